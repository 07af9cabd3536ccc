"""Post-incident safety audit of one recording against ISO/TS 15066 (``dsec-replay audit``).

The audit turns an :class:`~dsec_replay.analysis.Analysis` into a verdict per contact event and
overall, with the evidence behind each number. Rules (see ``docs/audit.md``):

* **event**: a body part within :data:`CONTACT_GAP_M` (5 mm) of any robot primitive in the
  *recorded* source's pairs table; touching spells separated by less than
  :data:`MERGE_GAP_S` are one event (bounces of one collision).
* **force evidence**: the wrist wrench magnitude ``|F|`` (N) over the event when every link
  touched is rigidly attached to the wrist sensor (``RobotModel.rigid_descendants``) ("measured");
  otherwise the momentum observer's force at the contact point where the recording has every
  DOF's effort ("estimated", dsec_replay/estimate.py); otherwise a transient event falls back to
  the *predicted* impact force F_imp (N) of the approach (at most :data:`APPROACH_WINDOW_S`
  before onset).
* **classification**: transient when the event lasted < :data:`TRANSIENT_MAX_S` (0.5 s), ended
  before the recording did and the part was not pinned between two robot links (opposing
  contact directions at the same time); quasi-static otherwise (conservative when unknown).
* **checks**: the onset (impact) is always a transient phase: relative speed against
  ``F_T / sqrt(mu k)`` and transferred energy ``1/2 mu v_rel^2`` against Table A.4 (or
  ``F_T^2/(2k)``) via :func:`~dsec_replay.physics.iso15066.check_contact`; the peak force against
  F_T (transient) or F_QS (quasi-static).
* **verdict**: FAIL when any usable check fails; otherwise INCONCLUSIVE when evidence is missing
  (no force, part not tracked, recording damaged at the event); otherwise PASS.

``audit.json`` is canonical: sorted keys, floats rounded to 6 significant digits, no
timestamps and no absolute paths, so the same input and command give the same bytes.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from dsec_replay.errors import InputError, UsageError
from dsec_replay.metrics.blocks import unique_times
from dsec_replay.physics.body_model import BodyModel, BodyRegion, load_body_model
from dsec_replay.physics.iso15066 import check_contact

if TYPE_CHECKING:
    from dsec_replay.analysis import Analysis

SCHEMA_VERSION = 1
#: A body part closer than this to the robot (m) is in contact.
CONTACT_GAP_M = 0.005
#: Touching spells closer together than this (s) are one event.
MERGE_GAP_S = 0.1
#: A contact shorter than this (s), with a free body part, is transient (ISO/TS 15066 5.5.5).
TRANSIENT_MAX_S = 0.5
#: The approach window (s) before onset over which the impact speed / F_imp are taken.
APPROACH_WINDOW_S = 0.05
#: E_j <= Ē_j is checked over this window (s) before onset.
BOUND_WINDOW_S = 1.0
#: An event ending within this time (s) of the end of a damaged recording is unreliable.
DAMAGE_WINDOW_S = 0.5
#: A tracking gap (s) longer than this around the event makes the part "not tracked" (3 frames at 30 Hz).
MAX_TRACK_GAP_S = 0.1
#: Relative tolerance of the E_j <= Ē_j check (floating point of the recomputation).
BOUND_RTOL = 1e-9

#: The pairs-table columns the audit reads: selected once, so that the per-part and per-event row
#: selections copy these 15 columns and not the table's ~40 (on a 120 s recording 2.0 -> 0.9 CPU s).
AUDIT_COLUMNS = ("time_ns", "pair", "robot_link", "body_part", "body_region", "distance_m", "f_imp_n", "v_rel_mps",
                 "m_eff_kg", "danger_index_j", "energy_j", "energy_bound_j", "rx", "ry", "rz")  # fmt: skip

PASS = "PASS"
FAIL = "FAIL"
INCONCLUSIVE = "INCONCLUSIVE"


def _num(x: Any) -> float | None:
    """A finite float rounded to 6 significant digits, or ``None`` (never NaN/inf in JSON)."""
    if x is None:
        return None
    try:
        v = float(x)
    except (TypeError, ValueError):
        return None
    if not math.isfinite(v):
        return None
    return float(f"{v:.6g}") + 0.0  # + 0.0 turns -0.0 into 0.0


def canonical(obj: Any) -> Any:
    """Recursively round floats (see :func:`_num`) and turn numpy scalars/tuples into JSON types."""
    if isinstance(obj, dict):
        return {str(k): canonical(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [canonical(v) for v in obj]
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return _num(obj)
    if obj is None or isinstance(obj, str):
        return obj
    return str(obj)


def dumps(obj: Any) -> str:
    """The canonical JSON text of ``obj`` (sorted keys, 2-space indent, trailing newline)."""
    return json.dumps(canonical(obj), sort_keys=True, indent=2, ensure_ascii=False, allow_nan=False) + "\n"


@dataclass(frozen=True)
class AuditOptions:
    """What the audit was asked for.

    Attributes:
        body_region: ``None`` (each part's own region), a region for every part (``"hand"``) or
            ``"PART=REGION,PART=REGION"`` overrides; resolved through the body model.
        command: the command line as given (recorded verbatim in ``audit.json``).
    """

    body_region: str | None = None
    command: str = ""


def _region_overrides(spec: str | None, body_model: BodyModel, parts: list[str]) -> dict[str, BodyRegion]:
    if not spec:
        return {}
    try:
        return _parse_overrides(spec, body_model, parts)
    except InputError as err:
        msg = f"--body-region: {err}"
        raise UsageError(msg) from err


def _parse_overrides(spec: str, body_model: BodyModel, parts: list[str]) -> dict[str, BodyRegion]:
    if "=" not in spec:
        region = body_model.region(spec.strip())
        return {p: region for p in parts}
    out: dict[str, BodyRegion] = {}
    for item in spec.split(","):
        if not item.strip():
            continue
        if "=" not in item:
            msg = f"--body-region wants REGION or PART=REGION[,PART=REGION], got {spec!r}"
            raise UsageError(msg)
        part, reg = (s.strip() for s in item.split("=", 1))
        if part not in parts:
            msg = f"--body-region: no tracked body part {part!r}; tracked: {', '.join(parts) or '(none)'}"
            raise UsageError(msg)
        out[part] = body_model.region(reg)
    return out


def _spells(mask: np.ndarray, t_s: np.ndarray) -> list[tuple[int, int]]:
    """Index ranges [a, b] (inclusive) where ``mask`` holds, merging gaps < MERGE_GAP_S (s)."""
    if not mask.any():
        return []
    starts = np.where(mask & ~np.r_[False, mask[:-1]])[0]
    ends = np.where(mask & ~np.r_[mask[1:], False])[0]
    merged: list[tuple[int, int]] = []
    for a, b in zip(starts.tolist(), ends.tolist(), strict=True):
        if merged and t_s[a] - t_s[merged[-1][1]] < MERGE_GAP_S:
            merged[-1] = (merged[-1][0], b)
        else:
            merged.append((a, b))
    return merged


def _wrench_magnitude_n(robot: pd.DataFrame) -> pd.Series | None:
    cols = ["wrench_fx_n", "wrench_fy_n", "wrench_fz_n"]
    if not all(c in robot for c in cols):
        return None
    mag = pd.Series(np.linalg.norm(robot[cols].to_numpy(dtype=float), axis=1), index=robot["time_ns"].to_numpy())
    if not np.isfinite(mag.to_numpy()).any():
        return None
    return mag


def _between(series: pd.Series, lo: int, hi: int) -> np.ndarray:
    """The values of ``series`` with lo <= index <= hi (by binary search on a sorted index: a
    comparison of the whole index per contact made the audit quadratic in the run's length)."""
    index = series.index.to_numpy()
    if series.index.is_monotonic_increasing:
        return series.to_numpy()[int(np.searchsorted(index, lo, "left")) : int(np.searchsorted(index, hi, "right"))]
    return series.to_numpy()[(index >= lo) & (index <= hi)]


def _pinned(touch: pd.DataFrame) -> bool:
    """Whether two robot links touched the part at the same instant from opposing directions.

    Every two rows of one instant are compared at once (rows sorted by time, each row against
    the later rows of its instant): a loop over the instants took seconds on a long contact.
    """
    if len(touch) < 2:
        return False
    t = touch["time_ns"].to_numpy()
    order = np.argsort(t, kind="stable")
    t = t[order]
    links = pd.factorize(touch["robot_link"])[0][order]
    r = touch[["rx", "ry", "rz"]].to_numpy(dtype=float)[order]
    ends = np.searchsorted(t, t, side="right")  # one past each row's instant
    width = int((ends - np.arange(len(t))).max())
    for k in range(1, width):  # row i against row i + k of the same instant
        i = np.flatnonzero(np.arange(len(t)) + k < ends)
        j = i + k
        if np.any((links[i] != links[j]) & (np.einsum("nk,nk->n", r[i], r[j]) < 0.0)):
            return True
    return False


def _counterfactual(metrics: dict[str, Any], part: str, force_limit_n: float) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for source in ("fi", "bec", "dsec"):
        s = metrics.get("sources", {}).get(source)
        if s is None:
            continue
        contacts = [c for c in s.get("contacts") or [] if isinstance(c, dict) and c.get("body_part") == part]
        peaks = [float(c["peak_force_n"]) for c in contacts if c.get("peak_force_n") is not None]
        peak = max(peaks) if peaks else 0.0
        out[source] = {
            "contacts": len(contacts),
            "first_start_s": min((float(c["start_s"]) for c in contacts), default=None),
            "peak_force_n": peak,
            "force_limit_n": force_limit_n,
            "within_force_limit": peak <= force_limit_n,
        }
    return out


def _rows_between(rows: pd.DataFrame, order: tuple[np.ndarray, np.ndarray], lo_ns: int, hi_ns: int) -> pd.DataFrame:
    """The rows of one body part with lo_ns <= time_ns <= hi_ns, in their order; ``rows``: the
    pairs table, ``order``: the part's positions in it in stable time order and their times sorted
    (:func:`_time_order`, once per body part)."""
    positions, ts = order
    picked = np.sort(positions[int(np.searchsorted(ts, lo_ns, "left")) : int(np.searchsorted(ts, hi_ns, "right"))])
    return rows.iloc[picked]


def _time_order(times_ns: np.ndarray, positions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``positions`` (ascending, of rows whose times are ``times_ns[positions]``) in stable time
    order, and their times in that order."""
    t = times_ns[positions]
    order = np.argsort(t, kind="stable")
    return positions[order], t[order]


def _event(
    analysis: Analysis,
    part: str,
    region: BodyRegion,
    rows: pd.DataFrame,
    span: tuple[int, int],
    times_ns: np.ndarray,
    wrench: pd.Series | None,
    sensed: set[str],
    order: tuple[np.ndarray, np.ndarray],
    period_s: float,
) -> dict[str, Any]:
    """One contact event's record (``period_s``: the run table's sample period, computed once per audit)."""
    frame = analysis.run_table.frame
    t0 = int(frame.index[0])
    t_end = int(frame.index[-1])
    a, b = span
    start_ns, end_ns = int(times_ns[a]), int(times_ns[b])
    lo_ns = start_ns - int(APPROACH_WINDOW_S * 1e9)
    # the part's rows from the earliest window (approach, bound) to the end of the event, in their table order (the
    # same rows as filtering the whole table, found by the sorted times: per event the filters
    # made the audit quadratic in the run's length, 40 s of a 10-minute recording)
    rows = _rows_between(rows, order, start_ns - int(max(APPROACH_WINDOW_S, BOUND_WINDOW_S) * 1e9), end_ns)
    # the selections below on the window's numpy columns (pandas' boolean Series cost ~10 ms per event)
    t_rows = rows["time_ns"].to_numpy()
    touch = rows.iloc[np.flatnonzero((t_rows >= start_ns) & (t_rows <= end_ns)
                                     & (rows["distance_m"].to_numpy() < CONTACT_GAP_M))]  # fmt: skip
    links = sorted(set(touch["robot_link"].astype(str)))
    deepest = touch.loc[touch["distance_m"].idxmin()]
    first = touch[touch["time_ns"] == touch["time_ns"].min()]
    onset_pair = str(first.loc[first["distance_m"].idxmin(), "pair"])
    duration_s = (end_ns - start_ns) * 1e-9
    runs_to_end = end_ns >= t_end
    pinned = _pinned(touch)
    transient = duration_s < TRANSIENT_MAX_S and not pinned and not runs_to_end
    if pinned:
        why = "the part was pinned between two robot links (opposing contact directions)"
    elif duration_s >= TRANSIENT_MAX_S:
        why = f"the contact lasted {duration_s:.3f} s >= {TRANSIENT_MAX_S} s"
    elif runs_to_end:
        why = "the contact was still on when the recording ended (duration unknown): quasi-static, conservative"
    else:
        why = f"the contact lasted {duration_s:.3f} s < {TRANSIENT_MAX_S} s and the part was free to move away"
    force_limit_n = region.force_limit_n(transient=transient)
    notes: list[str] = []
    reasons: list[str] = []
    inconclusive: list[str] = []

    # tracking of the part around the event (approach window to end)
    gap_col = f"gap_{part}"
    index = frame.index.to_numpy()
    window = frame.iloc[int(np.searchsorted(index, lo_ns, "left")) : int(np.searchsorted(index, end_ns, "right"))]
    coords = [f"{part}_{c}" for c in "xyz"]
    if gap_col in window:
        missing = window[gap_col].astype(bool).to_numpy()
    elif all(c in window for c in coords):
        missing = (~np.isfinite(window[coords].to_numpy(dtype=float))).any(axis=1)
    else:
        missing = np.ones(len(window), dtype=bool)
    if len(window) == 0:
        missing = np.ones(1, dtype=bool)
    longest_gap_s = _longest_run(missing) * period_s
    untracked = int(missing.sum())
    tracked = longest_gap_s <= MAX_TRACK_GAP_S and not bool(missing.all())
    if not tracked:
        inconclusive.append(f"body part {part} not tracked at the event ({untracked} samples without data, "
                            f"longest gap {longest_gap_s:.3f} s > {MAX_TRACK_GAP_S} s)")

    # approach: the onset pair over APPROACH_WINDOW_S before onset (inclusive)
    pair_rows = rows.iloc[np.flatnonzero((rows["pair"] == onset_pair).to_numpy() & (t_rows >= lo_ns) & (t_rows <= start_ns))]
    impact: dict[str, Any] = {"pair": onset_pair}
    check = None
    f_imp = None
    if tracked and len(pair_rows):
        best = pair_rows.loc[pair_rows["f_imp_n"].idxmax()]
        v_rel = float(best["v_rel_mps"])
        m_r = float(best["m_eff_kg"])
        f_imp = float(best["f_imp_n"])
        if math.isfinite(v_rel) and math.isfinite(f_imp) and not (m_r <= 0.0 or math.isnan(m_r)):
            check = check_contact(region, peak_force_n=max(f_imp, 0.0), v_rel_mps=max(v_rel, 0.0), m_r_kg=m_r,
                                  transient=True)  # fmt: skip
            impact.update({
                "time_s": (int(best["time_ns"]) - t0) * 1e-9,
                "v_rel_mps": max(v_rel, 0.0), "m_r_kg": m_r if math.isfinite(m_r) else None,
                "m_r_infinite": not math.isfinite(m_r), "mu_kg": check.mu_kg,
                "predicted_f_imp_n": f_imp,
                "speed_limit_mps": check.speed_limit_mps, "speed_ok": check.speed_ok,
                "energy_j": check.energy_j, "energy_limit_j": check.energy_limit_j,
                "energy_limit_source": check.energy_limit_source, "energy_ok": check.energy_ok,
            })  # fmt: skip
            if not check.speed_ok:
                reasons.append(
                    f"relative speed {check.speed_mps:.3f} m/s > permissible {check.speed_limit_mps:.3f} m/s")
            if not check.energy_ok:
                reasons.append(f"transferred energy {check.energy_j:.3f} J > {check.energy_limit_j:.3f} J "
                               f"({check.energy_limit_source})")  # fmt: skip
            if check.verdict == "not_permissible":
                reasons.append(f"transient contact with {region.name} is not permissible (ISO/TS 15066 A.3.2)")
        else:
            f_imp = None
    if check is None and tracked:
        inconclusive.append("no usable approach sample (relative speed / reflected mass) before the contact")
    starts_with_recording = start_ns <= t0
    if starts_with_recording:
        inconclusive.append("the contact was already on when the recording started: its onset (impact speed, "
                            "energy) was not recorded")  # fmt: skip

    # force evidence
    measured = wrench is not None and bool(links) and all(lk in sensed for lk in links)
    force: dict[str, Any] = {"limit_n": force_limit_n}
    if measured:
        assert wrench is not None
        seg = _between(wrench, start_ns, end_ns)
        seg = seg[np.isfinite(seg)]
        if len(seg):
            force.update({"kind": "measured", "source": "wrist wrench |F|", "peak_n": float(seg.max())})
        else:
            measured = False
            notes.append("the wrist sensor has no sample during the event")
    if not measured:
        if wrench is None:
            notes.append("no wrench topic in the recording: no measured force")
        elif not all(lk in sensed for lk in links):
            notes.append(f"contact on {', '.join(lk for lk in links if lk not in sensed)}: "
                         "not measured by the wrist sensor")  # fmt: skip
        est = _estimated_peak(analysis, touch, start_ns, end_ns)
        if est is not None and transient and f_imp is not None and f_imp > est:
            # the observer's lag (5 ms) flattens a short impact: the closed-form impact peak is larger,
            # and the conservative of the two is judged
            force.update({"kind": "predicted", "peak_n": f_imp, "estimated_n": est,
                          "source": "F_imp = v_rel sqrt(k mu) before onset (above the observer's estimate)"})
        elif est is not None:
            force.update({"kind": "estimated", "peak_n": est, "predicted_n": f_imp,
                          "source": "momentum observer on the recorded joint efforts, F = (J^T)+ r at the contact point"})
        elif transient and f_imp is not None:
            force.update({"kind": "predicted", "source": "F_imp = v_rel sqrt(k mu) before onset", "peak_n": f_imp})
        else:
            force.update({"kind": "none", "source": None, "peak_n": None})
            if not transient and f_imp is not None:
                inconclusive.append("no force measurement, and the predicted impact force does not bound a "
                                    "quasi-static contact force")  # fmt: skip
            else:
                inconclusive.append("no force measurement and no usable prediction")
    peak = force.get("peak_n")
    force["ok"] = None if peak is None else bool(peak <= force_limit_n)
    if peak is not None and peak > force_limit_n:
        reasons.append(f"{force['kind']} {'transient' if transient else 'quasi-static'} peak force "
                       f"{peak:.1f} N > limit {force_limit_n:.1f} N")  # fmt: skip
    if force.get("kind") == "predicted" and f_imp is not None and not transient and f_imp > region.transient_force_limit_n():
        reasons.append(f"predicted impact force {f_imp:.1f} N > transient limit "
                       f"{region.transient_force_limit_n():.1f} N")  # fmt: skip

    # Danger Index and E_j <= Ē_j before onset
    bound_ns = start_ns - int(BOUND_WINDOW_S * 1e9)
    di = rows["danger_index_j"].to_numpy(dtype=float)[(t_rows >= bound_ns) & (t_rows <= end_ns)]
    di_inf = bool(np.isinf(di).any())
    di_fin = di[np.isfinite(di)]
    in_before = (t_rows >= bound_ns) & (t_rows < start_ns)
    t_before = t_rows[in_before]
    e = rows["energy_j"].to_numpy(dtype=float)[in_before]
    eb = rows["energy_bound_j"].to_numpy(dtype=float)[in_before]
    ok_mask = e <= eb * (1.0 + BOUND_RTOL) + 1e-12
    excess = e - eb
    bound: dict[str, Any] = {
        "window_s": BOUND_WINDOW_S,
        "samples": int(np.unique(t_before).size),
        "held": bool(ok_mask.all()) if len(e) else None,
        "max_excess_j": float(np.max(excess)) if len(e) else None,
        "time_over_bound_s": (int(np.unique(t_before[~ok_mask]).size) * period_s) if len(e) else None,
    }
    if not len(e):
        notes.append("no recorded samples in the second before the contact")

    # recording damage at the event
    health = analysis.run_table.header.get("health") or {}
    damaged = bool(health.get("recovered") or health.get("truncated"))
    if damaged and (t_end - end_ns) * 1e-9 <= DAMAGE_WINDOW_S:
        inconclusive.append(f"recording damaged (recovered/truncated) and the event is within the last "
                            f"{DAMAGE_WINDOW_S} s of what was read")  # fmt: skip

    for lost in lost_spans(health, t0):
        lo, hi = lost["start_ns"], lost["end_ns"]
        if lo is None or hi is None or (lo <= end_ns and hi >= start_ns - int(APPROACH_WINDOW_S * 1e9)):
            inconclusive.append(f"data lost at the event: {lost['what']}")

    verdict = FAIL if reasons else (INCONCLUSIVE if inconclusive else PASS)
    return {
        "body_part": part,
        "body_region": region.id,
        "region_profile": region.source,
        "robot_links": links,
        "robot_link": str(deepest["robot_link"]),
        "onset_pair": onset_pair,
        "start_s": (start_ns - t0) * 1e-9,
        "end_s": (end_ns - t0) * 1e-9,
        "duration_s": duration_s,
        "ends_with_recording": runs_to_end,
        "starts_with_recording": starts_with_recording,
        "min_distance_m": float(deepest["distance_m"]),
        "classification": {"kind": "transient" if transient else "quasi-static", "pinned": pinned, "reason": why},
        "force": force,
        "impact": impact,
        "peak_danger_index_j": float(di_fin.max()) if len(di_fin) else None,
        "danger_index_infinite": di_inf,
        "energy_bound_before_contact": bound,
        "counterfactual": _counterfactual(analysis.metrics, part, force_limit_n),
        "verdict": verdict,
        "reasons": reasons if verdict == FAIL else inconclusive if verdict == INCONCLUSIVE else [],
        "also_inconclusive": inconclusive if verdict == FAIL else [],
        "notes": notes,
    }


def _estimated_peak(analysis: Analysis, touch: pd.DataFrame, start_ns: int, end_ns: int) -> float | None:
    """The momentum observer's largest normal force (N) over the event on the pairs that touched,
    where the analysis has an estimate (every DOF's effort recorded), else None."""
    est = getattr(analysis, "estimated_force_n", None) or {}
    pairs = [p for p in sorted(set(touch["pair"].astype(str))) if p in est]
    if not pairs:
        return None
    rec = analysis.source_pairs("recorded")
    peak = 0.0
    for p in pairs:
        t = rec.loc[rec["pair"] == p, "time_ns"].to_numpy()
        f = np.asarray(est[p], dtype=float)
        if len(f) != len(t):
            continue
        sel = (t >= start_ns) & (t <= end_ns)
        if sel.any():
            peak = max(peak, float(np.max(f[sel])))
    return peak


def lost_spans(health: dict[str, Any], t0_ns: int) -> list[dict[str, Any]]:
    """The recording's lost data (skipped chunks) with times relative to ``t0_ns`` added (s)."""
    out = []
    for lost in health.get("lost") or []:
        lo, hi = lost.get("start_ns"), lost.get("end_ns")
        out.append({**lost, "start_s": None if lo is None else (lo - t0_ns) * 1e-9,
                    "end_s": None if hi is None else (hi - t0_ns) * 1e-9})  # fmt: skip
    return out


def _lost_note(lost: dict[str, Any]) -> str:
    if lost["start_s"] is None:
        return f"{lost['what']} (time span unknown)"
    return f"{lost['what']} ({lost['start_s']:.3f}-{lost['end_s']:.3f} s of the run)"


def _longest_run(mask: np.ndarray) -> int:
    """Length (samples) of the longest run of ``True`` in ``mask``."""
    best = cur = 0
    for m in mask.tolist():
        cur = cur + 1 if m else 0
        best = max(best, cur)
    return best


def _period_s(frame: pd.DataFrame) -> float:
    idx = frame.index.to_numpy()
    if len(idx) < 2:
        return 0.0
    return float(np.median(np.diff(idx))) * 1e-9


def audit_analysis(analysis: Analysis, options: AuditOptions | None = None,
                   body_model: BodyModel | None = None) -> dict[str, Any]:  # fmt: skip
    """The audit document (plain JSON types, not yet rounded) for one analysed recording."""
    options = options or AuditOptions()
    body_model = body_model or load_body_model()
    pairs = analysis.source_pairs("recorded")
    pairs = pairs[[c for c in AUDIT_COLUMNS if c in pairs]]
    parts = sorted({str(p) for p in pairs["body_part"].unique()})  # (not a Python set of every row's name)
    overrides = _region_overrides(options.body_region, body_model, parts)
    wrench = _wrench_magnitude_n(analysis.robot[analysis.robot["source"] == "recorded"])
    sensed = set(analysis.metrics.get("model", {}).get("sensed_links", []))  # the run's sensor link and its rigid children
    times_ns = unique_times(pairs)
    period_s = _period_s(analysis.run_table.frame)
    t_s = (times_ns - times_ns[0]) * 1e-9 if len(times_ns) else np.zeros(0)
    events: list[dict[str, Any]] = []
    # each part's rows by their positions in ``pairs``, not as a copy of its rows: the events take
    # their windows' rows from the whole table (a part's rows were ~half the recorded table, two
    # alive at once in this loop)
    row_times = pairs["time_ns"].to_numpy()
    distance = pairs["distance_m"].to_numpy()
    part_codes, part_names = pd.factorize(pairs["body_part"], sort=False)
    for part in parts:
        positions = np.flatnonzero(part_codes == list(map(str, part_names)).index(part))
        order = _time_order(row_times, positions)
        region = overrides.get(part) or body_model.region(str(pairs["body_region"].iloc[positions[0]]))
        closest = (pd.DataFrame({"time_ns": row_times[positions], "distance_m": distance[positions]})
                   .groupby("time_ns")["distance_m"].min().reindex(times_ns))  # fmt: skip
        mask = (closest.to_numpy() < CONTACT_GAP_M) & np.isfinite(closest.to_numpy())
        for span in _spells(mask, t_s):
            events.append(_event(analysis, part, region, pairs, span, times_ns, wrench, sensed, order, period_s))
    events.sort(key=lambda e: (e["start_s"], e["body_part"]))
    for i, ev in enumerate(events, start=1):
        ev["id"] = i
    verdicts = [e["verdict"] for e in events]
    overall = FAIL if FAIL in verdicts else INCONCLUSIVE if INCONCLUSIVE in verdicts else PASS
    notes = []
    health = analysis.run_table.header.get("health") or {}
    lost = lost_spans(health, int(analysis.run_table.frame.index[0]))
    if lost and overall == PASS:
        overall = INCONCLUSIVE
        notes.append(f"the recording lost data ({len(lost)} loss(es): skipped chunks, a cut, undecodable or missing values): a contact in what was lost "
                     f"cannot be excluded, so the run cannot PASS; first: {_lost_note(lost[0])}")  # fmt: skip
    elif lost:
        notes.append(f"the recording lost data ({len(lost)} loss(es): skipped chunks, a cut, undecodable or missing values); first: {_lost_note(lost[0])}")
    if not events:
        notes.append(f"no contact: no body part came within {CONTACT_GAP_M * 1e3:.0f} mm of the robot")
    m = analysis.metrics
    run_info = m.get("run_info") or {}
    return {
        "schema_version": SCHEMA_VERSION,
        "command": options.command,
        "input": {
            "name": Path(str(m["input"]["path"])).name,
            "sha256": m["input"]["sha256"],
            "format": m["input"]["format"],
            "duration_s": m["input"]["duration_s"],
            "recovered": bool(health.get("recovered")),
            "truncated": bool(health.get("truncated")),
            "skipped_chunks": int(health.get("skipped_chunks") or 0),
            "lost": [{k: v for k, v in x.items() if k != "start_ns" and k != "end_ns"} for x in lost],
            "data_loss": bool(lost),
        },
        "tool": m["tool"],
        "model": m["model"],
        "config": {
            **m["config"],
            "body_model": body_model.profile,
            "body_region": options.body_region,
            "rules": {
                "contact_gap_m": CONTACT_GAP_M, "merge_gap_s": MERGE_GAP_S, "transient_max_s": TRANSIENT_MAX_S,
                "approach_window_s": APPROACH_WINDOW_S, "bound_window_s": BOUND_WINDOW_S,
                "damage_window_s": DAMAGE_WINDOW_S, "max_track_gap_s": MAX_TRACK_GAP_S, "force_sensor_link": "arm_ft_link",
                "sensed_links": sorted(sensed),
            },
        },
        "run_info_summary": run_info.get("summary") if isinstance(run_info, dict) else None,
        "counterfactual_sources": sorted(k for k in m.get("sources", {}) if k != "recorded"),
        "events": events,
        "overall": {"verdict": overall, "events": len(events),
                    "counts": {v: verdicts.count(v) for v in (PASS, FAIL, INCONCLUSIVE)}, "notes": notes},
    }


__all__ = [
    "FAIL",
    "INCONCLUSIVE",
    "PASS",
    "AuditOptions",
    "audit_analysis",
    "canonical",
    "dumps",
]

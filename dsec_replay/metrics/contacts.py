"""Contact windows per pair and one record per contact (docs/metrics.md, "Contacts").

A contact is a spell of samples at which a pair touches, by the best evidence available for
that pair:

* ``measured``: the pair's link is seen by a force/torque sensor and the recording has its
  wrench: the measured force exceeds the sensor's own level away from contacts by
  :data:`FORCE_RISE_N` while the pair is the body part's closest sensed pair and within
  :data:`SENSED_CONTACT_GAP_M` (twice the 1 cm tracking error: a tracked hand lags the real one
  while it is being pushed, so a tighter gap would miss the impact peak);
* ``simulated``: a counterfactual, where the simulator knows the pair's contact force (> 0);
* ``predicted``: anything else touches when the recomputed distance is <= 0; the only force
  there is the prediction F_imp = v_rel sqrt(k mu) (eq. 23) at the instant of impact.

One contact = one row: the touching spells of one body part (over every pair of the source that
touches it, e.g. the two capsule ends at an elbow) less than :data:`MERGE_GAP_S` apart are one
contact, its ``bounces`` counted, its start/end spanning all of them, every source (recorded and
replays) merged the same way. The row's ``pair`` is the first pair to touch (among the pairs with
the best evidence); ``pairs`` lists every pair that touched. Its ``peak_force_n`` is the largest
force at one contact point (one pair), as ISO/TS 15066 limits a contact, ``total_peak_force_n`` the
largest sum over its touching pairs (the same where one pair touches at a time: a sensor, the observer).
The impact instant is the last sample at or before the row pair's first touch with a
positive distance (the approach): the impact speed, predicted F_imp and Danger Index are read
there, and compared with the peak of the first bounce (``impact_peak_force_n``: the transient
impact the closed form describes; the contact's ``peak_force_n`` also covers the push that may
follow). Each contact carries its body region's ISO/TS 15066 limits; the worst contact of a source
is the one with the largest peak force relative to its region's transient limit F_T.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from dsec_replay.metrics.blocks import pair_groups
from dsec_replay.physics import impact
from dsec_replay.physics.body_model import BodyModel
from dsec_replay.physics.observer import detect_contact, free_motion_threshold

#: A pair on a sensed link within this distance (m) of the body part may be in contact.
SENSED_CONTACT_GAP_M = 0.02
#: The measured force must exceed its level away from contacts by this much (N) to be a contact.
FORCE_RISE_N = 5.0
#: Spells of one body part closer together than this (s) are one contact (its bounces). A bounce
#: lasts the contact half-period pi sqrt(mu/k) of the linear-spring model: 7.7 ms for the hand
#: (k = 75 kN/m, m_H = 0.6 kg, mu = 0.46 kg against the quick start's 1.9 kg end effector; its
#: replays' first bounces last 8-9 ms), 15-27 ms for the arm, chest and leg regions at that mass;
#: the gaps between the rebounds of one impact are of the same order (4-26 ms on the quick start).
#: 0.1 s is 13 hand half-periods: a longer gap is a separation (in 0.1 s the robot re-approaches
#: 2.5 cm at the 0.25 m/s reduced speed). Against a nearly immovable robot (the base bumper) the
#: heaviest regions reach 0.1-0.2 s half-periods, but then a bounce is itself one long spell.
MERGE_GAP_S = 0.1
#: "Away from contacts" for the sensor's own level: every sensed pair farther than this (m).
SENSOR_QUIET_DISTANCE_M = 0.05

FORCE_KINDS = ("measured", "simulated", "estimated", "predicted")


@dataclass(frozen=True)
class Evidence:
    """Per pair: where it touches and, where known, the contact force on the source's grid.

    Attributes:
        touching: pair -> (N,) bool.
        force_n: pair -> (N,) force magnitude (N) for measured/simulated pairs.
        kind: pair -> ``measured``, ``simulated`` or ``predicted``.
        note: a sentence saying how the windows were found (recorded in metrics.json).
    """

    touching: dict[str, NDArray[np.bool_]]
    force_n: dict[str, NDArray[np.float64]] = field(default_factory=dict)
    kind: dict[str, str] = field(default_factory=dict)
    note: str = ""
    estimated_n: dict[str, NDArray[np.float64]] = field(default_factory=dict)


def _by_pair(pairs: pd.DataFrame, groups: Mapping[str, pd.DataFrame] | None) -> Mapping[str, pd.DataFrame]:
    """``groups`` when the caller has them (:func:`~dsec_replay.metrics.blocks.pair_groups` of ``pairs``)."""
    return pair_groups(pairs) if groups is None else groups


def recorded_evidence(
    pairs: pd.DataFrame,
    wrench_force_n: NDArray[np.float64] | None,
    sensed_links: set[str],
    estimated_n: Mapping[str, NDArray[np.float64]] | None = None,
    groups: Mapping[str, pd.DataFrame] | None = None,
) -> Evidence:
    """Contact windows of a recorded source (one source's pairs table, pair blocks on one grid).

    Args:
        pairs: the recorded source's rows.
        wrench_force_n: (N,) measured force magnitude |F| (N) on the grid, or None.
        sensed_links: links whose contacts the force sensor measures.
        estimated_n: per pair the momentum observer's normal force (N) on the grid, where the
            recording has every DOF's effort (:mod:`dsec_replay.estimate`): pairs the sensor does
            not see get ``estimated`` windows from it (on above max(5 N, the free-motion
            threshold), off below half of it, the body part's closest such pair within 2 cm).
        groups: the table per pair, when the caller has it (:func:`~dsec_replay.metrics.blocks.pair_groups`).
    """
    groups = _by_pair(pairs, groups)
    touching: dict[str, NDArray[np.bool_]] = {}
    force: dict[str, NDArray[np.float64]] = {}
    kind: dict[str, str] = {}
    sensed = [p for p, g in groups.items() if str(g["robot_link"].iloc[0]) in sensed_links]
    level = None
    if wrench_force_n is not None and sensed and np.isfinite(wrench_force_n).any():
        far = np.ones(len(wrench_force_n), dtype=bool)
        for p in sensed:
            far &= groups[p]["distance_m"].to_numpy() > SENSOR_QUIET_DISTANCE_M
        quiet = wrench_force_n[far & np.isfinite(wrench_force_n)]
        level = float(np.median(quiet)) if quiet.size else 0.0
    # per body part and sample, its closest sensed pair: one measured force, one contact
    closest: dict[str, NDArray[np.bool_]] = {}
    parts: dict[str, list[str]] = {}
    for p in sensed:
        parts.setdefault(str(groups[p]["body_part"].iloc[0]), []).append(p)
    for plist in parts.values():
        dist = np.stack([groups[p]["distance_m"].to_numpy() for p in plist])
        best = np.argmin(dist, axis=0)
        for k, p in enumerate(plist):
            closest[p] = best == k
    estimated = dict(estimated_n or {})
    est_closest: dict[str, NDArray[np.bool_]] = {}
    est_parts: dict[str, list[str]] = {}
    for p in estimated:
        if p in groups and p not in sensed:
            est_parts.setdefault(str(groups[p]["body_part"].iloc[0]), []).append(p)
    for plist in est_parts.values():
        dist = np.stack([groups[p]["distance_m"].to_numpy() for p in plist])
        best = np.argmin(dist, axis=0)
        for k, p in enumerate(plist):
            est_closest[p] = best == k
    for p, g in groups.items():
        d = g["distance_m"].to_numpy()
        if p in sensed and level is not None and wrench_force_n is not None:
            f = np.nan_to_num(wrench_force_n, nan=0.0)
            touching[p] = closest[p] & (d <= SENSED_CONTACT_GAP_M) & (f >= level + FORCE_RISE_N)
            force[p] = f
            kind[p] = "measured"
        elif p in est_closest:
            f = estimated[p]
            free = d > SENSOR_QUIET_DISTANCE_M
            on = FORCE_RISE_N
            if free.sum() >= 20:
                on = max(on, float(free_motion_threshold(f, free)))
            touching[p] = est_closest[p] & (d <= SENSED_CONTACT_GAP_M) & detect_contact(f, on, 0.5 * on)
            force[p] = f
            kind[p] = "estimated"
        else:
            touching[p] = d <= 0.0
            kind[p] = "predicted"
    note = (
        f"sensed links ({', '.join(sorted(sensed_links)) or 'none'}): the body part's closest sensed pair, within "
        f"{SENSED_CONTACT_GAP_M * 1e3:.0f} mm, and measured |F| >= {FORCE_RISE_N:.0f} N above its level away from contacts"
        + (f" ({level:.1f} N)" if level is not None else " (no wrench: not used)")
        + ("; pairs the sensor does not see: momentum-observer force (joint efforts) rising above max(5 N, its "
           "free-motion threshold) within 20 mm" if est_closest else "")
        + "; other pairs: recomputed distance <= 0"
    )
    return Evidence(touching, force, kind, note, estimated)


def simulated_evidence(pairs: pd.DataFrame, contact_force_n: Mapping[str, NDArray[np.float64]],
                       groups: Mapping[str, pd.DataFrame] | None = None) -> Evidence:  # fmt: skip
    """Contact windows of a counterfactual: the simulator's contact force per pair (> 0)."""
    touching: dict[str, NDArray[np.bool_]] = {}
    force: dict[str, NDArray[np.float64]] = {}
    kind: dict[str, str] = {}
    for p, g in _by_pair(pairs, groups).items():
        f = contact_force_n.get(p)
        if f is None or len(f) != len(g):
            touching[p] = g["distance_m"].to_numpy() <= 0.0
            kind[p] = "predicted"
            continue
        f = np.nan_to_num(np.asarray(f, dtype=float), nan=0.0)
        touching[p] = f > 0.0
        force[p] = f
        kind[p] = "simulated"
    return Evidence(touching, force, kind, "simulated contact force of the pair > 0")


def _spells(mask: NDArray[np.bool_], t_ns: NDArray[np.int64]) -> list[tuple[int, int, int, int]]:
    """(first, last, bounces, end of the first bounce) index ranges where ``mask`` holds, spells
    less than MERGE_GAP_S apart merged into one contact."""
    if not mask.any():
        return []
    starts = np.flatnonzero(mask & ~np.r_[False, mask[:-1]])
    ends = np.flatnonzero(mask & ~np.r_[mask[1:], False])
    out: list[tuple[int, int, int, int]] = []
    for a, b in zip(starts.tolist(), ends.tolist(), strict=True):
        if out and (t_ns[a] - t_ns[out[-1][1]]) * 1e-9 < MERGE_GAP_S:
            out[-1] = (out[-1][0], b, out[-1][2] + 1, out[-1][3])
        else:
            out.append((a, b, 1, b))
    return out


#: Evidence preference for the row pair of a contact touched by several pairs (best first).
_KIND_RANK = {k: i for i, k in enumerate(("measured", "simulated", "estimated", "predicted"))}


def _part_groups(groups: Mapping[str, pd.DataFrame], evidence: Evidence) -> list[list[str]]:
    """Pairs that touch, grouped per body part (and time grid: one source's pairs share one)."""
    parts: dict[tuple[str, int], list[str]] = {}
    for p, g in groups.items():
        mask = evidence.touching.get(p)
        if mask is not None and len(mask) == len(g) and mask.any():
            parts.setdefault((str(g["body_part"].iloc[0]), len(g)), []).append(p)
    return list(parts.values())


def contact_events(pairs: pd.DataFrame, evidence: Evidence, body_model: BodyModel, t0_ns: int,
                   groups: Mapping[str, pd.DataFrame] | None = None) -> list[dict[str, Any]]:  # fmt: skip
    """One record per contact of one source (one body part, its bounces merged), ordered by start (docs/metrics.md)."""
    events: list[dict[str, Any]] = []
    groups = _by_pair(pairs, groups)
    columns: dict[str, dict[str, Any]] = {}  # per pair, once: a long run has hundreds of contacts per pair
    for plist in _part_groups(groups, evidence):
        t = groups[plist[0]]["time_ns"].to_numpy(dtype=np.int64)
        masks = {p: np.asarray(evidence.touching[p], dtype=bool) for p in plist}
        union = np.logical_or.reduce([masks[p] for p in plist])
        forced = [p for p in plist if evidence.kind.get(p) in ("measured", "simulated") and p in evidence.force_n]
        on = [np.where(masks[p], evidence.force_n[p], 0.0) for p in forced]
        force = (np.max(on, axis=0), np.sum(on, axis=0)) if on else None
        for a, b, bounces, b1 in _spells(union, t):
            touched = sorted((p for p in plist if masks[p][a : b + 1].any()),
                             key=lambda p: (int(np.argmax(masks[p][a : b + 1])), p))  # fmt: skip
            p = min(touched, key=lambda q: _KIND_RANK.get(evidence.kind.get(q, "predicted"), 3))
            first = a + int(np.argmax(masks[p][a : b + 1]))
            if p not in columns:
                columns[p] = _pair_columns(groups[p])
            events.append(_event(columns[p], evidence, body_model, t0_ns, (a, b, bounces, b1, first), touched,
                                 force if p in forced else None))  # fmt: skip
    events.sort(key=lambda e: (e["start_ns"], e["pair"]))
    return events


def _pair_columns(g: pd.DataFrame) -> dict[str, Any]:
    """What a contact's record reads of its row pair's table: the labels and the numeric columns."""
    out: dict[str, Any] = {c: str(g[c].iloc[0]) for c in ("pair", "robot_link", "body_part", "body_region")}
    for c in ("time_ns", "distance_m", "v_rel_mps", "f_imp_n", "m_eff_kg", "danger_index_j"):
        out[c] = g[c].to_numpy(dtype=np.int64 if c == "time_ns" else None)
    return out


def _event(g: dict[str, Any], evidence: Evidence, body_model: BodyModel, t0_ns: int,
           span: tuple[int, int, int, int, int], touched: list[str],
           force: tuple[NDArray[np.float64], NDArray[np.float64]] | None) -> dict[str, Any]:  # fmt: skip
    """The record of one contact: ``span`` = (first, last, bounces, end of the first bounce, first
    touch of the row pair, whose columns are ``g``: :func:`_pair_columns`); ``force`` = (largest
    pair force, sum over the pairs) on the body part (N) at each sample, where a force is known."""
    a, b, bounces, b1, first = span
    p = g["pair"]
    t = g["time_ns"]
    d = g["distance_m"]
    region = body_model.region(g["body_region"])
    f_t = region.transient_force_limit_n()
    kind = evidence.kind.get(p, "predicted")
    i = _last_apart(d, first)
    row = {c: g[c][i] for c in ("v_rel_mps", "f_imp_n", "m_eff_kg", "danger_index_j")}  # the impact sample
    v_rel = max(float(row["v_rel_mps"]), 0.0)
    f_pred = float(row["f_imp_n"])
    if force is not None:
        peak = float(np.max(force[0][a : b + 1]))
        first_peak = float(np.max(force[0][a : b1 + 1]))
        total_peak = float(np.max(force[1][a : b + 1]))
    else:
        peak = first_peak = total_peak = f_pred
    inv = 1.0 / float(row["m_eff_kg"])
    mu = float(impact.reduced_mass_from_inverse_kg(region.m_h_kg, inv))
    return {
        "pair": p,
        "pairs": touched,
        "robot_link": g["robot_link"],
        "body_part": g["body_part"],
        "body_region": region.id,
        "start_s": (int(t[a]) - t0_ns) * 1e-9,
        "start_ns": int(t[a]),
        "end_s": (int(t[b]) - t0_ns) * 1e-9,
        "duration_s": (int(t[b]) - int(t[a])) * 1e-9,
        "bounces": bounces,
        "impact_time_s": (int(t[i]) - t0_ns) * 1e-9,
        "impact_speed_mps": v_rel,
        "m_eff_kg": float(row["m_eff_kg"]),
        "predicted_impact_force_n": f_pred,
        "danger_index": float(row["danger_index_j"]),
        "transferred_energy_j": 0.5 * mu * v_rel**2,
        "peak_force_n": peak,
        "impact_peak_force_n": first_peak,
        "total_peak_force_n": total_peak,
        "force_kind": kind,
        "estimated_peak_force_n": float(np.max(evidence.estimated_n[p][a : b + 1])) if p in evidence.estimated_n else None,
        "limits": {
            "f_qs_n": region.f_qs_n,
            "f_t_n": f_t,
            "energy_limit_j": region.energy_limit_j(),
            "energy_limit_source": region.energy_limit_source(),
            "transient_permissible": region.transient_applicable,
        },
        "peak_over_f_t": peak / f_t,
        "within_transient_limit": bool(peak <= f_t),
    }


def _last_apart(d: NDArray[np.float64], first: int, chunk: int = 256) -> int:
    """The last index <= ``first`` with a positive distance (the impact sample), else ``first``;
    searched backwards from ``first`` in chunks (a scan from the run's start per contact was
    quadratic in the run's length)."""
    hi = first + 1
    while hi > 0:
        lo = max(hi - chunk, 0)
        apart = np.flatnonzero(d[lo:hi] > 0.0)
        if apart.size:
            return lo + int(apart[-1])
        hi = lo
    return first


def worst_contact(events: list[dict[str, Any]]) -> dict[str, Any] | None:
    """The contact with the largest peak force relative to its region's F_T (first on ties)."""
    if not events:
        return None
    best = max(events, key=lambda e: (e["peak_over_f_t"], -e["start_ns"]))
    return dict(best)


def contact_mask(time_ns: NDArray[np.int64], events: list[dict[str, Any]], t0_ns: int) -> NDArray[np.bool_]:
    """(N,) True where any contact of the list is on (start to end, inclusive).

    Sorted times (a source's unique times): each contact's window by binary search and one running
    sum (a full-length comparison per contact was quadratic in the run's length); else compared."""
    time_ns = np.asarray(time_ns)
    starts = np.array([e["start_ns"] for e in events], dtype=np.int64)
    ends = np.array([t0_ns + round(e["end_s"] * 1e9) for e in events], dtype=np.int64)
    if len(time_ns) > 1 and not bool(np.all(time_ns[1:] >= time_ns[:-1])):
        out = np.zeros(len(time_ns), dtype=bool)
        for lo, hi in zip(starts.tolist(), ends.tolist(), strict=True):
            out |= (time_ns >= lo) & (time_ns <= hi)
        return out
    cover = np.zeros(len(time_ns) + 1, dtype=np.int64)
    np.add.at(cover, np.searchsorted(time_ns, starts, "left"), 1)
    np.add.at(cover, np.searchsorted(time_ns, ends, "right"), -1)
    return np.cumsum(cover[:-1]) > 0

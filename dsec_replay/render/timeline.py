"""The Rerun ``.rrd`` timeline of ``dsec-replay analyze`` (rerun-sdk 0.41); see docs/timeline.md.

One recording (application id ``dsec_replay``) on the recording's own clock: a single timeline
``time`` of kind *timestamp* holding each source's ``time_ns`` (int64 ns since the Unix epoch;
the counterfactual sources on the simulator's 1 kHz grid from the same start). Entity paths use
the source labels of :mod:`dsec_replay.metrics.names` and characters Rerun accepts unescaped
(anything else in a name becomes ``_``), so no path carries a backslash:

* ``/world/<Source>/robot/<primitive>``: ``Transform3D`` of each collision primitive (forward
  kinematics of the ``robot`` table) and its static shape; ``/world/<Source>/human_points`` (the
  human point of each body part's closest pair), ``/world/<Source>/critical_arrow`` (``r_hj`` of
  the pair with the largest ``E_j / Ē_j``, coloured green < 0.8 <= amber < 1 <= red);
  ``/world/human/<part>``: the tracked body-part centres of the run table.
* ``/pairs/<Source>/<primitive>/<part>/<column>`` for the ``TOP_PAIRS`` pairs of each source
  (:func:`ranked_pairs`): the ``pairs`` table columns of ``PAIR_SERIES`` (distance, v_proj,
  E_j, Ē_j, F_imp, Danger Index, d_DSEC), the ISO/TS 15066 limits of the pair's body region as
  constant series (``iso_f_qs_n``, ``iso_f_t_n`` in N, ``iso_energy_limit_j`` in J) and, for a
  pair in contact, ``contact_peak_force_n``: one marker per contact at its peak force (N).
* ``/robot/<Source>/<column>``: ``ROBOT_SERIES`` (kinetic energy, contact force, BEC's damping,
  total external power) and ``energy_ratio_max`` (max over pairs of ``E_j / Ē_j``, capped at 1e6).
* ``/events/<Source>``: ``TextLog`` entries of each contact of metrics.json
  (``sources.<s>.contacts``): start, impact, peak and end, with pair, region, peak force and kind.

Size rule (the viewer cannot show more): scalar series are decimated per ``SCALAR_BUCKET_S``
(20 ms) bucket to the bucket's minimum and maximum sample, plus the first and last samples (at
most 100 points per second per series; the series' extremes, such as the peak contact force,
are kept exactly); the 3-D data is logged at ``POSE_RATE_HZ`` (30 Hz); shapes and styles once
(static). The file stays below :func:`size_budget_bytes` (2 MB + 0.12 MB per source-second).
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from dsec_replay.errors import InputError, UsageError
from dsec_replay.metrics.blocks import aligned_blocks
from dsec_replay.metrics.names import DAMPING_UNIT, source_label
from dsec_replay.model.distance import shape_world_placement
from dsec_replay.model.primitives import Box, Capsule, MeshHull, Primitive, Sphere
from dsec_replay.model.robot import BASE_COORDINATES
from dsec_replay.render.selection import (
    TOP_PAIRS,
    PairInfo,
    contacts_of,
    energy_ratio,
    pair_part,
    pairs_by_source,
    path_part,
    ranked_pairs,
    source_order,
    source_part,
)

if TYPE_CHECKING:
    from dsec_replay.analysis import Analysis
    from dsec_replay.model.robot import RobotModel
    from dsec_replay.render.timeline_worker import TimelineWorker

FloatArray = NDArray[np.float64]

APPLICATION_ID = "dsec_replay"
TIMELINE = "time"
#: Per-pair series: pairs-table column -> (label, unit).
PAIR_SERIES: dict[str, tuple[str, str]] = {
    "distance_m": ("distance", "m"),
    "v_proj_mps": ("v_proj", "m/s"),
    "energy_j": ("E_j", "J"),
    "energy_bound_j": ("Ē_j", "J"),
    "f_imp_n": ("F_imp predicted", "N"),
    "danger_index_j": ("Danger Index", "J"),
    "d_dsec_nspm": ("d_DSEC applied damping", DAMPING_UNIT),
}
#: ISO/TS 15066 limits of the pair's body region: entity leaf -> (label, unit).
LIMIT_SERIES: dict[str, tuple[str, str]] = {
    "iso_f_qs_n": ("ISO F_QS", "N"),
    "iso_f_t_n": ("ISO F_T", "N"),
    "iso_energy_limit_j": ("ISO energy limit", "J"),
}
#: BEC's damping column, by weighting (``recompute.bec_damping_column``): one of them is present.
BEC_DAMPING_COLUMNS = ("d_bec_per_s", "d_bec_nspm_or_nmsprad")
#: Per-source series: robot-table column -> (label, unit).
ROBOT_SERIES: dict[str, tuple[str, str]] = {
    "kinetic_energy_j": ("kinetic energy", "J"),
    "contact_force_n": ("contact force", "N"),
    "d_bec_per_s": ("d_BEC applied damping", "1/s"),
    "d_bec_nspm_or_nmsprad": ("d_BEC applied damping", f"{DAMPING_UNIT} or N m s/rad"),
    "p_ext_total_w": ("external power", "W"),
}
PEAK_MARKER = "contact_peak_force_n"
#: Scalar decimation: per bucket of this width (s) the minimum and maximum sample are kept.
SCALAR_BUCKET_S = 0.02
#: Rate (Hz) of the 3-D data (transforms, human points, arrows, tracked body parts).
POSE_RATE_HZ = 30.0
#: The documented size budget of a timeline (bytes): a fixed part (static shapes, styles and the
#: per-entity overhead) plus a part per second of each source's data (docs/timeline.md).
SIZE_BUDGET_BASE_BYTES = 2_000_000
SIZE_BUDGET_BYTES_PER_SOURCE_S = 120_000
#: Shortest drawn arrow (m), so that r_hj stays visible at contact.
MIN_ARROW_M = 0.05
#: Colour thresholds on E_j / Ē_j (-): green below AMBER_RATIO, amber below RED_RATIO, red above.
AMBER_RATIO = 0.8
RED_RATIO = 1.0
GREEN_RGBA = 0x2CA02CFF
AMBER_RGBA = 0xFFB000FF
RED_RGBA = 0xD62728FF
_RATIO_PLOT_CAP = 1e6
_HUMAN_POINT_RADIUS_M = 0.02
_HUMAN_RGBA = 0xE377C2A0
_SOURCE_RGBA = {"recorded": 0x7F7F7FFF, "fi": 0x1F77B4FF, "bec": 0x9467BDFF, "dsec": 0x17BECFFF}
_LIMIT_RGBA = {"iso_f_qs_n": 0xFF7F0EFF, "iso_f_t_n": 0xD62728FF, "iso_energy_limit_j": 0xD62728FF}


def size_budget_bytes(analysis: Analysis) -> int:
    """The documented upper bound (bytes) of the timeline of ``analysis``: the base plus
    ``SIZE_BUDGET_BYTES_PER_SOURCE_S`` per second covered by each source's robot table."""
    span = analysis.robot.groupby("source")["time_ns"].agg(lambda t: (t.max() - t.min()) * 1e-9)
    return int(SIZE_BUDGET_BASE_BYTES + SIZE_BUDGET_BYTES_PER_SOURCE_S * float(span.sum()))


def minmax_indices(
    time_ns: NDArray[np.int64], values: FloatArray, bucket_ns: int
) -> NDArray[np.int64]:
    """Indices kept of a time-sorted series: per ``bucket_ns`` bucket the first minimum and the
    first maximum sample, plus the first and last samples (every extreme survives exactly)."""
    n = len(time_ns)
    if n <= 2:
        return np.arange(n, dtype=np.int64)
    v = np.asarray(values, dtype=float)
    bucket = (np.asarray(time_ns, dtype=np.int64) - int(time_ns[0])) // max(int(bucket_ns), 1)
    new_run = np.r_[True, bucket[1:] != bucket[:-1]]
    starts = np.flatnonzero(new_run)  # time-sorted: each bucket is one run of samples
    run = np.cumsum(new_run) - 1  # the run of each sample
    # NaN sorts last (as in a sort): a bucket's extremes of its non-NaN values, its first sample if all
    # are NaN; O(n) (two sorts of the whole series cost ~12x more: 0.42 of the guidance timeline's 1.8 s)
    nan = np.isnan(v)
    lo = np.minimum.reduceat(np.where(nan, np.inf, v), starts)
    hi = np.maximum.reduceat(np.where(nan, -np.inf, v), starts)
    all_nan = np.add.reduceat((~nan).astype(np.int64), starts) == 0
    picks = [np.array([0, n - 1]), starts[all_nan]]
    for extreme in (lo, hi):
        hit = np.flatnonzero(v == extreme[run])
        first = hit[np.r_[True, run[hit][1:] != run[hit][:-1]]] if hit.size else hit  # the first per bucket
        picks.append(first)
    return np.unique(np.concatenate(picks)).astype(np.int64)


def stride_indices(time_ns: NDArray[np.int64], rate_hz: float) -> NDArray[np.int64]:
    """Indices of the first sample of each ``1/rate_hz`` slot (time-sorted ``time_ns``)."""
    if len(time_ns) < 2:
        return np.arange(len(time_ns), dtype=np.int64)
    slot = (np.asarray(time_ns, dtype=np.int64) - int(time_ns[0])) // round(1e9 / rate_hz)
    return np.flatnonzero(np.r_[True, slot[1:] != slot[:-1]]).astype(np.int64)


def ratio_colors(ratio: FloatArray) -> NDArray[np.uint32]:
    """Packed RGBA (``0xRRGGBBAA``) of ``E_j / Ē_j`` (-): green < 0.8, amber < 1, red >= 1."""
    r = np.asarray(ratio, dtype=float)
    out = np.full(r.shape, RED_RGBA, dtype=np.uint32)
    out[r < RED_RATIO] = AMBER_RGBA
    out[r < AMBER_RATIO] = GREEN_RGBA
    return out


def rotation_to_quaternion_xyzw(rot: FloatArray) -> FloatArray:
    """Unit quaternions ``(x, y, z, w)`` of rotation matrices ``rot`` (N, 3, 3), with w >= 0.

    Shepperd's method: the largest of ``4w², 4x², 4y², 4z²`` (trace and diagonal) picks the
    branch, so the division is never by a small number.
    """
    m = np.asarray(rot, dtype=float)
    tr = np.trace(m, axis1=1, axis2=2)
    d0, d1, d2 = m[:, 0, 0], m[:, 1, 1], m[:, 2, 2]
    branch = np.argmax(np.stack([tr, d0, d1, d2], axis=1), axis=1)
    # antisymmetric (a_*) and symmetric (s_*) off-diagonal sums
    a_x, a_y, a_z = m[:, 2, 1] - m[:, 1, 2], m[:, 0, 2] - m[:, 2, 0], m[:, 1, 0] - m[:, 0, 1]
    s_xy, s_xz, s_yz = m[:, 0, 1] + m[:, 1, 0], m[:, 0, 2] + m[:, 2, 0], m[:, 1, 2] + m[:, 2, 1]
    # 4 w^2, 4 x^2, 4 y^2, 4 z^2 of each branch, clipped at 0 (rounding)
    four_sq = np.stack(
        [1.0 + tr, 1.0 + d0 - d1 - d2, 1.0 + d1 - d0 - d2, 1.0 + d2 - d0 - d1], axis=1
    )
    s = 2.0 * np.sqrt(np.maximum(four_sq[np.arange(len(m)), branch], 1e-300))
    q = np.empty((len(m), 4))  # x, y, z, w
    cases = {
        0: (a_x / s, a_y / s, a_z / s, 0.25 * s),
        1: (0.25 * s, s_xy / s, s_xz / s, a_x / s),
        2: (s_xy / s, 0.25 * s, s_yz / s, a_y / s),
        3: (s_xz / s, s_yz / s, 0.25 * s, a_z / s),
    }
    for b, comps in cases.items():
        sel = branch == b
        q[sel] = np.stack(comps, axis=1)[sel]
    q[q[:, 3] < 0.0] *= -1.0
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def _index(rr: Any, time_ns: NDArray[np.int64]) -> list[Any]:
    """The ``time`` timeline (timestamps, ns since the Unix epoch) for ``send_columns``."""
    stamps = np.asarray(time_ns, dtype=np.int64).astype("datetime64[ns]")
    return [rr.TimeColumn(TIMELINE, timestamp=stamps)]


def _coordinates(robot: pd.DataFrame, model: RobotModel) -> FloatArray:
    cols = [n if n in BASE_COORDINATES else f"q_{n}" for n in model.coordinate_names]
    missing = [c for c in cols if c not in robot]
    if missing:
        msg = f"the robot table has no {missing[0]!r}: cannot place the robot in the timeline"
        raise InputError(msg)
    return robot[cols].to_numpy(dtype=float)


def primitive_world_poses(
    model: RobotModel, coords: FloatArray, primitives: Sequence[Primitive]
) -> list[tuple[FloatArray, FloatArray]]:
    """World placement of each primitive's shape frame: ``[(R (N,3,3), t (N,3) in m), ...]``."""
    kin = model.kinematics(coords)
    placements = {lk: model.link_placement(kin, lk) for lk in sorted({p.link for p in primitives})}
    return [shape_world_placement(*placements[p.link], p) for p in primitives]


def _shape_archetype(rr: Any, prim: Primitive, rgba: int) -> Any:
    shape = prim.shape
    if isinstance(shape, Capsule):
        # package: segment -L/2..+L/2 on local z; Rerun: 0..L, hence the shift
        return rr.Capsules3D(
            lengths=[shape.length_m],
            radii=[shape.radius_m],
            translations=[[0.0, 0.0, -0.5 * shape.length_m]],
            colors=[rgba],
        )
    if isinstance(shape, Box):
        return rr.Boxes3D(half_sizes=[list(shape.half_extents_m)], colors=[rgba], fill_mode="solid")
    if isinstance(shape, Sphere):
        r = shape.radius_m
        return rr.Ellipsoids3D(half_sizes=[[r, r, r]], colors=[rgba], fill_mode="solid")
    if isinstance(shape, MeshHull):  # a mesh's convex hull: its vertices as points
        return rr.Points3D(shape.vertices_m, colors=[rgba], radii=[0.002])
    msg = f"primitive {prim.name!r} has an unsupported shape {type(shape).__name__}"
    raise InputError(msg)


def _send_robot(
    rr: Any,
    rec: Any,
    source: str,
    robot: pd.DataFrame,
    model: RobotModel,
    primitives: Sequence[Primitive],
) -> None:
    coords = _coordinates(robot, model)
    t = robot["time_ns"].to_numpy(dtype=np.int64)
    finite = np.isfinite(coords).all(axis=1)  # a sample without a pose is not drawn
    coords, t = coords[finite], t[finite]
    keep = stride_indices(t, POSE_RATE_HZ)
    coords, t = coords[keep], t[keep]
    if not len(t):
        return
    rgba = _SOURCE_RGBA.get(source, 0x7F7F7FFF)
    poses = primitive_world_poses(model, coords, primitives)
    for prim, (rot, trans) in zip(primitives, poses, strict=True):
        entity = f"/world/{source_part(source)}/robot/{path_part(prim.name)}"
        columns = rr.Transform3D.columns(
            translation=trans, quaternion=rotation_to_quaternion_xyzw(rot)
        )
        rec.send_columns(entity, indexes=_index(rr, t), columns=columns, strict=True)
        rec.log(entity, _shape_archetype(rr, prim, rgba), static=True, strict=True)


def _send_human_and_arrows(rr: Any, rec: Any, source: str, pairs: pd.DataFrame) -> None:
    if not len(pairs):
        return
    cols = [c for c in ("time_ns", "pair", "primitive", "body_part", "distance_m", "energy_j", "energy_bound_j",
                        "hx", "hy", "hz", "px", "py", "pz", "rx", "ry", "rz") if c in pairs]  # fmt: skip
    aligned = aligned_blocks(pairs)
    if aligned is not None:  # the pose-rate instants' rows by position, in the table's order
        times, n_pairs = aligned
        keep = stride_indices(times, POSE_RATE_HZ)
        pairs = pairs[cols].iloc[(np.arange(n_pairs)[:, None] * len(times) + keep[None, :]).ravel()]
    else:
        times = np.sort(pairs["time_ns"].unique())
        pairs = pairs.loc[pairs["time_ns"].isin(times[stride_indices(times, POSE_RATE_HZ)]), cols]
    sub = pairs.sort_values(["time_ns", "body_part", "distance_m"], kind="stable")
    # human points: per (time, body part) the human point of the closest pair
    closest = sub.drop_duplicates(["time_ns", "body_part"], keep="first")
    counts = closest.groupby("time_ns", sort=True).size()
    points = rr.Points3D.columns(
        positions=closest[["hx", "hy", "hz"]].to_numpy(dtype=float),
        radii=np.full(len(closest), _HUMAN_POINT_RADIUS_M),
        labels=closest["body_part"].astype(str).tolist(),
    ).partition(counts.to_numpy())
    base = f"/world/{source_part(source)}"
    idx = _index(rr, counts.index.to_numpy(dtype=np.int64))
    rec.send_columns(f"{base}/human_points", indexes=idx, columns=points, strict=True)
    # arrow r_hj of the most critical pair (largest E_j / Ē_j) per sample
    ratio = energy_ratio(sub["energy_j"].to_numpy(), sub["energy_bound_j"].to_numpy())
    ranked = sub.assign(_ratio=ratio).sort_values(
        ["time_ns", "_ratio"], ascending=[True, False], kind="stable"
    )
    worst = ranked.drop_duplicates("time_ns", keep="first")
    length_m = np.maximum(worst["distance_m"].to_numpy(dtype=float), MIN_ARROW_M)
    arrows = rr.Arrows3D.columns(
        origins=worst[["px", "py", "pz"]].to_numpy(dtype=float),
        vectors=worst[["rx", "ry", "rz"]].to_numpy(dtype=float) * length_m[:, None],
        colors=ratio_colors(worst["_ratio"].to_numpy()),
        labels=[
            pair_part(a, b) for a, b in zip(worst["primitive"], worst["body_part"], strict=True)
        ],
    )
    idx = _index(rr, worst["time_ns"].to_numpy(dtype=np.int64))
    rec.send_columns(f"{base}/critical_arrow", indexes=idx, columns=arrows, strict=True)


def _send_series(
    rr: Any, rec: Any, entity: str, t: NDArray[np.int64], values: FloatArray, name: str, rgba: int
) -> None:
    """One scalar series, min/max-decimated (non-finite samples are not logged), and its style."""
    v = np.asarray(values, dtype=float)
    ok = np.isfinite(v)
    t, v = t[ok], v[ok]
    if not len(t):
        return
    keep = minmax_indices(t, v, round(SCALAR_BUCKET_S * 1e9))
    columns = rr.Scalars.columns(scalars=v[keep])
    rec.send_columns(entity, indexes=_index(rr, t[keep]), columns=columns, strict=True)
    style = rr.SeriesLines(names=[name], colors=[rgba], aggregation_policy="MinMax")
    rec.log(entity, style, static=True, strict=True)


def _send_source_series(
    rr: Any,
    rec: Any,
    source: str,
    robot: pd.DataFrame,
    pairs: pd.DataFrame,
    top: Sequence[PairInfo],
) -> None:
    label, src = source_label(source), source_part(source)
    rgba = _SOURCE_RGBA.get(source, 0x7F7F7FFF)
    t = robot["time_ns"].to_numpy(dtype=np.int64)
    for col, (what, unit) in ROBOT_SERIES.items():
        if col in robot and robot[col].notna().any():
            _send_series(rr, rec, f"/robot/{src}/{col}", t, robot[col].to_numpy(dtype=float),
                         f"{label} {what} ({unit})", rgba)  # fmt: skip
    if len(pairs):
        capped = np.minimum(energy_ratio(pairs["energy_j"].to_numpy(), pairs["energy_bound_j"].to_numpy()),
                            _RATIO_PLOT_CAP)  # fmt: skip
        aligned = aligned_blocks(pairs)
        if aligned is not None:  # per instant the largest over the pairs (NaN skipped, as the groupby)
            times, n_pairs = aligned
            peak_t, peak_v = times, np.fmax.reduce(capped.reshape(n_pairs, len(times)), axis=0)
        else:
            peak = pd.Series(capped).groupby(pairs["time_ns"].to_numpy()).max().sort_index()
            peak_t, peak_v = peak.index.to_numpy(dtype=np.int64), peak.to_numpy(dtype=float)
        _send_series(rr, rec, f"/robot/{src}/energy_ratio_max", np.asarray(peak_t, dtype=np.int64),
                     np.asarray(peak_v, dtype=float), f"{label} max E_j/Ē_j", rgba)  # fmt: skip
    names = [p.pair for p in top]
    cols = ["pair", "time_ns", *[c for c in PAIR_SERIES if c in pairs]]
    wanted = pairs.loc[pairs["pair"].isin(names), cols] if len(pairs) else pairs
    by_pair = {str(k): g for k, g in wanted.groupby("pair", sort=False)}
    for info in top:
        grp = by_pair[info.pair].sort_values("time_ns")
        tp = grp["time_ns"].to_numpy(dtype=np.int64)
        base = f"/pairs/{src}/{info.path}"
        for col, (what, unit) in PAIR_SERIES.items():
            if col in grp:
                _send_series(rr, rec, f"{base}/{col}", tp, grp[col].to_numpy(dtype=float),
                             f"{label} {info.path} {what} ({unit})", rgba)  # fmt: skip
        for leaf, key in zip(LIMIT_SERIES, ("f_qs_n", "f_t_n", "energy_limit_j"), strict=True):
            if key in info.limits and len(tp):
                what, unit = LIMIT_SERIES[leaf]
                ends = np.array([tp[0], tp[-1]], dtype=np.int64)
                _send_series(rr, rec, f"{base}/{leaf}", ends, np.full(2, info.limits[key]),
                             f"{what} {info.body_region} ({unit})", _LIMIT_RGBA[leaf])  # fmt: skip


def _peak_time_ns(robot: pd.DataFrame, start_ns: int, end_ns: int, fallback_ns: int) -> int:
    """Time of the largest ``contact_force_n`` (N) within ``[start_ns, end_ns]`` (the window by
    binary search on the time-sorted table: a whole-table filter per contact was quadratic)."""
    if "contact_force_n" not in robot:
        return fallback_ns
    t = robot["time_ns"].to_numpy(dtype=np.int64)
    if robot["time_ns"].is_monotonic_increasing:
        sel: slice | np.ndarray = slice(int(np.searchsorted(t, start_ns, "left")), int(np.searchsorted(t, end_ns, "right")))
    else:
        sel = np.flatnonzero((t >= start_ns) & (t <= end_ns))
    force = robot["contact_force_n"].to_numpy(dtype=float)[sel]
    if not len(force) or not np.isfinite(force).any():
        return fallback_ns
    return int(t[sel][int(np.nanargmax(force))])


def _send_contacts(
    rr: Any, rec: Any, analysis: Analysis, source: str, robot: pd.DataFrame, top: Sequence[PairInfo]
) -> None:
    """``/events/<Source>``: start, impact, peak and end of each contact; peak-force markers."""
    contacts = contacts_of(analysis, source)
    if not contacts:
        return
    t0 = int((analysis.metrics.get("input") or {}).get("start_ns") or 0)
    paths = {p.pair: p.path for p in top}
    rows: list[tuple[int, str, str]] = []
    markers: dict[str, list[tuple[int, float]]] = {}
    for c in contacts:
        start = int(c["start_ns"])
        end = t0 + round(float(c["end_s"]) * 1e9)
        impact = t0 + round(float(c["impact_time_s"]) * 1e9)
        peak_t = (
            _peak_time_ns(robot, start, end, impact)
            if c.get("force_kind") != "predicted"
            else impact
        )
        f_t = (c.get("limits") or {}).get("f_t_n")
        level = "WARN" if c.get("within_transient_limit") is False else "INFO"
        what = (f"{source_label(source)} contact {pair_part(c['pair'].split('~')[0], c['body_part'])} "
                f"({c['body_region']}): peak {float(c['peak_force_n']):.1f} N ({c['force_kind']})"
                + (f", F_T {float(f_t):.0f} N" if f_t is not None else ""))  # fmt: skip
        rows += [(start, f"start: {what}", level), (impact, f"impact: {what}", level),
                 (peak_t, f"peak: {what}", level), (end, f"end: {what}", level)]  # fmt: skip
        if c["pair"] in paths:
            markers.setdefault(paths[c["pair"]], []).append((peak_t, float(c["peak_force_n"])))
    rows.sort(key=lambda r: r[0])
    columns = rr.TextLog.columns(text=[r[1] for r in rows], level=[r[2] for r in rows])
    idx = _index(rr, np.array([r[0] for r in rows], dtype=np.int64))
    rec.send_columns(f"/events/{source_part(source)}", indexes=idx, columns=columns, strict=True)
    for path, pts in markers.items():
        entity = f"/pairs/{source_part(source)}/{path}/{PEAK_MARKER}"
        pts.sort()
        idx = _index(rr, np.array([p[0] for p in pts], dtype=np.int64))
        rec.send_columns(
            entity,
            indexes=idx,
            columns=rr.Scalars.columns(scalars=[p[1] for p in pts]),
            strict=True,
        )
        style = rr.SeriesPoints(names=[f"{source_label(source)} peak contact force (N)"], colors=[RED_RGBA],
                                markers=["Cross"], marker_sizes=[6.0])  # fmt: skip
        rec.log(entity, style, static=True, strict=True)


def _send_tracked_humans(rr: Any, rec: Any, analysis: Analysis) -> None:
    """``/world/human/<part>``: the run table's tracked body-part centres (m), where valid."""
    frame_t = analysis.run_table.frame.index.to_numpy(dtype=np.int64)
    for name, part in analysis.run_table.human_parts().items():
        pts = np.asarray(part.point_m, dtype=float)
        ok = np.flatnonzero(np.asarray(part.valid, dtype=bool) & np.isfinite(pts).all(axis=1))
        if not len(ok):
            continue
        ok = ok[stride_indices(frame_t[ok], POSE_RATE_HZ)]
        entity = f"/world/human/{path_part(name)}"
        rec.send_columns(entity, indexes=_index(rr, frame_t[ok]), columns=rr.Points3D.columns(positions=pts[ok]),
                         strict=True)  # fmt: skip
        style = rr.Points3D.from_fields(radii=[max(part.radius_m, _HUMAN_POINT_RADIUS_M)],
                                        colors=[_HUMAN_RGBA], labels=[name])  # fmt: skip
        rec.log(entity, style, static=True, strict=True)


#: The blueprint's time-series views: title -> per-pair leaves (limits included), per-source leaves.
VIEWS: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "distance (m)": (("distance_m",), ()),
    "v_proj (m/s)": (("v_proj_mps",), ()),
    "E_j vs Ē_j and ISO energy limit (J)": (
        ("energy_j", "energy_bound_j", "iso_energy_limit_j"),
        (),
    ),
    "force vs ISO limits (N)": (
        ("f_imp_n", PEAK_MARKER, "iso_f_qs_n", "iso_f_t_n"),
        ("contact_force_n",),
    ),
    "Danger Index (J)": (("danger_index_j",), ()),
    f"applied damping (d_DSEC {DAMPING_UNIT}, d_BEC)": (("d_dsec_nspm",), BEC_DAMPING_COLUMNS),
}


def build_blueprint(sources: Sequence[str], worst: dict[str, PairInfo], rr: Any = None) -> Any:
    """Default layout: the 3-D views (a tab per source) beside the time series of each source's
    worst pair (one view per quantity, every source in it) over the contact-event log (``rr``:
    the rerun module, or a tape of it; imported when not given)."""
    if rr is None:
        import rerun as rr
    rrb = rr.blueprint

    views3d = [
        rrb.Spatial3DView(origin="/world", contents=[f"+ /world/{source_part(s)}/**", "+ /world/human/**"],
                          name=f"{source_label(s)}: robot and human")
        for s in sources
    ]  # fmt: skip
    series = []
    for title, (pair_leaves, robot_leaves) in VIEWS.items():
        contents: list[str] = []
        for s in sources:
            if s in worst:
                contents += [
                    f"+ /pairs/{source_part(s)}/{worst[s].path}/{leaf}" for leaf in pair_leaves
                ]
            contents += [f"+ /robot/{source_part(s)}/{leaf}" for leaf in robot_leaves]
        series.append(rrb.TimeSeriesView(origin="/", contents=contents, name=title))
    log = rrb.TextLogView(origin="/events", name="contact events")
    right = rrb.Vertical(rrb.Grid(*series, grid_columns=2), log, row_shares=[4, 1])
    return rrb.Blueprint(rrb.Horizontal(rrb.Tabs(*views3d), right, column_shares=[2, 3]))


def write_timeline(analysis: Analysis, path: Path, primitives: list[Primitive], *,
                   worker: TimelineWorker | None = None) -> Path:  # fmt: skip
    """Write the Rerun timeline of ``analysis`` to ``path`` (``.rrd``, atomically); return ``path``.

    Args:
        analysis: the result of :func:`dsec_replay.analysis.analyze_recording`.
        path: the ``.rrd`` file to write (replaced if it exists: written to a temporary file in
            the same folder, then renamed into place).
        primitives: the robot's collision primitives (those the analysis used).
        worker: a :class:`~dsec_replay.render.timeline_worker.TimelineWorker` that has imported
            rerun: the calls are recorded here (no rerun import) and made there; when it cannot,
            rerun is imported here and the calls made here. The same file either way.

    Raises:
        InputError: the robot table lacks a model coordinate, or a primitive has an unknown shape.
        UsageError: the file cannot be written.
    """
    sources = source_order(analysis)
    by_source = pairs_by_source(analysis)
    empty = analysis.source_pairs("")  # no source of that name: the columns, no rows
    top = {s: ranked_pairs(analysis, s, by_source.get(s, empty))[:TOP_PAIRS] for s in sources}
    path = Path(path)
    tmps: list[Path] = []
    try:
        written = False
        if worker is not None and worker.running:
            from dsec_replay.render.rerun_tape import Tape
            from dsec_replay.render.timeline_worker import TimelineWorkerError

            tape = Tape()
            _record(tape.rerun, analysis, primitives, _temporary(path, tmps), sources, by_source, top)
            try:
                worker.play(tape.ops)
                written = True
            except TimelineWorkerError:  # the worker is gone or failed: rerun here, the same file
                pass  # (in a file of its own: a failed worker's recording may still be writing its)
        if not written:
            import rerun as rr

            _record(rr, analysis, primitives, _temporary(path, tmps), sources, by_source, top)
        os.replace(tmps[-1], path)
    except OSError as err:
        msg = f"cannot write the timeline {path}: {err.strerror or err}"
        raise UsageError(msg) from err
    finally:
        for tmp in tmps:
            with contextlib.suppress(FileNotFoundError):
                tmp.unlink()
    return path


def _temporary(path: Path, made: list[Path]) -> Path:
    """A new temporary file beside ``path`` (appended to ``made``: removed at the end)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    made.append(Path(name))
    return made[-1]


def _record(rr: Any, analysis: Analysis, primitives: list[Primitive], tmp: Path, sources: list[str],
            by_source: dict[str, pd.DataFrame], top: dict[str, list[PairInfo]]) -> None:  # fmt: skip
    """Every call of the timeline on ``rr`` (rerun, or a tape of it), the recording saved to ``tmp``."""
    empty = analysis.source_pairs("")
    worst = {s: t[0] for s, t in top.items() if t}
    sha = str((analysis.metrics.get("input") or {}).get("sha256", ""))
    rec = rr.RecordingStream(
        APPLICATION_ID, recording_id=f"dsec-replay-{sha[:16]}" if sha else None
    )
    try:
        rec.save(str(tmp), default_blueprint=build_blueprint(sources, worst, rr))
        _send_tracked_humans(rr, rec, analysis)
        for source in sources:
            robot = analysis.robot[analysis.robot["source"] == source].sort_values("time_ns")
            pairs = by_source.get(source, empty)
            _send_robot(rr, rec, source, robot, analysis.model, primitives)
            _send_human_and_arrows(rr, rec, source, pairs)
            _send_source_series(rr, rec, source, robot, pairs, top[source])
            _send_contacts(rr, rec, analysis, source, robot, top[source])
    finally:
        rec.disconnect()  # flushes and writes the footer the readers need

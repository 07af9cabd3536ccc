"""The Rerun ``.rrd`` timeline of ``dsec-replay analyze`` (rerun-sdk 0.41).

One recording (application id ``dsec_replay``) on the recording's own clock: a single
timeline ``time`` of kind *timestamp* holding each source's ``time_ns`` (int64 ns since the
Unix epoch: the recorded source exactly as in the run table, the counterfactual sources on the
simulator's 1 kHz grid from the same start, so all share that clock). Everything
time-varying is bulk-logged with ``send_columns``; shapes and styling are static.

Entity layout, for each source ``S`` in ``recorded``, ``fi``, ``bec``, ``dsec`` present in the
analysis:

* ``world/S/robot/<primitive>``: a ``Transform3D`` column (translation in m, rotation as an
  ``xyzw`` quaternion) of the primitive's shape frame in the world frame, from forward
  kinematics of the source's joint and base coordinates (``robot`` table), and a static shape:
  ``Capsules3D`` (the package's capsule runs from ``-length_m/2`` to ``+length_m/2`` on local z;
  Rerun's from 0 to ``length``, so it is shifted by ``-length_m/2``), ``Boxes3D`` (half extents,
  m) or ``Ellipsoids3D`` (sphere radius, m).
* ``world/S/human_points``: ``Points3D`` per sample, one point per body part: the human point
  ``(hx, hy, hz)`` (m) of that part's closest pair (smallest ``distance_m``).
* ``world/S/critical_arrow``: one ``Arrows3D`` per sample from the robot point ``(px, py, pz)``
  along ``r_hj`` of the most critical pair (largest ``E_j / Ē_j``), of length
  ``max(distance_m, 0.05 m)`` so that it stays visible at contact, coloured by ``E_j / Ē_j``:
  green below 0.8, amber below 1, red from 1. ``E_j / Ē_j`` is defined as +inf where
  ``Ē_j <= 0 J`` and ``E_j > 0 J``, and 0 where both are 0 J (never NaN).
* ``plots/S/<pair>/<q>``: ``Scalars`` of ``energy_j`` (J), ``energy_bound_j`` (J),
  ``d_dsec_nspm`` (N s/m), ``p_ext_w`` (W), ``p_damp_w`` (W), ``f_imp_n`` (N),
  ``danger_index_j`` (J) per pair, and ``plots/S/energy_ratio_max`` (max over pairs of
  ``E_j / Ē_j``, -, non-finite values clipped to 1e6 for plotting);
* ``plots/S/<g>`` for the global quantities present in the robot table: ``kinetic_energy_j``
  (J), BEC's damping ``d_bec_per_s`` (1/s, mass weighting) or ``d_bec_nspm_or_nmsprad``
  (N s/m or N m s/rad, identity weighting; see
  :func:`dsec_replay.recompute.bec_damping_column`), ``p_ext_total_w`` (W),
  ``contact_force_n`` (N).

Besides, ``world/human/<part>`` holds the tracked body-part centres of the run table (m,
``Points3D`` with the part's radius, recorded samples where the track is valid); the
counterfactual replays move the same body parts along the same track.

Size policy (``max_bytes``, default 20 MB, estimated from the uncompressed payload before
writing): everything is logged at each source's own rate when it fits (a 1.4 s fixture with 4
sources, 30 pairs and 15 primitives, the counterfactuals at 1 kHz, is about 28 MB at full rate,
so the default budget cuts it). Otherwise the 3D data (transforms, human
points, arrows) is decimated to ``DECIMATED_RATE_HZ`` (50 Hz); if that still does not fit, the
per-pair scalar series are kept (at the source's rate) only for the ``TOP_PAIRS`` (8) pairs of
each source with the largest max ``E_j / Ē_j``, the global series always. The blueprint's
time-series views show those top pairs of each source in any case (all pairs stay in the file
and can be added in the viewer).

The blueprint (sent as the default blueprint of the file): a row of 3D views, one per source
(``world/S/**`` and ``world/human/**``), over tabs of time-series views with one view per source
side by side: energy ``E_j`` and bound ``Ē_j``; forces (``f_imp_n`` and ``contact_force_n``);
Danger Index; power (``p_ext_w``, ``p_damp_w`` and ``p_ext_total_w``); damping (``d_dsec_nspm``
and BEC's damping column).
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
from dsec_replay.model.distance import shape_world_placement
from dsec_replay.model.primitives import Box, Capsule, MeshHull, Primitive, Sphere
from dsec_replay.model.robot import BASE_COORDINATES

if TYPE_CHECKING:
    from dsec_replay.analysis import Analysis
    from dsec_replay.model.robot import RobotModel

FloatArray = NDArray[np.float64]

APPLICATION_ID = "dsec_replay"
TIMELINE = "time"
SOURCES = ("recorded", "fi", "bec", "dsec")
PAIR_QUANTITIES = ("energy_j", "energy_bound_j", "d_dsec_nspm", "p_ext_w", "p_damp_w", "f_imp_n", "danger_index_j")
#: BEC's damping column, by weighting (``recompute.bec_damping_column``): one of them is present.
BEC_DAMPING_COLUMNS = ("d_bec_per_s", "d_bec_nspm_or_nmsprad")
GLOBAL_QUANTITIES = ("kinetic_energy_j", *BEC_DAMPING_COLUMNS, "p_ext_total_w", "contact_force_n")
#: Rate (Hz) of the 3D data when the full-rate file would exceed the size budget.
DECIMATED_RATE_HZ = 50.0
#: Pairs per source kept (and shown in the blueprint) when the budget forces a cut.
TOP_PAIRS = 8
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
_PRIMITIVE_RGBA = {"recorded": 0x7F7F7FFF, "fi": 0x1F77B4FF, "bec": 0x9467BDFF, "dsec": 0x17BECFFF}
# bytes per logged row in the file, measured on rerun-sdk 0.41 with 1e5-row columns (row id, time,
# payload, list offsets, after the file's compression)
_TRANSFORM_ROW_BYTES = 46
_SCALAR_ROW_BYTES = 22
_POINTS_ROW_BYTES = 12
_POINT_BYTES = 13
_ARROW_ROW_BYTES = 54


def energy_ratio(energy_j: FloatArray, bound_j: FloatArray) -> FloatArray:
    """``E_j / Ē_j`` (-), the singular bound guarded.

    +inf where ``Ē_j <= 0 J`` and ``E_j > 0 J``; 0 where ``E_j = 0 J`` and ``Ē_j <= 0 J``.
    """
    e = np.asarray(energy_j, dtype=float)
    b = np.asarray(bound_j, dtype=float)
    out = np.zeros_like(e)
    pos = b > 0.0
    np.divide(e, b, out=out, where=pos)
    out[~pos & (e > 0.0)] = np.inf
    return out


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


def _stride(time_ns: NDArray[np.int64], rate_hz: float | None) -> NDArray[np.int64]:
    """Indices of ``time_ns`` kept at about ``rate_hz`` (Hz; all of them for ``None``)."""
    n = len(time_ns)
    if rate_hz is None or n < 2:
        return np.arange(n)
    period_ns = float(np.median(np.diff(time_ns)))
    step = max(1, round(float(1e9 / rate_hz / max(period_ns, 1.0))))
    return np.arange(0, n, step)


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


def _ranked_pairs(pairs: pd.DataFrame) -> list[str]:
    """Pairs of one source, by decreasing max ``E_j / Ē_j`` (ties by name)."""
    ratio = energy_ratio(pairs["energy_j"].to_numpy(), pairs["energy_bound_j"].to_numpy())
    peak = pd.Series(ratio).groupby(pairs["pair"].astype(str).to_numpy()).max()
    return [str(k) for k, _ in sorted(peak.items(), key=lambda kv: (-float(kv[1]), str(kv[0])))]


def _estimate_bytes(
    analysis: Analysis, primitives: Sequence[Primitive], rate_3d_hz: float | None, top_only: bool
) -> int:
    """Size (bytes) the file would have, from the measured bytes per row of each column kind."""
    total = 0
    per_3d_row = len(primitives) * _TRANSFORM_ROW_BYTES + _POINTS_ROW_BYTES + _ARROW_ROW_BYTES
    for source, robot in analysis.robot.groupby("source", sort=False):
        t = robot["time_ns"].to_numpy(dtype=np.int64)
        pairs = analysis.pairs[analysis.pairs["source"] == source]
        n_parts = int(pairs["body_part"].nunique())
        n_pairs = int(pairs["pair"].nunique())
        if top_only:
            n_pairs = min(n_pairs, TOP_PAIRS)
        total += len(_stride(t, rate_3d_hz)) * (per_3d_row + n_parts * _POINT_BYTES)
        n_globals = sum(q in robot for q in GLOBAL_QUANTITIES)
        n_series = len(PAIR_QUANTITIES) * n_pairs + n_globals + 1
        total += len(t) * _SCALAR_ROW_BYTES * n_series
    return total


def _send_robot(
    rr: Any, rec: Any, source: str, robot: pd.DataFrame, model: RobotModel,
    primitives: Sequence[Primitive], keep: NDArray[np.int64],
) -> None:  # fmt: skip
    coords = _coordinates(robot, model)[keep]
    t = robot["time_ns"].to_numpy(dtype=np.int64)[keep]
    finite = np.isfinite(coords).all(axis=1)  # a sample without a pose is not drawn
    coords, t = coords[finite], t[finite]
    if not len(t):
        return
    rgba = _PRIMITIVE_RGBA.get(source, 0x7F7F7FFF)
    poses = primitive_world_poses(model, coords, primitives)
    for prim, (rot, trans) in zip(primitives, poses, strict=True):
        entity = f"world/{source}/robot/{rr.escape_entity_path_part(prim.name)}"
        quat = rotation_to_quaternion_xyzw(rot)
        columns = rr.Transform3D.columns(translation=trans, quaternion=quat)
        rec.send_columns(entity, indexes=_index(rr, t), columns=columns, strict=True)
        rec.log(entity, _shape_archetype(rr, prim, rgba), static=True, strict=True)


def _send_human_and_arrows(rr: Any, rec: Any, source: str, pairs: pd.DataFrame) -> None:
    if not len(pairs):
        return
    sub = pairs.sort_values(["time_ns", "body_part", "distance_m"], kind="stable")
    # human points: per (time, body part) the human point of the closest pair
    closest = sub.drop_duplicates(["time_ns", "body_part"], keep="first")
    counts = closest.groupby("time_ns", sort=True).size()
    points = rr.Points3D.columns(
        positions=closest[["hx", "hy", "hz"]].to_numpy(dtype=float),
        radii=np.full(len(closest), _HUMAN_POINT_RADIUS_M),
        labels=closest["body_part"].astype(str).tolist(),
    ).partition(counts.to_numpy())
    times = counts.index.to_numpy(dtype=np.int64)
    entity = f"world/{source}/human_points"
    rec.send_columns(entity, indexes=_index(rr, times), columns=points, strict=True)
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
        labels=worst["pair"].astype(str).tolist(),
    )
    wt = worst["time_ns"].to_numpy(dtype=np.int64)
    entity = f"world/{source}/critical_arrow"
    rec.send_columns(entity, indexes=_index(rr, wt), columns=arrows, strict=True)


def _send_scalars(
    rr: Any, rec: Any, source: str, robot: pd.DataFrame, pairs: pd.DataFrame,
    pair_names: Sequence[str],
) -> None:  # fmt: skip
    t = robot["time_ns"].to_numpy(dtype=np.int64)
    for q in GLOBAL_QUANTITIES:
        if q in robot and robot[q].notna().any():
            columns = rr.Scalars.columns(scalars=robot[q].to_numpy(dtype=float))
            entity = f"plots/{source}/{q}"
            rec.send_columns(entity, indexes=_index(rr, t), columns=columns, strict=True)
    if not len(pairs):
        return
    ratio = energy_ratio(pairs["energy_j"].to_numpy(), pairs["energy_bound_j"].to_numpy())
    peak = pd.Series(np.minimum(ratio, _RATIO_PLOT_CAP)).groupby(pairs["time_ns"].to_numpy()).max()
    peak = peak.sort_index()
    columns = rr.Scalars.columns(scalars=peak.to_numpy(dtype=float))
    idx = _index(rr, peak.index.to_numpy())
    rec.send_columns(f"plots/{source}/energy_ratio_max", indexes=idx, columns=columns, strict=True)
    wanted = pairs[pairs["pair"].astype(str).isin(set(pair_names))]
    for pair, grp in wanted.groupby("pair", sort=True):
        grp = grp.sort_values("time_ns")
        idx = _index(rr, grp["time_ns"].to_numpy(dtype=np.int64))
        base = f"plots/{source}/{rr.escape_entity_path_part(str(pair))}"
        for q in PAIR_QUANTITIES:
            if q not in grp:
                continue
            columns = rr.Scalars.columns(scalars=grp[q].to_numpy(dtype=float))
            rec.send_columns(f"{base}/{q}", indexes=idx, columns=columns, strict=True)


def _send_tracked_humans(rr: Any, rec: Any, analysis: Analysis) -> None:
    """``world/human/<part>``: the run table's tracked body-part centres (m), where valid."""
    frame_t = analysis.run_table.frame.index.to_numpy(dtype=np.int64)
    for name, part in analysis.run_table.human_parts().items():
        pts = np.asarray(part.point_m, dtype=float)
        ok = np.asarray(part.valid, dtype=bool) & np.isfinite(pts).all(axis=1)
        if not ok.any():
            continue
        entity = f"world/human/{rr.escape_entity_path_part(name)}"
        columns = rr.Points3D.columns(positions=pts[ok])
        rec.send_columns(entity, indexes=_index(rr, frame_t[ok]), columns=columns, strict=True)
        style = rr.Points3D.from_fields(radii=[max(part.radius_m, _HUMAN_POINT_RADIUS_M)],
                                        colors=[_HUMAN_RGBA], labels=[name])  # fmt: skip
        rec.log(entity, style, static=True, strict=True)


def build_blueprint(sources: Sequence[str], top_pairs: dict[str, list[str]]) -> Any:
    """Default layout: a 3D view per source side by side, over tabs of per-source time series."""
    import rerun as rr
    import rerun.blueprint as rrb

    def series(source: str, quantities: Sequence[str], globals_: Sequence[str], title: str) -> Any:
        esc = [rr.escape_entity_path_part(p) for p in top_pairs.get(source, [])]
        contents = [f"+ /plots/{source}/{p}/{q}" for p in esc for q in quantities]
        contents += [f"+ /plots/{source}/{g}" for g in globals_]
        return rrb.TimeSeriesView(
            origin=f"/plots/{source}",
            contents=contents or f"+ /plots/{source}/**",
            name=f"{source}: {title}",
        )

    def row(quantities: Sequence[str], globals_: Sequence[str], title: str, tab: str) -> Any:
        return rrb.Horizontal(*[series(s, quantities, globals_, title) for s in sources], name=tab)

    views3d = [
        rrb.Spatial3DView(origin="/world", contents=[f"+ /world/{s}/**", "+ /world/human/**"],
                          name=f"{s}: robot and human")
        for s in sources
    ]
    tabs = rrb.Tabs(
        row(("energy_j", "energy_bound_j"), ("energy_ratio_max",), "E_j, Ē_j (J), ratio", "energy"),
        row(("f_imp_n",), ("contact_force_n",), "F_imp, contact force (N)", "forces"),
        row(("danger_index_j",), (), "Danger Index (J)", "Danger Index"),
        row(("p_ext_w", "p_damp_w"), ("p_ext_total_w",), "P_ext, P_damp (W)", "power"),
        row(("d_dsec_nspm",), BEC_DAMPING_COLUMNS, "damping (d_DSEC N s/m, d_BEC 1/s or N s/m)", "damping"),
    )
    return rrb.Blueprint(rrb.Vertical(rrb.Horizontal(*views3d), tabs, row_shares=[3, 2]))


def write_timeline(
    analysis: Analysis, path: Path, primitives: list[Primitive], *, max_bytes: int = 20_000_000
) -> Path:
    """Write the Rerun timeline of ``analysis`` to ``path`` (``.rrd``, atomically); return ``path``.

    Args:
        analysis: the result of :func:`dsec_replay.analysis.analyze_recording`.
        path: the ``.rrd`` file to write (replaced if it exists: written to a temporary file in
            the same folder, then renamed into place).
        primitives: the robot's collision primitives (those the analysis used).
        max_bytes: size budget (bytes, estimated before writing) above which the 3D data is
            decimated to 50 Hz, and then the per-pair series cut to the top 8 pairs per source
            (see the module docstring).

    Raises:
        InputError: the robot table lacks a model coordinate, or a primitive has an unknown shape.
        UsageError: the file cannot be written.
    """
    import rerun as rr

    present = [str(s) for s in analysis.robot["source"].unique()]
    sources = [s for s in SOURCES if s in present] + [s for s in present if s not in SOURCES]
    rate_3d: float | None = None
    top_only = False
    if _estimate_bytes(analysis, primitives, None, False) > max_bytes:
        rate_3d = DECIMATED_RATE_HZ
        top_only = _estimate_bytes(analysis, primitives, rate_3d, False) > max_bytes
    ranked = {s: _ranked_pairs(analysis.pairs[analysis.pairs["source"] == s]) for s in sources}
    top = {s: r[:TOP_PAIRS] for s, r in ranked.items()}
    sha = str((analysis.metrics.get("input") or {}).get("sha256", ""))
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp_name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
        os.close(fd)
    except OSError as err:
        msg = f"cannot write the timeline {path}: {err.strerror or err}"
        raise UsageError(msg) from err
    tmp = Path(tmp_name)
    recording_id = f"dsec-replay-{sha[:16]}" if sha else None
    rec = rr.RecordingStream(APPLICATION_ID, recording_id=recording_id)
    try:
        rec.save(tmp, default_blueprint=build_blueprint(sources, top))
        _send_tracked_humans(rr, rec, analysis)
        for source in sources:
            robot = analysis.robot[analysis.robot["source"] == source].sort_values("time_ns")
            pairs = analysis.pairs[analysis.pairs["source"] == source]
            keep = _stride(robot["time_ns"].to_numpy(dtype=np.int64), rate_3d)
            _send_robot(rr, rec, source, robot, analysis.model, primitives, keep)
            kept = robot["time_ns"].to_numpy(dtype=np.int64)[keep]
            _send_human_and_arrows(rr, rec, source, pairs[pairs["time_ns"].isin(kept)])
            names = top[source] if top_only else ranked[source]
            _send_scalars(rr, rec, source, robot, pairs, names)
        rec.disconnect()  # flushes and writes the footer the readers need
        os.replace(tmp, path)
    except OSError as err:
        msg = f"cannot write the timeline {path}: {err.strerror or err}"
        raise UsageError(msg) from err
    finally:
        with contextlib.suppress(Exception):
            rec.disconnect()
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
    return path

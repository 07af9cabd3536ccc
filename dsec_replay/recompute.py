"""Recompute the paper's per-pair and global quantities along a run (recorded or simulated).

Input: the robot model, N samples of coordinates and velocities (model coordinate order), the
body-part tracks, the collision primitives, the ISO body model and the law parameters. Output:
two pandas tables in the schema of ``pairs.parquet`` and ``robot.parquet`` (docs/physics.md):

* per sample and pair: robot point p (m), human point h (m), direction r_hj, distance (m),
  v_proj (m/s), m_eff (kg), E_j (J), Ē_j (J), the DSEC damping d_c,j (N s/m) the law asks for,
  the predicted impact force F_imp (N, eq. 23) and the Danger Index f_D (J, eq. 26);
* per sample: whole-body kinetic energy (J) and BEC's global damping.

The laws are evaluated at the run's own rate (dt = median sample period), with P_ext from the
power balance P_ext = dE/dt + P_damp, where P_damp is the damping power the recorded
controller applied (0 when unknown: the recorded run is then treated as fixed impedance).
Derivatives are causal backward differences: the replayed controller only knows the past.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from dsec_replay.critical_points import CriticalPair, HumanTrack, critical_pairs
from dsec_replay.errors import InputError
from dsec_replay.model.primitives import Primitive
from dsec_replay.model.robot import Kinematics, RobotModel
from dsec_replay.physics import damping, energy, impact
from dsec_replay.physics.iso15066 import BodyModel
from dsec_replay.physics.params import LawParams

FloatArray = NDArray[np.float64]

PAIR_COLUMNS = [
    "time_ns", "source", "pair", "robot_link", "primitive", "body_part", "body_region",
    "px", "py", "pz", "hx", "hy", "hz", "rx", "ry", "rz",
    "distance_m", "v_proj_mps", "v_tan_mps", "v_rel_mps", "m_eff_kg", "m_eff_capped", "energy_j", "energy_bound_j",
    "energy_bound_rate_jps", "p_ext_w", "p_damp_w", "d_dsec_nspm", "binding", "dsec_feasible", "monitored",
    "closable", "controller_state", "f_imp_n", "danger_index_j", "danger_threshold_j", "hazardous",
    "direction_fallback",
]  # fmt: skip
#: Controller-state columns a recorded or simulated controller can supply in place of the re-derivation.
STATE_COLUMNS = ("energy_j", "energy_bound_j", "energy_bound_rate_jps", "p_ext_w", "p_damp_w", "d_dsec_nspm",
                 "binding", "dsec_feasible")  # fmt: skip


def bec_damping_column(weighting: str) -> str:
    """Name of BEC's global damping column for a weighting, in its real unit: mass weighting
    (tau = -d M qdot) gives d in 1/s; identity weighting (tau = -d qdot) d in N s/m on base
    axes and N m s/rad on revolute joints."""
    return "d_bec_per_s" if weighting == "mass" else "d_bec_nspm_or_nmsprad"


@dataclass(frozen=True)
class Recomputed:
    """Per-pair and per-sample tables of one run and one source."""

    pairs: pd.DataFrame
    robot: pd.DataFrame
    #: the kinematics of the run's coordinates (reused by the callers: the costliest step)
    kin: Kinematics | None = None


def sample_period_s(time_ns: NDArray[np.int64]) -> float:
    """Median sample period (s) of strictly increasing int64 ns stamps."""
    t = np.asarray(time_ns, dtype=np.int64)
    if t.size < 2:
        msg = "a run needs at least two samples"
        raise InputError(msg)
    dt = np.diff(t)
    if np.any(dt <= 0):
        msg = "sample times must be strictly increasing"
        raise InputError(msg)
    return float(np.median(dt)) * 1e-9


def _pair_frame(
    pair: CriticalPair,
    time_ns: NDArray[np.int64],
    t_s: FloatArray,
    velocities: FloatArray,
    body: BodyModel,
    params: LawParams,
    dt_s: float,
    kin: Kinematics,
    total_mass_kg: float,
    p_damp_w: FloatArray | None,
) -> dict[str, object]:
    """The pairs-table columns of one pair (scalars for the per-pair constants)."""
    pts = pair.points
    region = body.region(pair.part.region)
    bound_params = params.bound_for(region)

    v_point = np.einsum("nkv,nv->nk", pair.jacobian, velocities)  # m/s
    v_proj = energy.projected_speed_mps(v_point, pts.direction)
    v_human = energy.time_derivative(pts.human_point_m, t_s)
    v_rel = np.einsum("nk,nk->n", v_point - v_human, pts.direction)
    inv_mass = RobotModel.inverse_directional_mass(kin, pair.jacobian, pts.direction)
    # one robot mass for E_j, F_imp and the Danger Index: m_eff capped at the robot's total mass,
    # so that E_j -> 0 as v_proj -> 0 in every direction and no mass is infinite
    inv_capped = impact.capped_inverse_mass_per_kg(inv_mass, total_mass_kg)
    m_eff = 1.0 / inv_capped
    e_j = energy.directional_energy_j(v_proj, inv_capped)
    bound = energy.energy_bound_j(pts.distance_m, bound_params)
    d_rate = energy.time_derivative(pts.distance_m, t_s)
    bound_rate = energy.energy_bound_rate_jps(pts.distance_m, d_rate, bound_params)
    p_ext = damping.estimate_p_ext_w(energy.time_derivative(e_j, t_s), p_damp_w)
    law = damping.dsec_damping(
        p_ext,
        e_j,
        bound,
        bound_rate,
        v_proj,
        dt_s,
        trigger=params.trigger,
        d_max_nspm=(
            damping.stable_dsec_d_max_nspm(inv_capped, dt_s) if params.dsec_d_max_nspm is None else params.dsec_d_max_nspm
        ),
        v_eps_mps=params.v_eps_mps,
    )
    monitored = params.monitors(pair.primitive.name, pair.primitive.link, pair.part.name)
    acts = pair.closable & monitored
    d = np.where(acts, law.damping, 0.0)
    f_imp = impact.impact_force_from_inverse_mass_n(v_rel, region.k_n_per_m, region.m_h_kg, inv_capped)
    di = impact.danger_index_j(f_imp, region.k_n_per_m, region.m_h_kg, inv_capped)
    threshold = impact.danger_threshold_j(region.transient_force_limit_n(), region.k_n_per_m, region.m_h_kg, inv_capped)
    return {
        "time_ns": time_ns,
        "pair": pair.name,
        "robot_link": pair.primitive.link,
        "primitive": pair.primitive.name,
        "body_part": pair.part.name,
        "body_region": region.id,
        "px": pts.robot_point_m[:, 0],
        "py": pts.robot_point_m[:, 1],
        "pz": pts.robot_point_m[:, 2],
        "hx": pts.human_point_m[:, 0],
        "hy": pts.human_point_m[:, 1],
        "hz": pts.human_point_m[:, 2],
        "rx": pts.direction[:, 0],
        "ry": pts.direction[:, 1],
        "rz": pts.direction[:, 2],
        "distance_m": pts.distance_m,
        "v_proj_mps": v_proj,
        "v_tan_mps": np.linalg.norm(v_point - v_proj[:, None] * pts.direction, axis=1),
        "v_rel_mps": v_rel,
        "m_eff_kg": m_eff,
        "m_eff_capped": inv_mass < inv_capped,
        "energy_j": e_j,
        "energy_bound_j": bound,
        "energy_bound_rate_jps": bound_rate,
        "p_ext_w": p_ext,
        "p_damp_w": d * v_proj**2,
        "d_dsec_nspm": d,
        "binding": d > 0.0,
        "dsec_feasible": law.feasible | ~acts,
        "monitored": monitored,
        "closable": pair.closable,
        "controller_state": "recomputed",
        "f_imp_n": f_imp,
        "danger_index_j": di,
        "danger_threshold_j": threshold,
        "hazardous": impact.hazardous(di, threshold),
        "direction_fallback": pts.degenerate,
    }


#: Per-pair constant columns (one value per pair block).
_CONSTANT_COLUMNS = ("pair", "robot_link", "primitive", "body_part", "body_region", "controller_state")


def _repeated_strings(values: list[str], blocks: NDArray[np.int32]) -> object:
    """``values[blocks]`` as the string column pandas infers from Python strings (``str``, Arrow
    storage), built by an Arrow ``take``: a tenth of the time of inferring it from an object array."""
    inferred = pd.Series(values).dtype  # what pandas makes of these strings (pandas 3: str, Arrow)
    if not (isinstance(inferred, pd.StringDtype) and inferred.storage == "pyarrow"):
        return np.asarray(values, dtype=object)[blocks]
    import pyarrow as pa

    taken = pa.array(values, type=pa.large_string()).take(pa.array(blocks))
    return pd.array(taken, dtype=inferred)


def _pairs_table(frames: Sequence[dict[str, object]], n: int) -> pd.DataFrame:
    """The pair blocks stacked into one table (the rows of ``pd.concat`` of per-pair frames, in
    pair order, without building a frame per pair: measured 2.5x faster on the guidance fixture)."""
    data: dict[str, object] = {}
    blocks = np.repeat(np.arange(len(frames), dtype=np.int32), n)
    for col in frames[0]:
        if col in _CONSTANT_COLUMNS:
            data[col] = _repeated_strings([str(f[col]) for f in frames], blocks)
        elif col == "monitored":
            data[col] = np.repeat(np.array([bool(f[col]) for f in frames]), n)
        else:
            data[col] = np.concatenate([np.asarray(f[col]) for f in frames])
    return pd.DataFrame(data, index=pd.RangeIndex(n * len(frames)))


def _closest_of_link(frames: Sequence[dict[str, object]], n: int) -> NDArray[np.bool_]:
    """True on the rows whose pair is the closest of its (link, body part) at that instant: the
    paper's critical point is the closest boundary point of each link (ties: the first pair).

    ``frames``: the pair blocks (each ``n`` samples on one time grid, in table order); the
    result is per row of the stacked table. Per (link, body part) group the blocks' distances
    are stacked (pairs x samples): the minimum ignores NaN, and the first pair attaining it wins.
    """
    out = np.zeros(n * len(frames), dtype=bool)
    groups: dict[tuple[object, object], list[int]] = {}
    for i, f in enumerate(frames):
        groups.setdefault((f["robot_link"], f["body_part"]), []).append(i)
    for members in groups.values():
        dist = np.stack([np.asarray(frames[i]["distance_m"], dtype=float) for i in members])
        with np.errstate(invalid="ignore"):
            winner = dist <= np.fmin.reduce(dist, axis=0)
        first = np.argmax(winner, axis=0)
        won = winner.any(axis=0)
        for k, i in enumerate(members):
            out[i * n : (i + 1) * n] = won & (first == k)
    return out


def apply_controller_state(
    pairs: pd.DataFrame, state: Mapping[str, Mapping[str, FloatArray]], kind: str
) -> pd.DataFrame:
    """Replace the re-derived controller columns by what the controller itself computed.

    Args:
        pairs: a pairs table of ONE source (rows in pair blocks on the same time grid).
        state: pair name -> column name (one of :data:`STATE_COLUMNS`) -> (N,) values on that
            grid; NaN keeps the re-derived value at that sample.
        kind: ``"simulated"`` or ``"recorded"``, written to ``controller_state`` where replaced.
    """
    out = pairs.copy(deep=False)  # copy-on-write: the columns replaced below leave ``pairs`` as it was
    # each touched column once as numpy (pandas indexing per pair and column dominated: 6 s on
    # the guidance fixture), the rows of every pair from one factorization of the pair column
    codes, names = pd.factorize(out["pair"], sort=False)
    code_of = {str(v): k for k, v in enumerate(names)}
    columns: dict[str, np.ndarray] = {}

    def column(col: str) -> np.ndarray:
        if col not in columns:
            columns[col] = out[col].to_numpy(copy=True)
        return columns[col]

    for name, cols in state.items():
        rows = np.flatnonzero(codes == code_of[name]) if name in code_of else np.zeros(0, dtype=np.intp)
        if not rows.size:
            continue
        replaced = np.zeros(rows.size, dtype=bool)
        for col, values in cols.items():
            if col not in STATE_COLUMNS:
                msg = f"unknown controller-state column {col!r}"
                raise InputError(msg)
            vals = np.asarray(values, dtype=float)
            if vals.shape != (rows.size,):
                msg = f"controller state {name}/{col}: {vals.shape} values for {rows.size} samples"
                raise InputError(msg)
            ok = np.isfinite(vals)
            target = column(col)
            if target.dtype == bool:
                current = target[rows]
                current[ok] = vals[ok] > 0.5
            else:
                if target.dtype != float:
                    target = columns[col] = target.astype(float)
                current = target[rows]
                current[ok] = vals[ok]
            target[rows] = current
            replaced |= ok
        if "d_dsec_nspm" in cols and "binding" not in cols:
            column("binding")[rows] = column("d_dsec_nspm")[rows] > 0.0
        if "d_dsec_nspm" in cols and "p_damp_w" not in cols:
            column("p_damp_w")[rows] = column("d_dsec_nspm")[rows] * column("v_proj_mps")[rows] ** 2
        ks = column("controller_state")
        if ks.dtype != object:
            ks = columns["controller_state"] = ks.astype(object)
        touched = rows[replaced]
        ks[touched] = kind
    for col, values in columns.items():
        out[col] = pd.array(values, dtype=pairs[col].dtype) if col == "controller_state" else values
    return out


def recompute(
    model: RobotModel,
    time_ns: NDArray[np.int64],
    coords: FloatArray,
    velocities: FloatArray,
    primitives: Sequence[Primitive],
    humans: Mapping[str, HumanTrack],
    body: BodyModel,
    params: LawParams,
    *,
    source: str = "recorded",
    p_damp_w: Mapping[str, FloatArray] | None = None,
    dt_s: float | None = None,
    kin: Kinematics | None = None,
) -> Recomputed:
    """All per-pair and global quantities of one run.

    Args:
        model: the robot model.
        time_ns: (N,) int64 sample times (ns).
        coords: (N, nv) coordinates in ``model.coordinate_names`` order (m, rad).
        velocities: (N, nv) velocities (m/s, rad/s; planar base in its own frame).
        primitives: collision primitives of the robot.
        humans: body-part tracks by name.
        body: ISO/TS 15066 body model for the region parameters.
        params: law parameters (resolved here against the model's total mass).
        source: value of the ``source`` column (``recorded``, ``fi``, ``bec``, ``dsec``).
        p_damp_w: optional damping power (W) the recorded controller applied, per pair name.
        dt_s: control period of the laws (s); default: the median sample period.
        kin: the kinematics of ``coords`` when the caller has them (``model.kinematics(coords)``,
            the run's costliest step: the sensitivity shifts reuse the recorded run's).
    """
    params = params.resolve(model.total_mass_kg)
    time_ns = np.asarray(time_ns, dtype=np.int64)
    coords = np.atleast_2d(np.asarray(coords, dtype=float))
    velocities = np.atleast_2d(np.asarray(velocities, dtype=float))
    n = len(time_ns)
    if coords.shape != (n, model.nv) or velocities.shape != (n, model.nv):
        msg = f"coordinates/velocities must be ({n}, {model.nv}), got {coords.shape} / {velocities.shape}"
        raise InputError(msg)
    if not np.all(np.isfinite(velocities)):
        msg = "velocities contain NaN (fill gaps before the physics)"
        raise InputError(msg)
    period = sample_period_s(time_ns)
    dt_s = period if dt_s is None else float(dt_s)
    t_s = (time_ns - time_ns[0]) * 1e-9
    if kin is None:
        kin = model.kinematics(coords)
    elif kin.mass_matrix.shape != (n, model.nv, model.nv):
        msg = f"kinematics of {kin.mass_matrix.shape[0]} samples given for {n} samples"
        raise InputError(msg)
    pairs = critical_pairs(model, kin, primitives, humans)
    frames = [
        _pair_frame(
            p, time_ns, t_s, velocities, body, params, dt_s, kin, model.total_mass_kg,
            None if p_damp_w is None else p_damp_w.get(p.name),
        )
        for p in pairs
    ]  # fmt: skip
    if frames:
        pair_df = _pairs_table(frames, n)
        # of a link's primitives only the closest one per body part applies damping
        keep = _closest_of_link(frames, n)
        d = np.where(keep, pair_df["d_dsec_nspm"].to_numpy(), 0.0)
        pair_df["d_dsec_nspm"] = d
        pair_df["binding"] = d > 0.0
        pair_df["p_damp_w"] = d * pair_df["v_proj_mps"].to_numpy() ** 2
    else:
        pair_df = pd.DataFrame({c: [] for c in PAIR_COLUMNS if c != "source"})
    pair_df.insert(1, "source", source)
    pair_df = pair_df[PAIR_COLUMNS]

    ke = energy.kinetic_energy_j(kin.mass_matrix, velocities)
    p_ext = damping.estimate_p_ext_w(energy.time_derivative(ke, t_s))
    if params.bec_bound == "fixed" or not frames:
        bec_bound = np.full(n, params.bec_bound_value_j)
    else:
        bec_bound = np.min(np.stack([np.asarray(f["energy_bound_j"]) for f in frames]), axis=0)
    bec = damping.bec_damping(
        p_ext,
        ke,
        bec_bound,
        energy.time_derivative(bec_bound, t_s),
        velocities,
        dt_s,
        mass_matrix=kin.mass_matrix,
        weighting=params.bec_weighting,
        trigger=params.trigger,
        d_max=(
            damping.stable_bec_d_max(kin.mass_matrix, dt_s, params.bec_weighting)
            if params.bec_d_max is None
            else params.bec_d_max
        ),
        v_eps=params.v_eps_mps,
    )
    robot = pd.DataFrame({"time_ns": time_ns, "source": source})
    for i, name in enumerate(model.coordinate_names):
        robot[f"q_{name}"] = coords[:, i]
    for i, name in enumerate(model.coordinate_names):
        robot[f"v_{name}"] = velocities[:, i]
    robot["kinetic_energy_j"] = ke
    robot["bec_bound_j"] = bec_bound
    robot["p_ext_total_w"] = p_ext
    robot[bec_damping_column(params.bec_weighting)] = bec.damping
    robot["bec_feasible"] = bec.feasible
    return Recomputed(pairs=pair_df, robot=robot, kin=kin)

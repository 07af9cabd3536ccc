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
) -> pd.DataFrame:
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
    n = len(time_ns)
    return pd.DataFrame(
        {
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
            "monitored": np.full(n, monitored),
            "closable": pair.closable,
            "controller_state": "recomputed",
            "f_imp_n": f_imp,
            "danger_index_j": di,
            "danger_threshold_j": threshold,
            "hazardous": impact.hazardous(di, threshold),
            "direction_fallback": pts.degenerate,
        },
        index=pd.RangeIndex(n),
    )


def _closest_of_link(pairs: pd.DataFrame) -> NDArray[np.bool_]:
    """True on the rows whose pair is the closest of its (link, body part) at that instant: the
    paper's critical point is the closest boundary point of each link (ties: the first pair)."""
    keys = [pairs["time_ns"], pairs["robot_link"], pairs["body_part"]]
    best = pairs.groupby(keys, sort=False)["distance_m"].transform("min").to_numpy()
    winner = pairs["distance_m"].to_numpy() <= best
    first = ~pd.DataFrame({"t": pairs["time_ns"], "l": pairs["robot_link"], "b": pairs["body_part"], "w": winner})[
        winner
    ].duplicated(["t", "l", "b"])
    out = np.zeros(len(pairs), dtype=bool)
    out[np.flatnonzero(winner)[first.to_numpy()]] = True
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
    out = pairs.copy()
    for name, cols in state.items():
        rows = np.flatnonzero(out["pair"].to_numpy() == name)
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
            current = out[col].to_numpy()[rows].copy()
            if current.dtype == bool:
                current[ok] = vals[ok] > 0.5
            else:
                current = current.astype(float)
                current[ok] = vals[ok]
            out.iloc[rows, out.columns.get_loc(col)] = current
            replaced |= ok
        if "d_dsec_nspm" in cols and "binding" not in cols:
            d = out["d_dsec_nspm"].to_numpy()[rows]
            out.iloc[rows, out.columns.get_loc("binding")] = d > 0.0
        if "d_dsec_nspm" in cols and "p_damp_w" not in cols:
            d = out["d_dsec_nspm"].to_numpy()[rows]
            v = out["v_proj_mps"].to_numpy()[rows]
            out.iloc[rows, out.columns.get_loc("p_damp_w")] = d * v**2
        ks = out["controller_state"].to_numpy()[rows].astype(object)
        ks[replaced] = kind
        out.iloc[rows, out.columns.get_loc("controller_state")] = ks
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
    kin = model.kinematics(coords)
    pairs = critical_pairs(model, kin, primitives, humans)
    frames = [
        _pair_frame(
            p, time_ns, t_s, velocities, body, params, dt_s, kin, model.total_mass_kg,
            None if p_damp_w is None else p_damp_w.get(p.name),
        )
        for p in pairs
    ]  # fmt: skip
    if frames:
        pair_df = pd.concat(frames, ignore_index=True)
        # of a link's primitives only the closest one per body part applies damping
        keep = _closest_of_link(pair_df)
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
        bec_bound = np.min(np.stack([f["energy_bound_j"].to_numpy() for f in frames]), axis=0)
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
    return Recomputed(pairs=pair_df, robot=robot)

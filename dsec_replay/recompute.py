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

from dsec_replay.critical_points import HumanTrack, PairGeometry, pair_geometry
from dsec_replay.errors import InputError, PhysicsError
from dsec_replay.model.primitives import Primitive
from dsec_replay.model.robot import Kinematics, RobotModel
from dsec_replay.physics import damping, energy, impact, laws_kernel
from dsec_replay.physics.body_model import BodyModel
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


#: Per-sample pair columns of :func:`_pair_laws`, (P, N) arrays, in table order.
_LAW_COLUMNS = ("v_proj_mps", "v_tan_mps", "v_rel_mps", "m_eff_kg", "m_eff_capped", "energy_j", "energy_bound_j",
                "energy_bound_rate_jps", "p_ext_w", "d_dsec_nspm", "dsec_feasible", "f_imp_n", "danger_index_j",
                "danger_threshold_j", "hazardous")  # fmt: skip


def _pair_constants(geo: PairGeometry, body: BodyModel, params: LawParams) -> tuple[FloatArray, list[bool]]:
    """Each pair's law constants, (6, P) rows :data:`laws_kernel.CONSTANTS` (its region's bound
    E_max, E_min, lambda, stiffness k_c, human mass m_h, transient force limit F_t), and whether
    each pair is monitored."""
    regions = [body.region(part.region) for part in geo.parts]
    bounds = [params.bound_for(region) for region in regions]
    constants = np.array(
        [[getattr(b, f) for b in bounds] for f in ("e_max_j", "e_min_j", "decay_per_m")]
        + [[r.k_n_per_m for r in regions], [r.m_h_kg for r in regions], [r.transient_force_limit_n() for r in regions]],
        dtype=float,
    ).reshape(len(laws_kernel.CONSTANTS), len(geo.names))
    monitored = [bool(params.monitors(prim.name, prim.link, part.name)) for prim, part in
                 zip(geo.primitives, geo.parts, strict=True)]  # fmt: skip
    return constants, monitored


def _pair_laws(
    geo: PairGeometry,
    t_s: FloatArray,
    body: BodyModel,
    params: LawParams,
    dt_s: float,
    total_mass_kg: float,
    p_damp_w: Mapping[str, FloatArray] | None,
) -> tuple[dict[str, np.ndarray], list[bool]]:
    """Every pair's per-sample columns as (P, N) arrays, all pairs at once (each pair's region
    parameters broadcast as a (P, 1) column); the law's damping before the closest-of-link rule.
    Returns the columns and whether each pair is monitored. The numpy reference of
    :func:`_compiled_laws` (which the recompute uses)."""
    n_pairs = len(geo.names)
    constants, monitored = _pair_constants(geo, body, params)
    e_max, e_min, decay, k_c, m_h, f_t = (row.reshape(n_pairs, 1) for row in constants)
    acts = geo.closable & np.asarray(monitored, dtype=bool).reshape(n_pairs, 1)

    def rate(x: np.ndarray) -> np.ndarray:
        """Causal backward difference along the samples (the last axis)."""
        return energy.time_derivative(x, t_s, axis=-1)

    direction = np.moveaxis(geo.direction, 0, -1)  # (P, N, 3) views
    v_point = np.moveaxis(geo.v_point_mps, 0, -1)
    distance = geo.distance_m
    v_proj = energy.projected_speed_mps(v_point, direction)
    v_human = np.moveaxis(rate(geo.human_point_m), 0, -1)
    v_rel = np.einsum("...k,...k->...", v_point - v_human, direction)
    inv_mass = geo.inverse_mass_per_kg
    # one robot mass for E_j, F_imp and the Danger Index: m_eff capped at the robot's total mass,
    # so that E_j -> 0 as v_proj -> 0 in every direction and no mass is infinite
    inv_capped = impact.capped_inverse_mass_per_kg(inv_mass, total_mass_kg)
    e_j = energy.directional_energy_j(v_proj, inv_capped)
    bound = energy.bound_from_arrays_j(distance, e_max, e_min, decay)
    bound_rate = energy.bound_rate_from_arrays_jps(distance, rate(distance), e_max, decay)
    p_damp = None
    if p_damp_w:
        p_damp = np.zeros((n_pairs, len(t_s)))
        for i, name in enumerate(geo.names):
            if name in p_damp_w:
                p_damp[i] = p_damp_w[name]
    p_ext = damping.estimate_p_ext_w(rate(e_j), p_damp)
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
    f_imp = impact.impact_force_from_inverse_mass_n(v_rel, k_c, m_h, inv_capped)
    di = impact.danger_index_j(f_imp, k_c, m_h, inv_capped)
    threshold = impact.danger_threshold_j(f_t, k_c, m_h, inv_capped)
    laws = {
        "v_proj_mps": v_proj,
        "v_tan_mps": np.sqrt(np.sum((v_point - v_proj[..., None] * direction) ** 2, axis=-1)),
        "v_rel_mps": v_rel,
        "m_eff_kg": 1.0 / inv_capped,
        "m_eff_capped": inv_mass < inv_capped,
        "energy_j": e_j,
        "energy_bound_j": bound,
        "energy_bound_rate_jps": bound_rate,
        "p_ext_w": p_ext,
        "d_dsec_nspm": np.where(acts, law.damping, 0.0),
        "dsec_feasible": law.feasible | ~acts,
        "f_imp_n": f_imp,
        "danger_index_j": di,
        "danger_threshold_j": threshold,
        "hazardous": impact.hazardous(di, threshold),
    }
    return laws, monitored


def _compiled_laws(
    geo: PairGeometry, t_s: FloatArray, body: BodyModel, params: LawParams, dt_s: float, total_mass_kg: float,
    p_damp_w: Mapping[str, FloatArray] | None,
) -> tuple[dict[str, np.ndarray], list[bool]]:  # fmt: skip
    """The columns of :func:`_pair_laws` (its reference) from the compiled
    :func:`laws_kernel.pair_laws`: one pass per pair over the samples, no temporaries; each
    column a contiguous (P, N) row of two output arrays. Raises the numpy path's errors."""
    n_pairs, n = geo.distance_m.shape
    constants, monitored = _pair_constants(geo, body, params)
    if not total_mass_kg > 0.0:
        msg = f"robot mass cap must be > 0 kg, got {total_mass_kg}"
        raise PhysicsError(msg)
    if not dt_s > 0.0 or not np.isfinite(dt_s):
        msg = f"control period must be > 0 s, got {dt_s}"
        raise PhysicsError(msg)
    if params.trigger not in ("kkt", "paper"):
        msg = f"unknown damping trigger {params.trigger!r} (use kkt or paper)"
        raise PhysicsError(msg)
    d_max = params.dsec_d_max_nspm
    if (d_max is not None and not d_max > 0.0) or not params.v_eps_mps > 0.0:
        msg = f"d_max and v_eps must be > 0, got {d_max}, {params.v_eps_mps}"
        raise PhysicsError(msg)
    for row, what in ((3, "contact stiffness k_c (N/m)"), (4, "human effective mass m_h (kg)")):
        if np.any(~(constants[row] > 0.0)):
            msg = f"{what} must be > 0"
            raise PhysicsError(msg)
    p_damp = np.zeros((0, n))
    if p_damp_w:
        p_damp = np.zeros((n_pairs, n))
        for i, name in enumerate(geo.names):
            if name in p_damp_w:
                p_damp[i] = p_damp_w[name]
    out = np.empty((len(laws_kernel.FLOAT_COLUMNS), n_pairs, n))
    flags = np.empty((len(laws_kernel.FLAG_COLUMNS), n_pairs, n), dtype=bool)
    bad = laws_kernel.pair_laws(
        np.ascontiguousarray(t_s, dtype=float), geo.direction, geo.v_point_mps, geo.human_point_m, geo.distance_m,
        geo.inverse_mass_per_kg, geo.closable, np.asarray(monitored, dtype=np.bool_), constants, p_damp, float(dt_s),
        params.trigger == "paper", 0.0 if d_max is None else float(d_max), float(params.v_eps_mps),
        1.0 / total_mass_kg, out, flags,
    )  # fmt: skip
    if bad:
        msg = "robot inverse effective mass must be finite and >= 0 1/kg"
        raise PhysicsError(msg)
    laws: dict[str, np.ndarray] = dict(zip(laws_kernel.FLOAT_COLUMNS, out, strict=True))
    laws.update(zip(laws_kernel.FLAG_COLUMNS, flags, strict=True))
    return {col: laws[col] for col in _LAW_COLUMNS}, monitored


#: The categories of the ``source`` and ``controller_state`` columns every table shares (so that the
#: sources' tables stack without leaving the categorical dtype; another source name is appended).
SOURCE_CATEGORIES = ("recorded", "fi", "bec", "dsec")
STATE_KINDS = ("recomputed", "simulated", "recorded")


def _labels(per_row: Sequence[str], rows: NDArray[np.integer], categories: Sequence[str] = ()) -> pd.Categorical:
    """``per_row[rows]`` as a categorical column: the distinct labels as categories (``categories``
    first, then the others in order of appearance), one small integer code per row. The pairs
    table's seven label columns were Arrow strings, ~35 B per row and column: 181 MB of a 30 s
    recording's 690 MB peak; as categories they take one byte per row."""
    cats, codes = _label_codes(per_row, categories)
    return pd.Categorical.from_codes(codes[rows] if len(codes) else np.zeros(len(rows), dtype=codes.dtype),
                                     categories=cats)  # fmt: skip


def label_codes(column: pd.Series) -> tuple[NDArray[np.integer], pd.Index]:
    """``pd.factorize(column, sort=False)`` for a label column: a categorical one (as the pairs
    table's) gives its own small codes, without factorize's hash pass and int64 copy (14 MB of
    a 30 s run's peak), when its categories are exactly the labels in order of first appearance."""
    if isinstance(column.dtype, pd.CategoricalDtype):
        codes = column.cat.codes.to_numpy()
        k = len(column.cat.categories)
        if codes.size and codes.min() >= 0:
            runs = codes[np.flatnonzero(np.r_[True, codes[1:] != codes[:-1]])]  # one code per run
            order = runs[np.sort(np.unique(runs, return_index=True)[1])]  # codes by first appearance
            if np.array_equal(order, np.arange(k)):
                return codes, column.cat.categories
    codes64, uniques = pd.factorize(column, sort=False)
    return codes64, pd.Index(uniques)


def _label_codes(per_row: Sequence[str], categories: Sequence[str]) -> tuple[list[str], NDArray[np.integer]]:
    """The categories of :func:`_labels` and the code of each of ``per_row``."""
    cats = list(dict.fromkeys([*categories, *per_row]))
    code_of = {c: i for i, c in enumerate(cats)}
    dtype = np.int16 if len(cats) < np.iinfo(np.int16).max else np.int32
    return cats, np.asarray([code_of[v] for v in per_row], dtype=dtype)


def _block_labels(per_pair: Sequence[str], n: int, categories: Sequence[str] = ()) -> pd.Categorical:
    """:func:`_labels` of ``per_pair`` for rows in pair blocks of ``n`` rows (``rows`` =
    ``np.repeat(np.arange(P), n)``): the codes repeated, not gathered (a tenth of the time)."""
    cats, codes = _label_codes(per_pair, categories)
    return pd.Categorical.from_codes(np.repeat(codes, n), categories=cats)


def _closest_of_link(geo: PairGeometry) -> NDArray[np.bool_]:
    """(P, N): True where the pair is the closest of its (link, body part) at that instant: the
    paper's critical point is the closest boundary point of each link (ties: the first pair).

    Per (link, body part) group the pairs' distances (pairs x samples): the minimum ignores NaN,
    and the first pair attaining it wins.
    """
    out = np.zeros(geo.distance_m.shape, dtype=bool)
    groups: dict[tuple[str, str], list[int]] = {}
    for i, (prim, part) in enumerate(zip(geo.primitives, geo.parts, strict=True)):
        groups.setdefault((prim.link, part.name), []).append(i)
    for members in groups.values():
        dist = geo.distance_m[members]
        with np.errstate(invalid="ignore"):
            winner = dist <= np.fmin.reduce(dist, axis=0)
        first = np.argmax(winner, axis=0)
        won = winner.any(axis=0)
        for k, i in enumerate(members):
            out[i] = won & (first == k)
    return out


def _pairs_table(
    geo: PairGeometry, time_ns: NDArray[np.int64], source: str, laws: Mapping[str, np.ndarray],
    monitored: Sequence[bool], replaced: NDArray[np.bool_] | None, state_kind: str,
) -> pd.DataFrame:  # fmt: skip
    """The pairs table in pair blocks: every (P, N) / (3, P, N) array's rows as one column (views
    where the layout allows), the per-pair constants as Arrow strings, no consolidation copy."""
    n_pairs, n = geo.distance_m.shape
    data: dict[str, object] = {
        "time_ns": np.tile(time_ns, n_pairs),
        "source": _block_labels([source], n_pairs * n, SOURCE_CATEGORIES),
        "pair": _block_labels(geo.names, n),
        "robot_link": _block_labels([p.link for p in geo.primitives], n),
        "primitive": _block_labels([p.name for p in geo.primitives], n),
        "body_part": _block_labels([p.name for p in geo.parts], n),
        "body_region": _block_labels([p.region for p in geo.parts], n),
    }
    for k, axis in enumerate("xyz"):
        data[f"p{axis}"] = geo.robot_point_m[k].reshape(-1)
    for k, axis in enumerate("xyz"):
        data[f"h{axis}"] = geo.human_point_m[k].reshape(-1)
    for k, axis in enumerate("xyz"):
        data[f"r{axis}"] = geo.direction[k].reshape(-1)
    data["distance_m"] = geo.distance_m.reshape(-1)
    for col in _LAW_COLUMNS:
        data[col] = laws[col].reshape(-1)
    data["p_damp_w"] = laws["p_damp_w"].reshape(-1)
    data["binding"] = laws["binding"].reshape(-1)
    data["monitored"] = np.repeat(np.asarray(monitored, dtype=bool), n)
    data["closable"] = geo.closable.reshape(-1)
    if replaced is None:
        data["controller_state"] = _block_labels(["recomputed"], n_pairs * n, [*STATE_KINDS, state_kind])
    else:
        kinds = replaced.reshape(-1).astype(np.int32)
        data["controller_state"] = _labels(["recomputed", state_kind], kinds, STATE_KINDS)
    data["direction_fallback"] = geo.degenerate.reshape(-1)
    return pd.DataFrame({c: data[c] for c in PAIR_COLUMNS}, index=pd.RangeIndex(n_pairs * n), copy=False)


def _apply_state(
    columns: Mapping[str, np.ndarray], names: Sequence[str], state: Mapping[str, Mapping[str, FloatArray]]
) -> NDArray[np.bool_]:
    """Write a controller's own state into (P, N) column arrays in place (rows: ``names``' pairs);
    returns (P, N) True where some value was replaced. Rules of :func:`apply_controller_state`."""
    row_of = {name: i for i, name in enumerate(names)}
    n_pairs, n = np.shape(columns["d_dsec_nspm"])
    replaced = np.zeros((n_pairs, n), dtype=bool)
    for name, cols in state.items():
        i = row_of.get(name)
        if i is None:
            continue
        for col, values in cols.items():
            if col not in STATE_COLUMNS:
                msg = f"unknown controller-state column {col!r}"
                raise InputError(msg)
            vals = np.asarray(values, dtype=float)
            if vals.shape != (n,):
                msg = f"controller state {name}/{col}: {vals.shape} values for {n} samples"
                raise InputError(msg)
            ok = np.isfinite(vals)
            target = columns[col][i]
            target[ok] = vals[ok] > 0.5 if target.dtype == bool else vals[ok]
            replaced[i] |= ok
        if "d_dsec_nspm" in cols and "binding" not in cols:
            columns["binding"][i] = columns["d_dsec_nspm"][i] > 0.0
        if "d_dsec_nspm" in cols and "p_damp_w" not in cols:
            columns["p_damp_w"][i] = columns["d_dsec_nspm"][i] * columns["v_proj_mps"][i] ** 2
    return replaced


def apply_controller_state(
    pairs: pd.DataFrame, state: Mapping[str, Mapping[str, FloatArray]], kind: str
) -> pd.DataFrame:
    """Replace the re-derived controller columns by what the controller itself computed.

    Args:
        pairs: a pairs table of ONE source, as :func:`recompute` makes it (rows in pair blocks of
            equal length on the same time grid).
        state: pair name -> column name (one of :data:`STATE_COLUMNS`) -> (N,) values on that
            grid; NaN keeps the re-derived value at that sample.
        kind: ``"simulated"`` or ``"recorded"``, written to ``controller_state`` where replaced.
    """
    out = pairs.copy(deep=False)  # copy-on-write: the columns replaced below leave ``pairs`` as it was
    codes, names = label_codes(out["pair"])
    n_pairs = len(names)
    n = len(out) // max(n_pairs, 1)
    blocks = n_pairs > 0 and n_pairs * n == len(codes) and bool(np.all(codes.reshape(n_pairs, n) == np.arange(n_pairs)[:, None]))
    del codes
    if not blocks:
        if n_pairs and len(out):
            msg = "apply_controller_state needs a pairs table of one source in pair blocks (as recompute makes it)"
            raise InputError(msg)
        return out
    touched = {c for cols in state.values() for c in cols} | {"binding", "p_damp_w", "d_dsec_nspm", "v_proj_mps"}
    # v_proj_mps is only read (P_damp from a recorded damping): not copied
    columns = {c: out[c].to_numpy(copy=c != "v_proj_mps").reshape(n_pairs, n) for c in touched if c in out}
    for col in list(columns):
        if col in STATE_COLUMNS and columns[col].dtype not in (bool, float):
            columns[col] = columns[col].astype(float)
    replaced = _apply_state(columns, [str(v) for v in names], state)
    for col in list(columns):
        values = columns.pop(col)
        if col != "v_proj_mps":  # a Series: taken as it is (an array would be copied once more)
            out[col] = pd.Series(values.reshape(-1), index=out.index, copy=False)
        del values
    if replaced.any():
        kinds, uniques = label_codes(out["controller_state"])
        labels = [str(x) for x in uniques]
        if kind not in labels:
            labels.append(kind)
        kinds = np.where(replaced.reshape(-1), labels.index(kind), kinds).astype(np.int32)
        out["controller_state"] = _labels(labels, kinds, STATE_KINDS)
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
    state: Mapping[str, Mapping[str, FloatArray]] | None = None,
    state_kind: str = "simulated",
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
        state: the controller's own state per pair (as :func:`apply_controller_state` takes it),
            written over the re-derived columns before the table is built; ``state_kind`` names it
            in ``controller_state`` (``simulated`` or ``recorded``).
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
    geo = pair_geometry(model, kin, primitives, humans, velocities)
    n_pairs = len(geo.names)
    if n_pairs:
        laws, monitored = _compiled_laws(geo, t_s, body, params, dt_s, model.total_mass_kg, p_damp_w)
        # of a link's primitives only the closest one per body part applies damping
        d = laws["d_dsec_nspm"] = np.where(_closest_of_link(geo), laws["d_dsec_nspm"], 0.0)
        laws["binding"] = d > 0.0
        laws["p_damp_w"] = d * laws["v_proj_mps"] ** 2
        # what the controller itself computed and applied, where the caller has it
        replaced = None if state is None else _apply_state(laws, geo.names, state)
        pair_df = _pairs_table(geo, time_ns, source, laws, monitored, replaced, state_kind)
    else:
        pair_df = pd.DataFrame({c: [] for c in PAIR_COLUMNS})
        for col in ("source", "pair", "robot_link", "primitive", "body_part", "body_region", "controller_state"):
            cats = SOURCE_CATEGORIES if col == "source" else STATE_KINDS if col == "controller_state" else ()
            pair_df[col] = _labels([source] if col == "source" else [], np.zeros(0, dtype=np.int32), cats)

    ke = energy.kinetic_energy_j(kin.mass_matrix, velocities)
    p_ext = damping.estimate_p_ext_w(energy.time_derivative(ke, t_s))
    if params.bec_bound == "fixed" or not n_pairs:
        bec_bound = np.full(n, params.bec_bound_value_j)
    else:
        bec_bound = laws["energy_bound_j"].min(axis=0)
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
        # qdot^T M qdot is 2 KE exactly (the same product, scaled by powers of two)
        speed_sq=2.0 * ke if params.bec_weighting == "mass" else None,
    )
    # one constructor call: inserting the 25 columns one by one cost 5 ms of the guidance fixture
    data: dict[str, object] = {"time_ns": time_ns, "source": source}
    data.update({f"q_{name}": coords[:, i] for i, name in enumerate(model.coordinate_names)})
    data.update({f"v_{name}": velocities[:, i] for i, name in enumerate(model.coordinate_names)})
    data.update({"kinetic_energy_j": ke, "bec_bound_j": bec_bound, "p_ext_total_w": p_ext,
                 bec_damping_column(params.bec_weighting): bec.damping, "bec_feasible": bec.feasible})  # fmt: skip
    robot = pd.DataFrame(data)
    return Recomputed(pairs=pair_df, robot=robot, kin=kin)

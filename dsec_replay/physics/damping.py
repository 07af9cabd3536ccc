"""Damping laws: fixed impedance, DSEC-Aware (eqs. 14-19) and BEC (reconstructed).

All laws share one construction, the one-step energy-rate condition of eq. 14 with the power
balance of eq. 15: for an energy E (J) with bound Ē (J), incoming power P_ext (W), the bound's
rate dĒ/dt (J/s), the control period dt (s) and the damping's dissipated power d * s (W, with
s the squared speed the damping acts on),

    P_ext - d s <= (Ē - E)/dt + dĒ/dt
    =>  d = max(0, (P_ext + (E - Ē)/dt - dĒ/dt) / s)                    (KKT solution)

This is the minimum-effort solution of Theorem 2 (min d >= 0 s.t. E_{n+1} <= Ē_{n+1}).
:func:`energy_rate_damping` implements it once; the laws differ only in *which* energy, speed
and bound they feed it:

* fixed impedance (:func:`fixed_impedance_damping`): no added damping;
* DSEC-Aware (:func:`dsec_damping`): per critical point j, the directional energy E_j, the
  projected speed v_proj,j (s = v_proj^2), the distance-dependent bound Ē_j(d);
* BEC (:func:`bec_damping`): the total kinetic energy 1/2 qdot^T M qdot, a fixed bound E_BEC,
  one global scalar damping on all joints (s = qdot^T W qdot, W = I or M).

Triggers: ``"kkt"`` (default) applies the KKT solution whenever it is positive, so the bound is
met at the next step even when E is still below Ē but about to cross it; ``"paper"`` applies it
only while E > Ē, as eq. 18 is printed (it lets E overshoot Ē by one step).

Guards: s below ``v_eps^2`` (the robot is almost still) means damping cannot dissipate power;
the law returns 0 there and flags the step as infeasible when the numerator is positive. The
result is clipped at ``d_max``; a clipped step is also flagged infeasible. Motion away from the
human (v_proj <= 0) is never damped by DSEC-Aware.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dsec_replay.errors import PhysicsError

FloatArray = NDArray[np.float64]
Trigger = Literal["kkt", "paper"]
BecWeighting = Literal["identity", "mass"]

#: Clip of the DSEC damping d_c,j (N s/m) used when no stability clip is computed.
DSEC_D_MAX_NSPM = 2000.0
#: Clip of BEC's global damping used when no stability clip is computed (unit of the weighting).
BEC_D_MAX = 2000.0
#: Fraction of the one-step stability limit the stability clips allow (see stable_*_d_max).
STABILITY_FRACTION = 0.5
#: Speed below which damping cannot dissipate power (m/s, or rad/s for joint speeds).
V_EPS_MPS = 1e-3


@dataclass(frozen=True)
class DampingResult:
    """Output of a damping law for N samples (and J critical points where applicable).

    Attributes:
        damping: added damping (N s/m for DSEC; BEC: see :data:`BEC_D_MAX`), >= 0.
        active: the law asked for damping at this sample.
        feasible: the constraint E_{n+1} <= Ē_{n+1} can be met with damping in [0, d_max].
        required: unclipped KKT damping (same unit as ``damping``), >= 0 (inf when s -> 0).
    """

    damping: FloatArray
    active: NDArray[np.bool_]
    feasible: NDArray[np.bool_]
    required: FloatArray


def _arr(x: ArrayLike) -> FloatArray:
    return np.asarray(x, dtype=float)


def energy_rate_damping(
    p_ext_w: ArrayLike,
    energy_j: ArrayLike,
    bound_j: ArrayLike,
    bound_rate_jps: ArrayLike,
    speed_sq: ArrayLike,
    dt_s: float,
    *,
    trigger: Trigger = "kkt",
    d_max: ArrayLike = DSEC_D_MAX_NSPM,
    v_eps: float = V_EPS_MPS,
) -> DampingResult:
    """The shared one-step energy-rate law: d = max(0, (P_ext + (E - Ē)/dt - dĒ/dt) / s).

    Args:
        p_ext_w: power (W) of every force except the added damping along the damped motion.
        energy_j: current energy E_n (J).
        bound_j: current bound Ē_n (J).
        bound_rate_jps: dĒ/dt (J/s).
        speed_sq: s, the squared speed the damping acts on ((m/s)^2 or (rad/s)^2).
        dt_s: control period delta t (s), > 0.
        trigger: ``"kkt"`` or ``"paper"`` (see module docstring).
        d_max: clip of the returned damping.
        v_eps: speed under which no damping is applied (m/s or rad/s).
    """
    if not dt_s > 0.0 or not np.isfinite(dt_s):
        msg = f"control period must be > 0 s, got {dt_s}"
        raise PhysicsError(msg)
    if trigger not in ("kkt", "paper"):
        msg = f"unknown damping trigger {trigger!r} (use kkt or paper)"
        raise PhysicsError(msg)
    d_max = _arr(d_max)
    if not np.all(d_max > 0.0) or not v_eps > 0.0:
        msg = f"d_max and v_eps must be > 0, got {d_max}, {v_eps}"
        raise PhysicsError(msg)
    p, e, eb, ebr, s = np.broadcast_arrays(*(_arr(a) for a in (p_ext_w, energy_j, bound_j, bound_rate_jps, speed_sq)))
    numerator = p + (e - eb) / dt_s - ebr
    moving = s >= v_eps**2
    want = numerator > 0.0
    if trigger == "paper":
        want = want & (e > eb)
    required = np.zeros(s.shape)
    np.divide(numerator, s, out=required, where=want & moving)
    required = np.where(want & ~moving, np.inf, required)
    damping = np.where(moving, np.clip(required, 0.0, d_max), 0.0)
    feasible = ~want | (moving & (required <= d_max))
    return DampingResult(damping=damping, active=want & moving, feasible=feasible, required=required)


def fixed_impedance_damping(n_samples: int, n_points: int | None = None) -> DampingResult:
    """Fixed impedance: no added damping (zeros of shape (N,) or (N, J))."""
    shape: tuple[int, ...] = (n_samples,) if n_points is None else (n_samples, n_points)
    zeros = np.zeros(shape)
    return DampingResult(zeros, np.zeros(shape, bool), np.ones(shape, bool), zeros.copy())


def dsec_damping(
    p_ext_w: ArrayLike,
    energy_j: ArrayLike,
    bound_j: ArrayLike,
    bound_rate_jps: ArrayLike,
    v_proj_mps: ArrayLike,
    dt_s: float,
    *,
    trigger: Trigger = "kkt",
    d_max_nspm: ArrayLike = DSEC_D_MAX_NSPM,
    v_eps_mps: float = V_EPS_MPS,
) -> DampingResult:
    """DSEC-Aware scalar damping d_c,j (N s/m) per critical point, eq. 18 / Theorem 2.

    Arrays broadcast to (N, J). ``energy_j`` is the approaching-only directional energy; a point
    moving away from the human (v_proj <= 0) is never damped.
    """
    v = _arr(v_proj_mps)
    res = energy_rate_damping(
        p_ext_w, energy_j, bound_j, bound_rate_jps, v**2, dt_s, trigger=trigger, d_max=d_max_nspm, v_eps=v_eps_mps
    )
    approaching = np.broadcast_to(v > 0.0, res.damping.shape)
    return DampingResult(
        damping=np.where(approaching, res.damping, 0.0),
        active=res.active & approaching,
        feasible=res.feasible | ~approaching,
        required=np.where(approaching, res.required, 0.0),
    )


def dsec_damping_matrix(damping_nspm: ArrayLike, directions: ArrayLike) -> FloatArray:
    """D_c = sum_j d_c,j r_hj r_hj^T (N s/m), eq. 19: (N, J) dampings, (N, J, 3) directions -> (N, 3, 3).

    Meaningful as one Cartesian matrix when all critical points sit on the same body (the end
    effector, as in eq. 1); for points on different links use :func:`dsec_joint_torque`.
    """
    d = _arr(damping_nspm)
    r = _arr(directions)
    return np.einsum("nj,nja,njb->nab", d, r, r)


def dsec_joint_torque(
    damping_nspm: ArrayLike,
    directions: ArrayLike,
    point_jacobians: ArrayLike,
    velocities: ArrayLike,
) -> FloatArray:
    """Joint torque of the DSEC damping: tau = -sum_j J_j^T d_c,j r r^T J_j qdot (N or N m).

    Each critical point's damping acts at that point, along r_hj, through that point's
    translational Jacobian.

    Args:
        damping_nspm: (N, J) d_c,j (N s/m).
        directions: (N, J, 3) unit r_hj.
        point_jacobians: (N, J, 3, nv) translational Jacobians of the points p_j.
        velocities: (N, nv) joint velocities qdot.
    """
    d = _arr(damping_nspm)
    r = _arr(directions)
    jac = _arr(point_jacobians)
    qd = _arr(velocities)
    v_proj = np.einsum("nja,njav,nv->nj", r, jac, qd)  # r^T J qdot (m/s)
    force = d * v_proj  # N, along r
    return -np.einsum("nj,nja,njav->nv", force, r, jac)


def bec_speed_sq(velocities: ArrayLike, mass_matrix: ArrayLike | None, weighting: BecWeighting) -> FloatArray:
    """s = qdot^T W qdot for BEC's global damping tau = -d W qdot (W = I or M)."""
    qd = _arr(velocities)
    if weighting == "identity":
        return np.einsum("nv,nv->n", qd, qd)
    if weighting == "mass":
        if mass_matrix is None:
            msg = "mass-weighted BEC needs the mass matrix"
            raise PhysicsError(msg)
        return np.einsum("ni,nij,nj->n", qd, _arr(mass_matrix), qd)
    msg = f"unknown BEC weighting {weighting!r} (use identity or mass)"
    raise PhysicsError(msg)


def bec_damping(
    p_ext_w: ArrayLike,
    kinetic_energy_j: ArrayLike,
    bound_j: ArrayLike,
    bound_rate_jps: ArrayLike,
    velocities: ArrayLike,
    dt_s: float,
    *,
    mass_matrix: ArrayLike | None = None,
    weighting: BecWeighting = "identity",
    trigger: Trigger = "kkt",
    d_max: ArrayLike = BEC_D_MAX,
    v_eps: float = V_EPS_MPS,
    speed_sq: ArrayLike | None = None,
) -> DampingResult:
    """BEC's global scalar damping (reconstruction of Sandoval et al. 2022, see docs/physics.md).

    The total kinetic energy 1/2 qdot^T M qdot (J) is held under ``bound_j`` (a fixed E_BEC by
    default; a distance-dependent bound for the ablation) by tau = -d W qdot on all joints,
    chosen with the same one-step energy-rate condition as DSEC-Aware. ``speed_sq``: the
    caller's :func:`bec_speed_sq` when it has it (mass weighting: twice the kinetic energy).
    """
    s = bec_speed_sq(velocities, mass_matrix, weighting) if speed_sq is None else _arr(speed_sq)
    return energy_rate_damping(
        p_ext_w, kinetic_energy_j, bound_j, bound_rate_jps, s, dt_s, trigger=trigger, d_max=d_max, v_eps=v_eps
    )


def bec_joint_torque(damping: ArrayLike, velocities: ArrayLike, mass_matrix: ArrayLike | None = None) -> FloatArray:
    """tau = -d W qdot: W = I when ``mass_matrix`` is None, else W = M."""
    d = _arr(damping)
    qd = _arr(velocities)
    if mass_matrix is None:
        return -d[:, None] * qd
    return -d[:, None] * np.einsum("nij,nj->ni", _arr(mass_matrix), qd)


def stable_dsec_d_max_nspm(inverse_mass_per_kg: ArrayLike, dt_s: float) -> FloatArray:
    """Largest d_c,j (N s/m) a loop of period dt applies without overshoot: 0.5 m_eff / dt.

    A damping force -d v_proj r at a point of effective mass m_eff changes v_proj by
    -d v_proj dt / m_eff in one held step; the step is monotone (no sign flip) for d dt/m_eff < 1
    and unstable beyond 2. Half the monotone limit keeps a margin for the coupling between
    critical points. Immovable directions (1/m_eff -> 0) get an infinite clip (they carry no energy).
    """
    inv = _arr(inverse_mass_per_kg)
    out = np.full(inv.shape, np.inf)
    np.divide(STABILITY_FRACTION, inv * dt_s, out=out, where=inv > 0.0)
    return out


def stable_bec_d_max(mass_matrix: ArrayLike, dt_s: float, weighting: BecWeighting) -> FloatArray:
    """Largest global damping a loop of period dt applies without overshoot, per sample.

    Mass weighting (tau = -d M qdot, qddot = -d qdot): 0.5 / dt (1/s). Identity weighting
    (qddot = -d M^-1 qdot): 0.5 lambda_min(M) / dt, set by the lightest joint.
    """
    m = _arr(mass_matrix)
    if weighting == "mass":
        return np.full(m.shape[0], STABILITY_FRACTION / dt_s)
    return np.asarray(STABILITY_FRACTION * np.linalg.eigvalsh(m)[:, 0] / dt_s, dtype=np.float64)


def estimate_p_ext_w(energy_rate_jps: ArrayLike, p_damp_w: ArrayLike | None = None) -> FloatArray:
    """P_ext = dE/dt + P_damp (W), the power balance of eq. 15 solved for P_ext.

    For a recorded run, dE/dt comes from the energy series and P_damp from the damping the
    controller applied (0 under fixed impedance or when the controller state is not recorded).
    """
    rate = _arr(energy_rate_jps)
    return rate if p_damp_w is None else rate + _arr(p_damp_w)

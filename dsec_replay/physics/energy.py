"""Directional kinetic energy and its distance-dependent bound (DSEC-Aware eqs. 6-10).

Everything here is pure numpy on arrays with a leading sample axis N; no file is read and no
robot model is called (the caller supplies Jacobian products from :mod:`dsec_replay.model`).

Conventions (all SI):

* ``direction`` is the unit vector r_hj from the robot point p_j towards the human point p_h
  (eq. 5), so a positive projected speed v_proj,j = v_j . r_hj (m/s) means *approaching*.
* ``inverse_mass_per_kg`` is u^T J M^-1 J^T u (1/kg), the inverse of the whole-body effective
  mass m_eff,j along r_hj (eq. 8), as returned by
  :meth:`dsec_replay.model.robot.RobotModel.inverse_directional_mass`.

Approaching-only energy: eq. 9 squares v_proj, so read literally it gives the same energy to a
robot that moves away from the human as to one that moves towards it. Only the approaching
component can be converted into deformation of the human at that critical point, so
:func:`directional_energy_j` counts E_j = 1/2 m_eff v_proj^2 for v_proj > 0 and 0 otherwise
(``approaching_only=False`` restores the literal eq. 9).

Singular cases, handled explicitly:

* m_eff -> infinity (u^T J M^-1 J^T u -> 0): the robot cannot move its point along r_hj at all
  (J^T u = 0, so v_proj = 0 too). Such samples get ``m_eff_kg = inf`` and energy 0 J, and are
  reported by :func:`immovable`.
* distance -> 0 or negative (penetration): the bound is evaluated at distance 0, i.e. E_min.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dsec_replay.errors import PhysicsError

FloatArray = NDArray[np.float64]

#: Below this inverse effective mass (1/kg), i.e. above 1e9 kg, a direction counts as immovable.
INVERSE_MASS_EPS_PER_KG = 1e-9


def _arr(x: ArrayLike) -> FloatArray:
    return np.asarray(x, dtype=float)


def projected_speed_mps(point_velocity_mps: ArrayLike, direction: ArrayLike) -> FloatArray:
    """v_proj,j = v_j . r_hj (m/s), eq. 7; positive when the robot point approaches the human.

    Args:
        point_velocity_mps: (N, 3) velocity of the robot point p_j (m/s), v_j = J_j(q) qdot.
        direction: (N, 3) unit direction r_hj.
    """
    v = _arr(point_velocity_mps)
    r = _arr(direction)
    if v.shape != r.shape or v.shape[-1] != 3:
        msg = f"velocity {v.shape} and direction {r.shape} must both be (N, 3)"
        raise PhysicsError(msg)
    return np.einsum("...k,...k->...", v, r)


def immovable(inverse_mass_per_kg: ArrayLike) -> NDArray[np.bool_]:
    """True where the robot cannot move its point along r_hj (m_eff above 1e9 kg)."""
    return _arr(inverse_mass_per_kg) < INVERSE_MASS_EPS_PER_KG


def effective_mass_kg(inverse_mass_per_kg: ArrayLike) -> FloatArray:
    """m_eff,j = 1 / (u^T J M^-1 J^T u) (kg), eq. 8; ``inf`` where the direction is immovable."""
    inv = _arr(inverse_mass_per_kg)
    if np.any(inv < -1e-12) or not np.all(np.isfinite(inv)):
        msg = "inverse effective mass must be finite and >= 0 1/kg"
        raise PhysicsError(msg)
    out = np.full(inv.shape, np.inf)
    ok = ~immovable(inv)
    np.divide(1.0, inv, out=out, where=ok)
    return out


def directional_energy_j(
    v_proj_mps: ArrayLike,
    inverse_mass_per_kg: ArrayLike,
    *,
    approaching_only: bool = True,
) -> FloatArray:
    """E_j = 1/2 m_eff,j v_proj,j^2 (J), eq. 9, from the inverse effective mass.

    Computed as 1/2 v^2 / (u^T J M^-1 J^T u) so that m_eff never has to be inverted back. Immovable
    directions carry 0 J (their v_proj is 0 by construction). With ``approaching_only`` (the
    default) motion away from the human (v_proj <= 0) carries no collision energy.
    """
    v = _arr(v_proj_mps)
    inv = _arr(inverse_mass_per_kg)
    speed = np.maximum(v, 0.0) if approaching_only else np.abs(v)
    out = np.zeros(np.broadcast(speed, inv).shape)
    ok = ~immovable(inv)
    np.divide(0.5 * speed**2, inv, out=out, where=np.broadcast_to(ok, out.shape))
    return out


@dataclass(frozen=True)
class BoundParams:
    """Parameters of the distance-dependent energy bound of eq. 10.

    Attributes:
        e_max_j: E_max (J), the allowance added far from the human.
        e_min_j: E_min (J), the bound at contact (distance 0).
        decay_per_m: lambda (1/m), how fast the bound opens with distance.
    """

    e_max_j: float
    e_min_j: float
    decay_per_m: float

    def __post_init__(self) -> None:
        if not (self.e_max_j >= 0.0 and self.e_min_j > 0.0 and self.decay_per_m > 0.0):
            msg = (
                "energy bound needs E_max >= 0 J, E_min > 0 J and lambda > 0 1/m, got "
                f"{self.e_max_j}, {self.e_min_j}, {self.decay_per_m}"
            )
            raise PhysicsError(msg)
        if not all(np.isfinite([self.e_max_j, self.e_min_j, self.decay_per_m])):
            msg = "energy bound parameters must be finite"
            raise PhysicsError(msg)


def energy_bound_j(distance_m: ArrayLike, params: BoundParams) -> FloatArray:
    """Ē_j(d) = E_max (1 - exp(-lambda d)) + E_min (J), eq. 10; d < 0 (penetration) counts as 0."""
    return bound_from_arrays_j(distance_m, params.e_max_j, params.e_min_j, params.decay_per_m)


def bound_from_arrays_j(distance_m: ArrayLike, e_max_j: ArrayLike, e_min_j: ArrayLike, decay_per_m: ArrayLike) -> FloatArray:
    """Eq. 10 with per-pair parameter arrays (J); the caller validates them (see BoundParams)."""
    d = np.maximum(_arr(distance_m), 0.0)
    return _arr(e_max_j) * -np.expm1(-_arr(decay_per_m) * d) + _arr(e_min_j)


def energy_bound_rate_jps(distance_m: ArrayLike, distance_rate_mps: ArrayLike, params: BoundParams) -> FloatArray:
    """dĒ_j/dt = E_max lambda exp(-lambda d) dd/dt (J/s); 0 while in penetration (bound flat at E_min)."""
    return bound_rate_from_arrays_jps(distance_m, distance_rate_mps, params.e_max_j, params.decay_per_m)


def bound_rate_from_arrays_jps(
    distance_m: ArrayLike, distance_rate_mps: ArrayLike, e_max_j: ArrayLike, decay_per_m: ArrayLike
) -> FloatArray:
    """Rate of eq. 10 with per-pair parameter arrays (J/s)."""
    d = _arr(distance_m)
    lam = _arr(decay_per_m)
    slope = _arr(e_max_j) * lam * np.exp(-lam * np.maximum(d, 0.0))
    return np.where(d > 0.0, slope * _arr(distance_rate_mps), 0.0)


def kinetic_energy_j(mass_matrix: ArrayLike, velocities: ArrayLike) -> FloatArray:
    """Whole-body kinetic energy 1/2 qdot^T M qdot (J) for (N, nv, nv) M and (N, nv) qdot."""
    m = _arr(mass_matrix)
    v = _arr(velocities)
    return 0.5 * np.einsum("ni,nij,nj->n", v, m, v)


def time_derivative(values: ArrayLike, time_s: ArrayLike, *, axis: int = 0) -> FloatArray:
    """Causal backward difference dx/dt (units of x per s) along ``axis`` (the samples); the first
    sample gets 0.

    Causal on purpose: the controller being replayed only knows the past. Repeated time stamps
    (dt <= 0) raise :class:`PhysicsError` instead of dividing by zero. ``axis=-1`` differentiates
    (..., N) arrays along their last axis (the recompute's (pairs x samples) layout, contiguous:
    a transposed view differentiated along axis 0 was 10x slower on long runs).
    """
    x = _arr(values)
    t = _arr(time_s)
    ax = axis % x.ndim if x.ndim else 0
    n = x.shape[ax] if x.ndim else 0
    if n != t.shape[0]:
        msg = f"values ({n}) and times ({t.shape[0]}) differ in length"
        raise PhysicsError(msg)
    out = np.zeros_like(x)
    if n < 2:
        return out
    dt = np.diff(t)
    if np.any(dt <= 0.0):
        msg = "time stamps must be strictly increasing to differentiate"
        raise PhysicsError(msg)
    shape = [1] * x.ndim
    shape[ax] = n - 1
    later = [slice(None)] * x.ndim
    later[ax] = slice(1, None)
    out[tuple(later)] = np.diff(x, axis=ax) / dt.reshape(shape)
    return out

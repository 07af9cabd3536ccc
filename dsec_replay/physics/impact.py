"""Impact force and the Danger Index (DSEC-Aware eqs. 20-26).

The collision is a two-mass, one-spring event: the robot's effective mass m_r along the contact
normal, the human body part's effective mass m_h, a linear contact stiffness k_c (N/m). All of
the relative kinetic energy 1/2 mu v_rel^2 (mu = reduced mass) turns into spring energy, so

    F_imp = v_rel sqrt(k_c mu)                                                  (eq. 21)
          = v_rel sqrt(k_c m_h / (m_h u^T J M^-1 J^T u + 1))                     (eq. 23)
    f_D   = m_max^2 F_imp^2 / (m_h m_r k_c) = m_max^2 v_rel^2 / (m_h + m_r)       (eq. 26)

The Danger Index f_D has the unit of an energy (J); it does not depend on k_c.

Theorem 1 is printed as F <= sqrt(2 k_c m_eff E), which is not dimensionally consistent
(kg N^2 under the root). From the two facts the theorem states, E = 1/2 k_c x^2 and F = k_c x,
the bound is F <= sqrt(2 k_c E): :func:`force_bound_from_energy_n` implements that.

Singular cases: an immovable robot direction (m_r -> infinity) gives mu = m_h exactly (the
formulas are written in the inverse mass, which is 0 there); m_r and the Danger Index are capped
at ``m_r_cap_kg`` (default: no cap -> m_max is infinite and f_D is reported as ``inf``; callers
pass the robot's total mass, which bounds m_eff for any horizontal direction of a free base).
Separating motion (v_rel <= 0) gives F_imp = 0 and f_D = 0.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dsec_replay.errors import PhysicsError

FloatArray = NDArray[np.float64]


def _arr(x: ArrayLike) -> FloatArray:
    return np.asarray(x, dtype=float)


def _check_positive(name: str, value: FloatArray) -> None:
    if np.any(~(value > 0.0)):
        msg = f"{name} must be > 0"
        raise PhysicsError(msg)


def reduced_mass_from_inverse_kg(m_h_kg: ArrayLike, inverse_mass_per_kg: ArrayLike) -> FloatArray:
    """mu = (1/m_h + 1/m_r)^-1 (kg), with the robot given by its inverse mass 1/m_r (1/kg, >= 0)."""
    m_h = _arr(m_h_kg)
    inv = _arr(inverse_mass_per_kg)
    _check_positive("human effective mass m_h (kg)", m_h)
    if np.any(inv < 0.0) or not np.all(np.isfinite(inv)):
        msg = "robot inverse effective mass must be finite and >= 0 1/kg"
        raise PhysicsError(msg)
    return m_h / (1.0 + m_h * inv)


def reduced_mass_kg(m_h_kg: ArrayLike, m_r_kg: ArrayLike) -> FloatArray:
    """mu = (1/m_h + 1/m_r)^-1 (kg); m_r = inf gives mu = m_h."""
    m_r = _arr(m_r_kg)
    _check_positive("robot effective mass m_r (kg)", m_r)
    return reduced_mass_from_inverse_kg(m_h_kg, 1.0 / m_r)


def impact_force_n(v_rel_mps: ArrayLike, k_c_npm: ArrayLike, m_h_kg: ArrayLike, m_r_kg: ArrayLike) -> FloatArray:
    """F_imp = v_rel sqrt(k_c mu) (N), eq. 21; v_rel (m/s) <= 0 (separating) gives 0 N."""
    k = _arr(k_c_npm)
    _check_positive("contact stiffness k_c (N/m)", k)
    mu = reduced_mass_kg(m_h_kg, m_r_kg)
    return np.maximum(_arr(v_rel_mps), 0.0) * np.sqrt(k * mu)


def impact_force_from_inverse_mass_n(
    v_rel_mps: ArrayLike, k_c_npm: ArrayLike, m_h_kg: ArrayLike, inverse_mass_per_kg: ArrayLike
) -> FloatArray:
    """F_imp = v_rel sqrt(k_c m_h / (m_h u^T J M^-1 J^T u + 1)) (N), eq. 23."""
    k = _arr(k_c_npm)
    _check_positive("contact stiffness k_c (N/m)", k)
    mu = reduced_mass_from_inverse_kg(m_h_kg, inverse_mass_per_kg)
    return np.maximum(_arr(v_rel_mps), 0.0) * np.sqrt(k * mu)


def force_bound_from_energy_n(k_c_npm: ArrayLike, energy_j: ArrayLike) -> FloatArray:
    """Peak spring force F = sqrt(2 k_c E) (N) that energy E (J) can produce in a spring k_c (N/m)."""
    k = _arr(k_c_npm)
    _check_positive("contact stiffness k_c (N/m)", k)
    return np.sqrt(2.0 * k * np.maximum(_arr(energy_j), 0.0))


def _capped_robot_mass(inverse_mass_per_kg: ArrayLike, m_r_cap_kg: float | None) -> FloatArray:
    inv = _arr(inverse_mass_per_kg)
    if np.any(inv < 0.0) or not np.all(np.isfinite(inv)):
        msg = "robot inverse effective mass must be finite and >= 0 1/kg"
        raise PhysicsError(msg)
    m_r = np.full(inv.shape, np.inf)
    np.divide(1.0, inv, out=m_r, where=inv > 0.0)
    if m_r_cap_kg is not None:
        if not m_r_cap_kg > 0.0:
            msg = f"robot mass cap must be > 0 kg, got {m_r_cap_kg}"
            raise PhysicsError(msg)
        m_r = np.minimum(m_r, m_r_cap_kg)
    return m_r


def danger_index_j(
    f_imp_n: ArrayLike,
    k_c_npm: ArrayLike,
    m_h_kg: ArrayLike,
    inverse_mass_per_kg: ArrayLike,
    *,
    m_r_cap_kg: float | None = None,
) -> FloatArray:
    """f_D = m_max^2 F_imp^2 / (m_h m_r k_c) (J), eq. 26, m_max = max(m_h, m_r).

    Written as (m_max / m_h) (m_max / m_r) F^2 / k_c so that both ratios stay finite; with an
    infinite m_r and no cap, f_D is ``inf`` wherever F_imp > 0 (and 0 where F_imp = 0).
    """
    f = np.maximum(_arr(f_imp_n), 0.0)
    k = _arr(k_c_npm)
    m_h = _arr(m_h_kg)
    _check_positive("contact stiffness k_c (N/m)", k)
    _check_positive("human effective mass m_h (kg)", m_h)
    m_r = _capped_robot_mass(inverse_mass_per_kg, m_r_cap_kg)
    base = f**2 / k
    m_max = np.maximum(m_h, m_r)
    # elementwise, no fancy indexing (10x faster on long runs); where m_r is infinite the ratio is
    # inf / inf and replaced: inf for a contact with force, 0 without
    with np.errstate(invalid="ignore"):
        finite = (m_max / m_h) * (m_max / m_r) * base
    out = np.where(np.isinf(m_r), np.where(base > 0.0, np.inf, 0.0), finite)
    return out[()] if out.ndim == 0 else out


def danger_index_from_speed_j(v_rel_mps: ArrayLike, m_h_kg: ArrayLike, m_r_kg: ArrayLike) -> FloatArray:
    """The simplified form f_D = m_max^2 v_rel^2 / (m_h + m_r) (J), independent of k_c."""
    m_h = _arr(m_h_kg)
    m_r = _arr(m_r_kg)
    _check_positive("human effective mass m_h (kg)", m_h)
    _check_positive("robot effective mass m_r (kg)", m_r)
    if np.any(np.isinf(m_r)):
        msg = "the simplified Danger Index needs a finite robot mass; cap m_r first"
        raise PhysicsError(msg)
    v = np.maximum(_arr(v_rel_mps), 0.0)
    return np.maximum(m_h, m_r) ** 2 * v**2 / (m_h + m_r)


def danger_threshold_j(
    force_limit_n: ArrayLike,
    k_c_npm: ArrayLike,
    m_h_kg: ArrayLike,
    inverse_mass_per_kg: ArrayLike,
    *,
    m_r_cap_kg: float | None = None,
) -> FloatArray:
    """Default hazard threshold (J): the Danger Index a contact would have at F_imp = force limit.

    With this threshold "hazardous" (Fig. 4) means the predicted impact force reaches the body
    region's limit at the current masses; an absolute threshold in J may be configured instead.
    """
    return danger_index_j(force_limit_n, k_c_npm, m_h_kg, inverse_mass_per_kg, m_r_cap_kg=m_r_cap_kg)


def capped_inverse_mass_per_kg(inverse_mass_per_kg: ArrayLike, m_r_cap_kg: float) -> FloatArray:
    """1/m_r with m_r capped at ``m_r_cap_kg`` (kg): the robot mass used for F_imp and f_D.

    A transient contact cannot set more than the whole robot in motion; along directions where
    the reflected mass exceeds the robot's total mass (a vertical push on a planar base, an arm
    near a singularity) the robot's support carries the load, a quasi-static case the two-mass
    formulas do not describe. Capping keeps eq. 23 and eq. 26 consistent with each other.
    """
    if not m_r_cap_kg > 0.0:
        msg = f"robot mass cap must be > 0 kg, got {m_r_cap_kg}"
        raise PhysicsError(msg)
    return np.maximum(_arr(inverse_mass_per_kg), 1.0 / m_r_cap_kg)


def hazardous(danger_index: ArrayLike, threshold_j: ArrayLike) -> NDArray[np.bool_]:
    """True where the Danger Index exceeds the threshold (the hazardous state of Fig. 4)."""
    return _arr(danger_index) > _arr(threshold_j)

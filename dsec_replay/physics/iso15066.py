"""ISO/TS 15066 transient-contact physics on the body model: the Annex A formulas and the check.

The body regions and their limits come from :mod:`dsec_replay.physics.body_model`
(:func:`~dsec_replay.physics.body_model.load_body_model`); this module evaluates them.

Transient-contact model of ISO/TS 15066 Annex A (free two-body impact on a linear spring):

* reduced mass ``mu_kg = (1/m_h_kg + 1/m_r_kg)^-1``
* peak force ``F_n = v_rel_mps * sqrt(k_n_per_m * mu_kg)``
* transferred energy ``E_j = F_n^2 / (2 k_n_per_m) = 1/2 mu_kg v_rel_mps^2``
* permissible relative speed ``v_rel,max_mps = F_T_n / sqrt(mu_kg * k_n_per_m)``

Units: forces in N, pressures in N/cm^2, contact areas in cm^2, stiffness in N/m (the TOML
stores Table A.3's K in N/mm; ``k_n_per_m = 1000 * K``), masses in kg, speeds in m/s, energies in J.

The numeric functions accept floats or numpy arrays (broadcast together) and return float64
arrays (0-d for scalar input). Non-physical inputs raise :class:`~dsec_replay.errors.PhysicsError`;
a robot mass of ``inf`` (an immovable robot) is allowed and handled explicitly (``mu = m_h``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dsec_replay.errors import PhysicsError
from dsec_replay.physics.body_model import BodyRegion

FloatArray = NDArray[np.float64]

ENERGY_SOURCE_F_QS = "F_QS^2/(2k)"

Verdict = Literal["pass", "fail", "not_permissible"]


# --------------------------------------------------------------------------- numerics


def _as_array(value: ArrayLike, what: str) -> FloatArray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as err:
        msg = f"{what} must be a number or an array of numbers"
        raise PhysicsError(msg) from err
    if np.any(np.isnan(arr)):
        msg = f"{what} contains NaN"
        raise PhysicsError(msg)
    return arr


def reduced_mass_kg(m_h_kg: ArrayLike, m_r_kg: ArrayLike) -> FloatArray:
    """Reduced (two-body) mass ``mu_kg = (1/m_h_kg + 1/m_r_kg)^-1`` (kg), broadcast over arrays.

    Args:
        m_h_kg: effective mass of the human body region (kg), finite and > 0.
        m_r_kg: reflected (effective) robot mass along the contact direction (kg), > 0;
            ``inf`` means an immovable robot and gives ``mu = m_h`` (handled explicitly).

    Raises:
        PhysicsError: NaN, m_h not finite or <= 0, m_r <= 0, or shapes that do not broadcast.
    """
    m_h = _as_array(m_h_kg, "m_h_kg")
    m_r = _as_array(m_r_kg, "m_r_kg")
    if np.any(~np.isfinite(m_h)) or np.any(m_h <= 0.0):
        msg = "human effective mass m_h_kg must be finite and > 0 kg"
        raise PhysicsError(msg)
    if np.any(m_r <= 0.0):
        msg = "robot reflected mass m_r_kg must be > 0 kg (inf for an immovable robot)"
        raise PhysicsError(msg)
    try:
        m_h_b, m_r_b = np.broadcast_arrays(m_h, m_r)
    except ValueError as err:
        msg = f"m_h_kg {m_h.shape} and m_r_kg {m_r.shape} do not broadcast"
        raise PhysicsError(msg) from err
    immovable = np.isinf(m_r_b)
    m_r_finite = np.where(immovable, 1.0, m_r_b)
    # m_h / (1 + m_h/m_r) == (1/m_h + 1/m_r)^-1, without overflow of m_h*m_r for huge m_r.
    mu = m_h_b / (1.0 + m_h_b / m_r_finite)
    return np.asarray(np.where(immovable, m_h_b, mu), dtype=np.float64)


def max_relative_speed_mps(
    region: BodyRegion, m_r_kg: ArrayLike, *, force_limit_n: ArrayLike | None = None
) -> FloatArray:
    """Permissible relative speed ``v_rel,max_mps = F_n / sqrt(mu_kg * k_n_per_m)`` (m/s).

    Args:
        region: body region (gives m_h_kg and k_n_per_m).
        m_r_kg: reflected robot mass (kg), > 0, ``inf`` allowed.
        force_limit_n: force limit (N) to use; defaults to
            :meth:`BodyRegion.transient_force_limit_n` (F_T, or F_QS where transient n/a).
            Pass ``region.pressure_limit_n_per_cm2() * area_cm2`` (N) to get the pressure-based
            speed limit ``p_max A / sqrt(mu k)`` of Annex A.
    """
    mu = reduced_mass_kg(region.m_h_kg, m_r_kg)
    if force_limit_n is None:
        force_limit_n = region.transient_force_limit_n()
    f_n = _as_array(force_limit_n, "force_limit_n")
    if np.any(~np.isfinite(f_n)) or np.any(f_n < 0.0):
        msg = "force_limit_n must be finite and >= 0 N"
        raise PhysicsError(msg)
    denom = np.sqrt(mu * region.k_n_per_m)
    if np.any(denom <= 0.0):
        msg = "mu_kg * k_n_per_m underflows to 0: reflected mass m_r_kg too small"
        raise PhysicsError(msg)
    try:
        return np.asarray(f_n / denom, dtype=np.float64)
    except ValueError as err:
        msg = f"force_limit_n {f_n.shape} and m_r_kg {mu.shape} do not broadcast"
        raise PhysicsError(msg) from err


def transferred_energy_j(region: BodyRegion, m_r_kg: ArrayLike, v_rel_mps: ArrayLike) -> FloatArray:
    """Energy transferred to the body region in a free impact, ``E_j = 1/2 mu_kg v_rel_mps^2`` (J).

    Args:
        region: body region (gives m_h_kg).
        m_r_kg: reflected robot mass (kg), > 0, ``inf`` allowed.
        v_rel_mps: relative (approach) speed before contact (m/s), finite; its sign is irrelevant.
    """
    mu = reduced_mass_kg(region.m_h_kg, m_r_kg)
    v = _as_array(v_rel_mps, "v_rel_mps")
    if np.any(~np.isfinite(v)):
        msg = "v_rel_mps must be finite (m/s)"
        raise PhysicsError(msg)
    try:
        return np.asarray(0.5 * mu * v * v, dtype=np.float64)
    except ValueError as err:
        msg = f"v_rel_mps {v.shape} and m_r_kg {mu.shape} do not broadcast"
        raise PhysicsError(msg) from err


# --------------------------------------------------------------------------- contact check


@dataclass(frozen=True)
class ContactCheck:
    """Result of :func:`check_contact` for one contact against one body region.

    Every limit is compared as ``value <= limit``. Attributes (units in the names):
    ``region_id``, ``profile``, ``transient``; ``force_n`` vs ``force_limit_n``; ``energy_j``
    (1/2 mu v^2) vs ``energy_limit_j`` (its origin in ``energy_limit_source``); ``speed_mps``
    (|v_rel|) vs ``speed_limit_mps`` (force limit / sqrt(mu k)); ``pressure_n_per_cm2``
    (force / area, ``None`` without an area) vs ``pressure_limit_n_per_cm2``; ``mu_kg``;
    ``verdict``: ``"pass"`` when every check holds, ``"fail"`` otherwise, and
    ``"not_permissible"`` for a transient contact with a region where ISO/TS 15066 A.3.2 forbids
    it (skull/forehead, face), whatever the numbers; ``reasons``: one line per failed check.
    """

    region_id: str
    profile: str
    transient: bool
    force_n: float
    force_limit_n: float
    force_ok: bool
    energy_j: float
    energy_limit_j: float
    energy_limit_source: str
    energy_ok: bool
    speed_mps: float
    speed_limit_mps: float
    speed_ok: bool
    pressure_n_per_cm2: float | None
    pressure_limit_n_per_cm2: float
    pressure_ok: bool | None
    mu_kg: float
    verdict: Verdict
    reasons: tuple[str, ...] = field(default=())

    @property
    def ok(self) -> bool:
        """``True`` only for ``verdict == "pass"``."""
        return self.verdict == "pass"


def _scalar(value: float, what: str) -> float:
    if np.ndim(value) != 0:
        msg = f"check_contact takes scalars: {what} has shape {np.shape(value)}"
        raise PhysicsError(msg)
    out = float(_as_array(value, what))
    if not math.isfinite(out):
        msg = f"{what} must be finite, got {out}"
        raise PhysicsError(msg)
    return out


def check_contact(
    region: BodyRegion,
    *,
    peak_force_n: float,
    v_rel_mps: float,
    m_r_kg: float,
    contact_area_cm2: float | None = None,
    transient: bool = True,
    body_area: str | None = None,
    use_table_a4: bool = True,
) -> ContactCheck:
    """Check one contact against the region's force, energy, speed and pressure limits.

    Args:
        region: the body region hit.
        peak_force_n: peak contact force (N), measured or modelled, >= 0.
        v_rel_mps: relative approach speed before contact (m/s); its magnitude is used.
        m_r_kg: reflected robot mass along the contact direction (kg), > 0, ``inf`` allowed.
        contact_area_cm2: contact area (cm^2), > 0; without it no pressure check is made.
        transient: ``True`` for a transient (free, impact) contact: limits F_T, 2 p_QS and the
            energy limit of :meth:`BodyRegion.energy_limit_j`. ``False`` for quasi-static
            (clamping) contact: limits F_QS, p_QS and the energy ``F_QS^2/(2k)``.
        body_area: optional Table A.2 area (e.g. ``"palm"``) for the pressure limit; default is
            the region's lowest pressure.
        use_table_a4: passed to :meth:`BodyRegion.energy_limit_j` (transient contacts only).

    Returns:
        a :class:`ContactCheck`; never raises for a limit violation.

    Raises:
        PhysicsError: non-scalar, NaN/inf or negative inputs (except ``m_r_kg = inf``), area <= 0.
    """
    force_n = _scalar(peak_force_n, "peak_force_n")
    if force_n < 0.0:
        msg = f"peak_force_n must be >= 0 N, got {force_n}"
        raise PhysicsError(msg)
    speed_mps = abs(_scalar(v_rel_mps, "v_rel_mps"))
    if np.ndim(m_r_kg) != 0:
        msg = f"check_contact takes scalars: m_r_kg has shape {np.shape(m_r_kg)}"
        raise PhysicsError(msg)
    mu_kg = float(reduced_mass_kg(region.m_h_kg, m_r_kg))

    force_limit_n = region.force_limit_n(transient=transient)
    if transient:
        energy_limit_j = region.energy_limit_j(use_table_a4=use_table_a4)
        energy_source = region.energy_limit_source(use_table_a4=use_table_a4)
    else:
        energy_limit_j = region.f_qs_n * region.f_qs_n / (2.0 * region.k_n_per_m)
        energy_source = ENERGY_SOURCE_F_QS
    energy_j = 0.5 * mu_kg * speed_mps * speed_mps
    speed_limit_mps = force_limit_n / math.sqrt(mu_kg * region.k_n_per_m)
    pressure_limit = region.pressure_limit_n_per_cm2(transient=transient, area=body_area)

    pressure: float | None = None
    pressure_ok: bool | None = None
    if contact_area_cm2 is not None:
        area_cm2 = _scalar(contact_area_cm2, "contact_area_cm2")
        if area_cm2 <= 0.0:
            msg = f"contact_area_cm2 must be > 0 cm^2, got {area_cm2}"
            raise PhysicsError(msg)
        pressure = force_n / area_cm2
        pressure_ok = pressure <= pressure_limit

    force_ok = force_n <= force_limit_n
    energy_ok = energy_j <= energy_limit_j
    speed_ok = speed_mps <= speed_limit_mps
    kind = "transient" if transient else "quasi-static"

    reasons: list[str] = []
    not_permissible = transient and not region.transient_applicable
    if not_permissible:
        reasons.append(
            f"transient contact with {region.name} is not permissible (ISO/TS 15066 A.3.2)"
        )
    if not force_ok:
        reasons.append(f"{kind} force {force_n:.1f} N > limit {force_limit_n:.1f} N")
    if not energy_ok:
        reasons.append(
            f"transferred energy {energy_j:.3f} J > limit {energy_limit_j:.3f} J ({energy_source})"
        )
    if not speed_ok:
        reasons.append(f"relative speed {speed_mps:.3f} m/s > limit {speed_limit_mps:.3f} m/s")
    if pressure_ok is False:
        assert pressure is not None
        reasons.append(f"{kind} pressure {pressure:.1f} N/cm^2 > limit {pressure_limit:.1f} N/cm^2")

    verdict: Verdict
    if not_permissible:
        verdict = "not_permissible"
    elif reasons:
        verdict = "fail"
    else:
        verdict = "pass"

    return ContactCheck(
        region_id=region.id,
        profile=region.source,
        transient=transient,
        force_n=force_n,
        force_limit_n=force_limit_n,
        force_ok=force_ok,
        energy_j=energy_j,
        energy_limit_j=energy_limit_j,
        energy_limit_source=energy_source,
        energy_ok=energy_ok,
        speed_mps=speed_mps,
        speed_limit_mps=speed_limit_mps,
        speed_ok=speed_ok,
        pressure_n_per_cm2=pressure,
        pressure_limit_n_per_cm2=pressure_limit,
        pressure_ok=pressure_ok,
        mu_kg=mu_kg,
        verdict=verdict,
        reasons=tuple(reasons),
    )


__all__ = [
    "ENERGY_SOURCE_F_QS",
    "ContactCheck",
    "check_contact",
    "max_relative_speed_mps",
    "reduced_mass_kg",
    "transferred_energy_j",
]

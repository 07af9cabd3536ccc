"""Parameters of the energy bounds and damping laws, and the one criterion their defaults follow.

The criterion (docs/physics.md, "Derived defaults"): *a contact that the human tracker places
up to its error delta too far away stays within the body region's ISO/TS 15066 transient force
limit F_T, a contact at the bound is within half of it (the quasi-static limit F_QS = F_T/2 that
applies if the contact turns into a clamp), the bound never limits the whole robot at its top
speed far from people, and BEC lets the whole robot move at the collaborative reduced speed.*
Every default is computed from it, the robot's total mass M (from the URDF) and the region's
ISO data (F_T, k); nothing is tuned:

* ``E_T = F_T^2 / (2 k)`` (J): the energy whose full conversion into the contact spring k
  reaches F_T (ISO/TS 15066 Annex A, E = F^2/2k);
* ``E_min = (f F_T)^2 / (2 k)`` with ``f = 0.5`` (``contact_force_fraction``): the bound at
  contact. A robot reaching contact with directional energy E_r stores at most
  1/2 mu v^2 <= E_r in the spring, so its impact peak is at most sqrt(2 k E_r) = f F_T = F_QS;
* ``E_max = 1/2 M v_top^2`` with ``v_top = 0.5 m/s`` (``top_speed_mps``): far from people,
  E_j <= 1/2 M v^2 <= E_max for every direction (m_eff is capped at M), so the robot is not
  limited at or below its top speed;
* ``lambda = -ln(1 - (E_T - E_min) / E_max) / delta`` per region, ``delta = 0.01 m``
  (``tracking_error_m``, the human-position error of a real tracker): solves
  Ē(delta) = E_T, so a contact the tracker places delta too far still stays within F_T;
* ``E_BEC = 1/2 M v_red^2`` with ``v_red = 0.25 m/s`` (``reduced_speed_mps``, the reduced speed
  of ISO 10218-1 5.6): BEC's fixed total-energy bound lets the whole robot move at it.

Consequence checked by the tests: at the reduced speed the whole robot's energy 1/2 M v_red^2
meets the bound at a distance (the braking distance) far larger than delta.

Damping clips: the stability clips of :mod:`dsec_replay.physics.damping`, the largest damping
the discrete loop (period dt) applies without overshoot: 0.5 m_eff,j/dt for DSEC (m_eff capped at
M), 0.5/dt for mass-weighted BEC.

BEC (reconstruction, see docs/physics.md): mass-weighted global damping tau = -d M qdot (d in
1/s), the only global scalar damping a 1 kHz loop can apply to a robot whose inertias span five
orders of magnitude without going unstable on the lightest joint. The ablation
``bec_bound = "distance"`` uses the DSEC bound of the most critical pair instead.

A :class:`LawParams` with ``None`` for ``e_max_j``, ``bec_bound_j`` or ``decay_per_m`` means
"derived"; :meth:`LawParams.resolve` fills them in from the robot's total mass, and
:meth:`LawParams.bound_for` derives each region's bound.
"""

from __future__ import annotations

import fnmatch
import math
from dataclasses import dataclass, field, replace
from typing import Any, Literal

from dsec_replay.errors import PhysicsError
from dsec_replay.physics.damping import V_EPS_MPS, BecWeighting, Trigger
from dsec_replay.physics.energy import BoundParams

#: f in E_min = (f F_T)^2 / (2k): the impact at the bound reaches half the transient limit (F_QS).
DEFAULT_CONTACT_FORCE_FRACTION = 0.5
#: Top speed (m/s) the far-field allowance E_max lets the whole robot keep.
DEFAULT_TOP_SPEED_MPS = 0.5
#: Reduced speed (m/s, ISO 10218-1 5.6) BEC's bound lets the whole robot keep.
DEFAULT_REDUCED_SPEED_MPS = 0.25
#: Human-position error (m) of a real tracker: the bound reaches E_T at this distance.
DEFAULT_TRACKING_ERROR_M = 0.01


def transient_energy_j(f_t_n: float, k_npm: float) -> float:
    """E_T = F_T^2 / (2 k) (J): the energy that reaches the transient force limit in spring k."""
    return f_t_n * f_t_n / (2.0 * k_npm)


def robot_energy_j(total_mass_kg: float, speed_mps: float) -> float:
    """1/2 M v^2 (J): the whole robot's kinetic energy at a speed."""
    return 0.5 * total_mass_kg * speed_mps * speed_mps


def derived_decay_per_m(e_t_j: float, e_min_j: float, e_max_j: float, tracking_error_m: float) -> float:
    """lambda (1/m) with Ē(delta) = E_T: -ln(1 - (E_T - E_min)/E_max) / delta.

    Where the far-field allowance is too small to reach E_T at all (E_max <= E_T - E_min), the
    bound can never exceed E_T and lambda is chosen so that Ē(delta) is 99.9 % of its ceiling.
    """
    excess = e_t_j - e_min_j
    if not (e_max_j > 0.0 and tracking_error_m > 0.0):
        msg = f"need E_max > 0 J and a tracking error > 0 m, got {e_max_j}, {tracking_error_m}"
        raise PhysicsError(msg)
    share = min(max(excess, 0.0) / e_max_j, 0.999)
    if share <= 0.0:
        share = 1e-6  # E_min already at E_T: open the bound as slowly as the criterion allows
    return -math.log1p(-share) / tracking_error_m


def region_bound_params(
    f_t_n: float,
    k_npm: float,
    *,
    e_max_j: float,
    decay_per_m: float | None = None,
    force_fraction: float = DEFAULT_CONTACT_FORCE_FRACTION,
    tracking_error_m: float = DEFAULT_TRACKING_ERROR_M,
) -> BoundParams:
    """The derived DSEC bound of a region: E_min = (f F_T)^2/(2k), lambda from Ē(delta) = E_T.

    Args:
        f_t_n: the region's transient force limit F_T (N) (F_QS where transient contact is not
            permissible, see ``BodyRegion.transient_force_limit_n``).
        k_npm: the region's effective spring constant (N/m).
        e_max_j: E_max (J).
        decay_per_m: lambda (1/m); None derives it from the tracking error.
        force_fraction: f.
        tracking_error_m: delta (m).
    """
    if not (f_t_n > 0.0 and k_npm > 0.0 and 0.0 < force_fraction <= 1.0):
        msg = f"region needs F_T > 0 N, k > 0 N/m and 0 < f <= 1, got {f_t_n}, {k_npm}, {force_fraction}"
        raise PhysicsError(msg)
    e_min = transient_energy_j(force_fraction * f_t_n, k_npm)
    lam = decay_per_m
    if lam is None:
        lam = derived_decay_per_m(transient_energy_j(f_t_n, k_npm), e_min, e_max_j, tracking_error_m)
    return BoundParams(e_max_j=e_max_j, e_min_j=e_min, decay_per_m=lam)


def _positive(name: str, value: float | None, *, allow_none: bool = True) -> None:
    if value is None and allow_none:
        return
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value) or value <= 0.0:
        msg = f"law parameter {name} must be a finite number > 0, got {value!r}"
        raise PhysicsError(msg)


@dataclass(frozen=True)
class LawParams:
    """Everything the damping laws need besides the signals.

    Attributes:
        trigger: DSEC/BEC trigger, ``"kkt"`` (default) or ``"paper"``.
        dsec_d_max_nspm: clip of d_c,j (N s/m); None (default): the stability clip
            0.5 m_eff,j / dt of :func:`damping.stable_dsec_d_max_nspm`.
        bec_d_max: clip of BEC's global damping (1/s for mass weighting); None (default): the
            stability clip of :func:`damping.stable_bec_d_max`.
        v_eps_mps: speed under which no damping is applied (m/s, rad/s).
        bec_bound_j: E_BEC (J), fixed total-energy bound; None: 1/2 M v_red^2.
        bec_bound: ``"fixed"`` (BEC as published) or ``"distance"`` (ablation: DSEC's bound
            of the most critical pair, i.e. the smallest Ē_j at each sample).
        bec_weighting: ``"mass"`` (default, tau = -d M qdot, d in 1/s) or ``"identity"``
            (tau = -d qdot, d in N s/m on base axes and N m s/rad on revolute joints).
        e_max_j: E_max (J) of every region's bound; None: 1/2 M v_top^2.
        decay_per_m: lambda (1/m) of every region's bound; None: derived per region so that
            Ē(tracking_error_m) = E_T.
        contact_force_fraction: f in E_min = (f F_T)^2 / (2k).
        top_speed_mps / reduced_speed_mps / tracking_error_m: inputs of the derivation.
        region_overrides: region id -> BoundParams replacing the derived bound.
        exclude_pairs / include_pairs: shell patterns (``fnmatch``) on ``<primitive>~<part>`` or
            ``<link>~<part>``: excluded pairs are never damped by DSEC-Aware; when
            ``include_pairs`` is given, only matching pairs are.
        robot_mass_kg: the robot's total mass M (kg) the derived values were computed from
            (set by :meth:`resolve`).
    """

    trigger: Trigger = "kkt"
    dsec_d_max_nspm: float | None = None
    bec_d_max: float | None = None
    v_eps_mps: float = V_EPS_MPS
    bec_bound_j: float | None = None
    bec_bound: Literal["fixed", "distance"] = "fixed"
    bec_weighting: BecWeighting = "mass"
    e_max_j: float | None = None
    decay_per_m: float | None = None
    contact_force_fraction: float = DEFAULT_CONTACT_FORCE_FRACTION
    top_speed_mps: float = DEFAULT_TOP_SPEED_MPS
    reduced_speed_mps: float = DEFAULT_REDUCED_SPEED_MPS
    tracking_error_m: float = DEFAULT_TRACKING_ERROR_M
    region_overrides: dict[str, BoundParams] = field(default_factory=dict)
    exclude_pairs: tuple[str, ...] = ()
    include_pairs: tuple[str, ...] = ()
    robot_mass_kg: float | None = None

    def __post_init__(self) -> None:
        if self.trigger not in ("kkt", "paper"):
            msg = f"unknown damping trigger {self.trigger!r} (use kkt or paper)"
            raise PhysicsError(msg)
        if self.bec_bound not in ("fixed", "distance"):
            msg = f"unknown BEC bound {self.bec_bound!r} (use fixed or distance)"
            raise PhysicsError(msg)
        if self.bec_weighting not in ("mass", "identity"):
            msg = f"unknown BEC weighting {self.bec_weighting!r} (use mass or identity)"
            raise PhysicsError(msg)
        for name in ("dsec_d_max_nspm", "bec_d_max", "bec_bound_j", "e_max_j", "decay_per_m", "robot_mass_kg"):
            _positive(name, getattr(self, name))
        for name in ("v_eps_mps", "top_speed_mps", "reduced_speed_mps", "tracking_error_m"):
            _positive(name, getattr(self, name), allow_none=False)
        f = self.contact_force_fraction
        if not isinstance(f, (int, float)) or not (0.0 < f <= 1.0):
            msg = f"law parameter contact_force_fraction must be in (0, 1], got {f!r}"
            raise PhysicsError(msg)
        for name in ("exclude_pairs", "include_pairs"):
            pats = getattr(self, name)
            if not isinstance(pats, tuple) or not all(isinstance(p, str) and p for p in pats):
                msg = f"law parameter {name} must be a list of non-empty patterns such as 'base_bumper~*'"
                raise PhysicsError(msg)

    # ------------------------------------------------------------------ derivation
    def resolve(self, total_mass_kg: float) -> LawParams:
        """A copy with E_max and E_BEC derived from the robot's total mass M (kg) where not given."""
        _positive("robot total mass (kg)", total_mass_kg, allow_none=False)
        return replace(
            self,
            robot_mass_kg=float(total_mass_kg),
            e_max_j=self.e_max_j if self.e_max_j is not None else robot_energy_j(total_mass_kg, self.top_speed_mps),
            bec_bound_j=(
                self.bec_bound_j if self.bec_bound_j is not None else robot_energy_j(total_mass_kg, self.reduced_speed_mps)
            ),
        )

    @property
    def resolved(self) -> bool:
        """Whether E_max and E_BEC are concrete numbers (see :meth:`resolve`)."""
        return self.e_max_j is not None and self.bec_bound_j is not None

    def _require_resolved(self) -> tuple[float, float]:
        if self.e_max_j is None or self.bec_bound_j is None:
            msg = "law parameters are not resolved against a robot model (call LawParams.resolve(total_mass_kg))"
            raise PhysicsError(msg)
        return self.e_max_j, self.bec_bound_j

    @property
    def bec_bound_value_j(self) -> float:
        """E_BEC (J) of a resolved law."""
        return self._require_resolved()[1]

    def bound_for(self, region: Any) -> BoundParams:
        """The bound of one ISO body region (``BodyRegion``): an override, else the derived one."""
        if region.id in self.region_overrides:
            return self.region_overrides[region.id]
        e_max, _ = self._require_resolved()
        return region_bound_params(
            region.transient_force_limit_n(), region.k_n_per_m, e_max_j=e_max, decay_per_m=self.decay_per_m,
            force_fraction=self.contact_force_fraction, tracking_error_m=self.tracking_error_m,
        )  # fmt: skip

    def derivation(self, region: Any) -> dict[str, Any]:
        """Every number of a region's bound with the inputs it came from (metrics.json, docs)."""
        bound = self.bound_for(region)
        f_t = region.transient_force_limit_n()
        e_t = transient_energy_j(f_t, region.k_n_per_m)
        d_brake = None
        if self.robot_mass_kg is not None:
            e_nom = robot_energy_j(self.robot_mass_kg, self.reduced_speed_mps)
            share = (e_nom - bound.e_min_j) / bound.e_max_j if bound.e_max_j > 0 else 1.0
            d_brake = -math.log1p(-share) / bound.decay_per_m if 0.0 < share < 1.0 else (0.0 if share <= 0 else None)
        return {
            "region": region.id,
            "source": "override" if region.id in self.region_overrides else "derived",
            "f_t_n": f_t,
            "k_npm": region.k_n_per_m,
            "e_t_j": e_t,
            "e_min_j": bound.e_min_j,
            "e_max_j": bound.e_max_j,
            "decay_per_m": bound.decay_per_m,
            "bound_at_tracking_error_j": bound.e_max_j * -math.expm1(-bound.decay_per_m * self.tracking_error_m)
            + bound.e_min_j,
            "braking_distance_at_reduced_speed_m": d_brake,
        }

    # ------------------------------------------------------------------ monitored pairs
    def monitors(self, primitive: str, link: str, part: str) -> bool:
        """Whether DSEC-Aware may damp the pair (``exclude_pairs`` / ``include_pairs``)."""
        names = (f"{primitive}~{part}", f"{link}~{part}")

        def hit(patterns: tuple[str, ...]) -> bool:
            return any(fnmatch.fnmatchcase(n, p) for n in names for p in patterns)

        if self.include_pairs and not hit(self.include_pairs):
            return False
        return not hit(self.exclude_pairs)

    def with_changes(self, **changes: object) -> LawParams:
        """A copy with some fields replaced."""
        return replace(self, **changes)  # type: ignore[arg-type]

    def as_dict(self) -> dict[str, object]:
        """Plain values for metrics.json's ``config``."""
        return {
            "trigger": self.trigger,
            "dsec_d_max_nspm": self.dsec_d_max_nspm,
            "bec_d_max": self.bec_d_max,
            "v_eps_mps": self.v_eps_mps,
            "bec_bound_j": self.bec_bound_j,
            "bec_bound": self.bec_bound,
            "bec_weighting": self.bec_weighting,
            "e_max_j": self.e_max_j,
            "decay_per_m": self.decay_per_m,
            "contact_force_fraction": self.contact_force_fraction,
            "top_speed_mps": self.top_speed_mps,
            "reduced_speed_mps": self.reduced_speed_mps,
            "tracking_error_m": self.tracking_error_m,
            "region_overrides": {
                k: {"e_max_j": v.e_max_j, "e_min_j": v.e_min_j, "decay_per_m": v.decay_per_m}
                for k, v in self.region_overrides.items()
            },
            "exclude_pairs": list(self.exclude_pairs),
            "include_pairs": list(self.include_pairs),
            "robot_mass_kg": self.robot_mass_kg,
        }

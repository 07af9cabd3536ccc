"""Contact force laws between a robot primitive and a body (human part or object).

Both laws act along the contact normal only (frictionless), push the two bodies apart and never
pull (the force is clipped at 0 N when the surfaces separate).

* :class:`LinearSpring` (default): F = k_c delta, with the penetration delta (m) and the body
  region's ISO/TS 15066 stiffness k_c (N/m). This is the model behind ISO/TS 15066 Annex A and the
  paper's eqs. 20-21, so a free two-body impact peaks at exactly F = v sqrt(k_c mu).
* :class:`HuntCrossley` (optional): F = k_hc delta^n (1 + 3/2 alpha delta_dot), a nonlinear
  spring with hysteretic damping (Hunt & Crossley 1975). ``from_linear`` calibrates k_hc so that
  the peak force of an undamped impact at the reference speed equals the linear model's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from dsec_replay.errors import PhysicsError


@dataclass(frozen=True)
class LinearSpring:
    """F = k_npm * delta (N), delta = penetration (m) >= 0."""

    k_npm: float

    def __post_init__(self) -> None:
        if not self.k_npm > 0.0:
            msg = f"contact stiffness must be > 0 N/m, got {self.k_npm}"
            raise PhysicsError(msg)

    def force_n(self, penetration_m: float, penetration_rate_mps: float) -> float:
        """Normal force (N) for penetration (m) and its rate (m/s, > 0 while compressing)."""
        return self.k_npm * penetration_m if penetration_m > 0.0 else 0.0


@dataclass(frozen=True)
class HuntCrossley:
    """F = k * delta^n * (1 + 1.5 alpha delta_dot) (N), clipped at 0.

    Attributes:
        k: stiffness coefficient (N/m^n).
        exponent: n (1.5 for Hertzian contact of a sphere).
        alpha_spm: hysteretic damping alpha (s/m), related to the restitution e by
            alpha ~ (1 - e) / v_impact (Hunt & Crossley); 0 gives a conservative spring.
    """

    k: float
    exponent: float = 1.5
    alpha_spm: float = 0.0

    def __post_init__(self) -> None:
        if not (self.k > 0.0 and self.exponent >= 1.0 and self.alpha_spm >= 0.0):
            msg = f"Hunt-Crossley needs k > 0, n >= 1, alpha >= 0; got {self.k}, {self.exponent}, {self.alpha_spm}"
            raise PhysicsError(msg)

    @classmethod
    def from_linear(
        cls, k_linear_npm: float, mu_kg: float, v_ref_mps: float, exponent: float = 1.5, alpha_spm: float = 0.0
    ) -> HuntCrossley:
        """Calibrate k so an undamped impact of mass mu (kg) at v_ref (m/s) peaks like the linear spring.

        Energy balance for F = k delta^n: 1/2 mu v^2 = k delta^(n+1) / (n+1) at the peak, so
        delta_max = ((n+1) mu v^2 / (2k))^(1/(n+1)) and F_max = k delta_max^n. Setting F_max equal
        to v sqrt(k_lin mu) and solving for k gives the value returned.
        """
        if not (k_linear_npm > 0.0 and mu_kg > 0.0 and v_ref_mps > 0.0):
            msg = "calibration needs k_linear > 0 N/m, mu > 0 kg and v_ref > 0 m/s"
            raise PhysicsError(msg)
        f_target = v_ref_mps * math.sqrt(k_linear_npm * mu_kg)
        energy = 0.5 * mu_kg * v_ref_mps**2
        # F_max = k delta^n with k delta^(n+1)/(n+1) = E  ->  delta = (n+1) E / F_max
        delta = (exponent + 1.0) * energy / f_target
        return cls(k=f_target / delta**exponent, exponent=exponent, alpha_spm=alpha_spm)

    def force_n(self, penetration_m: float, penetration_rate_mps: float) -> float:
        """Normal force (N) for penetration (m) and its rate (m/s, > 0 while compressing)."""
        if penetration_m <= 0.0:
            return 0.0
        f = self.k * penetration_m**self.exponent * (1.0 + 1.5 * self.alpha_spm * penetration_rate_mps)
        return max(f, 0.0)


ContactLaw = LinearSpring | HuntCrossley

"""Physics core against hand calculations, closed forms and a discrete 1-DOF simulation."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dsec_replay.errors import PhysicsError
from dsec_replay.physics import damping, energy, impact
from dsec_replay.physics.params import LawParams, region_bound_params

# ------------------------------------------------------------------ energy (eqs. 7-10)


def test_directional_energy_by_hand() -> None:
    # m_eff = 4 kg (inverse 0.25 1/kg), v = 0.5 m/s -> E = 1/2 * 4 * 0.25 = 0.5 J
    assert energy.directional_energy_j(0.5, 0.25) == pytest.approx(0.5)
    # receding motion carries no collision energy unless the literal eq. 9 is asked for
    assert energy.directional_energy_j(-0.5, 0.25) == 0.0
    assert energy.directional_energy_j(-0.5, 0.25, approaching_only=False) == pytest.approx(0.5)


def test_projected_speed_by_hand() -> None:
    v = np.array([[1.0, 2.0, 0.0]])
    r = np.array([[0.6, 0.8, 0.0]])
    assert energy.projected_speed_mps(v, r)[0] == pytest.approx(0.6 + 1.6)


def test_immovable_direction_is_explicit() -> None:
    inv = np.array([0.0, 1e-12, 0.5])
    m = energy.effective_mass_kg(inv)
    assert np.isinf(m[0]) and np.isinf(m[1]) and m[2] == pytest.approx(2.0)
    e = energy.directional_energy_j(np.array([0.0, 0.0, 1.0]), inv)
    assert list(e) == [0.0, 0.0, pytest.approx(1.0)]
    assert not np.any(np.isnan(e))
    with pytest.raises(PhysicsError):
        energy.effective_mass_kg(np.array([np.nan]))


def test_bound_limits_and_rate() -> None:
    p = energy.BoundParams(e_max_j=10.0, e_min_j=0.2, decay_per_m=3.0)
    assert energy.energy_bound_j(0.0, p) == pytest.approx(0.2)
    assert energy.energy_bound_j(-0.05, p) == pytest.approx(0.2)  # penetration counts as contact
    assert energy.energy_bound_j(1e3, p) == pytest.approx(10.2)
    # d = 0.5 m: 10 (1 - e^-1.5) + 0.2 = 7.968698...
    assert energy.energy_bound_j(0.5, p) == pytest.approx(10 * (1 - math.exp(-1.5)) + 0.2)
    # rate against a central difference of the bound along a trajectory d(t) = 1 - 0.3 t
    t = 0.7
    h = 1e-6
    num = (energy.energy_bound_j(1 - 0.3 * (t + h), p) - energy.energy_bound_j(1 - 0.3 * (t - h), p)) / (2 * h)
    assert energy.energy_bound_rate_jps(1 - 0.3 * t, -0.3, p) == pytest.approx(num, rel=1e-6)


def test_bound_params_validated() -> None:
    with pytest.raises(PhysicsError):
        energy.BoundParams(1.0, 0.0, 1.0)
    with pytest.raises(PhysicsError):
        energy.BoundParams(1.0, 0.1, -1.0)


def test_region_default_bound_from_tolerance() -> None:
    # hand: F_T 280 N, K 75 N/mm, f = 0.5 -> E_min = 140^2 / (2 * 75000) = 0.130667 J
    p = region_bound_params(280.0, 75_000.0, e_max_j=27.0)
    assert p.e_min_j == pytest.approx(140.0**2 / 150e3, rel=1e-12)
    # the peak force such an energy can put into the spring is f F_T = 140 N (= F_QS)
    assert impact.force_bound_from_energy_n(75_000.0, p.e_min_j) == pytest.approx(140.0)
    full = region_bound_params(280.0, 75_000.0, e_max_j=27.0, force_fraction=1.0)
    assert impact.force_bound_from_energy_n(75_000.0, full.e_min_j) == pytest.approx(280.0)
    # lambda: the bound reaches E_T = F_T^2/(2k) at the tracking error (1 cm)
    assert energy.energy_bound_j(0.01, p) == pytest.approx(280.0**2 / 150e3, rel=1e-9)


def test_time_derivative() -> None:
    t = np.array([0.0, 0.1, 0.3])
    x = np.array([1.0, 2.0, 2.5])
    assert list(energy.time_derivative(x, t)) == pytest.approx([0.0, 10.0, 2.5])
    with pytest.raises(PhysicsError):
        energy.time_derivative(x, np.array([0.0, 0.1, 0.1]))


# ------------------------------------------------------------------ damping laws


def test_kkt_damping_by_hand() -> None:
    # P_ext 10 W, E 2 J, Ē 1.5 J, dt 0.01 s, dĒ/dt -5 J/s: numerator 10 + 50 + 5 = 65 W, v 0.5 m/s
    res = damping.dsec_damping(10.0, 2.0, 1.5, -5.0, 0.5, 0.01)
    assert res.damping == pytest.approx(65 / 0.25)
    assert bool(res.active) and bool(res.feasible)


def test_kkt_vs_paper_trigger() -> None:
    # below the bound but about to cross it: 100 - 50 + 5 = 55 W -> kkt damps, the printed law waits
    kkt = damping.dsec_damping(100.0, 1.0, 1.5, -5.0, 0.5, 0.01)
    paper = damping.dsec_damping(100.0, 1.0, 1.5, -5.0, 0.5, 0.01, trigger="paper")
    assert kkt.damping == pytest.approx(220.0)
    assert paper.damping == 0.0
    # comfortably below: no damping under either trigger
    calm = damping.dsec_damping(1.0, 1.0, 1.5, 0.0, 0.5, 0.01)
    assert calm.damping == 0.0 and not bool(calm.active)


def test_damping_guards() -> None:
    # almost still: cannot dissipate -> 0, flagged infeasible, no NaN/inf in the damping
    res = damping.dsec_damping(1e4, 2.0, 1.0, 0.0, 1e-6, 0.01)
    assert res.damping == 0.0 and not bool(res.feasible) and np.isinf(res.required)
    # clipped at d_max
    clip = damping.dsec_damping(1e6, 2.0, 1.0, 0.0, 0.5, 0.01, d_max_nspm=500.0)
    assert clip.damping == 500.0 and not bool(clip.feasible)
    # receding motion is never damped by DSEC
    away = damping.dsec_damping(1e4, 2.0, 1.0, 0.0, -0.5, 0.01)
    assert away.damping == 0.0 and bool(away.feasible)
    with pytest.raises(PhysicsError):
        damping.dsec_damping(1.0, 1.0, 1.0, 0.0, 0.5, 0.0)
    with pytest.raises(PhysicsError):
        damping.dsec_damping(1.0, 1.0, 1.0, 0.0, 0.5, 0.01, trigger="always")  # type: ignore[arg-type]


def test_fixed_impedance_adds_nothing() -> None:
    res = damping.fixed_impedance_damping(5, 3)
    assert res.damping.shape == (5, 3) and not res.damping.any()


def test_dsec_torque_matches_cartesian_matrix_and_power() -> None:
    rng = np.random.default_rng(3)
    n, j, nv = 4, 3, 5
    jac = rng.normal(size=(n, j, 3, nv))
    r = rng.normal(size=(n, j, 3))
    r /= np.linalg.norm(r, axis=-1, keepdims=True)
    d = rng.uniform(0, 50, size=(n, j))
    qd = rng.normal(size=(n, nv))
    tau = damping.dsec_joint_torque(d, r, jac, qd)
    # independent form: sum_j -J_j^T (d_j r_j r_j^T) J_j qdot with explicit loops
    for i in range(n):
        want = np.zeros(nv)
        for k in range(j):
            dmat = d[i, k] * np.outer(r[i, k], r[i, k])
            want -= jac[i, k].T @ dmat @ jac[i, k] @ qd[i]
        assert tau[i] == pytest.approx(want)
        # dissipated power equals sum_j d_j v_proj,j^2 (eq. 16)
        vproj = np.array([r[i, k] @ jac[i, k] @ qd[i] for k in range(j)])
        assert -qd[i] @ tau[i] == pytest.approx(np.sum(d[i] * vproj**2))
    # eq. 19 for points that share one Jacobian
    shared = np.repeat(jac[:, :1], j, axis=1)
    dc = damping.dsec_damping_matrix(d, r)
    tau_shared = damping.dsec_joint_torque(d, r, shared, qd)
    for i in range(n):
        assert tau_shared[i] == pytest.approx(-shared[i, 0].T @ dc[i] @ shared[i, 0] @ qd[i])
        assert np.all(np.linalg.eigvalsh(dc[i]) >= -1e-12)  # PSD


def test_bec_mass_weighting_power() -> None:
    rng = np.random.default_rng(5)
    a = rng.normal(size=(3, 4, 4))
    m = a @ np.swapaxes(a, 1, 2) + 4 * np.eye(4)
    qd = rng.normal(size=(3, 4))
    ke = energy.kinetic_energy_j(m, qd)
    res = damping.bec_damping(5.0, ke, 0.1 * ke, 0.0, qd, 0.01, mass_matrix=m, weighting="mass", d_max=1e9)
    tau = damping.bec_joint_torque(res.damping, qd, m)
    # P_damp = d qdot^T M qdot = 2 d E, and it is exactly what the constraint asks for
    p_damp = -np.einsum("ni,ni->n", qd, tau)
    assert p_damp == pytest.approx(2 * res.damping * ke)
    assert 5.0 - p_damp == pytest.approx((0.1 * ke - ke) / 0.01)


# ------------------------------------------------------------------ 1-DOF discrete simulation


def _simulate_1dof(forces: list[float], law_on: bool) -> tuple[float, bool, float]:
    """Mass m approaching a human d0 away under a positive force; returns (worst excess, any excess).

    Explicit Euler on the velocity, the position updated with the new velocity. The damping law
    sees only step-n quantities. The excess E_{n+1} - Ē_{n+1} is compared with the one-step
    truncation error of the Taylor predictions (12)-(13), which is what the law neglects:
      E:  E_{n+1} - (E_n + dt Edot_n) = 1/2 m (a dt)^2
      Ē:  Ē(d_{n+1}) - (Ē_n + dt dĒ_n/dt) <= |dĒ/dd| |a| dt^2 + 1/2 E_max lambda^2 (v_{n+1} dt)^2
    (Ē is concave in d, so its second-order term can only help; its bound is kept anyway).
    """
    m, d_d, dt, d0 = 10.0, 5.0, 1e-3, 1.0
    p = energy.BoundParams(e_max_j=8.0, e_min_j=0.15, decay_per_m=3.0)
    x = v = 0.0
    worst = -np.inf
    exceeded = False
    max_ratio = 0.0
    for k in range(3000):
        f = forces[k % len(forces)]
        dist = d0 - x
        if dist <= 0.0:
            break
        e_n = 0.5 * m * v * v
        eb_n = float(energy.energy_bound_j(dist, p))
        deb = float(energy.energy_bound_rate_jps(dist, -v, p))
        p_ext = (f - d_d * v) * v
        dc = float(damping.dsec_damping(p_ext, e_n, eb_n, deb, v, dt, d_max_nspm=1e9).damping) if law_on else 0.0
        a = (f - (d_d + dc) * v) / m
        v_next = v + a * dt
        x += v_next * dt
        e_next = 0.5 * m * v_next**2
        eb_next = float(energy.energy_bound_j(d0 - x, p))
        slope = p.e_max_j * p.decay_per_m * math.exp(-p.decay_per_m * max(dist, 0.0))
        tol = 0.5 * m * (a * dt) ** 2 + slope * abs(a) * dt**2 + 0.5 * p.e_max_j * p.decay_per_m**2 * (v_next * dt) ** 2
        excess = e_next - eb_next
        exceeded |= excess > 0.0
        max_ratio = max(max_ratio, e_next / eb_next)
        worst = max(worst, excess - tol - 1e-12)
        v = v_next
    return worst, exceeded, max_ratio


@settings(max_examples=25, deadline=None)
@given(st.lists(st.floats(min_value=20.0, max_value=120.0), min_size=5, max_size=40))
def test_dsec_keeps_energy_under_bound_1dof(forces: list[float]) -> None:
    worst_on, _, ratio_on = _simulate_1dof(forces, law_on=True)
    assert worst_on <= 0.0, f"bound exceeded beyond the one-step truncation error by {worst_on} J"
    assert ratio_on > 0.99, "the law must have been active (energy ridden up to the bound)"
    _, exceeded_off, _ = _simulate_1dof(forces, law_on=False)
    assert exceeded_off, "without the law the same pushes must exceed the bound"


# ------------------------------------------------------------------ impact and Danger Index


@pytest.mark.parametrize(
    ("region", "k_npm", "m_h", "want_n"),
    [
        # Table I at v_rel 0.5 m/s against m_r 20 kg: mu = m_h 20 / (m_h + 20), F = 0.5 sqrt(k mu)
        ("forehead", 150e3, 4.4, 367.7579),
        ("face", 75e3, 4.4, 260.0441),
        ("forearm", 40e3, 2.0, 134.840),
        ("hand", 75e3, 0.6, 104.510),
    ],
)
def test_impact_force_table1_by_hand(region: str, k_npm: float, m_h: float, want_n: float) -> None:
    assert impact.impact_force_n(0.5, k_npm, m_h, 20.0) == pytest.approx(want_n, rel=1e-4), region
    # eq. 23 in the inverse mass gives the same number
    assert impact.impact_force_from_inverse_mass_n(0.5, k_npm, m_h, 1 / 20) == pytest.approx(want_n, rel=1e-4)


def test_impact_force_singular_cases() -> None:
    # immovable robot direction: mu = m_h exactly
    assert impact.impact_force_from_inverse_mass_n(1.0, 75e3, 0.6, 0.0) == pytest.approx(math.sqrt(75e3 * 0.6))
    assert impact.impact_force_n(1.0, 75e3, 0.6, np.inf) == pytest.approx(math.sqrt(75e3 * 0.6))
    assert impact.impact_force_n(-1.0, 75e3, 0.6, 10.0) == 0.0
    with pytest.raises(PhysicsError):
        impact.impact_force_n(1.0, 0.0, 0.6, 10.0)


@settings(max_examples=200, deadline=None)
@given(
    v=st.floats(0.0, 3.0),
    k=st.floats(1e3, 5e5),
    k2=st.floats(1e3, 5e5),
    m_h=st.floats(0.1, 80.0),
    m_r=st.floats(0.1, 400.0),
)
def test_danger_index_independent_of_stiffness(v: float, k: float, k2: float, m_h: float, m_r: float) -> None:
    f1 = impact.impact_force_n(v, k, m_h, m_r)
    f2 = impact.impact_force_n(v, k2, m_h, m_r)
    d1 = impact.danger_index_j(f1, k, m_h, 1 / m_r)
    d2 = impact.danger_index_j(f2, k2, m_h, 1 / m_r)
    want = max(m_h, m_r) ** 2 * v**2 / (m_h + m_r)
    assert d1 == pytest.approx(want, rel=1e-9, abs=1e-12)
    assert d2 == pytest.approx(want, rel=1e-9, abs=1e-12)
    assert impact.danger_index_from_speed_j(v, m_h, m_r) == pytest.approx(want, rel=1e-12, abs=1e-12)


def test_danger_index_guards_and_threshold() -> None:
    assert np.isinf(impact.danger_index_j(10.0, 75e3, 0.6, 0.0))
    assert impact.danger_index_j(0.0, 75e3, 0.6, 0.0) == 0.0
    capped = impact.danger_index_j(10.0, 75e3, 0.6, 0.0, m_r_cap_kg=200.0)
    assert capped == pytest.approx(200.0**2 * 100 / (0.6 * 200.0 * 75e3))
    thr = impact.danger_threshold_j(280.0, 75e3, 0.6, 1 / 20)
    f = impact.impact_force_n(np.array([1.0, 3.0]), 75e3, 0.6, 20.0)  # 209 N and 627 N
    hz = impact.hazardous(impact.danger_index_j(f, 75e3, 0.6, 1 / 20), thr)
    assert list(hz) == [False, True]


def test_law_params_validation() -> None:
    with pytest.raises(PhysicsError):
        LawParams(bec_bound="sometimes")  # type: ignore[arg-type]
    with pytest.raises(PhysicsError):
        LawParams(contact_force_fraction=0.0)
    with pytest.raises(PhysicsError):
        LawParams(e_max_j=float("inf"))
    lp = LawParams().resolve(200.0)
    from dsec_replay.physics.body_model import load_body_model

    assert lp.bound_for(load_body_model().region("hand")).e_min_j == pytest.approx(140.0**2 / 150e3)
    assert lp.as_dict()["bec_bound_j"] == pytest.approx(0.5 * 200.0 * 0.25**2)

"""The generalized-momentum observer (dsec_replay.physics.observer), against closed forms and
against the simulator, which knows the true contact forces."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from dsec_replay.critical_points import HumanTrack, critical_pairs
from dsec_replay.errors import PhysicsError
from dsec_replay.model.collision import default_primitives
from dsec_replay.model.primitives import BodyPart
from dsec_replay.model.robot import RobotModel
from dsec_replay.physics import observer as ob
from dsec_replay.physics.body_model import load_body_model
from dsec_replay.sim.runner import run_trial
from tests.urdf_builders import planar_two_link, prismatic_point_mass

#: Observer gain used on the simulated contacts (1/s): time constant 5 ms against force rises of
#: 50-100 ms (see docs/observer.md; 50 1/s attenuates the platform peak by 12 %).
GAIN = 200.0


# ---------------------------------------------------------------- closed forms
def test_constant_external_force_on_vertical_slider_is_an_exact_first_order_lag() -> None:
    """1 DOF, M = m, C = 0, g = m g0: v(t) = (tau + tau_ext - m g0) t / m in closed form, and the
    discrete observer gives r(t_k) = (1 - exp(-K t_k)) tau_ext exactly, on an uneven time grid."""
    mass, tau_ext, gain = 2.5, 7.0, 80.0
    model = RobotModel.from_urdf_string(prismatic_point_mass(mass, axis="0 0 1"), base="fixed")
    rng = np.random.default_rng(3)
    t = np.concatenate([[0.0], np.cumsum(rng.uniform(0.5e-3, 3e-3, size=400))])
    g0 = float(model.gravity_batch(np.zeros((1, 1)))[0, 0])
    assert g0 == pytest.approx(mass * 9.81, rel=1e-3)
    tau = np.full((t.size, 1), g0 + 1.5)  # gravity compensation plus a push
    v = ((tau[:, 0] + tau_ext - g0) / mass * t)[:, None]
    q = (0.5 * (tau[:, 0] + tau_ext - g0) / mass * t**2)[:, None]
    kin, cor, grav = model.momentum_terms_batch(q, v)
    assert np.all(cor == 0.0)
    r = ob.momentum_observer(t, v, kin.mass_matrix, cor, grav, tau, gain)
    np.testing.assert_allclose(r[:, 0], tau_ext * (1.0 - np.exp(-gain * t)), rtol=0, atol=1e-9)


def _rk4_two_link(model: RobotModel, tau_ext: np.ndarray, t_end: float, dt: float, sub: int) -> tuple[Any, ...]:
    """Integrate M a + b = tau_ext (no actuation) with RK4 on the bias b from RNEA (not C)."""

    def acc(q: np.ndarray, v: np.ndarray) -> np.ndarray:
        kin, bias, _ = model.dynamics_batch(q, v)
        return np.linalg.solve(kin.mass_matrix[0], tau_ext - bias[0])

    n = round(t_end / dt) + 1
    qs, vs = np.zeros((n, 2)), np.zeros((n, 2))
    q, v = np.array([0.3, 1.1]), np.array([2.0, -3.0])
    h = dt / sub
    for k in range(n):
        qs[k], vs[k] = q, v
        for _ in range(sub):
            k1q, k1v = v, acc(q, v)
            k2q, k2v = v + 0.5 * h * k1v, acc(q + 0.5 * h * k1q, v + 0.5 * h * k1v)
            k3q, k3v = v + 0.5 * h * k2v, acc(q + 0.5 * h * k2q, v + 0.5 * h * k2v)
            k4q, k4v = v + h * k3v, acc(q + h * k3q, v + h * k3v)
            q = q + h / 6 * (k1q + 2 * k2q + 2 * k3q + k4q)
            v = v + h / 6 * (k1v + 2 * k2v + 2 * k3v + k4v)
    return np.arange(n) * dt, qs, vs


def test_two_link_needs_c_transpose_and_recovers_a_constant_torque() -> None:
    """A fast-spinning two-link arm (large Coriolis terms, integrated with RK4 on RNEA's bias, not
    on C) under a constant external torque: r is the first-order lag of tau_ext to within the
    discretization error; with C v in place of C^T v the residual is wrong by tens of percent."""
    model = RobotModel.from_urdf_string(planar_two_link(0.5, 0.4, 2.0, 1.0), base="fixed")
    tau_ext = np.array([1.5, -0.8])
    t, q, v = _rk4_two_link(model, tau_ext, 0.4, 1e-3, 4)
    kin, cor, grav = model.momentum_terms_batch(q, v)
    tau = np.zeros_like(v)
    r = ob.momentum_observer(t, v, kin.mass_matrix, cor, grav, tau, 100.0)
    expected = (1.0 - np.exp(-100.0 * t))[:, None] * tau_ext
    err = np.abs(r - expected).max()
    assert err < 1e-3 * np.abs(tau_ext).max(), err  # trapezoid on C^T v - g: O(dt^2), 3e-5 N m
    left = ob.momentum_observer(t, v, kin.mass_matrix, cor, grav, tau, 100.0, model_rule="left")
    assert np.abs(left - expected).max() < 0.02 * np.abs(tau_ext).max()  # O(dt): 0.015 N m at 1 ms
    wrong = ob.momentum_observer(t, v, kin.mass_matrix, np.swapaxes(cor, 1, 2), grav, tau, 100.0)
    assert np.abs(wrong - expected).max() > 0.2 * np.abs(tau_ext).max()


def test_constant_tip_force_is_identified_through_the_pseudo_inverse() -> None:
    """tau_ext = J_tip^T F with a constant world force F at the tip: after 5 time constants the
    least-squares (J^T)^+ r gives F back (its z component, which no joint of the planar arm
    feels, is unobservable and returned as 0)."""
    model = RobotModel.from_urdf_string(planar_two_link(0.5, 0.4, 2.0, 1.0), base="fixed")
    force = np.array([3.0, -2.0, 5.0])
    tip = np.array([0.4, 0.0, 0.0])
    q = np.array([[0.2, 0.9]])
    kin = model.kinematics(q)
    rot, pos = model.link_placement(kin, "link2")
    jac = model.point_jacobians(kin, "link2", pos + rot @ tip)
    tau_ext = np.einsum("nkv,nk->nv", jac, force[None])
    assert ob.observable_rank(jac).tolist() == [2]
    est = ob.contact_force_n(tau_ext, jac)
    np.testing.assert_allclose(est[0], [3.0, -2.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(ob.jacobian_transpose_torque(jac, force[None]), tau_ext)


# ---------------------------------------------------------------- guards
def _tiny_inputs(n: int = 5, nv: int = 2) -> dict[str, Any]:
    return {
        "time_s": np.arange(n) * 1e-3,
        "velocities": np.zeros((n, nv)),
        "mass_matrix": np.tile(np.eye(nv), (n, 1, 1)),
        "coriolis": np.zeros((n, nv, nv)),
        "gravity": np.zeros((n, nv)),
        "tau": np.zeros((n, nv)),
        "gain_per_s": 100.0,
    }


@pytest.mark.parametrize(
    ("key", "value"),
    [
        ("gain_per_s", 0.0),
        ("gain_per_s", -5.0),
        ("gain_per_s", np.inf),
        ("gain_per_s", [100.0, 0.0]),
        ("time_s", np.array([0.0, 1e-3, 1e-3, 2e-3, 3e-3])),
        ("time_s", np.array([0.0, 1e-3, 0.5e-3, 2e-3, 3e-3])),
        ("velocities", np.array([[0.0, np.nan]] * 5)),
        ("tau", np.zeros((5, 3))),
    ],
)
def test_observer_refuses_singular_or_malformed_inputs(key: str, value: Any) -> None:
    args = _tiny_inputs()
    args[key] = value
    with pytest.raises(PhysicsError):
        ob.momentum_observer(**args)


def test_force_identification_guards() -> None:
    r = np.ones((2, 3))
    with pytest.raises(PhysicsError, match="zero"):
        ob.contact_force_n(r, np.zeros((2, 3, 3)))
    with pytest.raises(PhysicsError):
        ob.contact_force_n(r, np.full((2, 3, 3), np.nan))
    with pytest.raises(PhysicsError):
        ob.contact_force_n(r, np.tile(np.eye(3), (2, 1, 1)), rcond=0.0)
    # rank 1: only the component along the moving direction is returned, finite
    jac = np.zeros((2, 3, 3))
    jac[:, 0, 0] = 1.0
    est = ob.contact_force_n(r, jac)
    np.testing.assert_array_equal(est, [[1.0, 0.0, 0.0]] * 2)
    assert ob.observable_rank(jac).tolist() == [1, 1]


def test_hysteresis_and_threshold() -> None:
    x = np.array([0.0, 4.0, 6.0, 4.0, 2.9, 3.5, 5.0, 0.0])
    assert ob.detect_contact(x, 5.0, 3.0).tolist() == [False, False, True, True, False, False, True, False]
    with pytest.raises(PhysicsError):
        ob.detect_contact(x, 3.0, 3.0)
    with pytest.raises(PhysicsError):
        ob.detect_contact(np.array([np.nan]), 3.0, 1.0)
    rng = np.random.default_rng(0)
    noise = 2.0 + rng.normal(0.0, 0.5, size=5000)
    noise[::100] = 80.0  # sparse outliers do not inflate the robust std
    thr = float(ob.free_motion_threshold(noise, np.ones(noise.size, dtype=bool), k=5.0))
    assert thr == pytest.approx(2.0 + 5 * 0.5, rel=0.05)
    with pytest.raises(PhysicsError):
        ob.free_motion_threshold(noise, np.zeros(noise.size, dtype=bool))


# ---------------------------------------------------------------- simulator ground truth
@pytest.fixture(scope="module")
def setup() -> tuple[Any, ...]:
    return RobotModel.default(), default_primitives(), load_body_model()


def _observe(setup: tuple[Any, ...], scenario: str, controller: str) -> dict[str, Any]:
    model, prims, body_model = setup
    run = run_trial(scenario, controller, model, prims, body_model)  # type: ignore[arg-type]
    frame = run.result.frame
    names = model.coordinate_names
    # collision scenarios have no intent force: the contacts are the only external forces
    assert np.all(frame[["intent_fx_n", "intent_fy_n", "intent_fz_n"]].to_numpy() == 0.0)
    t = frame.index.to_numpy() / 1e9
    q = frame[[f"q_{n}" for n in names]].to_numpy()
    v = frame[[f"v_{n}" for n in names]].to_numpy()
    tau = frame[[f"tau_{n}" for n in names]].to_numpy()  # applied (clipped), gravity comp. included
    kin, cor, grav = model.momentum_terms_batch(q, v)
    residual = ob.momentum_observer(t, v, kin.mass_matrix, cor, grav, tau, GAIN)
    top = run.result.contacts.sort_values("peak_force_n").iloc[-1]
    prim = next(p for p in prims if p.name == top["primitive"])
    body = next(b for b in run.trial.inputs.bodies if b.name == top["body"])
    track = HumanTrack(
        BodyPart(body.name, body.region or "none", body.radius_m),
        frame[[f"{body.name}_x", f"{body.name}_y", f"{body.name}_z"]].to_numpy(),
    )
    pair = critical_pairs(model, kin, [prim], {body.name: track})[0]
    force = ob.contact_force_n(residual, pair.jacobian)
    # the simulator pushes the robot along -r_hj (r_hj from the robot point to the body)
    normal = -np.einsum("nk,nk->n", force, pair.points.direction)
    on_body = [c for c in frame.columns if c.startswith("fc~") and c.endswith(f"~{body.name}")]
    return {
        "t": t,
        "force": force,
        "normal": normal,
        "true": frame[f"fc~{top['pair']}"].to_numpy(),
        "true_total": frame[on_body].sum(axis=1).to_numpy(),
        "rank": ob.observable_rank(pair.jacobian),
    }


@pytest.mark.parametrize(
    ("scenario", "controller"),
    [("platform_foot", "fi"), ("platform_foot", "bec"), ("elbow_body", "bec")],
)
def test_observer_peak_force_matches_simulated_contact(setup: tuple[Any, ...], scenario: str, controller: str) -> None:
    obs = _observe(setup, scenario, controller)
    peak_true = obs["true"].max()
    assert peak_true > 100.0
    assert obs["normal"].max() == pytest.approx(peak_true, rel=0.10)
    # measured: within 1.5 % at K_O = 200 1/s (docs/observer.md)
    assert obs["normal"].max() == pytest.approx(peak_true, rel=0.015)
    assert np.all(np.isfinite(obs["force"]))
    onset = int(np.argmax(obs["true_total"] > 0.0))
    mag = np.linalg.norm(obs["force"], axis=1)
    free = np.zeros(mag.size, dtype=bool)
    free[:onset - 20] = True  # free motion up to 20 ms before the first touch
    on = max(float(ob.free_motion_threshold(mag, free, k=5.0)), 5.0)  # 5 N floor
    detected = ob.detect_contact(mag, on, 0.5 * on)
    first = int(np.argmax(detected))
    assert not detected[:onset].any()
    assert 0 <= first - onset <= 10  # detection within 10 ms of the first touch
    if scenario == "platform_foot":
        assert set(obs["rank"].tolist()) == {2}  # a planar base cannot feel vertical forces


def test_simultaneous_nearby_contacts_are_seen_as_their_resultant(setup: tuple[Any, ...]) -> None:
    """elbow_body under FI touches the torso with three primitives around the elbow at once: the
    single-point estimate at the hardest one is the resultant of all three (2 % here), not that
    pair's own force (about 1.6 times larger)."""
    obs = _observe(setup, "elbow_body", "fi")
    assert obs["normal"].max() > 1.3 * obs["true"].max()
    assert obs["normal"].max() == pytest.approx(obs["true_total"].max(), rel=0.05)

"""The compiled control loop (dsec_replay/sim/kernel_loop.py) against its reference, the Python loop
of ``sim.compiled.run_one``: whole replays give the same frames, contacts and completion bit for bit;
and the compiled dynamics (dsec_replay/model/dynamics_kernel.py) against Pinocchio's."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pinocchio as pin
import pytest

from dsec_replay.errors import PhysicsError
from dsec_replay.io.profile import load_profile
from dsec_replay.io.readers import open_recording
from dsec_replay.io.runtable_build import build_run_table
from dsec_replay.metrics.completion import Target
from dsec_replay.model import dynamics_kernel as D
from dsec_replay.model.collision import default_primitives
from dsec_replay.model.robot import RobotModel
from dsec_replay.physics.body_model import load_body_model
from dsec_replay.sim import compiled, kernel_loop
from dsec_replay.sim import counterfactual as cf
from dsec_replay.sim.engine import ImpedanceParams
from tests.test_sim_kernel import _kinematics_of, _models

FIXTURES = Path(__file__).resolve().parents[1] / "fixtures"


def _replays(name: str, controllers: list[str], **kwargs: Any) -> list[Any]:
    path = FIXTURES / name
    if not path.exists():
        pytest.skip(f"{path.name} missing: regenerate the fixtures with `make fixtures`")
    rt = build_run_table(open_recording(path), load_profile("ridgeback-6dof"))
    model, body, prims = RobotModel.default(), load_body_model(), default_primitives()
    if name.startswith("guidance"):
        end = cf.recorded_inputs(rt, model, body, prims).ee[-1]  # type: ignore[arg-type]  # the recorded tool's end
        kwargs |= {"target": Target((float(end[0]), float(end[1]), float(end[2])), 0.05, None, "test"),
                   "synchronize": True, "sustained": True}  # fmt: skip
    return cf.replay(rt, model, prims, body, controllers, **kwargs)  # type: ignore[arg-type]


def _counted(monkeypatch: pytest.MonkeyPatch) -> list[int]:
    """Count the compiled loop's calls (it is called through the module)."""
    calls: list[int] = []
    run = kernel_loop.run_steps

    def counted(*args: Any) -> Any:
        calls.append(1)
        return run(*args)

    monkeypatch.setattr(kernel_loop, "run_steps", counted)
    return calls


@pytest.mark.parametrize("name", ["guidance_dsec_t000.mcap", "ee_hand_dsec_t000.bag"])
def test_compiled_loop_is_the_python_loop_bit_for_bit(name: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """Every controller's replay (synchronized guidance with its completion; a collision with its
    contacts) through the compiled loop, with room for no event row at first (the rows grow),
    against the Python loop: the same frames, contacts and completion, exactly."""
    calls = _counted(monkeypatch)
    monkeypatch.setattr(compiled, "EVENTS_PER_PAIR", 0)
    fused = _replays(name, ["fi", "bec", "dsec"])
    assert len(calls) == 3  # every replay took the compiled loop
    monkeypatch.setattr(compiled, "FUSED", False)
    reference = _replays(name, ["fi", "bec", "dsec"])
    assert len(calls) == 3
    for a, b in zip(fused, reference, strict=True):
        pd.testing.assert_frame_equal(a.frame, b.frame, check_exact=True)
        pd.testing.assert_frame_equal(a.result.contacts, b.result.contacts, check_exact=True)
        assert a.result.completed_s == b.result.completed_s
    if name.startswith("guidance"):
        assert any(r.result.completed_s is not None for r in fused)
    else:
        assert all(len(r.result.contacts) > 0 for r in fused)


def test_compiled_loop_stops_a_diverging_run_as_the_python_loop(monkeypatch: pytest.MonkeyPatch) -> None:
    """Negative joint damping makes the run blow up: both loops stop it at the same step, one line."""
    messages = []
    for fused in (True, False):
        monkeypatch.setattr(compiled, "FUSED", fused)
        with pytest.raises(PhysicsError, match="diverged") as err:
            _replays("ee_hand_dsec_t000.bag", ["fi"], impedance=ImpedanceParams(joint_damping_nmsprad=-1e4))
        messages.append(str(err.value))
    assert messages[0] == messages[1]
    assert "\n" not in messages[0]


@pytest.mark.parametrize(("name", "model"), _models(), ids=[n for n, _ in _models()])
def test_compiled_dynamics_equal_pinocchio(name: str, model: RobotModel) -> None:
    """M(q), b(q, v) = C(q, v) v + g(q) and g(q) of the compiled dynamics equal Pinocchio's crba,
    nonLinearEffects and computeGeneralizedGravity (1e-12 of each vector's largest entry) over random
    states of the default model, small URDFs and the public robot descriptions; M is the batch
    kernel's (``mass_matrices``) exactly."""
    from dsec_replay.model.kinematics_kernel import mass_matrices

    tree = model.kinematic_tree()
    assert tree is not None
    nv_joint, link_mass, lever, inertia, armature = model.body_inertias()
    gravity = model.gravity_mps2
    nj = len(tree.parent)
    rng = np.random.default_rng(11)
    data = model._model.createData()
    for _ in range(40):
        coords, v = rng.uniform(-2.0, 2.0, model.nv), rng.uniform(-3.0, 3.0, model.nv)
        rot, pos, jac, q_pin = _kinematics_of(model, coords)
        mass, bias, grav = np.empty((model.nv, model.nv)), np.empty(model.nv), np.empty(model.nv)
        D.dynamics(rot, pos, jac, v, tree.parent, tree.idx_v, nv_joint, link_mass, lever, inertia, armature, gravity,
                   np.empty((nj, D.WORK_COLUMNS)), mass, bias, grav)  # fmt: skip
        b_ref = np.asarray(pin.nonLinearEffects(model._model, data, q_pin, v))
        g_ref = np.asarray(pin.computeGeneralizedGravity(model._model, data, q_pin))
        m_ref = np.triu(pin.crba(model._model, data, q_pin))
        m_ref = m_ref + np.triu(m_ref, 1).T
        np.testing.assert_allclose(bias, b_ref, rtol=0, atol=1e-12 * max(np.abs(b_ref).max(), 1.0))
        np.testing.assert_allclose(grav, g_ref, rtol=0, atol=1e-12 * max(np.abs(g_ref).max(), 1.0))
        np.testing.assert_allclose(mass, m_ref, rtol=1e-12, atol=1e-14 * np.abs(m_ref).max())
        batch = np.empty((1, model.nv, model.nv))
        mass_matrices(rot[None], pos[None], jac[None], tree.parent, tree.idx_v, nv_joint, link_mass, lever, inertia,
                      armature, batch)  # fmt: skip
        np.testing.assert_array_equal(mass, batch[0])


def test_compiled_dynamics_of_a_pendulum_are_the_closed_form() -> None:
    """A point mass m on a massless rod of length l about a horizontal axis (the 1-DOF pendulum):
    M = m l^2 and g(q) = m g l sin(q); b = g whatever the velocity (one DOF: no velocity product)."""
    from tests import urdf_builders

    m_kg, l_m = 2.0, 0.7
    model = RobotModel.from_urdf_string(urdf_builders.pendulum(m_kg, l_m), base="fixed")
    tree = model.kinematic_tree()
    assert tree is not None
    nv_joint, link_mass, lever, inertia, armature = model.body_inertias()
    for q0, v0 in ((0.3, 0.0), (1.1, 2.5), (-2.0, -4.0)):
        rot, pos, jac, _ = _kinematics_of(model, np.array([q0]))
        mass, bias, grav = np.empty((1, 1)), np.empty(1), np.empty(1)
        D.dynamics(rot, pos, jac, np.array([v0]), tree.parent, tree.idx_v, nv_joint, link_mass, lever, inertia,
                   armature, model.gravity_mps2, np.empty((len(tree.parent), D.WORK_COLUMNS)), mass, bias, grav)  # fmt: skip
        # (the builder's bob has a rotational inertia of 1e-9 kg m^2 about its centre)
        assert mass[0, 0] == pytest.approx(m_kg * l_m**2 + 1e-9 + armature[0], rel=1e-12)
        assert abs(grav[0]) == pytest.approx(m_kg * 9.81 * l_m * abs(np.sin(q0)), rel=1e-9)
        assert bias[0] == pytest.approx(grav[0], rel=1e-12, abs=1e-12)


def test_compiled_velocity_product_of_two_links_is_the_closed_form() -> None:
    """The planar two-link arm (point masses m1, m2 at the ends of links l1, l2; joints about the
    vertical axis, so no gravity torque): b1 = -h (2 qd1 qd2 + qd2^2), b2 = h qd1^2, with
    h = m2 l1 l2 sin(q2) (the textbook Coriolis and centrifugal terms)."""
    from tests import urdf_builders

    l1, l2, m1, m2 = 0.4, 0.3, 1.0, 2.0
    model = RobotModel.from_urdf_string(urdf_builders.planar_two_link(l1, l2, m1, m2), base="fixed")
    tree = model.kinematic_tree()
    assert tree is not None
    nv_joint, link_mass, lever, inertia, armature = model.body_inertias()
    for q, qd in (((0.2, 0.9), (1.5, -0.7)), ((-1.0, 2.2), (0.3, 2.0))):
        rot, pos, jac, _ = _kinematics_of(model, np.array(q))
        mass, bias, grav = np.empty((2, 2)), np.empty(2), np.empty(2)
        D.dynamics(rot, pos, jac, np.array(qd), tree.parent, tree.idx_v, nv_joint, link_mass, lever, inertia,
                   armature, model.gravity_mps2, np.empty((len(tree.parent), D.WORK_COLUMNS)), mass, bias, grav)  # fmt: skip
        h = m2 * l1 * l2 * np.sin(q[1])
        np.testing.assert_allclose(bias, [-h * (2 * qd[0] * qd[1] + qd[1] ** 2), h * qd[0] ** 2], rtol=1e-6, atol=1e-9)
        np.testing.assert_allclose(grav, 0.0, atol=1e-12)

"""The compiled simulator (sim/kernel.py, sim/compiled.py) against its plain-Python reference
(sim/reference.py) and Pinocchio: the same numbers, to rounding, on every scenario family, law
variant and model shape the simulator supports."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pandas as pd
import pinocchio as pin
import pytest

from dsec_replay.model import kinematics_kernel as K
from dsec_replay.model.collision import default_primitives
from dsec_replay.model.robot import RobotModel
from dsec_replay.physics.body_model import load_body_model
from dsec_replay.physics.params import LawParams
from dsec_replay.sim.contact import HuntCrossley
from dsec_replay.sim.engine import SimConfig, SimInputs, SimResult, Simulator
from dsec_replay.sim.runner import region_table
from dsec_replay.sim.scenarios import build_inputs
from tests import urdf_builders

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data" / "robots"
THIRD_PARTY_URDFS = [
    SHARED / "example-robot-data" / "robots" / "panda_description" / "urdf" / "panda.urdf",
    SHARED / "example-robot-data" / "robots" / "z1_description" / "urdf" / "z1.urdf",
    SHARED / "thing_ridgeback_ur10" / "upstream_compiled_acd7a78" / "thing_no_wheels.urdf",
    SHARED / "luxai_qtrobot" / "models" / "qtrobot.urdf",
]

MODEL = RobotModel.default()
BODY = load_body_model()


def _kinematics_of(model: RobotModel, coords: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    tree = model.kinematic_tree()
    assert tree is not None
    nj = len(tree.parent)
    rot, pos, jac = np.empty((nj, 3, 3)), np.empty((nj, 3)), np.empty((6, model.nv))
    q_pin = np.empty(model.nq)
    link = model.link_names[-1]
    jids, f_rot, f_off = model.link_frames([link])
    out = [np.empty((3, 3)), np.empty(3), np.empty((3, model.nv)), np.empty((3, model.nv)), np.empty(3)]
    K.kinematics(
        coords, tree.parent, tree.jtype, tree.axis, tree.place_r, tree.place_t, tree.idx_v, tree.q_plain, tree.v_plain,
        tree.q_cos, tree.q_sin, tree.v_trig, int(jids[0]), f_rot[0], f_off[0], model.support_mask(link).astype(float),
        np.zeros(model.nv), rot, pos, jac, q_pin, *out,
    )  # fmt: skip
    return rot, pos, jac, q_pin


def _models() -> list[tuple[str, RobotModel]]:
    out = [
        ("default", MODEL),
        ("default_fixed_base", RobotModel.default(base="fixed")),
        ("prismatic_oblique", RobotModel.from_urdf_string(urdf_builders.prismatic_point_mass(2.0, "0.6 0 0.8"), base="fixed")),
        ("two_link_planar_base", RobotModel.from_urdf_string(urdf_builders.planar_two_link(0.4, 0.3, 1.0, 2.0))),
    ]
    for path in THIRD_PARTY_URDFS:
        if path.exists():
            out.append((path.stem, RobotModel.from_urdf_file(path, base="fixed")))
    return out


@pytest.mark.parametrize(("name", "model"), _models(), ids=[n for n, _ in _models()])
def test_compiled_kinematics_equal_pinocchio(name: str, model: RobotModel) -> None:
    """Joint placements, the stacked WORLD Jacobian and Pinocchio's q from the compiled forward
    kinematics equal Pinocchio's own (computeJointJacobians / crba through RobotModel.kinematics)."""
    rng = np.random.default_rng(7)
    for _ in range(5):
        coords = rng.uniform(-2.0, 2.0, model.nv)
        rot, pos, jac, q_pin = _kinematics_of(model, coords)
        # Pinocchio itself (RobotModel.kinematics uses the compiled kernel: not a reference)
        data = model._model.createData()
        pin.computeJointJacobians(model._model, data, model.to_pinocchio_q(coords))
        ref_rot = np.stack([np.asarray(data.oMi[j].rotation) for j in range(model._model.njoints)])
        ref_pos = np.stack([np.asarray(data.oMi[j].translation) for j in range(model._model.njoints)])
        np.testing.assert_allclose(rot, ref_rot, atol=1e-12)
        np.testing.assert_allclose(pos, ref_pos, atol=1e-12)
        np.testing.assert_allclose(jac, np.reshape(data.J, (6, model.nv)), atol=1e-12)
        kin = model.kinematics(coords)  # the batch path: the same placements, the compiled mass matrix
        np.testing.assert_allclose(kin.joint_rotation[0], ref_rot, atol=1e-12)
        np.testing.assert_allclose(kin.jacobian_world[0], np.reshape(data.J, (6, model.nv)), atol=1e-12)
        m_ref = np.triu(pin.crba(model._model, data, model.to_pinocchio_q(coords)))  # the upper triangle
        m_ref = m_ref + np.triu(m_ref, 1).T
        np.testing.assert_array_equal(kin.mass_matrix[0], kin.mass_matrix[0].T)
        np.testing.assert_allclose(kin.mass_matrix[0], m_ref, rtol=1e-12, atol=1e-14 * np.abs(m_ref).max())
        np.testing.assert_allclose(q_pin, model.to_pinocchio_q(coords), atol=1e-15)


def test_mirror_upper_is_the_numpy_mirror() -> None:
    """kinematics_kernel.mirror_upper: the numbers of triu(m) + triu(m, 1)^T, signed zeros included."""
    m = np.random.default_rng(1).normal(size=(20, 9, 9))
    m[3, 1, 4] = m[5, 2, 2] = -0.0
    ref = np.triu(m) + np.swapaxes(np.triu(m, 1), -1, -2)
    K.mirror_upper(m)
    np.testing.assert_array_equal(m, ref)
    np.testing.assert_array_equal(np.signbit(m), np.signbit(ref))


@pytest.mark.parametrize(("name", "model"), _models(), ids=[n for n, _ in _models()])
def test_compiled_mass_matrices_equal_pinocchio(name: str, model: RobotModel) -> None:
    """The batch mass matrices (kinematics_kernel.mass_matrices) equal Pinocchio's crba with the
    armature, sample by sample, over many random configurations (and a changed armature)."""
    rng = np.random.default_rng(3)
    coords = rng.uniform(-3.0, 3.0, (300, model.nv))
    before = {n: model.armature.get(n, 0.0) for n in model.coordinate_names}
    try:
        model.set_armature({model.coordinate_names[-1]: 0.07})  # read at each call (shared models: restored)
        kin = model.kinematics(coords)
        data = model._model.createData()
        for k in range(len(coords)):
            m_ref = np.triu(pin.crba(model._model, data, model.to_pinocchio_q(coords[k])))
            m_ref = m_ref + np.triu(m_ref, 1).T
            np.testing.assert_allclose(kin.mass_matrix[k], m_ref, rtol=1e-12, atol=1e-14 * np.abs(m_ref).max())
    finally:
        model.set_armature(before)


def test_third_party_models_are_covered() -> None:
    """The public robot descriptions load with a compiled kinematic tree (none falls back)."""
    present = [p for p in THIRD_PARTY_URDFS if p.exists()]
    if not present:
        pytest.skip(f"public robot descriptions absent ({SHARED} is not laid out here)")
    for path in present:
        assert RobotModel.from_urdf_file(path, base="fixed").kinematic_tree() is not None, path.name


def _pair(inputs: SimInputs, config: SimConfig, model: RobotModel = MODEL) -> tuple[SimResult, SimResult]:
    law = config.law
    table = region_table(BODY, law, model.total_mass_kg)
    prims = default_primitives()
    compiled = Simulator(model, prims, dataclasses.replace(config, kernel="compiled"), table)
    reference = Simulator(model, prims, dataclasses.replace(config, kernel="reference"), table)
    assert compiled.kernel == "compiled" and reference.kernel == "reference"
    return compiled.run(inputs), reference.run(inputs)


def _assert_same(a: SimResult, b: SimResult) -> None:
    assert list(a.frame.columns) == list(b.frame.columns)
    assert a.frame.index.equals(b.frame.index)
    x, y = a.frame.to_numpy(), b.frame.to_numpy()
    assert np.all(np.isfinite(x))
    scale = np.maximum(np.max(np.abs(y), axis=0), 1e-3)  # per column: relative to its range
    err = np.max(np.abs(x - y), axis=0) / scale
    worst = int(np.argmax(err))
    assert err[worst] < 1e-6, f"{a.frame.columns[worst]}: {err[worst]:.2e}"
    pd.testing.assert_frame_equal(
        a.contacts.drop(columns=["peak_force_n", "impact_speed_mps"]), b.contacts.drop(columns=["peak_force_n", "impact_speed_mps"])
    )
    assert a.pairs == b.pairs and a.completed_s == b.completed_s
    if a.contacts.empty:
        return
    np.testing.assert_allclose(a.contacts["peak_force_n"], b.contacts["peak_force_n"], rtol=1e-6)
    np.testing.assert_allclose(a.contacts["impact_speed_mps"], b.contacts["impact_speed_mps"], rtol=1e-6, atol=1e-9)
    assert a.pairs == b.pairs and a.completed_s == b.completed_s


def _inputs(scenario: str, cap_s: float | None = None, trial: int = 0) -> SimInputs:
    inp = build_inputs(scenario, MODEL, BODY, trial=trial, seed=0).inputs
    return inp if cap_s is None else dataclasses.replace(inp, duration_s=min(cap_s, inp.duration_s))


@pytest.mark.parametrize("controller", ["fi", "bec", "dsec"])
def test_compiled_equals_reference_through_a_hand_impact(controller: str) -> None:
    """The collision the quick start records (ee_hand), under every law, through the contact."""
    a, b = _pair(_inputs("ee_hand"), SimConfig(controller=controller))  # type: ignore[arg-type]
    assert len(a.contacts) > 0
    _assert_same(a, b)


@pytest.mark.parametrize(
    ("scenario", "controller", "cap_s"),
    [("elbow_body", "dsec", None), ("platform_foot", "bec", 2.0), ("unexpected_obstacle", "dsec", 2.0),
     ("guidance", "dsec", 1.5), ("wall_slide", "bec", 1.5)],
)  # fmt: skip
def test_compiled_equals_reference_on_every_scenario_family(scenario: str, controller: str, cap_s: float | None) -> None:
    """Box primitives (platform_foot), free objects (unexpected_obstacle), bodies attached to the
    end effector and a completion predicate (guidance), a sustained sliding contact (wall_slide)."""
    a, b = _pair(_inputs(scenario, cap_s), SimConfig(controller=controller))  # type: ignore[arg-type]
    _assert_same(a, b)


@pytest.mark.parametrize(
    "law",
    [LawParams(trigger="paper"), LawParams(bec_weighting="identity"), LawParams(bec_bound="distance"),
     LawParams(dsec_d_max_nspm=150.0, bec_d_max=5.0)],
    ids=["paper_trigger", "bec_identity", "bec_distance_bound", "fixed_clips"],
)  # fmt: skip
def test_compiled_equals_reference_for_every_law_variant(law: LawParams) -> None:
    for controller in ("bec", "dsec"):
        a, b = _pair(_inputs("ee_hand"), SimConfig(controller=controller, law=law))  # type: ignore[arg-type]
        _assert_same(a, b)


def test_compiled_equals_reference_with_a_hunt_crossley_contact() -> None:
    inp = _inputs("ee_hand")
    hc = HuntCrossley.from_linear(75_000.0, 0.6, 0.5, alpha_spm=0.3)
    bodies = [dataclasses.replace(b, contact=hc) if b.contact is not None else b for b in inp.bodies]
    a, b = _pair(dataclasses.replace(inp, bodies=bodies), SimConfig(controller="dsec"))
    assert len(a.contacts) > 0
    _assert_same(a, b)


def test_a_batch_is_the_runs_one_by_one() -> None:
    """Runs are independent: each result of a batch is bit-identical to the run simulated alone."""
    law = LawParams()
    sim = Simulator(MODEL, default_primitives(), SimConfig(controller="dsec", law=law), region_table(BODY, law, MODEL.total_mass_kg))
    runs = [_inputs("ee_hand", trial=t) for t in (0, 1)]
    batch = sim.run_batch(runs)
    for inp, res in zip(runs, batch, strict=True):
        alone = sim.run(inp)
        assert np.array_equal(alone.frame.to_numpy(), res.frame.to_numpy())
        pd.testing.assert_frame_equal(alone.contacts, res.contacts)


def test_unknown_kernel_is_a_physics_error() -> None:
    from dsec_replay.errors import PhysicsError

    with pytest.raises(PhysicsError, match="kernel"):
        SimConfig(kernel="fortran")  # type: ignore[arg-type]


def test_compiled_equals_reference_with_decimation_refinement_and_no_bodies() -> None:
    """Every 5th step logged, two integration substeps outside contact; and a run with no body
    at all (no pairs: zero-size arrays through the packed buffers)."""
    config = SimConfig(controller="dsec", decimate=5, min_substeps=2, substep_resolution=0.005)
    a, b = _pair(_inputs("ee_hand"), config)
    assert len(a.frame) == len(b.frame) < 400
    _assert_same(a, b)
    empty = dataclasses.replace(_inputs("ee_hand", cap_s=0.3), bodies=[])
    a, b = _pair(empty, SimConfig(controller="bec"))
    assert a.pairs == [] and a.contacts.empty
    _assert_same(a, b)


def test_packed_buffers_refuse_a_missing_slot() -> None:
    from dsec_replay.errors import PhysicsError
    from dsec_replay.sim.compiled import Packed

    packed = Packed(2, np.float64, {0: np.arange(3.0), 1: np.ones((2, 2))})
    packed[1][1, 1] = 5.0
    assert packed.flat.tolist() == [0.0, 1.0, 2.0, 1.0, 1.0, 1.0, 5.0]  # views share the buffer
    assert packed.dims.tolist() == [[3, 0, 0], [2, 2, 0]]
    with pytest.raises(PhysicsError, match="missing"):
        Packed(3, np.float64, {0: np.zeros(1), 2: np.zeros(1)})

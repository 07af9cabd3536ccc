"""The Pinocchio adapter against closed forms and finite differences."""

from __future__ import annotations

import numpy as np
import pytest

from dsec_replay.errors import ModelError
from dsec_replay.model.robot import RobotModel
from tests.urdf_builders import box_base, planar_two_link, prismatic_point_mass


def _m_eff(model: RobotModel, coords: np.ndarray, link: str, point: np.ndarray, u: np.ndarray) -> float:
    kin = model.kinematics(coords)
    jac = model.point_jacobians(kin, link, point[None])
    return 1.0 / float(model.inverse_directional_mass(kin, jac, u[None])[0])


def test_prismatic_point_mass_effective_mass_equals_mass() -> None:
    model = RobotModel.from_urdf_string(prismatic_point_mass(3.7), base="fixed")
    coords = np.array([0.25])
    kin = model.kinematics(coords)
    _rot, pos = model.link_placement(kin, "slider")
    np.testing.assert_allclose(pos[0], [0.25, 0.0, 0.0], atol=1e-12)
    assert _m_eff(model, coords, "slider", pos[0], np.array([1.0, 0.0, 0.0])) == pytest.approx(3.7, rel=1e-9)
    # Along y the slider cannot move: the inverse directional mass is 0 (m_eff -> infinity).
    jac = model.point_jacobians(kin, "slider", pos)
    assert model.inverse_directional_mass(kin, jac, np.array([[0.0, 1.0, 0.0]]))[0] == pytest.approx(0.0, abs=1e-15)


@pytest.mark.parametrize(
    ("q1", "q2", "u_angle"),
    [(0.0, 0.5, 0.0), (0.3, 1.2, 1.0), (-1.0, -2.0, 2.5), (2.0, 0.7, -0.4)],
)
def test_two_link_effective_mass_matches_closed_form(q1: float, q2: float, u_angle: float) -> None:
    l1, l2, m1, m2 = 0.6, 0.45, 2.0, 1.5
    model = RobotModel.from_urdf_string(planar_two_link(l1, l2, m1, m2), base="fixed")
    c2 = np.cos(q2)
    s1, c1 = np.sin(q1), np.cos(q1)
    s12, c12 = np.sin(q1 + q2), np.cos(q1 + q2)
    # Point-mass mass matrix and end-point Jacobian, written by hand.
    mass = np.array(
        [
            [m1 * l1**2 + m2 * (l1**2 + l2**2 + 2 * l1 * l2 * c2), m2 * (l2**2 + l1 * l2 * c2)],
            [m2 * (l2**2 + l1 * l2 * c2), m2 * l2**2],
        ],
    )
    jac = np.array([[-l1 * s1 - l2 * s12, -l2 * s12], [l1 * c1 + l2 * c12, l2 * c12]])
    u2 = np.array([np.cos(u_angle), np.sin(u_angle)])
    expected = 1.0 / (u2 @ jac @ np.linalg.solve(mass, jac.T @ u2))
    tip = np.array([l1 * c1 + l2 * c12, l1 * s1 + l2 * s12, 0.0])
    coords = np.array([q1, q2])
    _, pos = model.link_placement(model.kinematics(coords), "tip")
    np.testing.assert_allclose(pos[0], tip, atol=1e-12)
    got = _m_eff(model, coords, "link2", tip, np.array([u2[0], u2[1], 0.0]))
    assert got == pytest.approx(expected, rel=1e-6)


def test_point_jacobian_matches_finite_differences_of_forward_kinematics() -> None:
    model = RobotModel.from_urdf_string(planar_two_link(0.6, 0.45, 2.0, 1.5), base="planar")
    rng = np.random.default_rng(3)
    coords = rng.uniform(-1.0, 1.0, size=model.nv)
    v = rng.uniform(-1.0, 1.0, size=model.nv)
    offset = np.array([0.1, -0.05, 0.02])  # a point fixed in link2's frame
    kin = model.kinematics(coords)
    rot, pos = model.link_placement(kin, "link2")
    point = pos[0] + rot[0] @ offset
    jac = model.point_jacobians(kin, "link2", point[None])[0]

    # Finite difference: integrate coordinates. For the planar base, the velocity is in the
    # base frame, so the base position moves by R(yaw) [vx, vy] dt.
    def point_at(c: np.ndarray) -> np.ndarray:
        k = model.kinematics(c)
        r, p = model.link_placement(k, "link2")
        return p[0] + r[0] @ offset

    h = 1e-6
    yaw = coords[2]
    rot_yaw = np.array([[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]])
    step = v.copy()
    step[:2] = rot_yaw @ v[:2]
    numeric = (point_at(coords + h * step) - point_at(coords - h * step)) / (2 * h)
    np.testing.assert_allclose(jac @ v, numeric, atol=1e-6)


def test_planar_base_kinetic_energy_closed_form() -> None:
    mass, izz = 50.0, 4.0
    model = RobotModel.from_urdf_string(box_base(mass, izz), base="planar")
    assert model.coordinate_names == ["base_x", "base_y", "base_yaw"]
    assert model.total_mass_kg == pytest.approx(mass)
    v = np.array([[0.4, -0.3, 0.5]])
    kin = model.kinematics(np.array([[1.0, 2.0, 0.7]]))
    expected = 0.5 * mass * (0.4**2 + 0.3**2) + 0.5 * izz * 0.5**2
    assert model.kinetic_energy(kin, v)[0] == pytest.approx(expected, rel=1e-12)


def test_batched_kinematics_equal_single_samples() -> None:
    model = RobotModel.from_urdf_string(planar_two_link(0.6, 0.45, 2.0, 1.5), base="planar")
    rng = np.random.default_rng(0)
    coords = rng.uniform(-2, 2, size=(5, model.nv))
    batch = model.kinematics(coords)
    for i in range(5):
        single = model.kinematics(coords[i])
        np.testing.assert_allclose(batch.mass_matrix[i], single.mass_matrix[0])
        np.testing.assert_allclose(batch.jacobian_world[i], single.jacobian_world[0])


def test_bad_inputs_raise_model_error() -> None:
    with pytest.raises(ModelError, match="cannot load URDF"):
        RobotModel.from_urdf_string("<robot name='x'><link name='a'/><joint name='j' type='revolute'/></robot>")
    with pytest.raises(ModelError, match="DOCTYPE"):
        RobotModel.from_urdf_string('<!DOCTYPE r [<!ENTITY x "y">]><robot name="r"><link name="a"/></robot>')
    with pytest.raises(ModelError, match="base type"):
        RobotModel.from_urdf_string(prismatic_point_mass(1.0), base="floating")
    model = RobotModel.from_urdf_string(prismatic_point_mass(1.0), base="fixed")
    with pytest.raises(ModelError, match="unknown link"):
        model.point_jacobians(model.kinematics(np.zeros(1)), "nope", np.zeros((1, 3)))
    with pytest.raises(ModelError, match="NaN"):
        model.kinematics(np.array([np.nan]))

"""The simulation engine against closed forms."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dsec_replay.errors import PhysicsError
from dsec_replay.model.primitives import Primitive, Sphere
from dsec_replay.model.robot import RobotModel
from dsec_replay.physics.energy import BoundParams
from dsec_replay.sim.contact import HuntCrossley, LinearSpring
from dsec_replay.sim.engine import Body, ImpedanceParams, SimConfig, SimInputs, Simulator

FREE_MASS_URDF = """<robot name="puck">
<link name="base_link"><inertial><mass value="{m}"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link>
<link name="arm_ft_link"/><link name="ee_link"/>
<joint name="ft" type="fixed"><parent link="base_link"/><child link="arm_ft_link"/></joint>
<joint name="ee" type="fixed"><parent link="arm_ft_link"/><child link="ee_link"/></joint>
</robot>"""

LIMP = ImpedanceParams(
    k_trans_npm=0.0, d_trans_nspm=0.0, k_rot_nmprad=0.0, d_rot_nmsprad=0.0,
    joint_damping_nmsprad=0.0, posture_nmprad=0.0, base_gain=(0.0, 0.0, 0.0), base_limit=(0.0, 0.0, 0.0),
)  # fmt: skip


def _free_mass_run(m_r: float, m_h: float, k: float, v0: float, contact, substeps: int = 50) -> float:  # type: ignore[no-untyped-def]
    model = RobotModel.from_urdf_string(FREE_MASS_URDF.format(m=m_r))
    prim = Primitive("puck", "base_link", Sphere(0.1))
    start = np.array([0.2, 0.0, 0.0])  # 5 cm gap
    body = Body("hand", 0.05, m_h, contact, path=lambda t: (start, np.zeros(3)))
    inputs = SimInputs(
        duration_s=0.6,
        coords0=np.zeros(model.nv),
        velocities0=np.array([v0, 0.0, 0.0]),
        ee_goal_base=lambda t: np.zeros(3),
        base_cmd=lambda t, s: np.zeros(3),
        intent_force=lambda t, s: np.zeros(3),
        bodies=[body],
    )
    sim = Simulator(model, [prim], SimConfig(controller="fi", impedance=LIMP, substeps=substeps),
                    lambda region: (BoundParams(1.0, 0.1, 1.0), k, m_h))  # fmt: skip
    res = sim.run(inputs)
    assert len(res.contacts) == 1
    return float(res.contacts["peak_force_n"].iloc[0])


@pytest.mark.parametrize(("m_r", "m_h", "k", "v0"), [(10.0, 2.0, 40e3, 1.0), (200.0, 0.6, 75e3, 0.5), (20.0, 75.0, 60e3, 0.3)])
def test_free_mass_impact_matches_closed_form(m_r: float, m_h: float, k: float, v0: float) -> None:
    mu = m_r * m_h / (m_r + m_h)
    want = v0 * math.sqrt(k * mu)
    got = _free_mass_run(m_r, m_h, k, v0, LinearSpring(k))
    assert got == pytest.approx(want, rel=0.01)


def test_hunt_crossley_calibrated_peak() -> None:
    m_r, m_h, k, v0 = 10.0, 2.0, 40e3, 1.0
    mu = m_r * m_h / (m_r + m_h)
    hc = HuntCrossley.from_linear(k, mu, v0)
    got = _free_mass_run(m_r, m_h, k, v0, hc)
    assert got == pytest.approx(v0 * math.sqrt(k * mu), rel=0.01)


def test_an_initial_state_of_the_wrong_length_is_refused() -> None:
    """The compiled kernels copy the state by index (unchecked): a state with one value too many or
    too few is refused in one line, not read past its end."""
    model = RobotModel.from_urdf_string(FREE_MASS_URDF.format(m=10.0))
    sim = Simulator(model, [Primitive("puck", "base_link", Sphere(0.1))], SimConfig(controller="fi", impedance=LIMP),
                    lambda region: (BoundParams(1.0, 0.1, 1.0), 40e3, 2.0))  # fmt: skip
    for q0, v0 in ((np.zeros(model.nv + 1), None), (np.zeros(model.nv), np.zeros(model.nv - 1))):
        inputs = SimInputs(duration_s=0.01, coords0=q0, velocities0=v0, ee_goal_base=lambda t: np.zeros(3),
                           base_cmd=lambda t, s: np.zeros(3), intent_force=lambda t, s: np.zeros(3), bodies=[])  # fmt: skip
        with pytest.raises(PhysicsError, match=r"the initial state has .* give one value per degree of freedom"):
            sim.run(inputs)

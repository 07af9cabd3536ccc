"""Counterfactuals on another model than the default: a fixed-base arm reaching into a hand.

The recording is written in the test by the simulator and the recorder (the UR5e-class arm of the
default URDF bolted to the world, `--base fixed`); `analyze` then replays it under FI, BEC and
DSEC-Aware on that model. Expected physics, independent of the tool's numbers: fixed impedance
hits hardest, DSEC-Aware's bound at contact keeps the impact within the hand's F_QS, and BEC's
global bound (1/2 M v_red^2 of the arm alone, far less than the mobile robot's) sits between.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from dsec_replay.analysis import AnalyzeOptions, analyze_recording
from dsec_replay.model.collision import default_primitives
from dsec_replay.model.robot import RobotModel
from dsec_replay.physics.iso15066 import load_body_model
from dsec_replay.physics.params import LawParams
from dsec_replay.sim.contact import LinearSpring
from dsec_replay.sim.engine import Body, SimConfig, SimInputs, Simulator
from dsec_replay.sim.recorder import write_run
from dsec_replay.sim.runner import region_table

ARM_RAD = [0.0, -1.6, 1.6, -1.57, -1.57, 0.0]


def _reach(tmp_path: Path, controller: str = "dsec") -> tuple[Path, RobotModel]:
    model = RobotModel.default(base="fixed")
    prims = default_primitives()
    body = load_body_model()
    hand = body.region("hand")
    q0 = np.array(ARM_RAD, dtype=float)
    _, ee0 = model.link_placement(model.kinematics(q0[None, :]), "ee_link")
    start = ee0[0].copy()
    hand_at = start + np.array([0.25, 0.0, 0.0])

    def goal(t: float) -> np.ndarray:
        return start + np.array([min(1.0 * t, 0.40), 0.0, 0.0])  # a fast 40 cm reach at 1 m/s through the hand

    def still(t: float) -> tuple[np.ndarray, np.ndarray]:
        return hand_at.copy(), np.zeros(3)

    inputs = SimInputs(
        duration_s=1.6, coords0=q0, ee_goal_base=goal, base_cmd=lambda t, s: np.zeros(3),
        intent_force=lambda t, s: np.zeros(3),
        bodies=[Body("right_hand", 0.04, hand.m_h_kg, LinearSpring(hand.k_n_per_m), still, 300.0, 25.0,
                     region="hand", kinematic_until_contact=True)],
        stop_after_contact_s=0.3,
    )  # fmt: skip
    law = LawParams()
    sim = Simulator(model, prims, SimConfig(controller=controller, law=law), region_table(body, law, model.total_mass_kg))
    result = sim.run(inputs)
    assert len(result.contacts), "the reach must end in a contact"
    path = write_run(result, tmp_path / f"reach_{controller}.mcap", "mcap",
                     run_info={"scenario": "fixed_reach", "controller": controller, "model": model.name},
                     urdf_text=model.urdf_text, bodies=[("right_hand", "hand", 0.04)])  # fmt: skip
    return path, model


@pytest.mark.slow
def test_a_fixed_base_arm_is_replayed_under_every_controller(tmp_path: Path) -> None:
    path, model = _reach(tmp_path)
    a = analyze_recording(path, AnalyzeOptions(base="fixed", rerun=False, sensitivity=False))
    assert a.model.base == "fixed"
    s = a.metrics["sources"]
    assert {"fi", "bec", "dsec"} <= set(s), a.metrics["notes"]
    # the impact (first bounce) is what the laws shape; the push that follows is the impedance's
    peaks = {c: s[c]["worst_contact"]["impact_peak_force_n"] for c in ("fi", "bec", "dsec")}
    assert peaks["fi"] > peaks["bec"] > peaks["dsec"] > 0.0, peaks
    assert peaks["dsec"] < load_body_model().region("hand").f_qs_n
    # the arm alone is the robot that moves: E_BEC follows its mass, not the mobile robot's
    assert a.metrics["config"]["law"]["robot_mass_kg"] == pytest.approx(model.total_mass_kg)

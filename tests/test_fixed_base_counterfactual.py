"""Counterfactuals on another model than the default: a fixed-base arm reaching into a hand.

The recording is written in the test by the simulator and the recorder (the UR5e-class arm of the
default URDF bolted to the world, `--base fixed`); `analyze` then replays it under FI, BEC and
DSEC-Aware on that model. Expected physics, independent of the tool's numbers: fixed impedance
hits hardest, DSEC-Aware's bound at contact keeps the impact within the hand's F_QS, and BEC's
global bound (1/2 M v_red^2 of the arm alone, far less than the mobile robot's) sits between.
"""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

import numpy as np
import pytest

from dsec_replay.analysis import AnalyzeOptions, analyze_recording
from dsec_replay.model.collision import default_primitives
from dsec_replay.model.robot import RobotModel
from dsec_replay.physics.body_model import load_body_model
from dsec_replay.physics.params import LawParams
from dsec_replay.sim.contact import LinearSpring
from dsec_replay.sim.engine import Body, SimConfig, SimInputs, Simulator
from dsec_replay.sim.evaluate import summarize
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
                     run_info={"scenario": "fixed_reach", "controller": controller, "model": model.name,
                               "summary": asdict(summarize(result))},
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
    # derived defaults: fixed impedance hits hardest, DSEC-Aware keeps the impact within the hand's
    # F_QS (its criterion), BEC's bound of the arm's own energy (1/2 M v_red^2, 0.58 J) is tighter
    assert peaks["fi"] > peaks["dsec"] > 0.0 and peaks["fi"] > peaks["bec"] > 0.0, peaks
    assert peaks["dsec"] < load_body_model().region("hand").f_qs_n
    # the DSEC replay of a DSEC recording reproduces its impact (the simulator's own summary)
    assert s["dsec"]["worst_contact"]["impact_speed_mps"] == pytest.approx(
        a.metrics["run_info"]["summary"]["impact_speed_mps"], rel=0.1)
    # the arm alone is the robot that moves: E_BEC follows its mass, not the mobile robot's
    assert a.metrics["config"]["law"]["robot_mass_kg"] == pytest.approx(model.total_mass_kg)
    # with the contact force fraction that reproduces the paper's 58 % (docs/simulation.md), the
    # paper's ordering FI > BEC > DSEC appears on this arm too
    paper = AnalyzeOptions(base="fixed", rerun=False, sensitivity=False, law=LawParams(contact_force_fraction=0.1))
    b = analyze_recording(path, paper).metrics["sources"]
    pk = {c: b[c]["worst_contact"]["impact_peak_force_n"] for c in ("fi", "bec", "dsec")}
    assert pk["fi"] > pk["bec"] > pk["dsec"] > 0.0, pk


@pytest.mark.slow
def test_the_momentum_observer_estimates_the_contact_force_from_recorded_efforts(tmp_path: Path) -> None:
    """A fixed-base arm records every DOF's effort: the observer's force at the contact point
    follows the simulator's true contact force through the observer's own first-order lag (the
    closed form r' = K (tau_ext - r)), and labels contacts no sensor sees as "estimated"."""
    captured: dict[str, object] = {}
    import dsec_replay.sim.recorder as recorder_module

    def keep(result, *args, **kwargs):  # type: ignore[no-untyped-def]
        captured["result"] = result
        return recorder_module.write_run(result, *args, **kwargs)

    module = globals()
    module["write_run"] = keep
    try:
        path, _ = _reach(tmp_path)
    finally:
        module["write_run"] = recorder_module.write_run
    result = captured["result"]
    frame = result.frame  # type: ignore[attr-defined]
    truth = sum(frame[c].to_numpy() for c in frame.columns if c.startswith("fc~") and c.endswith("~right_hand"))
    from dsec_replay.estimate import OBSERVER_GAIN_PER_S

    a_lag = np.exp(-OBSERVER_GAIN_PER_S * 1e-3)
    lagged = np.zeros_like(truth)
    for i in range(1, len(truth)):
        lagged[i] = a_lag * lagged[i - 1] + (1.0 - a_lag) * truth[i - 1]
    a = analyze_recording(path, AnalyzeOptions(base="fixed", counterfactual=False, rerun=False, sensitivity=False))
    assert a.metrics["force_estimate"]["available"], a.metrics["force_estimate"]
    w = a.metrics["sources"]["recorded"]["worst_contact"]
    assert w["force_kind"] == "measured"
    # 500 Hz joint states with the recorder's noise: within 25 % of the lagged truth's peak, and
    # below the true peak of this 9 ms hand impact (a lag only flattens it)
    assert w["estimated_peak_force_n"] == pytest.approx(float(lagged.max()), rel=0.25)
    assert w["estimated_peak_force_n"] < float(truth.max())
    # free motion: the residual's force stays near zero before the contact
    est = a.estimated_force_n["ee_sphere~right_hand"]
    rec = a.pairs[(a.pairs["source"] == "recorded") & (a.pairs["pair"] == "ee_sphere~right_hand")]
    t = (rec["time_ns"].to_numpy() - a.metrics["input"]["start_ns"]) * 1e-9
    assert float(np.median(est[t < w["start_s"] - 0.05])) < 1.0
    # with the sensor on a link that does not see the tool, the same contact is "estimated"
    blind = AnalyzeOptions(base="fixed", counterfactual=False, rerun=False, sensitivity=False,
                           maps=("wrench.link=base_link",))  # fmt: skip
    b = analyze_recording(path, blind)
    wb = b.metrics["sources"]["recorded"]["worst_contact"]
    assert wb["force_kind"] == "estimated" and wb["body_part"] == "right_hand"
    from dsec_replay.audit import audit_analysis

    doc = audit_analysis(b)
    force = doc["events"][0]["force"]
    assert force["kind"] in ("estimated", "predicted")  # the conservative of the two is judged
    assert force["peak_n"] >= wb["estimated_peak_force_n"] - 1e-9

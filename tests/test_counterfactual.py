"""Counterfactual replay of the bundled fixtures: self-consistency and the controllers' ordering."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from dsec_replay.io.profile import load_profile
from dsec_replay.io.readers import open_recording
from dsec_replay.io.runtable_build import build_run_table
from dsec_replay.model.collision import default_primitives
from dsec_replay.model.robot import BASE_COORDINATES, RobotModel
from dsec_replay.physics.body_model import load_body_model
from dsec_replay.sim.counterfactual import replay
from dsec_replay.sim.evaluate import summarize

FIXTURES = Path(__file__).resolve().parents[1] / "fixtures"
CASES = [
    ("ee_hand", ".bag"),
    ("elbow_body", "_ros2"),
    ("platform_foot", ".mcap"),
    ("unexpected_obstacle", ".bag"),
]


def _recorded_ee(rt, model: RobotModel) -> np.ndarray:  # type: ignore[no-untyped-def]
    q = np.zeros((len(rt.frame), model.nv))
    for i, name in enumerate(model.coordinate_names):
        col = name if name in BASE_COORDINATES else f"q_{name}"
        q[:, i] = rt.frame[col].interpolate(limit_direction="both").to_numpy()
    _, ee = model.link_placement(model.kinematics(q), "ee_link")
    return ee


def _cases() -> list[object]:
    return [
        pytest.param(scenario, suffix, controller, id=f"{scenario}-{controller}")
        for scenario, suffix in CASES
        for controller in ("bec", "dsec")
    ]


@pytest.mark.parametrize(("scenario", "suffix", "controller"), _cases())
def test_replaying_a_fixture_under_its_own_controller_reproduces_it(scenario: str, suffix: str, controller: str) -> None:
    path = FIXTURES / f"{scenario}_{controller}_t000{suffix}"
    if not path.exists():
        pytest.skip(f"{path.name} missing: regenerate the fixtures with `make fixtures`")
    rt = build_run_table(open_recording(path), load_profile("ridgeback-6dof"))
    info = rt.header["run_info"]
    assert info["scenario"] == scenario and info["controller"] == controller
    recorded_peak = float(info["summary"]["peak_impact_force_n"])
    model = RobotModel.default()
    (cf,) = replay(rt, model, default_primitives(), load_body_model(), [controller])  # type: ignore[list-item]
    peak = summarize(cf.result).peak_impact_force_n
    assert peak == pytest.approx(recorded_peak, rel=0.05), (peak, recorded_peak)
    # end-effector path: replayed vs recorded (forward kinematics of the recorded joints), 1 cm RMS
    rec_ee = _recorded_ee(rt, model)
    t_rec = (rt.frame.index.to_numpy() - rt.frame.index[0]) * 1e-9
    t_cf = (cf.frame.index.to_numpy() - cf.frame.index[0]) * 1e-9
    end = min(t_rec[-1], t_cf[-1])
    grid = t_rec[t_rec <= end]
    sim_ee = np.stack([np.interp(grid, t_cf, cf.frame[f"ee_{a}"].to_numpy()) for a in "xyz"], axis=1)
    rms = float(np.sqrt(np.mean(np.sum((sim_ee - rec_ee[: len(grid)]) ** 2, axis=1))))
    assert rms < 0.01, f"end-effector path differs by {rms * 100:.2f} cm RMS"


def test_counterfactual_of_a_dsec_fixture_orders_the_controllers() -> None:
    path = FIXTURES / "platform_foot_dsec_t000.mcap"
    if not path.exists():
        pytest.skip(f"{path.name} missing: regenerate the fixtures with `make fixtures`")
    rt = build_run_table(open_recording(path), load_profile("ridgeback-6dof"))
    runs = replay(rt, RobotModel.default(), default_primitives(), load_body_model(), ["fi", "bec", "dsec"])
    peaks = {cf.controller: summarize(cf.result).peak_impact_force_n for cf in runs}
    assert peaks["fi"] > peaks["bec"] > peaks["dsec"] > 0.0, peaks
    # the counterfactual comes back in run-table form, on the recording's own clock
    for cf in runs:
        assert cf.frame.index[0] == rt.frame.index[0]
        assert {"base_x", "base_y", "base_yaw", "wrench_fx_n", "right_foot_x"} <= set(cf.frame.columns)

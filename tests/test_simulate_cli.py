"""`dsec-replay simulate` and `dsec-replay scenarios` through Typer's CliRunner."""

from __future__ import annotations

import json
from pathlib import Path

from typer.testing import CliRunner

from dsec_replay.io.readers import open_recording
from dsec_replay_cli.app import app

runner = CliRunner()


def test_scenarios_lists_every_scenario_with_ranges() -> None:
    res = runner.invoke(app, ["scenarios", "--json"])
    assert res.exit_code == 0, res.output
    specs = json.loads(res.output)
    assert {"ee_hand", "elbow_body", "platform_foot", "unexpected_obstacle", "guidance", "wall_slide"} <= set(specs)
    assert specs["ee_hand"]["base_speed_mps"] == [0.40, 0.50]
    text = runner.invoke(app, ["scenarios"])
    assert text.exit_code == 0 and "Mobile platform vs foot" in text.output


def test_simulate_writes_readable_recordings_and_refuses_to_overwrite(tmp_path: Path) -> None:
    args = ["simulate", "platform_foot", "--controller", "dsec", "--trials", "1", "--format", "mcap",
            "--out", str(tmp_path), "--json"]  # fmt: skip
    res = runner.invoke(app, args)
    assert res.exit_code == 0, res.output
    doc = json.loads(res.output[res.output.index("{") :])
    (run,) = doc["runs"]
    path = Path(run["path"])
    assert path.name == "platform_foot_dsec_t000.mcap"
    rec = open_recording(path)
    assert rec.topics["/joint_states"].count > 100
    assert rec.topics["/human/right_foot"].count > 10
    assert 0.0 < run["peak_impact_force_n"] < 300.0
    again = runner.invoke(app, args)
    assert again.exit_code == 2
    assert "exists" in again.output and "--force" in again.output
    forced = runner.invoke(app, [*args, "--force"])
    assert forced.exit_code == 0


def test_simulate_bad_arguments_exit_2(tmp_path: Path) -> None:
    for args in (
        ["simulate", "no_such_scenario", "--out", str(tmp_path)],
        ["simulate", "ee_hand", "--controller", "pid", "--out", str(tmp_path)],
        ["simulate", "ee_hand", "--format", "csv", "--out", str(tmp_path)],
        ["simulate", "ee_hand", "--trials", "0", "--out", str(tmp_path)],
    ):
        res = runner.invoke(app, args)
        assert res.exit_code == 2, (args, res.output)
        assert "dsec-replay: error:" in res.output

"""One run-option set on every command that reads a recording (cli/options.py)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import typer
from typer.testing import CliRunner

from dsec_replay_cli.app import app

FIXTURE = Path(__file__).resolve().parents[1] / "fixtures" / "ee_hand_dsec_t000.bag"
SHARED = {"--profile", "--config", "--map", "--urdf", "--base", "--primitives", "--human", "--msg-path", "--time-base"}
RECORDING = {"--profile", "--map", "--msg-path", "--time-base"}
runner = CliRunner()


def _options(name: str) -> dict[str, str]:
    group = typer.main.get_command(app)
    cmd = group.commands[name]  # type: ignore[attr-defined]
    return {opt: (p.help or "") for p in cmd.params for opt in p.opts if opt.startswith("--")}


@pytest.mark.parametrize("name", ["analyze", "audit", "report", "sweep"])
def test_every_command_that_reads_a_recording_takes_the_same_options(name: str) -> None:
    got = _options(name)
    ref = _options("analyze")
    assert SHARED <= set(got), SHARED - set(got)
    assert {k: got[k] for k in SHARED} == {k: ref[k] for k in SHARED}  # same help text: defined once


def test_inspect_takes_the_recording_subset() -> None:
    got = _options("inspect")
    assert RECORDING <= set(got) and not (SHARED - RECORDING) & set(got)
    assert {k: got[k] for k in RECORDING} == {k: _options("analyze")[k] for k in RECORDING}


def _need() -> Path:
    if not FIXTURE.exists():
        pytest.skip("fixtures missing: run `make fixtures`")
    return FIXTURE


def test_analyze_honours_primitives_time_base_map_and_armature(tmp_path: Path) -> None:
    prims = tmp_path / "prims.toml"
    prims.write_text('[[primitive]]\nname = "tool"\nlink = "ee_link"\ntype = "sphere"\nradius_m = 0.06\n')
    cfg = tmp_path / "cfg.toml"
    cfg.write_text("counterfactual = false\nrerun = false\nsensitivity = false\n[armature]\narm_shoulder_pan_joint = 0.5\n")
    out = tmp_path / "a"
    res = runner.invoke(app, ["analyze", str(_need()), "--out", str(out), "--primitives", str(prims), "--time-base",
                              "log", "--map", "wrench=/wrist_ft", "--config", str(cfg)])  # fmt: skip
    assert res.exit_code == 0, res.output
    m = json.loads((out / "metrics.json").read_text())
    assert m["model"]["primitives_source"] == "sidecar"
    assert [p["name"] for p in m["model"]["primitives"]] == ["tool"]
    assert m["config"]["time_base"] == "log" and m["config"]["maps"] == ["wrench=/wrist_ft"]
    assert m["model"]["armature_kgm2"]["arm_shoulder_pan_joint"] == 0.5
    assert m["config"]["config"] == str(cfg)


def test_audit_takes_the_run_options_and_records_them(tmp_path: Path) -> None:
    prims = tmp_path / "prims.toml"
    prims.write_text('[[primitive]]\nname = "tool"\nlink = "ee_link"\ntype = "sphere"\nradius_m = 0.06\n')
    out = tmp_path / "au"
    res = runner.invoke(app, ["audit", str(_need()), "--out", str(out), "--no-counterfactual", "--primitives",
                              str(prims), "--profile", "ridgeback-6dof"])  # fmt: skip
    assert res.exit_code == 0, res.output
    doc = json.loads((out / "audit.json").read_text())
    assert "--primitives" in doc["command"]
    assert all(e["onset_pair"].startswith("tool~") for e in doc["events"])


def test_bad_run_options_are_one_line_usage_errors(tmp_path: Path) -> None:
    for args in (["--base", "wobbly"], ["--time-base", "wall"], ["--map", "nonsense"], ["--human", "hand=1,2"]):
        res = runner.invoke(app, ["analyze", str(_need()), "--out", str(tmp_path / "x"), *args])
        assert res.exit_code == 2, (args, res.output)
        assert "Traceback" not in res.output


def test_two_recordings_of_the_same_topics_are_not_one_run(tmp_path: Path) -> None:
    other = FIXTURE.with_name("ee_hand_bec_t000.bag")
    if not other.exists():
        pytest.skip("fixtures missing: run `make fixtures`")
    res = runner.invoke(app, ["analyze", str(_need()), str(other), "--out", str(tmp_path / "y"), "--no-counterfactual"])
    assert res.exit_code == 3, res.output
    assert "Traceback" not in res.output


def test_report_takes_run_options_per_file_from_its_manifest(tmp_path: Path) -> None:
    other = FIXTURE.with_name("ee_hand_bec_t000.bag")
    if not other.exists():
        pytest.skip("fixtures missing: run `make fixtures`")
    prims = tmp_path / "prims.toml"
    prims.write_text('[[primitive]]\nname = "tool"\nlink = "ee_link"\ntype = "sphere"\nradius_m = 0.06\n')
    manifest = tmp_path / "m.csv"
    manifest.write_text(f"file,primitives,site\n{_need().name},{prims},lab\n{other.name},,lab\n")
    out = tmp_path / "rep"
    res = runner.invoke(app, ["report", str(_need()), str(other), "--out", str(out), "--no-counterfactual",
                              "--manifest", str(manifest), "--group-by", "site,controller"])  # fmt: skip
    assert res.exit_code == 0, res.output
    runs = {p.name.split("-")[0]: json.loads((p / "metrics.json").read_text()) for p in (out / "runs").iterdir()}
    assert runs["ee_hand_dsec_t000"]["model"]["primitives_source"] == "sidecar"
    assert runs["ee_hand_bec_t000"]["model"]["primitives_source"] == "urdf"


def test_impedance_of_the_replay_comes_from_the_config(tmp_path: Path) -> None:
    from dsec_replay.analysis import AnalyzeOptions, analyze_recording
    from dsec_replay.options import load_config

    cfg = tmp_path / "imp.toml"
    cfg.write_text("[impedance]\nk_trans_npm = 1200.0\nd_trans_nspm = 240.0\n")
    base = AnalyzeOptions(controllers=("fi",), rerun=False, sensitivity=False)
    stiff = load_config(cfg, base)
    assert stiff.impedance == {"k_trans_npm": 1200.0, "d_trans_nspm": 240.0}
    a = analyze_recording(_need(), base)
    b = analyze_recording(_need(), stiff)
    assert b.metrics["config"]["impedance"] == stiff.impedance
    assert a.metrics["sources"]["fi"]["peak_impact_force_n"] != b.metrics["sources"]["fi"]["peak_impact_force_n"]
    bad = tmp_path / "bad.toml"
    bad.write_text("[impedance]\nstiffness = 3\n")
    res = runner.invoke(app, ["analyze", str(_need()), "--out", str(tmp_path / "z"), "--config", str(bad)])
    assert res.exit_code == 2 and "impedance" in res.output

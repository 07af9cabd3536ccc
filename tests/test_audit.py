"""`dsec-replay audit`: verdicts on the fixtures, hand-checked limits, byte-identical output,
damaged recordings, exit codes through CliRunner."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import typer
from typer.testing import CliRunner

from dsec_replay.analysis import Analysis, AnalyzeOptions, analyze_recording
from dsec_replay.audit import AuditOptions, audit_analysis, canonical, dumps
from dsec_replay.run_folder import write_audit
from dsec_replay_cli import audit_cmd
from dsec_replay_cli.app import map_errors

ROOT = Path(__file__).resolve().parents[1]
FOOT = ROOT / "fixtures" / "platform_foot_bec_t000.mcap"
# the BEC hand fixture: its hand track has no occlusion gap at the contact (the DSEC one has,
# and its audit is rightly INCONCLUSIVE)
HAND = ROOT / "fixtures" / "ee_hand_bec_t000.bag"
runner = CliRunner()

# ISO/TS 15066 Table A.2/A.3, typed in from the standard (not read from the package):
LOWER_LEG = {"f_t_n": 260.0, "f_qs_n": 130.0, "k_npm": 60_000.0, "m_h_kg": 75.0}
HAND_LIMITS = {"f_t_n": 280.0, "f_qs_n": 140.0}


def _need(path: Path) -> None:
    if not path.exists():
        pytest.skip("fixtures missing: run `make fixtures`")


def _app() -> typer.Typer:
    app = typer.Typer()
    audit_cmd.register(app)

    @app.callback()
    def _root() -> None:
        """test app"""

    for info in app.registered_commands:
        assert info.callback is not None
        info.callback = map_errors(info.callback)
    return app


@pytest.fixture(scope="module")
def foot() -> tuple[Analysis, dict[str, Any]]:
    _need(FOOT)
    analysis = analyze_recording(FOOT, AnalyzeOptions(counterfactual=False))
    return analysis, canonical(audit_analysis(analysis, AuditOptions(command="t")))


@pytest.fixture(scope="module")
def hand() -> tuple[Analysis, dict[str, Any]]:
    _need(HAND)
    analysis = analyze_recording(HAND, AnalyzeOptions(counterfactual=True))
    return analysis, canonical(audit_analysis(analysis, AuditOptions(command="t")))


def test_foot_fails_with_hand_checked_limits(foot: tuple[Analysis, dict[str, Any]]) -> None:
    _, doc = foot
    assert doc["overall"]["verdict"] == "FAIL"
    (ev,) = doc["events"]
    assert ev["body_part"] == "right_foot" and ev["body_region"] == "lower_leg"
    assert ev["robot_link"] == "base_link"
    assert ev["force"]["kind"] == "none"  # the wrist sensor does not see the base
    imp = ev["impact"]
    mu = 1.0 / (1.0 / LOWER_LEG["m_h_kg"] + 1.0 / imp["m_r_kg"])
    assert imp["mu_kg"] == pytest.approx(mu, rel=1e-5)
    assert imp["energy_j"] == pytest.approx(0.5 * mu * imp["v_rel_mps"] ** 2, rel=1e-5)
    v_max = LOWER_LEG["f_t_n"] / math.sqrt(mu * LOWER_LEG["k_npm"])
    assert imp["speed_limit_mps"] == pytest.approx(v_max, rel=1e-5)
    assert imp["v_rel_mps"] > v_max
    # energy limit without a verified Table A.4 value: F_T^2 / (2k)
    assert imp["energy_limit_j"] == pytest.approx(260.0**2 / (2 * 60_000.0), rel=1e-5)
    assert imp["predicted_f_imp_n"] > LOWER_LEG["f_t_n"]
    assert imp["predicted_f_imp_n"] == pytest.approx(imp["v_rel_mps"] * math.sqrt(60_000.0 * mu), rel=1e-4)
    assert any("relative speed" in r for r in ev["reasons"])
    # the simulator's own summary agrees: first contact and a peak force far above the limit
    assert ev["start_s"] == pytest.approx(doc["run_info_summary"]["first_contact_s"], abs=0.02)
    assert doc["run_info_summary"]["peak_impact_force_n"] > LOWER_LEG["f_t_n"]


def test_foot_bound_record_matches_pairs(foot: tuple[Analysis, dict[str, Any]]) -> None:
    analysis, doc = foot
    (ev,) = doc["events"]
    p = analysis.pairs[(analysis.pairs["source"] == "recorded") & (analysis.pairs["body_part"] == "right_foot")]
    t0 = analysis.run_table.frame.index[0]
    t_on = t0 + round(ev["start_s"] * 1e9)
    win = p[(p["time_ns"] >= t_on - 1_000_000_000) & (p["time_ns"] < t_on)]
    excess = (win["energy_j"] - win["energy_bound_j"]).max()
    assert ev["energy_bound_before_contact"]["held"] is bool(excess <= 0)
    assert ev["energy_bound_before_contact"]["max_excess_j"] == pytest.approx(excess, rel=1e-5)


def test_hand_passes_with_measured_force(hand: tuple[Analysis, dict[str, Any]]) -> None:
    analysis, doc = hand
    assert doc["overall"]["verdict"] == "PASS"
    (ev,) = doc["events"]
    assert ev["body_region"] == "hand" and ev["robot_link"] == "ee_link"
    assert ev["force"]["kind"] == "measured"
    rob = analysis.robot[analysis.robot["source"] == "recorded"]
    t0 = analysis.run_table.frame.index[0]
    sel = (rob["time_ns"] >= t0 + round(ev["start_s"] * 1e9)) & (rob["time_ns"] <= t0 + round(ev["end_s"] * 1e9))
    f = np.sqrt((rob.loc[sel, ["wrench_fx_n", "wrench_fy_n", "wrench_fz_n"]] ** 2).sum(axis=1)).max()
    assert ev["force"]["peak_n"] == pytest.approx(f, rel=1e-5)
    # the wrist wrench is sampled at the sensor's rate, so the measured peak is at most the
    # simulator's own peak (run info) and can miss part of a few-ms impact
    sim_peak = analysis.run_table.header["run_info"]["summary"]["peak_impact_force_n"]
    assert 0.4 * sim_peak < ev["force"]["peak_n"] <= 1.05 * sim_peak
    limit = HAND_LIMITS["f_t_n"] if ev["classification"]["kind"] == "transient" else HAND_LIMITS["f_qs_n"]
    assert ev["force"]["limit_n"] == limit and ev["force"]["peak_n"] < limit
    # counterfactuals: the simulated contacts with the same body part
    for source in ("bec", "dsec"):
        contacts = [c for c in analysis.metrics["sources"][source]["contacts"] if c.get("body_part") == "right_hand"]
        assert ev["counterfactual"][source]["peak_force_n"] == pytest.approx(max(c["peak_force_n"] for c in contacts),
                                                                             rel=1e-5)  # fmt: skip
    assert ev["counterfactual"]["fi"]["peak_force_n"] > ev["counterfactual"]["dsec"]["peak_force_n"]


def test_body_region_override_changes_limits(foot: tuple[Analysis, dict[str, Any]]) -> None:
    analysis, _ = foot
    doc = canonical(audit_analysis(analysis, AuditOptions(body_region="right_foot=hand")))
    (ev,) = doc["events"]
    assert ev["body_region"] == "hand" and ev["force"]["limit_n"] == HAND_LIMITS["f_qs_n"]


def test_byte_identical(tmp_path: Path) -> None:
    _need(FOOT)
    blobs = []
    for i in range(2):
        analysis = analyze_recording(FOOT, AnalyzeOptions(counterfactual=False))
        out = write_audit(audit_analysis(analysis, AuditOptions(command="dsec-replay audit x")), tmp_path / f"r{i}")
        blobs.append(((out / "audit.json").read_bytes(), (out / "audit.md").read_bytes()))
    assert blobs[0] == blobs[1]
    doc = json.loads(blobs[0][0])
    assert doc["schema_version"] == 1 and doc["input"]["sha256"] and doc["model"]["urdf_sha256"]
    assert str(tmp_path) not in blobs[0][0].decode()
    assert dumps(doc) == blobs[0][0].decode()  # canonical: re-dumping changes nothing


def _cut(tmp_path: Path, frac: float) -> Path:
    src = ROOT / "fixtures" / "ee_hand_dsec_t000.bag"  # its contact runs from 1.03 s to the end (1.33 s)
    _need(src)
    dst = tmp_path / f"cut_{frac}.bag"
    data = src.read_bytes()
    dst.write_bytes(data[: int(len(data) * frac)])
    return dst


def test_cut_inside_contact_is_inconclusive(tmp_path: Path) -> None:
    analysis = analyze_recording(_cut(tmp_path, 0.82), AnalyzeOptions(counterfactual=False))
    assert analysis.run_table.header["health"]["truncated"]
    doc = canonical(audit_analysis(analysis))
    assert doc["input"]["truncated"] is True
    assert doc["overall"]["verdict"] == "INCONCLUSIVE"
    (ev,) = doc["events"]
    assert any("recording damaged" in r for r in ev["reasons"])


def test_cut_before_contact_is_inconclusive_not_pass(tmp_path: Path) -> None:
    # The cut lost the contact (1.03 s on): what follows a cut is lost data, so no PASS
    # (issue 12: a damaged copy of a FAIL recording used to audit PASS this way).
    analysis = analyze_recording(_cut(tmp_path, 0.6), AnalyzeOptions(counterfactual=False))
    doc = canonical(audit_analysis(analysis))
    assert doc["events"] == [] and doc["overall"]["verdict"] == "INCONCLUSIVE"
    assert doc["input"]["data_loss"] is True and "cut short" in doc["input"]["lost"][0]["what"]
    assert any("no contact" in n for n in doc["overall"]["notes"])
    assert any("cannot PASS" in n for n in doc["overall"]["notes"])


def test_cli_fail_on_violation_and_force(tmp_path: Path) -> None:
    _need(FOOT)
    app = _app()
    out = tmp_path / "audit"
    args = ["audit", str(FOOT), "--out", str(out), "--no-counterfactual"]
    res = runner.invoke(app, args)
    assert res.exit_code == 0, res.output
    doc = json.loads((out / "audit.json").read_text())
    assert doc["overall"]["verdict"] == "FAIL"
    assert doc["command"].startswith("dsec-replay audit ")
    assert (out / "audit.md").read_text().startswith("# dsec-replay audit")
    res = runner.invoke(app, args)
    assert res.exit_code == 2  # exists without --force
    res = runner.invoke(app, [*args, "--force", "--fail-on-violation"])
    assert res.exit_code == 4, res.output


def test_counterfactual_audit_is_reproducible(hand: tuple[Analysis, dict[str, Any]]) -> None:
    _, doc = hand
    again = analyze_recording(HAND, AnalyzeOptions(counterfactual=True))
    assert dumps(audit_analysis(again, AuditOptions(command="t"))) == dumps(doc)
    assert doc["counterfactual_sources"] == ["bec", "dsec", "fi"]


def test_bad_body_region_is_usage_error(tmp_path: Path) -> None:
    _need(FOOT)
    app = _app()
    for spec in ("elbowz", "nosuchpart=hand"):
        res = runner.invoke(app, ["audit", str(FOOT), "--out", str(tmp_path / "a"), "--no-counterfactual",
                                  "--body-region", spec])  # fmt: skip
        assert res.exit_code == 2, res.output
        assert not (tmp_path / "a" / "audit.json").exists()

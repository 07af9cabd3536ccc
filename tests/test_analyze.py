"""`dsec-replay analyze` on the bundled fixtures: files, row-by-row physics identities, ordering."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from dsec_replay.model.robot import RobotModel
from dsec_replay.physics.body_model import load_body_model
from dsec_replay.recompute import bec_damping_column
from dsec_replay_cli.app import app

ROOT = Path(__file__).resolve().parents[1]
FIXTURE = ROOT / "fixtures" / "ee_hand_dsec_t000.bag"
SHARED = ROOT.parent / "shared" / "data"
runner = CliRunner()


@pytest.fixture(scope="module")
def analysis_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    if not FIXTURE.exists():
        pytest.skip("fixtures missing: run `make fixtures`")
    out = tmp_path_factory.mktemp("analyze") / "ee_hand"
    res = runner.invoke(app, ["analyze", str(FIXTURE), "--out", str(out)])
    assert res.exit_code == 0, res.output
    return out


def test_writes_every_file(analysis_dir: Path) -> None:
    for name in ("pairs.parquet", "robot.parquet", "metrics.json", "report.md", "report.html", "timeline.rrd", "figures/force.png",
                 "figures/energy.png", "audit.json", "audit.md", "figures/ee_path.png", "figures/internal_states.png"):  # fmt: skip
        assert (analysis_dir / name).is_file(), name
    m = json.loads((analysis_dir / "metrics.json").read_text())
    assert m["schema_version"] == 2
    assert m["input"]["format"] == "ros1-bag" and len(m["input"]["sha256"]) == 64
    assert m["model"]["source"] == "recording" and m["tool"]["name"] == "dsec-replay"
    assert set(m["sources"]) == {"recorded", "fi", "bec", "dsec"}
    pairs = pd.read_parquet(analysis_dir / "pairs.parquet")
    need = {"time_ns", "source", "pair", "robot_link", "body_part", "body_region", "px", "py", "pz", "hx", "hy", "hz",
            "rx", "ry", "rz", "distance_m", "v_proj_mps", "m_eff_kg", "energy_j", "energy_bound_j", "d_dsec_nspm",
            "f_imp_n", "danger_index_j", "danger_threshold_j", "m_eff_capped", "p_damp_w", "binding", "monitored",
            "closable", "controller_state"}  # fmt: skip
    assert need <= set(pairs.columns)
    robot = pd.read_parquet(analysis_dir / "robot.parquet")
    assert {"time_ns", "source", "base_x", "base_y", "base_yaw", "q_arm_elbow_joint", "v_arm_elbow_joint",
            "kinetic_energy_j", bec_damping_column(m["config"]["law"]["bec_weighting"]), "wrench_fx_n", "wrench_tz_nm",
            "contact_force_n"} <= set(robot.columns)  # fmt: skip


def test_verdict_first_from_the_audit(analysis_dir: Path) -> None:
    """report.html/md open with the audit's verdict (audit.json written beside, linked) and the
    headline in metrics.json names the audit's worst event and each source's peak on that part."""
    m = json.loads((analysis_dir / "metrics.json").read_text())
    audit = json.loads((analysis_dir / "audit.json").read_text())
    assert m["verdict"]["verdict"] == audit["overall"]["verdict"]
    worst = m["verdict"]["worst"]
    event = next(e for e in audit["events"] if e["id"] == worst["event_id"])
    assert worst["peak_force_n"] == event["force"]["peak_n"] and worst["body_part"] == event["body_part"]
    html = (analysis_dir / "report.html").read_text()
    md = (analysis_dir / "report.md").read_text()
    assert html.index(f'class="badge {audit["overall"]["verdict"]}"') < html.index("<h2>Sources</h2>") < html.index("<h2>Evidence</h2>")
    assert md.splitlines()[4] == f"## Verdict: **{audit['overall']['verdict']}**"
    assert 'href="audit.md"' in html and "(audit.md)" in md
    dsec_peak = max(c["peak_force_n"] for c in m["sources"]["dsec"]["contacts"] if c["body_part"] == worst["body_part"])
    assert f"DSEC-Aware {dsec_peak:.1f} N" in m["verdict"]["sentence"]


def test_pairs_rows_satisfy_the_paper_formulas(analysis_dir: Path) -> None:
    pairs = pd.read_parquet(analysis_dir / "pairs.parquet")
    bounds = json.loads((analysis_dir / "metrics.json").read_text())["config"]["bounds"]
    body = load_body_model()
    total = RobotModel.default().total_mass_kg
    finite = np.isfinite(pairs["m_eff_kg"])
    p = pairs[finite]
    # eq. 9, approaching only
    want_e = 0.5 * p["m_eff_kg"] * np.maximum(p["v_proj_mps"], 0.0) ** 2
    assert np.allclose(p["energy_j"], want_e, rtol=1e-9, atol=1e-12)
    for region_id, grp in p.groupby("body_region"):
        region = body.region(str(region_id))
        b = bounds[str(region_id)]  # the bound derived per region (config.bounds)
        d = np.maximum(grp["distance_m"], 0.0)
        want_b = b["e_max_j"] * (1 - np.exp(-b["decay_per_m"] * d)) + b["e_min_j"]  # eq. 10
        assert np.allclose(grp["energy_bound_j"], want_b, rtol=1e-9)
        # eq. 26 simplified: m_max^2 v_rel^2 / (m_h + m_r), m_r capped at the robot's total mass
        m_r = np.minimum(grp["m_eff_kg"], total)
        m_max = np.maximum(region.m_h_kg, m_r)
        want_di = m_max**2 * np.maximum(grp["v_rel_mps"], 0.0) ** 2 / (region.m_h_kg + m_r)
        assert np.allclose(grp["danger_index_j"], want_di, rtol=1e-6, atol=1e-9)


def test_counterfactual_peaks_keep_the_simulator_ordering(analysis_dir: Path) -> None:
    s = json.loads((analysis_dir / "metrics.json").read_text())["sources"]
    assert s["fi"]["peak_impact_force_n"] > s["bec"]["peak_impact_force_n"] > 0
    assert s["fi"]["peak_impact_force_n"] > s["dsec"]["peak_impact_force_n"] > 0
    # DSEC-Aware's own criterion: a contact at the bound stays within F_QS of the hand (140 N)
    assert s["dsec"]["peak_impact_force_n"] < 140.0
    # the DSEC replay reproduces the simulator's own peak of the recorded run (its run info)
    m = json.loads((analysis_dir / "metrics.json").read_text())
    assert s["dsec"]["peak_impact_force_n"] == pytest.approx(m["run_info"]["summary"]["peak_impact_force_n"], rel=0.05)


def test_errors_and_overwrite_protection(tmp_path: Path) -> None:
    if not FIXTURE.exists():
        pytest.skip("fixtures missing: run `make fixtures`")
    out = tmp_path / "a"
    ok = runner.invoke(app, ["analyze", str(FIXTURE), "--out", str(out), "--no-counterfactual"])
    assert ok.exit_code == 0, ok.output
    assert set(json.loads((out / "metrics.json").read_text())["sources"]) == {"recorded"}
    again = runner.invoke(app, ["analyze", str(FIXTURE), "--out", str(out)])
    assert again.exit_code == 2 and "--force" in again.output
    bad = runner.invoke(app, ["analyze", str(FIXTURE), "--out", str(tmp_path / "b"), "--human", "hand=1,2"])
    assert bad.exit_code == 2
    missing = runner.invoke(app, ["analyze", str(tmp_path / "nope.bag"), "--out", str(tmp_path / "c")])
    assert missing.exit_code == 3 and "Traceback" not in missing.output


@pytest.mark.slow
def test_analyze_and_audit_end_to_end_as_subprocesses(tmp_path: Path) -> None:
    import subprocess
    import sys

    if not FIXTURE.exists():
        pytest.skip("fixtures missing: run `make fixtures`")
    for cmd in (["analyze", str(FIXTURE), "--out", str(tmp_path / "an"), "--no-rerun"],
                ["audit", str(FIXTURE), "--out", str(tmp_path / "au"), "--no-counterfactual", "--fail-on-violation"],
                ["report", str(FIXTURE), "--out", str(tmp_path / "rep"), "--no-counterfactual"]):  # fmt: skip
        proc = subprocess.run([sys.executable, "-m", "dsec_replay_cli", *cmd], capture_output=True, text=True, check=False)
        assert proc.returncode == 0, proc.stderr[-2000:]
    assert (tmp_path / "an" / "metrics.json").is_file()
    audit = json.loads((tmp_path / "au" / "audit.json").read_text())
    # the quick-start hand contact: within the limits where measured, never FAIL (its hand track
    # has an occlusion gap at the contact, so the audit may rightly say INCONCLUSIVE)
    assert audit["overall"]["verdict"] in ("PASS", "INCONCLUSIVE")
    assert (tmp_path / "rep" / "table.tex").is_file() and (tmp_path / "rep" / "report.html").is_file()


@pytest.mark.shared_data
def test_fixed_base_arm_with_a_static_body_part(tmp_path: Path) -> None:
    bag = SHARED / "panda_objecttracking" / "joint_states.bag"
    urdf = SHARED / "robots" / "example-robot-data" / "robots" / "panda_description" / "urdf" / "panda.urdf"
    if not bag.exists() or not urdf.exists():
        pytest.skip("../shared/data not present (public test data lives beside the checkout)")
    out = tmp_path / "panda"
    res = runner.invoke(app, ["analyze", str(bag), "--urdf", str(urdf), "--base", "fixed",
                              "--human", "right_hand=0.5,0.2,0.4", "--out", str(out)])  # fmt: skip
    assert res.exit_code == 0, res.output
    pairs = pd.read_parquet(out / "pairs.parquet")
    assert set(pairs["body_part"]) == {"right_hand"} and set(pairs["body_region"]) == {"hand"}
    assert np.allclose(pairs[["hx", "hy", "hz"]].to_numpy() + 0.05 * pairs[["rx", "ry", "rz"]].to_numpy(),
                       np.tile([0.5, 0.2, 0.4], (len(pairs), 1)), atol=1e-9)  # fmt: skip
    assert (pairs["m_eff_kg"] > 0).all()
    assert json.loads((out / "metrics.json").read_text())["model"]["source"] == "file"


def test_config_file_sets_the_law_parameters(tmp_path: Path) -> None:
    if not FIXTURE.exists():
        pytest.skip("fixtures missing: run `make fixtures`")
    cfg = tmp_path / "cfg.toml"
    cfg.write_text("counterfactual = false\nrerun = false\n[law]\ncontact_force_fraction = 0.7\ne_max_j = 10.0\n")
    out = tmp_path / "out"
    res = runner.invoke(app, ["analyze", str(FIXTURE), "--config", str(cfg), "--out", str(out)])
    assert res.exit_code == 0, res.output
    m = json.loads((out / "metrics.json").read_text())
    assert m["config"]["law"]["contact_force_fraction"] == 0.7 and m["config"]["law"]["e_max_j"] == 10.0
    pairs = pd.read_parquet(out / "pairs.parquet")
    hand = m["config"]["bounds"]["hand"]  # the bound derived for the region from the law (config.bounds)
    region = load_body_model().region("hand")
    assert hand["e_max_j"] == 10.0
    assert hand["e_min_j"] == pytest.approx((0.7 * region.transient_force_limit_n()) ** 2 / (2 * region.k_n_per_m))
    rows = pairs[pairs["body_region"] == "hand"]
    want = 10.0 * (1 - np.exp(-hand["decay_per_m"] * np.maximum(rows["distance_m"], 0))) + hand["e_min_j"]
    assert np.allclose(rows["energy_bound_j"], want, rtol=1e-9)
    bad = tmp_path / "bad.toml"
    bad.write_text("[law]\nno_such_knob = 1\n")
    res = runner.invoke(app, ["analyze", str(FIXTURE), "--config", str(bad), "--out", str(tmp_path / "x")])
    assert res.exit_code == 2 and "no_such_knob" in res.output

"""`dsec-replay report` on the bundled fixtures: discovery, cache, manifest/tags, progress, exit codes."""

from __future__ import annotations

import csv
import json
import re
import shutil
import statistics
import subprocess
import time
from pathlib import Path
from typing import Any

import pytest
import typer
from typer.testing import CliRunner

import dsec_replay.analysis
from dsec_replay.analysis import AnalyzeOptions, analyze_recording
from dsec_replay.batch import OUTPUT_FILES, aggregate, write_tables
from dsec_replay.batch.cache import cache_key, options_config
from dsec_replay.batch.discover import discover
from dsec_replay.batch.runner import RunResult, run_batch
from dsec_replay.physics.params import LawParams
from dsec_replay.render.tables import fmt_number
from dsec_replay_cli import report_cmd
from dsec_replay_cli.app import map_errors

ROOT = Path(__file__).resolve().parents[1]
FIXTURES = ROOT / "fixtures"
runner = CliRunner()


def _app() -> typer.Typer:
    app = typer.Typer()

    @app.callback()
    def _root() -> None:
        """Test root (keeps `report` a sub-command)."""

    report_cmd.register(app)
    for info in app.registered_commands:
        info.callback = map_errors(info.callback)  # type: ignore[arg-type]
    return app


APP = _app()


def _need_fixtures() -> None:
    if not (FIXTURES / "ee_hand_bec_t000.bag").exists():
        pytest.skip("fixtures missing: run `make fixtures`")


@pytest.fixture(scope="module")
def recordings(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A private copy of the bundled fixtures (`make fixtures` may rewrite them meanwhile)."""
    _need_fixtures()
    copy = tmp_path_factory.mktemp("fixtures") / "fixtures"
    shutil.copytree(FIXTURES, copy)
    return copy


@pytest.fixture(scope="module")
def report_dir(recordings: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("report") / "batch"
    res = runner.invoke(APP, ["report", str(recordings), "--out", str(out), "--group-by", "controller",
                              "--no-counterfactual", "--jobs", "2"])  # fmt: skip
    assert res.exit_code == 0, res.output
    return out


def test_discover_finds_every_fixture_once(recordings: Path) -> None:
    found = discover([recordings, recordings / "ee_hand_bec_t000.bag", str(recordings / "*_ros2")])
    names = sorted(p.name for p in found)
    # 8 files (.bag/.mcap) + 4 ROS 2 bag folders, the explicit file and the glob add no duplicate
    assert len(names) == 12
    assert "wall_slide_bec_t000_ros2" in names and "ee_hand_bec_t000.bag" in names
    assert not any(n.endswith(".yaml") for n in names)


def test_table3_equals_independent_per_run_metrics(report_dir: Path, recordings: Path) -> None:
    # Independent: analyze the BEC collision recordings directly and compute the statistics here.
    bec_files = [p for p in sorted(recordings.iterdir()) if "_bec_" in p.name
                 and not p.name.startswith(("guidance", "wall_slide"))]  # fmt: skip
    forces = []
    for p in bec_files:
        m = analyze_recording(p, AnalyzeOptions(counterfactual=False)).metrics
        assert m["run_info"]["controller"] == "bec"
        f = m["sources"]["recorded"]["peak_impact_force_n"]
        if f is not None:
            forces.append(float(f))
    assert len(forces) >= 2
    want_mean, want_std = statistics.mean(forces), statistics.stdev(forces)  # stdev: ddof = 1

    doc = json.loads((report_dir / "table.json").read_text())
    assert doc["schema_version"] == 2 and doc["group_by"] == ["controller"]
    row = next(r for r in doc["table3"]["rows"] if r["task"] == "collision" and r["basis"] == "recorded"
               and r["metric"]["key"] == "peak_impact_force_n")  # fmt: skip
    stat = row["bec"]
    assert stat["n"] == len(forces) and stat["label"] == "BEC"
    assert stat["mean"] == pytest.approx(want_mean, rel=1e-12)
    assert stat["std"] == pytest.approx(want_std, rel=1e-12)
    with (report_dir / "table3.csv").open() as fh:
        rows = [r for r in csv.DictReader(fh) if r["task"] == "collision" and r["metric"] == "peak_impact_force_n"]
    assert len(rows) == 1 and rows[0]["basis"] == "Recorded"
    assert float(rows[0]["BEC mean"]) == pytest.approx(want_mean, rel=1e-12)
    assert float(rows[0]["BEC std"]) == pytest.approx(want_std, rel=1e-12)
    md = (report_dir / "table.md").read_text()
    assert f"{fmt_number(want_mean)} ± {fmt_number(want_std)}" in md


def test_outputs_exist_and_tex_is_booktabs(report_dir: Path) -> None:
    for name in OUTPUT_FILES:
        assert (report_dir / name).is_file(), name
    assert len(list((report_dir / "runs").glob("*/metrics.json"))) == 12
    tex = (report_dir / "table.tex").read_text()
    for rule in ("\\toprule", "\\midrule", "\\bottomrule", "\\begin{tabular}", "\\end{tabular}"):
        assert rule in tex
    assert tex.index("\\toprule") < tex.index("\\midrule") < tex.index("\\bottomrule")
    body = "\n".join(line for line in tex.splitlines() if not line.startswith("%"))
    assert body.count("\\begin{") == body.count("\\end{")
    text = re.sub(r"\$[^$]*\$", "", body)  # outside math, every underscore is escaped
    assert re.search(r"(?<!\\)_", text) is None


def test_cache_reused_then_invalidated(
    report_dir: Path, recordings: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    metrics_files = sorted((report_dir / "runs").glob("*/metrics.json"))
    before = {p: p.stat().st_mtime_ns for p in metrics_files}
    calls: list[str] = []
    real = dsec_replay.analysis.analyze_recording

    def counting(path: Path, options: AnalyzeOptions, **kwargs: Any) -> Any:
        calls.append(Path(path).name)
        return real(path, options, **kwargs)

    monkeypatch.setattr(dsec_replay.analysis, "analyze_recording", counting)
    res = runner.invoke(APP, ["report", str(recordings), "--out", str(report_dir), "--group-by", "controller",
                              "--no-counterfactual", "--force"])  # fmt: skip
    assert res.exit_code == 0, res.output
    assert calls == []  # nothing recomputed
    assert {p: p.stat().st_mtime_ns for p in metrics_files} == before
    doc = json.loads((report_dir / "table.json").read_text())
    assert all(r["cached"] for r in doc["runs"])

    # A config change (another energy bound parameter) invalidates the cache of that run.
    one = [recordings / "ee_hand_bec_t000.bag"]
    changed = AnalyzeOptions(counterfactual=False, law=LawParams(e_max_j=20.0))
    [result] = run_batch(one, changed, report_dir)
    assert calls == ["ee_hand_bec_t000.bag"] and not result.cached
    assert result.metrics["config"]["law"]["e_max_j"] == 20.0
    [again] = run_batch(one, changed, report_dir)
    assert again.cached and calls == ["ee_hand_bec_t000.bag"]
    # A changed input (same file name, other bytes) gets a new cache folder and is recomputed.
    single = tmp_path / "one" / "run.bag"
    single.parent.mkdir()
    shutil.copyfile(recordings / "ee_hand_bec_t000.bag", single)
    first = run_batch([single], changed, tmp_path / "out")[0]
    shutil.copyfile(recordings / "ee_hand_dsec_t000.bag", single)
    second = run_batch([single], changed, tmp_path / "out")[0]
    assert not second.cached and second.name != first.name
    assert second.metrics["run_info"]["controller"] == "dsec"
    assert second.sha256 == second.metrics["input"]["sha256"]
    # The key covers the input digest and every config entry, --no-counterfactual included.
    cfg = options_config(AnalyzeOptions(counterfactual=False))
    cfg_cf = options_config(AnalyzeOptions(counterfactual=True))
    assert cache_key("a" * 64, cfg) != cache_key("a" * 64, cfg_cf)
    assert cache_key("a" * 64, cfg) != cache_key("b" * 64, cfg)
    assert cache_key("a" * 64, cfg) == cache_key("a" * 64, json.loads(json.dumps(cfg)))


def test_tampered_cache_is_recomputed_not_a_crash(recordings: Path, tmp_path: Path) -> None:
    """Issue 12 finding 7: a cache edited by hand (``"sources": 5``) used to exit 1."""
    one = [recordings / "ee_hand_bec_t000.bag"]
    options = AnalyzeOptions(counterfactual=False, sensitivity=False)
    [first] = run_batch(one, options, tmp_path)
    [cached] = run_batch(one, options, tmp_path)
    assert cached.cached
    metrics_file = next((tmp_path / "runs").glob("*/metrics.json"))
    doc = json.loads(metrics_file.read_text())
    doc["sources"] = 5
    metrics_file.write_text(json.dumps(doc))
    [again] = run_batch(one, options, tmp_path)
    assert not again.cached and isinstance(again.metrics["sources"], dict)
    assert again.metrics["sources"] == first.metrics["sources"]


def test_manifest_and_tag_keys(report_dir: Path, recordings: Path, tmp_path: Path) -> None:
    manifest = tmp_path / "subjects.csv"
    files = sorted(p.name for p in recordings.iterdir())
    lines = ["file,subject"] + [f"{name},{'S1' if i % 2 else 'S2'}" for i, name in enumerate(files)]
    manifest.write_text("\n".join(lines) + "\n")
    res = runner.invoke(APP, ["report", str(recordings), "--out", str(report_dir), "--group-by", "subject",
                              "--manifest", str(manifest), "--tag", "site=lab_1", "--no-counterfactual", "--force"])  # fmt: skip
    assert res.exit_code == 0, res.output
    doc = json.loads((report_dir / "table.json").read_text())
    assert doc["group_by"] == ["subject", "site"]
    keys = sorted((r["group"]["subject"], r["group"]["site"]) for r in doc["runs"])
    assert keys == [("S1", "lab_1")] * 6 + [("S2", "lab_1")] * 6
    assert {tuple(r["group"].values()) for r in doc["table3"]["rows"]} == {("S1", "lab_1"), ("S2", "lab_1")}
    assert "lab\\_1" in (report_dir / "table.tex").read_text()


def test_config_file_enters_the_cache_key(recordings: Path, tmp_path: Path) -> None:
    cfg = tmp_path / "law.toml"
    cfg.write_text("counterfactual = false\n[law]\ne_max_j = 20.0\n")
    one = str(recordings / "ee_hand_dsec_t000.bag")
    out = tmp_path / "out"
    res = runner.invoke(APP, ["report", one, "--out", str(out), "--config", str(cfg)])
    assert res.exit_code == 0, res.output
    doc = json.loads((out / "table.json").read_text())
    assert doc["config"]["law"]["e_max_j"] == 20.0 and doc["config"]["counterfactual"] is False
    cached = json.loads(next((out / "runs").glob("*/metrics.json")).read_text())
    assert cached["config"]["law"]["e_max_j"] == 20.0
    res = runner.invoke(APP, ["report", one, "--out", str(out), "--no-counterfactual", "--force"])
    assert res.exit_code == 0, res.output
    assert json.loads((out / "table.json").read_text())["runs"][0]["cached"] is False  # default law: recomputed


def test_cli_exit_codes(report_dir: Path, recordings: Path, tmp_path: Path) -> None:
    res = runner.invoke(APP, ["report", str(tmp_path / "missing.bag"), "--out", str(tmp_path / "o")])
    assert res.exit_code == 3 and "no such file" in res.output
    junk = tmp_path / "junk.bag"
    junk.write_bytes(b"not a bag at all")
    res = runner.invoke(APP, ["report", str(junk), "--out", str(tmp_path / "o")])
    assert res.exit_code == 3
    res = runner.invoke(APP, ["report", str(tmp_path / "*.mcap"), "--out", str(tmp_path / "o")])
    assert res.exit_code == 3 and "matches no file" in res.output
    res = runner.invoke(APP, ["report", str(recordings), "--out", str(report_dir), "--no-counterfactual"])
    assert res.exit_code == 2 and "--force" in res.output
    res = runner.invoke(APP, ["report", str(recordings), "--out", str(tmp_path / "o"), "--tag", "novalue"])
    assert res.exit_code == 2


def test_cli_progress_on_non_terminal_stderr(recordings: Path, tmp_path: Path) -> None:
    out = tmp_path / "two"
    files = [str(recordings / "ee_hand_bec_t000.bag"), str(recordings / "ee_hand_dsec_t000.bag")]
    res = runner.invoke(APP, ["report", *files, "--out", str(out), "--no-counterfactual",
                              "--tag", "site=<img src=x onerror=alert(1)>"])  # fmt: skip
    assert res.exit_code == 0, res.output
    err = res.stderr.splitlines()
    assert err[0] == "report: 2 recording(s) found"
    assert re.fullmatch(r"report: 1/2 analyzed \(ee_hand_(bec|dsec)_t000\.bag, \d+ s\)", err[1]), err
    assert re.fullmatch(r"report: 2/2 analyzed \(ee_hand_(bec|dsec)_t000\.bag, \d+ s\)", err[2]), err
    assert "report: writing tables and figure" in err
    assert any(line.startswith("report: time budget: 2 run(s) analyzed in ") for line in err)
    assert "\x1b[" not in res.stderr  # plain lines, no terminal control codes
    for name in OUTPUT_FILES:
        assert (out / name).is_file(), name
    md, tex, page = ((out / n).read_text() for n in ("table.md", "table.tex", "report.html"))
    for text in (md, tex, page):
        assert "Peak impact force (N)" in text and "DSEC-Aware" in text and "Recorded" in text
    assert "<img src=x" not in page and "&lt;img src=x onerror=alert(1)&gt;" in page
    assert r"\<img src=x onerror=alert(1)\>" in md
    doc = json.loads((out / "table.json").read_text())
    [row] = doc["table2"]["rows"]
    assert row["group"]["scenario"] == "ee_hand" and row["cells"]["fi"]["note"] == "no run recorded under FI"
    cached = {r["name"]: r for r in doc["runs"]}
    bec = json.loads((out / cached[next(n for n in cached if "_bec_" in n)]["metrics_json"]).read_text())
    assert row["cells"]["bec"]["mean"] == bec["sources"]["recorded"]["peak_impact_force_n"]
    assert row["cells"]["bec"]["std"] is None  # one trial


CHROMIUM = next((p for p in ("/usr/bin/chromium", shutil.which("chromium") or "") if p and Path(p).exists()), None)


@pytest.mark.skipif(CHROMIUM is None, reason="/usr/bin/chromium is absent (Debian package chromium; .ci/run installs it)")
def test_report_html_renders_in_headless_chromium(tmp_path: Path) -> None:
    assert CHROMIUM is not None
    evil = "<script>alert(1)</script>"
    runs = [RunResult(Path(f"{c}.bag"), c, "0" * 64, False,
                      {"run_info": {"scenario": evil, "controller": c}, "sources": {"recorded": {"peak_impact_force_n": f}}})
            for c, f in (("bec", 10.0), ("dsec", 8.0))]  # fmt: skip
    write_tables(aggregate(runs), tmp_path)
    page = tmp_path / "report.html"
    cmd = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
           "--enable-logging=stderr", "--v=0", f"--user-data-dir={tmp_path / 'profile'}", "--dump-dom",
           page.as_uri()]  # fmt: skip
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=60, check=False)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "Table II: Peak impact force (N)" in proc.stdout
    assert "&lt;script&gt;alert(1)&lt;/script&gt;" in proc.stdout and evil not in proc.stdout
    assert "Uncaught" not in proc.stderr
    assert not re.search(r"CONSOLE\(\d+\)", proc.stderr), proc.stderr[-2000:]


def test_progress_lines_heartbeat_without_a_terminal() -> None:
    import io as _io

    stream = _io.StringIO()
    lines = report_cmd.ProgressLines(stream, quiet_s=0.05)
    lines.discovered(2)
    time.sleep(1.6)
    lines.close()
    text = stream.getvalue().splitlines()
    assert text[0] == "report: 2 recording(s) found"
    assert any(re.fullmatch(r"report: 0/2 analyzed, still analyzing \(\d+ s elapsed\)", t) for t in text), text

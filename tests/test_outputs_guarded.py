"""Inputs are sacred, outputs atomic and exclusive, signals and bad command lines end in one line
(issue 12 findings 3, 5, 6, 7 as regression tests: each reproduced first, then fixed)."""

from __future__ import annotations

import hashlib
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from dsec_replay.outputs import MARKER, check_output, claim_output, staged_folder
from dsec_replay_cli.app import app

ROOT = Path(__file__).resolve().parents[1]
BAG = ROOT / "fixtures" / "ee_hand_dsec_t000.bag"
ROS2 = ROOT / "fixtures" / "elbow_body_dsec_t000_ros2"
runner = CliRunner()
FAST = ["--no-counterfactual", "--no-rerun"]


def _digest(path: Path) -> str:
    h = hashlib.sha256()
    for p in sorted(path.rglob("*")) if path.is_dir() else [path]:
        if p.is_file():
            h.update(p.read_bytes())
    return h.hexdigest()


@pytest.fixture
def work(tmp_path: Path) -> Path:
    if not BAG.exists() or not ROS2.exists():
        pytest.skip("fixtures missing: run `make fixtures`")
    shutil.copytree(ROS2, tmp_path / "X_ros2")
    (tmp_path / "dir").mkdir()
    shutil.copy(BAG, tmp_path / "dir" / "run.bag")
    (tmp_path / "outfile.txt").write_text("keep\n")
    return tmp_path


@pytest.mark.parametrize(("args", "needle"), [
    (["X_ros2", "--out", "X_ros2"], "is the input"),
    (["dir/run.bag", "--out", "dir"], "contains the input"),
    (["dir/run.bag", "--out", "dir/run.bag/x"], "is inside the input"),
    (["dir/run.bag", "--out", "."], "contains the input"),
    (["dir/run.bag", "--out", "outfile.txt"], "is an existing file"),
    (["dir/run.bag", "--out", "outfile.txt/x"], "is a file, not a folder"),
])  # fmt: skip
def test_force_never_touches_an_input(work: Path, args: list[str], needle: str, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(work)
    before = {p: _digest(work / p) for p in ("X_ros2", "dir", "outfile.txt")}
    res = runner.invoke(app, ["analyze", *args, "--force", *FAST])
    assert res.exit_code == 2, res.output
    assert needle in res.output and "Traceback" not in res.output
    assert {p: _digest(work / p) for p in before} == before
    assert sorted(os.listdir(work)) == ["X_ros2", "dir", "outfile.txt"]  # no staging, no lock left


def test_force_replaces_only_our_own_folders(work: Path) -> None:
    other = work / "other"
    other.mkdir()
    (other / "a").write_text("user data\n")
    res = runner.invoke(app, ["analyze", str(work / "dir" / "run.bag"), "--out", str(other), "--force", *FAST])
    assert res.exit_code == 2 and "not written by dsec-replay" in res.output
    assert (other / "a").read_text() == "user data\n"
    ours = work / "ours"
    res = runner.invoke(app, ["analyze", str(work / "dir" / "run.bag"), "--out", str(ours), *FAST])
    assert res.exit_code == 0, res.output
    assert (ours / MARKER).is_file()
    res = runner.invoke(app, ["analyze", str(work / "dir" / "run.bag"), "--out", str(ours), *FAST])
    assert res.exit_code == 2 and "use --force" in res.output  # exists, no --force
    res = runner.invoke(app, ["analyze", str(work / "dir" / "run.bag"), "--out", str(ours), "--force", *FAST])
    assert res.exit_code == 0, res.output


def test_second_concurrent_writer_refused(tmp_path: Path) -> None:
    holder = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
    try:
        (tmp_path / ".out.lock").write_text(f"{holder.pid}\n")
        with pytest.raises(Exception, match=f"pid {holder.pid}"), claim_output(tmp_path / "out", []):
            pass
    finally:
        holder.kill()
        holder.wait()
    with claim_output(tmp_path / "out", []):  # the holder is gone: a stale lock is taken over
        assert (tmp_path / ".out.lock").read_text().strip() == str(os.getpid())
    assert not (tmp_path / ".out.lock").exists()


def test_staging_removed_and_previous_intact_on_error(tmp_path: Path) -> None:
    out = tmp_path / "out"
    with staged_folder(out) as stage:
        (stage / "v").write_text("1")
    with pytest.raises(KeyboardInterrupt), staged_folder(out, force=True) as stage:
        (stage / "v").write_text("2")
        raise KeyboardInterrupt
    assert (out / "v").read_text() == "1" and sorted(os.listdir(tmp_path)) == ["out"]
    check_output(out, [], force=True)  # ours: may be replaced


@pytest.mark.parametrize(("sig", "code"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_signal_mid_run_one_line_previous_intact(work: Path, sig: signal.Signals, code: int) -> None:
    exe = [sys.executable, "-m", "dsec_replay_cli", "analyze", str(work / "dir" / "run.bag"), "--out", str(work / "good")]
    assert subprocess.run([*exe, *FAST], capture_output=True, check=False).returncode == 0
    before = _digest(work / "good")
    # at the start, and mid-run: as soon as the run says its first step is done (a fixed delay
    # let a fast machine finish the run before the signal came)
    for after in ("analyzing", "load done"):
        proc = subprocess.Popen([*exe, "--force", "--no-rerun"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        assert proc.stderr is not None
        seen = ""
        while after not in seen:  # our code runs (a signal during interpreter start-up is Python's)
            line = proc.stderr.readline()
            assert line, f"the run ended before {after!r}: {seen}"
            seen += line
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=120)
        err = seen + err
        assert proc.returncode == code, err
        assert "Traceback" not in err
        assert err.strip().splitlines()[-1].startswith(("dsec-replay: interrupted", "dsec-replay: terminated"))
        assert _digest(work / "good") == before
        assert sorted(p for p in os.listdir(work) if p.startswith(".")) == []  # no staging, no lock


def test_usage_errors_are_one_line() -> None:
    for args in (["simulate", "ee_hand", "--seed", "-1"], ["simulate", "ee_hand", "--trials", "99999999999999999999"],
                 ["analyze", "--bogus"]):  # fmt: skip
        proc = subprocess.run([sys.executable, "-m", "dsec_replay_cli", *args], capture_output=True, text=True, check=False)
        assert proc.returncode == 2, proc.stderr
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("dsec-replay: error:"), proc.stderr


# 0.5 s: below any machine's analyze of the file (2 s was not, on a fast one)
@pytest.mark.parametrize(("env", "needle"), [({"DSEC_REPLAY_MAX_SECONDS": "0.5"}, "wall-clock budget of 0.5 s")])
def test_wall_clock_guard(work: Path, env: dict[str, str], needle: str) -> None:
    """Issue 12 deliver 2: a command past its budget ends in one line, exit 3, nothing half-written."""
    cmd = [sys.executable, "-m", "dsec_replay_cli", "analyze", str(work / "dir" / "run.bag"), "--out", str(work / "g")]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300, check=False, env={**os.environ, **env})
    assert proc.returncode == 3, proc.stderr[-2000:]
    assert "Traceback" not in proc.stderr and proc.stderr.strip().splitlines()[-1].startswith("dsec-replay: error: ")
    assert needle in proc.stderr
    assert not (work / "g").exists() and not [p for p in os.listdir(work) if p.startswith(".")]


def test_budget_derived_from_the_input_size(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from dsec_replay import guard

    monkeypatch.delenv("DSEC_REPLAY_MAX_SECONDS", raising=False)
    f = tmp_path / "x.bag"
    f.write_bytes(b"\0" * 3_000_000)
    b = guard.budget_for(["analyze", str(f), "--out", str(tmp_path / "nope")])
    assert b.input_mb == pytest.approx(3.0)
    assert b.seconds == pytest.approx(guard.BASE_SECONDS + 3.0 * guard.SECONDS_PER_MB)
    monkeypatch.setenv("DSEC_REPLAY_MAX_SECONDS", "0")
    assert guard.budget_for([str(f)]).seconds is None


CONFIGS = [  # issue 12 findings 7-9: each used to exit 1, run anyway, or write invalid JSON
    "law = 5", "humans = 3", "controllers = 5", '[humans]\nright_hand = "abc"', "[humans]\nright_hand = [1.0]",
    '[law]\ne_max_j = "abc"', "[law]\nregion_overrides = 5", "[law.region_overrides]\nhand = 3",
    "[law.region_overrides.hand]\ne_max_j = 20.0", 'counterfactual = "no"', "[law]\nbec_bound_j = inf",
    "[law]\nv_eps_mps = nan", 'base = "wobbly"', 'controllers = [",,,"]', "strict = 1",
]


@pytest.mark.parametrize("text", CONFIGS)
def test_wrong_config_values_are_one_line_exit_2(text: str, tmp_path: Path) -> None:
    if not BAG.exists():
        pytest.skip("fixtures missing: run `make fixtures`")
    cfg = tmp_path / "c.toml"
    cfg.write_text(text + "\n")
    res = runner.invoke(app, ["analyze", str(BAG), "--out", str(tmp_path / "o"), "--config", str(cfg), *FAST])
    assert res.exit_code == 2, (text, res.output)
    errors = [ln for ln in res.output.splitlines() if ln.startswith("dsec-replay: error:")]
    assert len(errors) == 1 and len(errors[0]) < 400, res.output  # one short line (no 10 KB array)
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize(("args", "needle"), [
    (["analyze", "{bag}", "--human", "right_hand=-1e308,0,1"], "coordinates must be finite"),
    (["analyze", "{bag}", "--human", "wobble=1,0,1"], "--human wobble"),
    (["analyze", "{bag}", "--controllers", ",,,"], "--controllers"),
    (["inspect", "{bag}", "--msg-path", "/nonexistent"], "--msg-path /nonexistent"),
])  # fmt: skip
def test_bad_command_lines_exit_2_in_one_line(args: list[str], needle: str, tmp_path: Path) -> None:
    if not BAG.exists():
        pytest.skip("fixtures missing: run `make fixtures`")
    argv = [a.replace("{bag}", str(BAG)) for a in args]
    if argv[0] == "analyze":
        argv += ["--out", str(tmp_path / "o"), *FAST]
    proc = subprocess.run([sys.executable, "-m", "dsec_replay_cli", *argv], capture_output=True, text=True,
                          timeout=120, check=False)  # fmt: skip
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert lines[-1].startswith("dsec-replay: error:") and needle in lines[-1]
    assert "Warning" not in proc.stderr and "Traceback" not in proc.stderr

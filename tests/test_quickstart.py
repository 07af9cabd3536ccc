"""The README's two quick-start commands, checked in a fresh clone.

The test command is the one CI runs (`.ci/run` on a clean clone); running it again from inside
the suite would recurse, so here the clone runs the *main job* command for real (a fresh venv,
installed from PyPI) and the test command is checked to be the one `.ci/run` calls.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _quick_start_commands() -> list[str]:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    section = re.search(r"^## Quick start\n(.*?)(?=^## )", text, flags=re.MULTILINE | re.DOTALL)
    assert section is not None, "README needs a '## Quick start' section"
    blocks = re.findall(r"^```[a-z]*\n(.*?)^```", section.group(1), flags=re.MULTILINE | re.DOTALL)
    return [b.strip() for b in blocks]


def test_readme_has_exactly_two_single_line_commands() -> None:
    cmds = _quick_start_commands()
    assert len(cmds) == 2, cmds
    assert all("\n" not in c for c in cmds), cmds


def test_ci_runs_exactly_the_readme_test_command() -> None:
    test_cmd = _quick_start_commands()[1]
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8")
    lines = [ln.strip() for ln in ci.splitlines() if ln.strip() and not ln.strip().startswith("#")]
    assert lines[-1] == test_cmd
    assert os.access(ROOT / ".ci" / "run", os.X_OK)


@pytest.mark.slow
def test_main_job_runs_in_a_fresh_clone(tmp_path: Path) -> None:
    if shutil.which("git") is None or shutil.which("make") is None:
        pytest.skip("git and make are needed to clone and run the quick start")
    if not (ROOT / ".git").exists():
        pytest.skip("not a git checkout: nothing to clone")
    clone = tmp_path / "clone"
    subprocess.run(["git", "clone", "--quiet", str(ROOT), str(clone)], check=True)
    if not (clone / "README.md").exists():
        pytest.skip("HEAD has no README yet (uncommitted work): nothing to check in a clone")
    demo_cmd = _quick_start_commands()[0]
    env = {k: v for k, v in os.environ.items() if k not in ("VIRTUAL_ENV", "PYTHONPATH")}
    proc = subprocess.run(
        demo_cmd, shell=True, cwd=clone, env=env, capture_output=True, text=True, timeout=1200, check=False
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert "dsec-replay analyze" in proc.stdout
    if "NUMBA_CACHE_DIR" not in env:  # a fresh clone compiles its kernels, and says so first
        from dsec_replay.compile_once import FIRST_RUN_NOTE

        assert FIRST_RUN_NOTE in proc.stdout + proc.stderr
    out = clone / "reports" / "ee_hand_dsec_t000"
    for name in ("pairs.parquet", "robot.parquet", "metrics.json", "report.md", "figures/force.png", "audit.md"):
        assert (out / name).is_file(), name
    # the test command resolves to pytest in the clone's own venv
    dry = subprocess.run(["make", "-n", "test"], cwd=clone, capture_output=True, text=True, check=True)
    assert "pytest" in dry.stdout

"""The Typer application: version, help, the demo command, error mapping."""

from __future__ import annotations

import re
import subprocess
import sys

import pytest
from typer.testing import CliRunner

from dsec_replay import __version__
from dsec_replay_cli.app import app

runner = CliRunner()


def test_version() -> None:
    res = runner.invoke(app, ["--version"])
    assert res.exit_code == 0
    assert res.output.strip() == f"dsec-replay {__version__}"


def test_help_lists_commands() -> None:
    res = runner.invoke(app, ["--help"])
    assert res.exit_code == 0
    for cmd in ("demo", "inspect"):
        assert cmd in res.output


def test_demo_table() -> None:
    res = runner.invoke(app, ["demo", "--every", "1.0"])
    assert res.exit_code == 0, res.output
    # 6 s run printed every 1 s: rows for t = 0 ... 6
    rows = re.findall(r"^│\s+(\d\.\d\d) │", res.output, flags=re.MULTILINE)
    assert rows == [f"{t:.2f}" for t in range(7)]
    peak = re.search(r"peak predicted impact force ([\d.]+) N", res.output)
    assert peak is not None and float(peak.group(1)) > 0.0


def test_bad_option_value_is_one_line_exit_2() -> None:
    res = runner.invoke(app, ["demo", "--every", "-1"])
    assert res.exit_code == 2
    assert "dsec-replay: error: --every must be > 0 s" in res.output
    assert "Traceback" not in res.output


def test_console_script_maps_errors() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "dsec_replay_cli", "demo", "--trigger", "sometimes"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0
    assert proc.stderr.startswith("dsec-replay: error:")


@pytest.mark.parametrize("args", [["no-such-command"], ["demo", "--no-such-option"]])
def test_usage_errors_exit_2(args: list[str]) -> None:
    res = runner.invoke(app, args)
    assert res.exit_code == 2

"""The damaged-input corpus (tests/corpus.py) through the readers, the run table and the CLI.

Every case: either success whose losses are all said (health / warnings), or one
:class:`~dsec_replay.errors.DsecReplayError` line with exit code 2 or 3; never another exception,
a hang or memory beyond a fixed bound. A subset runs the real CLI in a subprocess (timeout,
address-space limit) and checks that an audit of a damaged copy is never PASS where the intact
file is FAIL. More seeds: ``DSEC_CORPUS_SEEDS=1,2,3 pytest tests/test_corpus.py``.
"""

from __future__ import annotations

import json
import os
import resource
import signal
import subprocess
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from dsec_replay.errors import DsecReplayError
from dsec_replay.io.inspect import inspect_paths
from dsec_replay.loading import load_run
from dsec_replay.options import AnalyzeOptions
from tests.corpus import FIXTURES, Case, cases

SEEDS = [int(s) for s in os.environ.get("DSEC_CORPUS_SEEDS", "0").split(",") if s.strip()]
CASES = [(seed, c) for seed in SEEDS for c in cases(seed)]
TIMEOUT_S = 30  # one in-process case
CLI_TIMEOUT_S = 90
MEMORY_BOUND = 3 << 30  # bytes of address space over the test process's (in-process) / for the CLI
DURATION_SLACK_S = 1.0
#: The intact platform_foot_bec audit FAILs on the right foot hit 1.488 s into the run: data of
#: the foot, the joints and the base within this window of it must not go missing silently
#: (the in-process stand-in for "a damaged copy never audits PASS"; the CLI subset runs the audit).
EVENT = {"mcap": (1.488, 0.3, ("right_foot_", "q_", "base_"))}

#: Cases that find a bug not fixed yet: xfail(strict=True) with the reason (none at the moment).
KNOWN: dict[str, str] = {}

pytestmark = pytest.mark.skipif(not all(p.exists() for p in FIXTURES.values()), reason="fixtures missing")


def _ids(items: list[tuple[int, Case]]) -> list[Any]:
    out = []
    for seed, c in items:
        marks = [pytest.mark.xfail(strict=True, reason=KNOWN[c.name])] if c.name in KNOWN else []
        out.append(pytest.param(seed, c, id=f"s{seed}-{c.name}", marks=marks))
    return out


class Hang(Exception):
    pass


@contextmanager
def bounded(seconds: int, extra_bytes: int) -> Iterator[None]:
    """Fail a hang (SIGALRM) and cap the address space at the current size + ``extra_bytes``."""

    def on_alarm(_sig: int, _frame: Any) -> None:
        raise Hang(f"no answer in {seconds} s")

    old = signal.signal(signal.SIGALRM, on_alarm)
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    vm = int(Path("/proc/self/statm").read_text().split()[0]) * resource.getpagesize()
    resource.setrlimit(resource.RLIMIT_AS, (vm + extra_bytes, hard))
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        resource.setrlimit(resource.RLIMIT_AS, (soft, hard))
        signal.signal(signal.SIGALRM, old)


@dataclass(frozen=True)
class Outcome:
    header: dict[str, Any] | None
    span_s: float
    nan_cols: dict[str, int]
    has_inf: bool
    error: DsecReplayError | None
    event_values: int = 0  # finite values of the EVENT columns in its window
    start_ns: int = 0


def _load(path: Path, source: str, start_ns: int | None = None) -> Outcome:
    try:
        run = load_run(path, AnalyzeOptions())
        rt = run.run_table
        rt.joint_positions(run.model.coordinate_names)  # the replay's next step: joints map by name
    except DsecReplayError as err:
        return Outcome(None, 0.0, {}, False, err)
    t = rt.times_s
    num = rt.frame.select_dtypes(include="number")
    vals = num.to_numpy(dtype=np.float64)
    t0 = int(rt.times_ns[0]) if start_ns is None and t.size else (start_ns or 0)
    event = 0
    if source in EVENT:
        at_s, half_s, prefixes = EVENT[source]
        lo, hi = t0 + int((at_s - half_s) * 1e9), t0 + int((at_s + half_s) * 1e9)
        cols = [c for c in num.columns if c.startswith(prefixes)]
        win = num.loc[(num.index >= lo) & (num.index <= hi), cols].to_numpy(dtype=np.float64)
        event = int(np.isfinite(win).sum())
    return Outcome(rt.header, float(t[-1]) if t.size else 0.0, {c: int(n) for c, n in num.isna().sum().items()},
                   bool(np.isinf(vals).any()), None, event, t0)


@cache
def intact(source: str) -> Outcome:
    out = _load(FIXTURES[source], source)
    assert out.error is None and out.header is not None
    return out


def _signalled(h: dict[str, Any], base: dict[str, Any]) -> list[str]:
    """What the damaged run says about itself beyond what the intact one says."""
    health = h.get("health") or {}
    said = [k for k in ("truncated", "recovered") if health.get(k)]
    said += ["lost"] * bool(health.get("lost")) + ["skipped"] * bool(health.get("skipped_chunks"))
    said += [w for w in h.get("warnings", []) if w not in base.get("warnings", [])]
    said += [str(p) for p in (h.get("clock") or {}).get("problems", [])]
    return said


def _check_error(err: BaseException) -> None:
    assert isinstance(err, DsecReplayError)
    assert err.exit_code in (2, 3), (type(err).__name__, err.exit_code, str(err))
    assert "\n" not in str(err) and str(err).strip(), repr(str(err))


def _check_success(case: Case, got: Outcome) -> None:
    base = intact(case.source)
    assert got.header is not None and base.header is not None
    said = _signalled(got.header, base.header)
    assert not got.has_inf, "inf in the run table"
    assert got.span_s <= base.span_s + DURATION_SLACK_S, (got.span_s, base.span_s, said)
    fewer = [
        f"{name}: {s['samples']} < {base.header['streams'][name]['samples']}"
        for name, s in got.header["streams"].items()
        if name in base.header["streams"] and s["samples"] < base.header["streams"][name]["samples"]
    ]
    missing = [n for n in base.header["streams"] if n not in got.header["streams"]]
    assert not (fewer or missing) or said, f"silent loss: {fewer} {missing}"
    gone = [c for c in base.nan_cols if c not in got.nan_cols]  # e.g. a field renamed by a flip
    assert not gone or said, f"columns silently gone: {gone[:5]}"
    more_nan = [c for c, n in got.nan_cols.items() if n > base.nan_cols.get(c, 0) and base.nan_cols.get(c, 0) == 0]
    assert not more_nan or said, f"silent NaN in {more_nan[:5]}"
    if case.source in EVENT and got.event_values < base.event_values:  # the audit must not PASS
        assert (got.header.get("health") or {}).get("lost"), (
            f"data at the FAIL event went missing ({got.event_values} < {base.event_values} values) "
            f"and health.lost is empty: {said}")


@pytest.mark.parametrize(("seed", "case"), _ids(CASES))
def test_damaged_input_in_process(seed: int, case: Case, tmp_path: Path) -> None:
    damaged = case.make(FIXTURES[case.source], tmp_path)
    start_ns = intact(case.source).start_ns  # outside the bounds: cached
    with bounded(TIMEOUT_S, MEMORY_BOUND):
        got = _load(damaged, case.source, start_ns)
        try:
            report = inspect_paths([damaged])
        except DsecReplayError as err:
            _check_error(err)
            report = None
    if got.error is not None:
        _check_error(got.error)
    else:
        _check_success(case, got)
    if report is not None:
        for _path, line in report.failed:
            assert "\n" not in line and line.strip()


# --------------------------------------------------------------------------- the real CLI


def _limit_memory() -> None:  # runs in the child before exec
    resource.setrlimit(resource.RLIMIT_AS, (MEMORY_BOUND, MEMORY_BOUND))


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    return subprocess.run(
        [sys.executable, "-m", "dsec_replay_cli", *args], capture_output=True, text=True, env=env,
        timeout=CLI_TIMEOUT_S, preexec_fn=_limit_memory, check=False,
    )


def _check_cli(res: subprocess.CompletedProcess[str]) -> None:
    assert res.returncode in (0, 2, 3, 4), (res.returncode, res.stderr[-2000:])
    assert "Traceback" not in res.stderr and "Traceback" not in res.stdout, res.stderr[-2000:]
    if res.returncode in (2, 3):
        errors = [ln for ln in res.stderr.splitlines() if ln.strip() and not ln.startswith("dsec-replay ")
                  and "warning:" not in ln]
        assert len(errors) <= 1, res.stderr[-2000:]


@cache
def intact_verdict(source: str, out: Path) -> str:
    res = _cli("audit", str(FIXTURES[source]), "--out", str(out), "--no-counterfactual")
    assert res.returncode == 0, res.stderr
    return str(json.loads((out / "audit.json").read_text())["overall"]["verdict"])


CLI_CASES = [(s, c) for s, c in CASES if c.cli]


@pytest.mark.parametrize(("seed", "case"), _ids(CLI_CASES))
def test_damaged_input_cli(seed: int, case: Case, tmp_path: Path, tmp_path_factory: pytest.TempPathFactory) -> None:
    damaged = case.make(FIXTURES[case.source], tmp_path)
    if case.source != "mcap":  # the audit only where its verdict is worth checking: the FAIL fixture
        _check_cli(_cli("inspect", str(damaged)))
        return
    base = intact_verdict(case.source, tmp_path_factory.getbasetemp() / f"intact-{case.source}")
    res = _cli("audit", str(damaged), "--out", str(tmp_path / "out"), "--no-counterfactual")
    _check_cli(res)
    if res.returncode == 0:
        verdict = json.loads((tmp_path / "out" / "audit.json").read_text())["overall"]["verdict"]
        assert not (base == "FAIL" and verdict == "PASS"), res.stderr


def test_same_seed_same_bytes(tmp_path: Path) -> None:
    """Deterministic by seed: names and bytes (a random flip, a random cut, two re-writes)."""
    assert [c.name for c in cases(0)] == [c.name for c in cases(0)] != [c.name for c in cases(1)]
    picks = [c for c in cases(0) if c.kind in ("flip", "truncate") and c.name[-1].isdigit()][:2]
    picks += [c for c in cases(0) if c.name in ("mcap-dup-some", "bag-reorder-window")]
    assert len(picks) == 4
    for c in picks:
        (tmp_path / "a" / c.name).mkdir(parents=True)
        (tmp_path / "b" / c.name).mkdir(parents=True)
        a = c.make(FIXTURES[c.source], tmp_path / "a" / c.name)
        b = c.make(FIXTURES[c.source], tmp_path / "b" / c.name)
        fa, fb = (sorted(p.rglob("*.*")) if p.is_dir() else [p] for p in (a, b))
        assert [f.read_bytes() for f in fa] == [f.read_bytes() for f in fb], c.name
        if FIXTURES[c.source].is_file():
            assert fa[0].read_bytes() != FIXTURES[c.source].read_bytes(), c.name  # really damaged

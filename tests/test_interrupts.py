"""Interrupts (SIGINT, SIGTERM, the guard's SIGALRM) are raised where the code can unwind.

Regression of the CI hang at stop 11: the guard's alarm landed in the at-fork hook logging
registers, Python dropped the exception there ("Exception ignored"), the logging lock stayed
held, and ``analyze`` waited forever on an import lock (dsec_replay/interrupts.py). The
process-level cases run in a subprocess: they install signal handlers and a hook for the whole
interpreter.
"""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from dsec_replay import interrupts
from dsec_replay.outputs import staged_folder

ROOT = Path(__file__).resolve().parents[1]


def _python(code: str, timeout: float = 60) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=timeout,
                          check=False, env=env)  # fmt: skip


class Boom(BaseException):
    pass


def test_an_interrupt_inside_a_section_is_raised_at_its_end() -> None:
    reached = []
    with pytest.raises(Boom) as caught:
        with interrupts.deferred():
            interrupts.interrupt(Boom("first"))
            with interrupts.deferred():
                interrupts.interrupt(Boom("second"))  # the first one wins
            reached.append("inner end")  # not raised at the inner end: still inside the outer one
            assert interrupts.pending() is not None
        reached.append("never")
    assert reached == ["inner end"] and str(caught.value) == "first"
    assert interrupts.pending() is None
    with pytest.raises(Boom):  # outside any section: at once
        interrupts.interrupt(Boom("now"))


def test_a_section_in_another_thread_defers_nothing() -> None:
    """Only the main thread runs handlers: a section elsewhere must not hold them back."""
    seen: list[BaseException] = []

    def worker() -> None:
        with interrupts.deferred():
            try:
                interrupts.interrupt(Boom("here"))
            except Boom as exc:
                seen.append(exc)

    t = threading.Thread(target=worker)
    t.start()
    t.join()
    assert len(seen) == 1 and interrupts.pending() is None


def _previous_result(tmp_path: Path) -> Path:
    out = tmp_path / "out"
    out.mkdir()
    (out / "v").write_text("old")
    return out


def _replace_with(monkeypatch: pytest.MonkeyPatch, at: int, action: Callable[[], None]) -> list[object]:
    """``os.replace`` running ``action`` at its ``at``-th call, before that rename (which an
    exception from ``action`` prevents); returns the targets of the calls."""
    real_replace = os.replace
    calls: list[object] = []

    def replace(src: object, dst: object) -> None:
        calls.append(dst)
        if len(calls) == at:
            action()
        real_replace(src, dst)  # type: ignore[arg-type]

    monkeypatch.setattr(os, "replace", replace)
    return calls


def test_an_interrupt_during_the_swap_lands_after_it(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Ctrl-C between "previous result moved aside" and "new result moved in" would lose both
    names: the interrupt is kept until the swap is done, then raised."""
    out = _previous_result(tmp_path)
    # a handler running right at the first rename, as Python may run it
    calls = _replace_with(monkeypatch, 1, lambda: interrupts.interrupt(KeyboardInterrupt()))
    with pytest.raises(KeyboardInterrupt):
        with staged_folder(out, force=True) as stage:
            (stage / "v").write_text("new")
    monkeypatch.undo()
    assert len(calls) == 2 and (out / "v").read_text() == "new"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]  # no staging, no .out.old


def test_an_interrupt_in_the_forks_hooks_is_raised_after_the_fork() -> None:
    """The signal arrives while the fork runs its hooks (deterministic: a hook raises it). The
    exception must reach the caller (not "Exception ignored"), and the child be stopped."""
    code = """
import multiprocessing, os, signal, sys, time
from dsec_replay import interrupts
from dsec_replay.overlap import Forked
class Boom(BaseException): pass
signal.signal(signal.SIGUSR1, lambda s, f: interrupts.interrupt(Boom()))
os.register_at_fork(after_in_parent=lambda: signal.raise_signal(signal.SIGUSR1))
try:
    job = Forked(lambda: time.sleep(60))
except Boom:
    print("raised", len(multiprocessing.active_children()))
else:
    print("not raised")
    job.cancel()
"""
    proc = _python(code)
    assert proc.stdout.split() == ["raised", "0"], proc.stdout + proc.stderr
    assert "Exception ignored" not in proc.stderr, proc.stderr


def test_an_interrupt_python_dropped_is_raised_again_at_the_next_step() -> None:
    """A handler run inside a destructor: Python prints "Exception ignored" and goes on. The hook
    keeps the interrupt, silently; the next step's safe point raises it."""
    code = """
from dsec_replay import interrupts
from dsec_replay.progress import StepClock
interrupts.install()
class D:
    def __del__(self):
        interrupts.interrupt(KeyboardInterrupt())
d = D()
del d
print("went on")
try:
    StepClock().step("next")
except KeyboardInterrupt:
    print("raised again")
"""
    proc = _python(code)
    assert proc.stdout.split("\n")[:2] == ["went on", "raised again"], proc.stdout + proc.stderr
    assert "Exception ignored" not in proc.stderr, proc.stderr


def test_the_guard_raises_a_dropped_alarm_again_at_its_next_tick() -> None:
    code = """
import sys, time, types
from dsec_replay import guard
guard.TICK_SECONDS = 0.2
guard.install(guard.Budget(0.0, 0.3))
try:
    while True:
        time.sleep(0.01)
except guard.GuardExceeded as exc:  # dropped, as Python drops it in a callback
    sys.unraisablehook(types.SimpleNamespace(exc_type=type(exc), exc_value=exc, exc_traceback=None,
                                             err_msg=None, object=None))
t0 = time.monotonic()
try:
    while time.monotonic() - t0 < 5:
        time.sleep(0.01)
    print("lost")
except guard.GuardExceeded:
    print(f"again {time.monotonic() - t0:.2f}")
"""
    proc = _python(code)
    word, after = proc.stdout.split()
    # (at the guard's next ticks, not after the loop's 5 s: loose for two test workers on 2 CPUs)
    assert word == "again" and float(after) < 2.5, proc.stdout + proc.stderr
    assert "Exception ignored" not in proc.stderr, proc.stderr


def test_a_command_that_does_not_unwind_is_stopped(tmp_path: Path) -> None:
    """Past its budget by STOP_SECONDS, a command that took the alarm for its own error (or hangs)
    is ended: children killed, its staging folders removed, one line, exit 3."""
    code = f"""
import time
from pathlib import Path
from dsec_replay import guard, outputs
from dsec_replay.overlap import Forked
guard.TICK_SECONDS, guard.STOP_SECONDS = 0.1, 0.5
child = Forked(lambda: time.sleep(60))
print(child._proc.pid, flush=True)
cm = outputs.staged_folder(Path({str(tmp_path / "out")!r}))
stage = cm.__enter__()
guard.install(guard.Budget(1.0, 0.2))
while True:
    try:
        time.sleep(0.01)
    except guard.GuardExceeded:
        pass  # swallowed: the command goes on
"""
    t0 = time.monotonic()
    proc = _python(code, timeout=30)
    assert time.monotonic() - t0 < 20
    assert proc.returncode == 3, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("dsec-replay: error: the command ran past its wall-clock budget")
    assert "did not stop within 0.5 s of it, stopped now" in lines[0]
    assert list(tmp_path.iterdir()) == []  # the staging folder removed
    stat = Path(f"/proc/{proc.stdout.split()[0]}/stat")
    for _ in range(50):  # killed: gone, or a zombie until init reaps it
        if not stat.exists() or stat.read_text().rsplit(")", 1)[1].split()[0] == "Z":
            break
        time.sleep(0.1)
    else:
        pytest.fail("the forked child outlived the stopped command")


def test_a_command_stuck_in_native_code_is_stopped(tmp_path: Path) -> None:
    """The main thread deadlocked inside C (no bytecode runs, so no handler): the guard's watchdog
    thread still ends the command, its staging folder removed, one line, exit 3."""
    code = f"""
import ctypes
from pathlib import Path
from dsec_replay import guard, outputs
guard.TICK_SECONDS, guard.STOP_SECONDS = 0.1, 0.5
libc = ctypes.CDLL(None)
mutex = ctypes.create_string_buffer(64)  # PTHREAD_MUTEX_INITIALIZER is all zeros on glibc
libc.pthread_mutex_lock(mutex)
outputs.staged_folder(Path({str(tmp_path / "out")!r})).__enter__()
guard.install(guard.Budget(1.0, 0.2))
libc.pthread_mutex_lock(mutex)  # a self-deadlock in C
"""
    proc = _python(code, timeout=30)
    assert proc.returncode == 3, proc.stderr
    assert proc.stderr.strip().splitlines() == [proc.stderr.strip()]
    assert "did not stop within 0.5 s of it, stopped now" in proc.stderr
    assert list(tmp_path.iterdir()) == []


def test_a_swap_cut_between_its_renames_gets_the_previous_result_back(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The watchdog's last resort during the output swap (between "previous moved aside" and "new
    moved in"): the previous result is put back under its name, nothing else is left."""
    from dsec_replay import outputs

    def stopped_here() -> None:  # the new result's rename: the process is stopped right here
        outputs.remove_live()
        raise SystemExit(3)

    out = _previous_result(tmp_path)
    _replace_with(monkeypatch, 2, stopped_here)
    with pytest.raises(SystemExit):
        with staged_folder(out, force=True) as stage:
            (stage / "v").write_text("new")
    monkeypatch.undo()
    assert (out / "v").read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_an_interrupted_batch_drops_its_queue() -> None:
    """Ctrl-C (or the guard) during `report --jobs N`: the queued runs are dropped and the running
    ones stopped, not all of them analyzed first (the pool's shutdown used to wait for the queue)."""
    import multiprocessing

    from dsec_replay.batch.runner import executor_for

    others = set(multiprocessing.active_children())  # children of earlier tests in this process
    t0 = time.monotonic()
    with pytest.raises(KeyboardInterrupt):
        with executor_for("local", 2, None) as pool:
            futures = [pool.submit(time.sleep, 2.0) for _ in range(8)]
            time.sleep(0.3)
            raise KeyboardInterrupt
    assert time.monotonic() - t0 < 6.0  # not 8 x 2 s / 2 workers (loose for a loaded machine)
    assert not [f for f in futures if f.done() and not f.cancelled() and f.exception() is None]  # none ran to its end
    # the pool's workers gone (killed: on a loaded machine a killed process can take a moment to be
    # reaped, which the assertion waits for, up to 5 s)
    deadline = time.monotonic() + 5.0
    while (alive := [p for p in set(multiprocessing.active_children()) - others if p.is_alive()]) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not alive

"""The process entry point ``dsec-replay``: signals and errors become one line and an exit code.

Kept free of heavy imports: SIGINT/SIGTERM handling is installed before the application (and
the libraries behind it) is imported, so an interrupt at any moment prints one line, never a
traceback. Exit codes: README "Exit codes" and :mod:`dsec_replay.errors`.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
from types import FrameType

from dsec_replay import interrupts
from dsec_replay.errors import EXIT_STDOUT_CLOSED


def _terminate(signum: int, frame: FrameType | None) -> None:
    from dsec_replay.errors import Terminated

    interrupts.interrupt(Terminated())


def _interrupted(signum: int, frame: FrameType | None) -> None:
    interrupts.interrupt(KeyboardInterrupt())


def main() -> None:
    """Run the application; map errors, usage errors and signals to one stderr line + exit code."""
    signal.signal(signal.SIGTERM, _terminate)
    signal.signal(signal.SIGINT, _interrupted)  # also when started in the background
    interrupts.install()
    try:
        from dsec_replay import guard

        budget = guard.budget_for(sys.argv[1:])
        guard.install(budget)
        try:
            from dsec_replay_cli.app import run

            code = run()  # Typer turns a KeyboardInterrupt inside a command into exit code 130
        finally:
            guard.disarm()
    except KeyboardInterrupt:
        code = 130
    except BaseException as exc:
        from dsec_replay import guard
        from dsec_replay.errors import Terminated

        if isinstance(exc, Terminated):
            _ignore_signals()
            sys.stderr.write("dsec-replay: terminated (SIGTERM): previous outputs left intact, staging removed\n")
            _exit_now(143)
        if isinstance(exc, guard.GuardExceeded):
            _ignore_signals()
            sys.stderr.write(f"dsec-replay: error: {exc}\n")
            _exit_now(exc.exit_code)
        raise
    if code in (130, 143):
        _ignore_signals()
    if code == 130:
        sys.stderr.write("dsec-replay: interrupted (SIGINT): previous outputs left intact, staging removed\n")
        _exit_now(130)
    _finish(code)


def _finish(code: int) -> None:
    """Exit with ``code`` once the command has returned: its outputs are written and closed, its
    threads and children joined. The exit handlers and the other threads are run and joined as
    the interpreter would, the streams flushed (Python's and the C library's); then ``os._exit``
    skips the interpreter's teardown of every module and object, which cost 0.3-0.5 s after
    ``analyze`` (its tables freed object by object) and does nothing for the outputs
    (docs/performance.md, "Stop 13"). Under a profiler or a tracer (``python -m cProfile -o``,
    coverage), whose wrapper writes after ``main`` returns, the interpreter exits as usual."""
    if sys.getprofile() is not None or sys.gettrace() is not None:
        sys.exit(code)
    import atexit
    import threading

    shutdown = getattr(threading, "_shutdown", None)  # what the interpreter runs first at its exit
    if shutdown is not None:
        shutdown()  # the threads' exit hooks (executors woken), then every non-daemon thread joined
    atexit._run_exitfuncs()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # a closed pipe (``| head``): as a command that met it (app.run)
            code = code or EXIT_STDOUT_CLOSED
    with contextlib.suppress(Exception):  # what native code wrote through C's stdio
        import ctypes

        ctypes.CDLL(None).fflush(None)
    os._exit(code)


def _ignore_signals() -> None:
    """No second signal may interrupt the exit."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)


def _exit_now(code: int) -> None:
    """Exit with ``code`` after an interrupt. Every ``finally`` (staging, locks) has run by now;
    ``os._exit`` keeps CPython from re-raising the signal at shutdown (it does when the interrupt
    passed through C-level evaluation on its way, and the process would die of SIGINT, not 130),
    and from waiting at exit on a thread the interrupt left waiting. A child still running (the
    unwinding stops the command's own) is killed first: none outlives the command."""
    import multiprocessing

    for child in multiprocessing.active_children():
        child.kill()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)

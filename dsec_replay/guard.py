"""The wall-clock guard of a command, derived from the size of its inputs.

A damaged or hostile input must not make a command hang or eat the machine. The guards are
generous (measured: the quick start needs 12 s and 0.43 GB RSS; a 10 s guidance run with every
replay about 5 min on a loaded 2-core machine) and scale with what the command reads:

* wall clock: ``BASE_SECONDS + SECONDS_PER_MB x input MB``. At the budget SIGALRM raises
  :class:`GuardExceeded`, which unwinds like an interrupt: children stopped, staging removed, one
  line, exit 3. It is raised where the code can unwind, never inside a fork's hooks
  (:mod:`dsec_replay.interrupts`), and it is a ``BaseException`` like ``KeyboardInterrupt``, so no
  ``except Exception`` of the pipeline takes it for a failure of its own (a reader counted it as
  undecodable messages before). After the budget the alarm ticks every ``TICK_SECONDS``: an
  interrupt Python dropped (raised in a destructor or a native callback, "Exception ignored") is
  raised again, and a command still running ``STOP_SECONDS`` past its budget (its unwinding
  stuck, in Python or in native code) is stopped at once by a watchdog thread: children killed,
  its staging folders and lock files removed (an output swap half done is put back), one line,
  exit 3.
``DSEC_REPLAY_MAX_SECONDS`` overrides it (``0``: no guard). Installed by the process entry point
only (never inside a library caller). There is no memory limit: with one (``RLIMIT_DATA``/``AS``)
native libraries such as OpenBLAS abort the process on a failed allocation (exit 1, no cleanup)
instead of raising, so a limit would turn "too big" into a crash; memory is bounded at its causes
instead (bounded decompression, capped reads of declared lengths, bounded trial counts).
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from types import FrameType

from dsec_replay import interrupts
from dsec_replay.errors import EXIT_INPUT

BASE_SECONDS = 1800.0
SECONDS_PER_MB = 120.0
TICK_SECONDS = 1.0  #: after the budget, the alarm's period until the command has ended
STOP_SECONDS = 30.0  #: past the budget by this much, a command still running is stopped at once


class GuardExceeded(BaseException):
    """The command ran past the wall-clock budget derived from its inputs (exit 3; see the
    module docstring for why it is not an ``Exception``)."""

    exit_code = EXIT_INPUT

    def __init__(self, message: str) -> None:
        super().__init__(" ".join(str(message).split()))


@dataclass(frozen=True)
class Budget:
    """What a command may use: seconds of wall clock (None: unguarded)."""

    input_mb: float
    seconds: float | None


def input_size_mb(args: Sequence[str]) -> float:
    """Total size (MB) of the command-line arguments that are existing files or folders."""
    total = 0
    for arg in args:
        p = Path(arg)
        try:
            if p.is_file():
                total += p.stat().st_size
            elif p.is_dir():
                total += sum(f.stat().st_size for f in p.rglob("*") if f.is_file())
        except OSError:
            continue
    return total / 1e6


def _override(name: str) -> float | None:
    raw = os.environ.get(name)
    if raw is None:
        return None
    try:
        return float(raw)
    except ValueError:
        return None


def budget_for(args: Sequence[str]) -> Budget:
    """The budget of a command whose arguments are ``args`` (see the module docstring)."""
    mb = input_size_mb(args)
    seconds = _override("DSEC_REPLAY_MAX_SECONDS")
    seconds = BASE_SECONDS + SECONDS_PER_MB * mb if seconds is None else seconds
    return Budget(mb, seconds if seconds > 0 else None)


def install(budget: Budget) -> None:
    """Arm the wall-clock alarm (see the module docstring); :func:`disarm` stops it."""
    if budget.seconds is None:
        return
    seconds = budget.seconds
    shown = f"{seconds:.1f}".rstrip("0").rstrip(".")  # 2 s, 0.5 s, 1234.6 s
    msg = (f"the command ran past its wall-clock budget of {shown} s (derived from "
           f"{budget.input_mb:.1f} MB of input; DSEC_REPLAY_MAX_SECONDS overrides, 0 disables)")  # fmt: skip
    deadline = time.monotonic() + seconds
    fired = False

    def expired(signum: int, frame: FrameType | None) -> None:
        nonlocal fired
        if not fired:
            fired = True
            interrupts.interrupt(GuardExceeded(msg))
        else:
            interrupts.redeliver()

    def watch(stopped: threading.Event) -> None:
        # a thread, not the handler: Python runs handlers only while the main thread runs bytecode,
        # and a main thread stuck in native code never would
        if not stopped.wait(max(0.0, deadline + STOP_SECONDS - time.monotonic())):
            stop_now(f"{msg}; it did not stop within {STOP_SECONDS:g} s of it, stopped now")

    global _stopped
    interrupts.install()
    from dsec_replay import outputs  # noqa: F401  (imported now: stop_now needs it, from any thread)

    _stopped = threading.Event()
    threading.Thread(target=watch, args=(_stopped,), name="dsec-replay-guard", daemon=True).start()
    signal.signal(signal.SIGALRM, expired)
    signal.setitimer(signal.ITIMER_REAL, seconds, TICK_SECONDS)


_stopped: threading.Event | None = None  #: set by :func:`disarm`: the watchdog thread ends


def disarm() -> None:
    """Stop the alarm and its watchdog (the command has ended: its error, if any, is being reported)."""
    signal.setitimer(signal.ITIMER_REAL, 0)
    if _stopped is not None:
        _stopped.set()


def stop_now(message: str) -> None:
    """End the process at once: children killed, staging folders and lock files removed, one
    line on stderr, exit 3 (the guard's last resort: the command did not unwind)."""
    from dsec_replay.outputs import remove_live

    for child in multiprocessing.active_children():
        child.kill()
    remove_live()
    os.write(2, f"dsec-replay: error: {message}\n".encode())
    os._exit(EXIT_INPUT)

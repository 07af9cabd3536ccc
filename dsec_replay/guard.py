"""The wall-clock guard of a command, derived from the size of its inputs.

A damaged or hostile input must not make a command hang or eat the machine. The guards are
generous (measured: the quick start needs 12 s and 0.43 GB RSS; a 10 s guidance run with every
replay about 5 min on a loaded 2-core machine) and scale with what the command reads:

* wall clock: ``BASE_SECONDS + SECONDS_PER_MB x input MB`` (SIGALRM raises
  :class:`GuardExceeded`, which unwinds like any error: staging removed, exit 3);
``DSEC_REPLAY_MAX_SECONDS`` overrides it (``0``: no guard). Installed by the process entry point
only (never inside a library caller). There is no memory limit: with one (``RLIMIT_DATA``/``AS``)
native libraries such as OpenBLAS abort the process on a failed allocation (exit 1, no cleanup)
instead of raising, so a limit would turn "too big" into a crash; memory is bounded at its causes
instead (bounded decompression, capped reads of declared lengths, bounded trial counts).
"""

from __future__ import annotations

import os
import signal
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from types import FrameType

from dsec_replay.errors import InputError

BASE_SECONDS = 1800.0
SECONDS_PER_MB = 120.0


class GuardExceeded(InputError):
    """The command ran past the wall-clock budget derived from its inputs (exit 3)."""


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
    """Arm the wall-clock alarm."""
    if budget.seconds is not None:

        def expired(signum: int, frame: FrameType | None) -> None:
            msg = (f"the command ran past its wall-clock budget of {budget.seconds:.0f} s (derived from "
                   f"{budget.input_mb:.1f} MB of input; DSEC_REPLAY_MAX_SECONDS overrides, 0 disables)")  # fmt: skip
            raise GuardExceeded(msg)

        signal.signal(signal.SIGALRM, expired)
        signal.setitimer(signal.ITIMER_REAL, budget.seconds)

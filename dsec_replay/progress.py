"""Progress of long steps and the time budget printed at the end of a command.

A :class:`StepClock` times consecutive steps; each finished step is reported to a callback as
one plain line (the CLI writes them to stderr, so they show in a terminal, a CI log or a pipe
alike) and kept for the budget line (:meth:`StepClock.budget`).
"""

from __future__ import annotations

import time
from collections.abc import Callable

from dsec_replay import interrupts

Progress = Callable[[str], None]


class StepClock:
    """Times consecutive steps of one command (``step`` ends the current one)."""

    def __init__(self, progress: Progress | None = None, prefix: str = "") -> None:
        self._progress = progress
        self._prefix = prefix
        self._start = self._last = time.perf_counter()
        self.steps: list[tuple[str, float]] = []

    def step(self, name: str, detail: str = "") -> None:
        """End the current step as ``name`` and report it (a safe point: an interrupt Python
        dropped during the step is raised here, :func:`dsec_replay.interrupts.checkpoint`)."""
        interrupts.checkpoint()
        now = time.perf_counter()
        elapsed = now - self._last
        self._last = now
        self.steps.append((name, elapsed))
        if self._progress is not None:
            extra = f": {detail}" if detail else ""
            self._progress(f"{self._prefix}{name} done in {elapsed:.1f} s{extra}")

    def note(self, text: str) -> None:
        """Report a line without ending a step (e.g. what is about to start)."""
        if self._progress is not None:
            self._progress(f"{self._prefix}{text}")

    @property
    def total_s(self) -> float:
        return time.perf_counter() - self._start

    def budget(self) -> str:
        """``time: load 0.8 s, recompute 1.2 s, ... total 9.9 s``."""
        parts = ", ".join(f"{name} {s:.1f} s" for name, s in self.steps)
        return f"{self._prefix}time: {parts}{', ' if parts else ''}total {self.total_s:.1f} s"

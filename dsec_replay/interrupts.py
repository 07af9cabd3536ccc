"""Asynchronous interrupts raised only where the code can unwind from them.

An interrupt is an exception a signal handler raises: SIGINT (``KeyboardInterrupt``), SIGTERM
(:class:`~dsec_replay.errors.Terminated`) and the wall-clock guard's SIGALRM
(:class:`~dsec_replay.guard.GuardExceeded`). Python runs a handler in the main thread between
any two bytecodes, also inside callbacks whose exceptions it prints and drops ("Exception ignored
in ..."): the at-fork hooks that ``logging`` registers are one. An interrupt raised in the hook
that releases the logging lock after a fork leaves the lock held: the interrupt is lost, and the
next thread that logs (Rerun's import, running in the background) waits forever, holding an
import lock the main thread needs next. That hung ``analyze`` under its guard (CI, stop 11;
reproduced by ``tests/test_interrupts.py``).

:func:`deferred` marks such a section: the process's forks (:mod:`dsec_replay.overlap`, the
figure worker, the batch pool) and the output swap. An interrupt that arrives inside is kept and
raised when the outermost section ends, so it unwinds from a point where every lock is released.
Masking the signals (``pthread_sigmask``) does not do this alone: the mask is the calling
thread's, another thread receives the signal, and Python still runs the handler in the main
thread at its next bytecode.

Where Python drops an interrupt anyway (a handler run inside a destructor or a native library's
callback: numba's object cache is one), :func:`install`'s hook recognizes it and keeps it: it is
raised again at the next safe point (:func:`checkpoint`, between two steps of a command; the end
of a section) or at the guard's next tick (:mod:`dsec_replay.guard`). (One that native code
clears itself, or one dropped after a command's last step, is not seen: the guard's watchdog is
the last resort for the wall clock.)

The handlers call :func:`interrupt` (installed by the process entry point, :mod:`cli.entry`,
and :func:`dsec_replay.guard.install`). Deferral applies to the main thread only (the only thread
that runs handlers); a forked child starts with no section open and nothing pending.
"""

from __future__ import annotations

import os
import sys
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

_depth = 0  #: sections open in the main thread
_pending: BaseException | None = None  #: the first interrupt that arrived inside one
_raised: BaseException | None = None  #: the last interrupt raised (to recognize it when Python drops it)
_dropped: BaseException | None = None  #: an interrupt Python dropped, to raise again


def interrupt(exc: BaseException) -> None:
    """From a signal handler: raise ``exc`` now, or when the current :func:`deferred` section ends."""
    global _pending, _raised
    if _depth > 0:
        if _pending is None:  # the first one wins: a second SIGINT during a fork is the same request
            _pending = exc
        return
    _raised = exc
    raise exc


def redeliver() -> None:
    """From a signal handler or a safe point: raise again an interrupt Python dropped (none: return)."""
    global _dropped
    if _dropped is not None:
        exc, _dropped = _dropped, None
        interrupt(exc)


def checkpoint() -> None:
    """A safe point between two steps of a command: a dropped interrupt is raised here."""
    if _depth == 0:
        redeliver()


def _unraisable(hook: Callable[[Any], object]) -> Callable[[Any], object]:
    def on_unraisable(unraisable: Any) -> object:
        global _dropped
        if _raised is not None and unraisable.exc_value is _raised:  # ours, dropped: keep it, say nothing
            _dropped = _raised
            return None
        return hook(unraisable)

    on_unraisable.__dsec_interrupts__ = True  # type: ignore[attr-defined]
    return on_unraisable


def install() -> None:
    """Recognize the interrupts Python drops ("Exception ignored in ...") so that they are raised
    again (:func:`redeliver`, :func:`checkpoint`); installed by the process entry point."""
    if not getattr(sys.unraisablehook, "__dsec_interrupts__", False):
        sys.unraisablehook = _unraisable(sys.unraisablehook)


def pending() -> BaseException | None:
    """The interrupt kept for the end of the current section (None: none arrived)."""
    return _pending


@contextmanager
def deferred() -> Iterator[None]:
    """A section no interrupt may split (see the module docstring); re-entrant."""
    global _depth, _pending
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    _depth += 1
    try:
        yield
    finally:
        _depth -= 1
        if _depth == 0:
            if _pending is not None:
                exc, _pending = _pending, None
                interrupt(exc)
            redeliver()


def _reset_in_child() -> None:
    global _depth, _pending, _raised, _dropped
    _depth, _pending, _raised, _dropped = 0, None, None, None


os.register_at_fork(after_in_child=_reset_in_child)

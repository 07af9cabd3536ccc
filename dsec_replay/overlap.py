"""A computation in a forked child while the parent goes on (``analyze``'s sensitivity during the replays).

``analyze`` spends most of its time in the counterfactual replays, one core busy with the
simulator; the sensitivity of the recorded headline (six recomputes of the recorded run with
the human moved by the tracking error) needs nothing from them. :class:`Forked` runs such a
function in a ``fork``-ed child (it inherits the run already loaded: nothing is pickled on the
way in; only the small result comes back) and :meth:`Forked.result` waits for it. When no child
can run (a daemonic pool worker, no ``fork`` on the platform, the child died or raised), the
function runs in the parent instead: the result is the same either way, only when it is
computed differs. The child ignores SIGINT/SIGTERM handling of the parent (an interrupt is the
parent's to report) and leaves with ``os._exit``: no ``finally`` of the parent runs in it.
"""

from __future__ import annotations

import contextlib
import importlib
import multiprocessing
import os
import signal
import sys
import threading
import traceback
from collections.abc import Callable
from multiprocessing.connection import Connection
from typing import Any, Generic, TypeVar

from dsec_replay import interrupts

T = TypeVar("T")


def _die_with_parent() -> None:
    """Linux: this child is killed when its parent dies (a pool worker killed by the guard, the
    batch interrupted): no child computes on for nobody."""
    if sys.platform.startswith("linux"):
        import ctypes

        with contextlib.suppress(OSError, AttributeError):
            ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
            parent = multiprocessing.parent_process()
            if parent is not None and os.getppid() != parent.pid:  # the parent died before the call
                os._exit(0)


def _child(fn: Callable[[], Any], conn: Connection) -> None:
    _die_with_parent()
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    signal.signal(signal.SIGALRM, signal.SIG_IGN)  # the parent's wall-clock guard is the parent's
    try:
        conn.send(("ok", fn()))
    except BaseException:  # any failure: the parent computes it itself
        conn.send(("error", traceback.format_exc(limit=3)))
    finally:
        conn.close()
        os._exit(0)


class Forked(Generic[T]):
    """``fn()`` computed in a forked child from now on; :meth:`result` returns its value."""

    def __init__(self, fn: Callable[[], T], *, enabled: bool = True) -> None:
        self._fn = fn
        self._proc: Any = None
        self._conn: Connection | None = None
        self.where = "parent"  #: where the result was computed: "child" or "parent"
        if not enabled or "fork" not in multiprocessing.get_all_start_methods():
            return
        try:
            with interrupts.deferred():  # no interrupt inside the fork's hooks, nor before cancel() sees the child
                try:
                    ctx = multiprocessing.get_context("fork")
                    recv, send = ctx.Pipe(duplex=False)
                    proc = ctx.Process(target=_child, args=(fn, send), daemon=True)
                    proc.start()
                except (AssertionError, OSError, ValueError):  # daemonic parent, no processes: compute later, here
                    return
                send.close()
                self._proc, self._conn = proc, recv
        except BaseException:  # an interrupt kept for the end of the fork: stop the child, then unwind
            self.cancel()
            raise

    @property
    def running(self) -> bool:
        """Whether a child is computing the value (False: it will be computed here, or is done)."""
        return self._conn is not None

    def result(self) -> T:
        """The child's value (waiting for it), else ``fn()`` computed here."""
        if self._conn is not None:
            conn, proc = self._conn, self._proc
            self._conn = self._proc = None
            try:
                status, value = conn.recv()
            except (EOFError, OSError):  # the child died before sending
                status, value = "error", None
            except BaseException:  # interrupted while waiting: the child may block on a full pipe
                proc.kill()
                raise
            finally:
                conn.close()
                proc.join()
            if status == "ok":
                self.where = "child"
                return value  # type: ignore[no-any-return]
        return self._fn()

    def cancel(self) -> None:
        """Stop the child (the parent is unwinding: an error or an interrupt)."""
        if self._proc is not None:
            self._proc.kill()
            self._proc.join()
        if self._conn is not None:
            self._conn.close()
        self._conn = self._proc = None


def import_meanwhile(module: str) -> threading.Thread:
    """Import ``module`` in a daemon thread, for a process about to wait on a child (the wait
    releases the GIL, the import uses it): a later ``import module`` takes the finished module, or
    waits on Python's import lock for the thread to finish it. An import error stays for the
    later import to raise, where the caller handles it."""

    def run() -> None:
        try:
            importlib.import_module(module)
        except Exception:  # the caller's own import reports it
            return

    thread = threading.Thread(target=run, name=f"import {module}", daemon=True)
    thread.start()
    return thread

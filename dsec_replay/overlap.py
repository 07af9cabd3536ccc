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
import gc
import importlib
import multiprocessing
import os
import pickle
import signal
import sys
import threading
import traceback
from collections.abc import Callable, Iterator
from multiprocessing.connection import Connection
from typing import Any, Generic, TypeVar

from dsec_replay import interrupts

T = TypeVar("T")


def usable_cpus() -> int:
    """The CPUs this process may run on (its affinity; the machine's count where there is none)."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # not on Linux
        return os.cpu_count() or 1


def die_with_parent() -> None:
    """Linux: this child is killed when its parent dies (a pool worker killed by the guard, the
    batch interrupted): no child computes on for nobody."""
    if sys.platform.startswith("linux"):
        import ctypes

        with contextlib.suppress(OSError, AttributeError):
            ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
            parent = multiprocessing.parent_process()
            if parent is not None and os.getppid() != parent.pid:  # the parent died before the call
                os._exit(0)


def _child(fn: Callable[[], Any], conn: Connection, nice: int = 0) -> None:
    die_with_parent()
    if nice:
        with contextlib.suppress(OSError):
            os.nice(nice)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    signal.signal(signal.SIGALRM, signal.SIG_IGN)  # the parent's wall-clock guard is the parent's
    try:
        try:
            message = _packed(("ok", fn()))
        except BaseException:  # any failure (the computation, or its pickling): the parent computes it
            message = _packed(("error", traceback.format_exc(limit=3)))
        _write(conn, message)  # a failure once writing began: exit, the parent sees the pipe end
    finally:
        conn.close()
        os._exit(0)


def send_value(conn: Connection, value: Any) -> None:
    """Send ``value`` to :func:`recv_value`: pickled (protocol 5) with its arrays' memory out of
    band, written to the pipe straight from the arrays. ``conn.send`` pickled them into one
    bytes object first and the receiver read that into another before unpickling: two copies
    of a replay's ~60-80 MB tables, and as many fresh pages, per child (docs/performance.md).
    Pickling fails before anything is written."""
    _write(conn, _packed(value))


def _packed(value: Any) -> tuple[bytes, list[memoryview]]:
    buffers: list[pickle.PickleBuffer] = []
    payload = pickle.dumps(value, protocol=5, buffer_callback=buffers.append)
    return payload, [b.raw() for b in buffers]


def _write(conn: Connection, message: tuple[bytes, list[memoryview]]) -> None:
    payload, views = message
    conn.send((payload, [v.nbytes for v in views]))
    fd = conn.fileno()
    for view in views:
        done = 0
        while done < view.nbytes:
            done += os.write(fd, view[done:])


def recv_value(conn: Connection) -> Any:
    """The value :func:`send_value` sent: its arrays read from the pipe into their own (writable)
    memory, then the pickle loaded around them. EOFError when the sender died first."""
    payload, sizes = conn.recv()
    fd = conn.fileno()
    buffers = []
    for size in sizes:
        buf = bytearray(size)
        view, done = memoryview(buf), 0
        while done < size:
            n = os.readv(fd, [view[done:]])
            if n == 0:
                raise EOFError("the child ended while sending its result")
            done += n
        buffers.append(buf)
    return pickle.loads(payload, buffers=buffers)


def start_process(proc: Any) -> None:
    """Start the (fork) process ``proc``: Python's buffered output flushed first (a child whose
    start fails would flush it again), the heap frozen across the fork (:func:`frozen_heap`).
    The caller holds interrupts back around it (:func:`dsec_replay.interrupts.deferred`)."""
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    with frozen_heap():
        proc.start()


@contextlib.contextmanager
def frozen_heap() -> Iterator[None]:
    """Fork inside: the objects alive now are moved out of the collector's reach (``gc.freeze``)
    for the fork and given back after it in this process. The child keeps them frozen: its
    collections never visit (write to) the pages it shares with this process, which they did,
    copying them page by page (Python's documented use of ``gc.freeze``; docs/performance.md)."""
    gc.freeze()
    try:
        yield
    finally:
        gc.unfreeze()


class Forked(Generic[T]):
    """``fn()`` computed in a forked child from now on; :meth:`result` returns its value."""

    def __init__(self, fn: Callable[[], T], *, enabled: bool = True, nice: int = 0) -> None:
        """``nice``: the child's niceness increment (work off the critical path, which then runs
        where a core would idle, e.g. while the last replay ends alone)."""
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
                    proc = ctx.Process(target=_child, args=(fn, send, nice), daemon=True)
                    start_process(proc)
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
                status, value = recv_value(conn)
            except (EOFError, OSError):  # the child died before sending
                status, value = "error", None
            except Exception:  # its value cannot be read back (unpickled): computed here; the child
                proc.kill()  # may block on a full pipe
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

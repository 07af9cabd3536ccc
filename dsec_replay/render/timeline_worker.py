"""The timeline's warm worker: a process that imports rerun while ``analyze`` starts, then writes the timeline.

Rerun's import costs 0.4-0.8 CPU s (its archetype classes are built when it is imported). Imported
where the timeline is written (a child forked at the end of ``analyze``, docs/analyze.md) it sat
at the end of the run, behind the figures and the tables. A :class:`TimelineWorker` is forked
first thing in ``analyze``, before the analysis imports its own libraries, while the second core
has nothing else to do; it imports rerun and waits. The timeline is then recorded as a
:class:`~dsec_replay.render.rerun_tape.Tape` (the same calls, no rerun) in the timeline's child
and played here, which writes the file; the child waits for the answer. When the worker is
gone or fails, the timeline is written the way it was (rerun imported where it is written): the
same file either way.

Linux only (fork); elsewhere, on one CPU or with ``--no-rerun`` no worker is started.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import signal
import sys
import traceback
from multiprocessing.connection import Connection
from typing import Any

from dsec_replay import interrupts
from dsec_replay.overlap import die_with_parent, recv_value, send_value, start_process, usable_cpus


class TimelineWorkerError(RuntimeError):
    """The worker could not write the timeline (gone, or rerun failed there)."""


#: CPUs from which a worker is started (as the timeline's child, :data:`dsec_replay.run_folder.FORK_MIN_CPUS`).
MIN_CPUS = 2



#: The worker's niceness increment: its imports use a core the analysis leaves idle at its start,
#: its writing at the end must not slow the figures and the tables, which end the run.
NICE = 5


def _serve(inbox: Connection, outbox: Connection) -> None:
    die_with_parent()
    with contextlib.suppress(OSError):
        os.nice(NICE)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the command handles Ctrl-C, and stops this process
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    signal.signal(signal.SIGALRM, signal.SIG_IGN)
    failure = None
    try:
        # and what rerun imports on first use (its text columns go through pandas, which imports
        # pyarrow.compute: 0.45 s of the first timeline's calls in a fresh process)
        import pandas  # noqa: F401
        import pyarrow.compute  # noqa: F401
        import rerun as rr  # what this process is for: imported while the analysis starts
    except Exception:
        failure = traceback.format_exc(limit=3)
    try:
        while True:
            try:
                ops = recv_value(inbox)
            except (EOFError, OSError):
                return
            if ops is None:
                return
            if failure is not None:
                outbox.send(("error", failure))
                continue
            try:
                from dsec_replay.render.rerun_tape import play

                play(ops, rr)
            except Exception:
                # and end: the recording this play opened may still be writing its file (the
                # caller writes another, elsewhere); no later job may read a stream left mid-message
                outbox.send(("error", traceback.format_exc(limit=3)))
                return
            outbox.send(("ok", None))
    finally:
        os._exit(0)


class TimelineWorker:
    """One warm worker (see the module docstring); ``enabled=False`` starts none."""

    def __init__(self, *, enabled: bool = True) -> None:
        self._proc: Any = None
        self._to: Connection | None = None
        self._from: Connection | None = None
        if not enabled or not sys.platform.startswith("linux") or usable_cpus() < MIN_CPUS:
            return
        try:
            with interrupts.deferred():  # no interrupt inside the fork's hooks
                ctx = multiprocessing.get_context("fork")
                inbox, to_worker = ctx.Pipe(duplex=False)
                from_worker, outbox = ctx.Pipe(duplex=False)
                proc = ctx.Process(target=_serve, args=(inbox, outbox), daemon=True, name="dsec-replay-timeline")
                start_process(proc)
                inbox.close()
                outbox.close()
                self._proc, self._to, self._from = proc, to_worker, from_worker
        except (AssertionError, OSError, ValueError):  # no processes here: the timeline imports rerun itself
            self.close()
        except BaseException:  # an interrupt kept for the end of the fork: stop the worker, then unwind
            self.close()
            raise

    @property
    def running(self) -> bool:
        """Whether a worker was started (it may have died since: :meth:`play` says so)."""
        return self._to is not None

    def play(self, ops: list[Any]) -> None:
        """Have the worker make the recorded calls ``ops`` (which write the timeline's file); wait
        for it. Raises TimelineWorkerError when it cannot (the caller writes the timeline itself).
        One caller, once: the timeline's forked child (``write_run`` never gives the worker to
        its own fallback: a child that died mid-message would leave the pipes out of step)."""
        if self._to is None or self._from is None:
            raise TimelineWorkerError("no timeline worker")
        try:
            send_value(self._to, ops)
            status, detail = self._from.recv()
        except (EOFError, OSError) as err:
            raise TimelineWorkerError(f"the timeline worker is gone: {err}") from err
        if status != "ok":
            raise TimelineWorkerError(str(detail))

    def close(self) -> None:
        """Stop the worker."""
        proc, self._proc = self._proc, None
        for conn in (self._to, self._from):
            if conn is not None:
                with contextlib.suppress(Exception):
                    conn.close()
        self._to = self._from = None
        if proc is not None:
            with contextlib.suppress(Exception):
                proc.kill()
                proc.join()

    def __enter__(self) -> TimelineWorker:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

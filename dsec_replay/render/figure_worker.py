"""The figures of ``analyze`` drawn in a worker process, off the critical path.

Matplotlib costs seconds per run (its import, then ``savefig`` of four figures with Agg); the
parent meanwhile has the tables, metrics, the audit and the Rerun timeline to write. A
:class:`FigureWorker` is one worker process that imports matplotlib and the renderers as soon as
it starts, so that started at the beginning of ``analyze`` it is ready when the counterfactuals
end; it then draws from a :class:`~dsec_replay.render.figure_data.FigureData` (a few series, not
the analysis) while the parent writes the rest. Without a worker (or when it cannot start) the
figures are drawn in the calling process, the same files either way.

The worker is forked where the platform forks (Linux), else spawned. Forked, it inherits the
modules the parent has already imported (numpy, pandas and the package: ~0.5 CPU s a spawned
worker spends importing them again, measured on the guidance fixture, of its ~2.3 s); it is
started before the analysis starts any thread of its own (the parquet writer, Rerun's import),
as the analysis's own forked children are (:mod:`dsec_replay.overlap`), and draws with Agg only.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import signal
import sys
from concurrent.futures import Future, ProcessPoolExecutor
from pathlib import Path

from dsec_replay import interrupts
from dsec_replay.overlap import die_with_parent, frozen_heap, usable_cpus
from dsec_replay.render.figure_data import FigureData

#: CPUs from which the worker draws the internal-states figure in a forked twin while it draws
#: the other three (:func:`dsec_replay.render.figures.figures`, ``parallel``): the end of
#: ``analyze`` is this drawing while the tables are encoded (docs/performance.md, stop 14).
PARALLEL_MIN_CPUS = 2


def _warm() -> None:
    """Worker initializer: import what drawing needs (the seconds the parent does not wait).

    Ctrl-C reaches the whole process group: the parent handles it (one line, staging removed,
    the worker stopped), the worker ignores it rather than print a traceback of its own.
    """
    die_with_parent()  # killed with the command, whatever ends it (its twin with it in turn)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot

    import dsec_replay.render.figures  # noqa: F401


def _draw(data: FigureData, out: str, parallel: bool | None = None) -> list[tuple[str, str, str]]:
    """Draw the figures; ``parallel`` None: in the worker, with its forked twin where it is forked
    (Linux, as the worker itself) and two CPUs are; False: serially (the caller's process)."""
    from dsec_replay.render.figures import figures

    if parallel is None:
        parallel = sys.platform.startswith("linux") and usable_cpus() >= PARALLEL_MIN_CPUS
    return [(f.name, f.title, f.caption) for f in figures(data, Path(out), parallel=parallel)]


def _ready() -> bool:
    return True


class FigureWorker:
    """One worker process that draws a run's figures (see the module docstring)."""

    def __init__(self) -> None:
        self._pool: ProcessPoolExecutor | None = None
        # fork on Linux only (macOS offers it, but its system frameworks are not fork-safe)
        method = "fork" if sys.platform.startswith("linux") and "fork" in multiprocessing.get_all_start_methods() else "spawn"
        for stream in (sys.stdout, sys.stderr):  # nothing buffered here is written twice by the child
            with contextlib.suppress(Exception):
                stream.flush()
        try:
            with interrupts.deferred():  # the fork (in submit) runs at-fork hooks no interrupt may split
                self._pool = ProcessPoolExecutor(max_workers=1, mp_context=multiprocessing.get_context(method),
                                                 initializer=_warm)  # fmt: skip
                with frozen_heap():  # (dsec_replay/overlap.py)
                    self._pool.submit(_ready)  # start the process (and its imports) now
        except (OSError, RuntimeError, ValueError):  # no processes here: draw in the caller
            self._pool = None
        except BaseException:  # an interrupt kept for the end of the fork: stop the worker, then unwind
            self.close()
            raise

    def draw(self, data: FigureData, out: Path) -> Future[list[tuple[str, str, str]]]:
        """Draw the figures of ``data`` into ``out`` (in the worker if it runs, else now)."""
        if self._pool is not None:
            try:
                return self._pool.submit(_draw, data, str(out))
            except RuntimeError:  # the pool broke (its process died): draw here
                self._pool = None
        done: Future[list[tuple[str, str, str]]] = Future()
        done.set_result(_draw(data, str(out), parallel=False))  # here: no fork of the analysis process
        return done

    def close(self) -> None:
        """Stop the worker (cancels what it has not started)."""
        if self._pool is not None:
            with contextlib.suppress(Exception):
                self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def __enter__(self) -> FigureWorker:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

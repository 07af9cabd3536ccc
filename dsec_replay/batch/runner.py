"""Analyze many recordings: a local process pool or a Dask cluster, the per-run cache, progress.

The analysis (:mod:`dsec_replay.analysis`, Pinocchio and the simulator) is imported inside the
worker only, so importing this module (and ``dsec-replay report --help``) stays light.

Executors: ``local`` (a :class:`~concurrent.futures.ProcessPoolExecutor` of ``jobs`` processes,
or this process for ``jobs = 1``) and ``dask`` (a ``dask.distributed`` cluster at ``scheduler``,
e.g. ``tcp://10.0.0.5:8786``, through ``Client.get_executor()``: the same worker function and the
same cache, so the results are byte-identical to a local run; the recordings' paths must be
readable by the workers, e.g. on shared storage). The per-run results are cached and written
here, never on a worker; a worker reads and writes its recording's column cache itself
(:mod:`dsec_replay.batch.columns`, best effort: a worker that cannot write there re-reads).

Scaling (``bench/bench_batch.py``): the runs are submitted largest recording first (the batch
does not end on a long run started last); a pool worker caps BLAS / OpenMP / numba at
``cores // jobs`` threads (:func:`limit_threads`), a Dask task at one; a worker returns only the
run's ``metrics.json`` content (kilobytes), never its tables.
"""

from __future__ import annotations

import multiprocessing
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Executor, Future, ProcessPoolExecutor, wait
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from dsec_replay import interrupts
from dsec_replay.batch.cache import (
    Job,
    cache_key,
    input_sha256,
    load_cached,
    mesh_dependencies,
    options_config,
    plain_json,
    run_name,
    store,
)
from dsec_replay.errors import DsecReplayError, UsageError

if TYPE_CHECKING:
    from dsec_replay.options import AnalyzeOptions

#: Seconds between two ``running`` events while analyses are in flight (a pool only).
HEARTBEAT_S = 30.0


@dataclass(frozen=True)
class RunResult:
    """One recording's metrics, where they came from and how long they took (s, wall)."""

    path: Path
    name: str
    sha256: str
    cached: bool
    metrics: dict[str, Any]
    seconds: float = 0.0
    #: what the column cache did for a computed run: ``hit``, ``stored``, ``unwritable``, ``""``
    columns: str = ""


@dataclass(frozen=True)
class ProgressEvent:
    """What the runner reports: ``kind`` is ``done`` (one run finished: ``name``, ``seconds``,
    ``cached``, ``columns``: ``hit`` when its run table came from the column cache) or ``running`` (a heartbeat while runs are in flight: ``running`` names them)."""

    kind: str
    done: int
    total: int
    name: str = ""
    seconds: float = 0.0
    cached: bool = False
    running: tuple[str, ...] = ()
    elapsed_s: float = 0.0
    columns: str = ""


ProgressFn = Callable[[ProgressEvent], None]


#: Environment variables that cap the thread pools of BLAS / OpenMP / numba in a pool worker
#: (set before the worker imports the analysis; :func:`limit_threads`).
THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS")
#: How long (s) ``--executor dask`` tries to reach ``--scheduler`` before the usage error.
CONNECT_TIMEOUT_S = 20.0


def limit_threads(threads: int) -> None:
    """Pool-worker initializer: at most ``threads`` threads per numeric library in this process
    (``jobs`` workers with a BLAS pool of every core each would oversubscribe the machine)."""
    import os

    for var in THREAD_VARS:
        os.environ[var] = str(threads)
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover - declared dependency
        return
    threadpool_limits(threads)  # the libraries this process has loaded already (numpy's BLAS)


def worker_threads(workers: int) -> int:
    """Threads per worker so that ``workers`` workers fill the cores available, no more."""
    import os

    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return max(1, cores // max(1, workers))


def analyze_one(
    path: str, options: AnalyzeOptions, columns: str | None = None, sha256: str | None = None,
    threads: int | None = None,
) -> tuple[dict[str, Any], float, str, dict[str, Any]]:  # fmt: skip
    """Worker: the metrics of one recording, the wall time (s) they took, what the column cache
    did (``hit``, ``stored``, ``unwritable`` or ``""`` without one) and the collision meshes the
    run used (:func:`~dsec_replay.batch.cache.mesh_dependencies`). Top-level so a process pool
    or a Dask cluster can pickle it.

    Args:
        columns: the recording's column-cache folder (:mod:`dsec_replay.batch.columns`); None
            reads the recording without a cache.
        sha256: the recording's digest (already computed by the caller).
        threads: cap the numeric libraries' thread pools (a Dask worker; a local pool worker
            is capped by its initializer already).
    """
    from dsec_replay.analysis import analyze_recording
    from dsec_replay.batch.columns import ColumnCache
    from dsec_replay.loading import read_run_table

    start = time.perf_counter()
    cache = ColumnCache(Path(columns), sha256) if columns is not None else None
    try:
        if threads is not None:
            limit_threads(threads)
        analysis = analyze_recording(Path(path), options, read=cache.read if cache is not None else read_run_table)
    except DsecReplayError as err:
        if str(err).startswith(path):
            raise
        raise type(err)(f"{path}: {err}") from err
    result: dict[str, Any] = plain_json(analysis.metrics)
    urdf = None if options.urdf is None else str(options.urdf)
    depends = mesh_dependencies(analysis.model.urdf_text if options.primitives is None else None, urdf)
    return result, time.perf_counter() - start, cache.last if cache is not None else "", depends


def input_size(path: Path) -> int:
    """Bytes of a recording (a folder: all its files): the longest-first order of a batch."""
    try:
        if path.is_dir():
            return sum(p.stat().st_size for p in path.rglob("*") if p.is_file())
        return path.stat().st_size
    except OSError:
        return 0


EXECUTORS = ("local", "dask")


@contextmanager
def executor_for(kind: str, workers: int, scheduler: str | None) -> Iterator[Executor]:
    """A ``concurrent.futures`` executor: a local process pool, or a Dask cluster's executor."""
    if kind == "local":
        before = set(multiprocessing.active_children())
        pool = ProcessPoolExecutor(max_workers=workers, initializer=limit_threads, initargs=(worker_threads(workers),))
        try:
            yield pool
        except BaseException:  # an error or an interrupt: the queue is dropped, the running runs stopped
            pool.shutdown(wait=False, cancel_futures=True)
            running = set(multiprocessing.active_children()) - before
            for child in running:
                child.kill()
            for child in running:
                child.join(5.0)
            pool.shutdown(wait=True)
            raise
        pool.shutdown(wait=True)
        return
    try:
        from distributed import Client
    except ImportError as err:  # pragma: no cover - declared dependency
        msg = "--executor dask needs the 'distributed' package (pip install distributed)"
        raise UsageError(msg) from err
    if not scheduler:
        msg = "--executor dask needs --scheduler ADDRESS (e.g. tcp://host:8786, from `dask scheduler`)"
        raise UsageError(msg)
    try:
        client = Client(scheduler, timeout=f"{CONNECT_TIMEOUT_S:g}s", set_as_default=False)
    except (OSError, TimeoutError) as err:
        msg = f"--scheduler {scheduler}: cannot connect ({err}); is `dask scheduler` running there?"
        raise UsageError(msg) from err
    try:
        with client.get_executor(pure=False) as pool:
            yield pool
    finally:
        client.close()


def plan(recordings: Sequence[Path], configs: Sequence[dict[str, Any]], out: Path) -> list[Job]:
    """The cache folder and key of every recording."""
    jobs = []
    for path, config in zip(recordings, configs, strict=True):
        sha = input_sha256(path)
        name = run_name(path, sha)
        jobs.append(Job(path, sha, name, cache_key(sha, config), out / "runs" / name))
    return jobs


def run_batch(
    recordings: Sequence[Path],
    options: AnalyzeOptions,
    out: Path,
    *,
    jobs: int = 1,
    progress: ProgressFn | None = None,
    options_for: Callable[[Path], AnalyzeOptions] | None = None,
    heartbeat_s: float = HEARTBEAT_S,
    executor: str = "local",
    scheduler: str | None = None,
    columns_cache: bool = True,
) -> list[RunResult]:
    """Analyze every recording (or reuse its cached metrics) and return the results in order.

    Args:
        recordings: recordings from :func:`dsec_replay.batch.discover.discover`.
        options: the analysis options (the same for every run unless ``options_for`` gives a
            recording its own, e.g. from the manifest's run-option columns).
        out: the report folder; per-run caches go to ``out/runs/<name>-<sha8>/``.
        jobs: worker processes (1: in this process); with ``executor="dask"`` the number of runs
            kept in flight is the cluster's business (``jobs`` only caps the heartbeat's list).
        executor, scheduler: ``local`` or ``dask`` (``scheduler``: the cluster's address).
        columns_cache: read run tables through the column cache of each run's folder
            (:mod:`dsec_replay.batch.columns`); False reads every recording again.
        progress: called with a :class:`ProgressEvent` after each run (cached ones first) and,
            with a pool, every ``heartbeat_s`` while runs are in flight.

    Raises:
        UsageError: ``jobs < 1``.
        InputError / RecordingError: a recording cannot be analyzed (the file is named).
    """
    if jobs < 1:
        msg = f"--jobs must be >= 1, got {jobs}"
        raise UsageError(msg)
    if executor not in EXECUTORS:
        msg = f"--executor must be local or dask, got {executor!r}"
        raise UsageError(msg)
    start = time.perf_counter()
    per_run = [options if options_for is None else options_for(p) for p in recordings]
    configs = [options_config(o) for o in per_run]
    planned = plan(recordings, configs, out)
    results: dict[int, RunResult] = {}
    todo: list[int] = []
    total = len(planned)

    def emit(event: ProgressEvent) -> None:
        if progress is not None:
            progress(event)

    for i, job in enumerate(planned):
        t0 = time.perf_counter()
        cached = load_cached(job)
        if cached is None:
            todo.append(i)
            continue
        results[i] = RunResult(job.path, job.name, job.sha256, True, cached, time.perf_counter() - t0)
        emit(ProgressEvent("done", len(results), total, job.path.name, results[i].seconds, True))

    def finish(i: int, metrics: dict[str, Any], seconds: float, columns: str, depends: dict[str, Any]) -> None:
        job = planned[i]
        store(job, metrics, configs[i], depends)
        results[i] = RunResult(job.path, job.name, job.sha256, False, metrics, seconds, columns)
        emit(ProgressEvent("done", len(results), total, job.path.name, seconds, False,
                           elapsed_s=time.perf_counter() - start, columns=columns))  # fmt: skip

    def args(i: int, threads: int | None = None) -> tuple[Any, ...]:
        job = planned[i]
        folder = str(job.folder / "columns") if columns_cache else None
        return str(job.path), per_run[i], folder, job.sha256, threads

    # the largest recording first: with a pool, the last run to finish is then a short one
    todo.sort(key=lambda i: -input_size(planned[i].path))
    if executor == "local" and (jobs == 1 or len(todo) <= 1):
        for i in todo:
            finish(i, *analyze_one(*args(i)))
    elif todo:
        workers = min(jobs, len(todo))
        threads = 1 if executor == "dask" else None  # a local pool worker is capped by its initializer
        with executor_for(executor, workers, scheduler) as pool:
            with interrupts.deferred():  # the local pool forks its workers in the first submit
                futures: dict[Future[tuple[dict[str, Any], float, str, dict[str, Any]]], int] = {
                    pool.submit(analyze_one, *args(i, threads)): i for i in todo
                }
            pending = set(futures)
            while pending:
                finished, pending = wait(pending, timeout=heartbeat_s, return_when=FIRST_COMPLETED)
                for fut in finished:
                    finish(futures[fut], *fut.result())
                if not finished and pending:
                    # the pool runs in submission order: the first `workers` pending ones are running
                    order = sorted((f for f in pending), key=lambda f: todo.index(futures[f]))[:workers]
                    running = tuple(planned[futures[f]].path.name for f in order)
                    emit(ProgressEvent("running", len(results), total, running=running,
                                       elapsed_s=time.perf_counter() - start))  # fmt: skip
    return [results[i] for i in range(total)]

"""Analyze many recordings: a local process pool or a Dask cluster, the per-run cache, progress.

The analysis (:mod:`dsec_replay.analysis`, Pinocchio and the simulator) is imported inside the
worker only, so importing this module (and ``dsec-replay report --help``) stays light.

Executors: ``local`` (a :class:`~concurrent.futures.ProcessPoolExecutor` of ``jobs`` processes,
or this process for ``jobs = 1``) and ``dask`` (a ``dask.distributed`` cluster at ``scheduler``,
e.g. ``tcp://10.0.0.5:8786``, through ``Client.get_executor()``: the same worker function and the
same cache, so the results are byte-identical to a local run; the recordings' paths must be
readable by the workers, e.g. on shared storage). Caching and writing happen here, never on a
worker.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Executor, Future, ProcessPoolExecutor, wait
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from dsec_replay.batch.cache import (
    Job,
    cache_key,
    input_sha256,
    load_cached,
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


@dataclass(frozen=True)
class ProgressEvent:
    """What the runner reports: ``kind`` is ``done`` (one run finished: ``name``, ``seconds``,
    ``cached``) or ``running`` (a heartbeat while runs are in flight: ``running`` names them)."""

    kind: str
    done: int
    total: int
    name: str = ""
    seconds: float = 0.0
    cached: bool = False
    running: tuple[str, ...] = ()
    elapsed_s: float = 0.0


ProgressFn = Callable[[ProgressEvent], None]


def analyze_one(path: str, options: AnalyzeOptions) -> tuple[dict[str, Any], float]:
    """Worker: the metrics of one recording and the wall time (s) they took (top-level so a
    process pool can pickle it)."""
    from dsec_replay.analysis import analyze_recording

    start = time.perf_counter()
    try:
        metrics = analyze_recording(Path(path), options).metrics
    except DsecReplayError as err:
        if str(err).startswith(path):
            raise
        raise type(err)(f"{path}: {err}") from err
    result: dict[str, Any] = plain_json(metrics)
    return result, time.perf_counter() - start


EXECUTORS = ("local", "dask")


@contextmanager
def executor_for(kind: str, workers: int, scheduler: str | None) -> Iterator[Executor]:
    """A ``concurrent.futures`` executor: a local process pool, or a Dask cluster's executor."""
    if kind == "local":
        with ProcessPoolExecutor(max_workers=workers) as pool:
            yield pool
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
        client = Client(scheduler, timeout="20s", set_as_default=False)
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

    def finish(i: int, metrics: dict[str, Any], seconds: float) -> None:
        job = planned[i]
        store(job, metrics, configs[i])
        results[i] = RunResult(job.path, job.name, job.sha256, False, metrics, seconds)
        emit(ProgressEvent("done", len(results), total, job.path.name, seconds, False,
                           elapsed_s=time.perf_counter() - start))  # fmt: skip

    if executor == "local" and (jobs == 1 or len(todo) <= 1):
        for i in todo:
            finish(i, *analyze_one(str(planned[i].path), per_run[i]))
    elif todo:
        workers = min(jobs, len(todo))
        with executor_for(executor, workers, scheduler) as pool:
            futures: dict[Future[tuple[dict[str, Any], float]], int] = {
                pool.submit(analyze_one, str(planned[i].path), per_run[i]): i for i in todo
            }
            pending = set(futures)
            while pending:
                finished, pending = wait(pending, timeout=heartbeat_s, return_when=FIRST_COMPLETED)
                for fut in finished:
                    finish(futures[fut], *fut.result())
                if not finished and pending:
                    # the pool runs in submission order: the first `workers` pending ones are running
                    order = sorted(futures[f] for f in pending)[:workers]
                    running = tuple(planned[i].path.name for i in order)
                    emit(ProgressEvent("running", len(results), total, running=running,
                                       elapsed_s=time.perf_counter() - start))  # fmt: skip
    return [results[i] for i in range(total)]

"""One run's output folder (orchestration above the metrics and the renderers).

:func:`write_run` audits the analysis (:mod:`dsec_replay.audit`), computes the headline
(:mod:`dsec_replay.metrics.verdict`), draws the figures, renders the pages and writes the
Rerun timeline and the export into a staging folder renamed into place at the end
(:func:`dsec_replay.outputs.staged_folder`). With a figure worker
(:mod:`dsec_replay.render.figure_worker`, what ``analyze`` starts) the figures are drawn in
parallel with the tables, the audit and the timeline.

Folder contents: ``report.html`` (verdict first, self-contained), ``report.md``,
``audit.json``/``audit.md`` (the ISO/TS 15066 verdict the report links to), ``metrics.json``
(with the headline under ``verdict``), ``pairs.parquet``, ``robot.parquet``, ``figures/*.png``,
``timeline.rrd`` (unless ``--no-rerun``), ``export/`` (with ``--export``).
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Any

from dsec_replay import interrupts
from dsec_replay.audit import AuditOptions, audit_analysis, canonical, dumps
from dsec_replay.memory import trim_heap
from dsec_replay.metrics.verdict import headline
from dsec_replay.outputs import staged_folder
from dsec_replay.overlap import Forked, usable_cpus
from dsec_replay.progress import StepClock

if TYPE_CHECKING:
    import pandas as pd

    from dsec_replay.analysis import Analysis
    from dsec_replay.render.figure_worker import FigureWorker
    from dsec_replay.render.timeline_worker import TimelineWorker


def _sanitize(obj: Any) -> Any:
    from dsec_replay.analysis import sanitize

    return sanitize(obj)


def write_parquet(tables: Iterable[pd.DataFrame], path: Path) -> None:
    """Write ``tables`` (same columns) to ``path`` as one Parquet file, each table its row group(s):
    read back with pandas, the same frame as ``pd.concat(tables, ignore_index=True).to_parquet(path,
    index=False)`` writes, without the concatenated copy."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    frames = list(tables)
    if not frames:
        import pandas as pd

        pd.DataFrame().to_parquet(path, index=False)
        return
    arrow = pa.Table.from_pandas(frames[0], preserve_index=False)
    # dictionary encoding for the text columns only (names, a few values each): tried on the float
    # columns too (pyarrow's default, what ``to_parquet`` does) it gives up on each column after
    # building its page, 4x the writing time for a larger file; the values read back are the same
    text = [f.name for f in arrow.schema
            if pa.types.is_string(f.type) or pa.types.is_large_string(f.type) or pa.types.is_dictionary(f.type)]
    # min/max statistics for the columns a reader selects rows by (the time, the names): on every
    # float column they were a quarter of the encoding time (0.61 -> 0.45 s for the guidance run's
    # pairs); the values are the same
    keyed = [name for name in arrow.schema.names if name == "time_ns" or name in text]
    with pq.ParquetWriter(path, arrow.schema, compression="snappy", use_dictionary=text,
                          write_statistics=keyed) as writer:  # fmt: skip
        writer.write_table(arrow)
        for frame in frames[1:]:
            arrow = pa.Table.from_pandas(frame, preserve_index=False)
            if not arrow.schema.equals(writer.schema, check_metadata=False):
                arrow = arrow.cast(writer.schema)  # e.g. a column without a value in one source
            writer.write_table(arrow.replace_schema_metadata(writer.schema.metadata))


def _write_tables(analysis: Analysis, stage: Path) -> None:
    write_parquet(analysis.pair_tables.values(), stage / "pairs.parquet")
    write_parquet([analysis.robot], stage / "robot.parquet")


#: CPUs from which ``write_run`` writes the timeline in a forked child by default (and ``analyze``
#: does not import rerun itself). From 2: the same wall time as writing it here on the shared
#: 2-core machine, and the parent's peak RSS without rerun's ~90 MB (stop 12: 556 -> 482 MiB on a
#: 30 s recording with a camera topic; docs/analyze.md). On one CPU a child only adds its faults.
FORK_MIN_CPUS = 2


def timeline_forked() -> bool:
    """Whether ``write_run`` writes the timeline in a forked child by default (see :data:`FORK_MIN_CPUS`)."""
    return usable_cpus() >= FORK_MIN_CPUS



def _wait(timeline: Forked[Path], clock: StepClock) -> None:
    timeline.result()
    clock.step("timeline", "forked child (this step is the wait)" if timeline.where == "child" else "")


def _timeline(analysis: Analysis, path: Path, worker: TimelineWorker | None = None, parent_pid: int | None = None) -> Path:
    """Write the timeline (the forked child's work: rerun is imported there only, or in the warm
    ``worker``, which then writes it from the child's recorded calls). In ``parent_pid`` itself
    (the child failed, or none could run) without the worker: a child that died while talking to
    it may have left its pipes mid-message."""
    from dsec_replay.render.timeline import write_timeline

    if parent_pid is not None and os.getpid() == parent_pid:
        worker = None

    written = write_timeline(analysis, path, analysis.primitives, worker=worker)
    written.chmod(0o644)
    return written


#: The longest wait (s) for the figure worker's drawing when the run stops early.
SETTLE_S = 60.0


@contextmanager
def _settled() -> Iterator[list[Future[Any]]]:
    """A list to put background work in; leaving waits (up to SETTLE_S) for what is in it."""
    pending: list[Future[Any]] = []
    try:
        yield pending
    finally:
        if pending:
            wait(pending, timeout=SETTLE_S)


def write_run(analysis: Analysis, out: Path, *, force: bool = False, command: str = "",
              clock: StepClock | None = None, export: bool = False,
              figure_worker: FigureWorker | None = None, fork: bool | None = None,
              timeline_worker: TimelineWorker | None = None) -> dict[str, Any]:  # fmt: skip
    """Write the analysis folder ``out`` atomically; return the headline (verdict first).

    ``export``: also write ``export/`` (the run table as Parquet and JSON MCAP with PlotJuggler and
    Foxglove layouts, docs/timeline.md). ``figure_worker``: draw the figures in that process
    while this one writes the tables, the audit and the timeline (the pages, which embed the
    figures, come last); without one they are drawn here, first. ``fork=True``: write the
    timeline in a forked child (:class:`dsec_replay.overlap.Forked`, started first; rerun is
    imported there only) while this process writes the rest, waited for last; ``fork=False``:
    here, while the tables are encoded (where no child can run: here, last); ``None`` (default):
    forked when the process has at least :data:`FORK_MIN_CPUS` CPUs. ``timeline_worker``: a warm
    worker that imported rerun while the analysis ran (:mod:`dsec_replay.render.timeline_worker`,
    what ``analyze`` starts): the timeline's calls are made there. The files are the same.
    """
    from dsec_replay.render.figure_data import figure_data
    from dsec_replay.render.figures import figures
    from dsec_replay.render.pages import PageFigure, audit_markdown, run_html, run_markdown

    clock = clock or StepClock()
    fork = timeline_forked() if fork is None else fork
    # (the worker's drawing is waited for before the staging is removed on an error or an interrupt:
    # a file it writes under the removal would leave the staging behind; the timeline's child is
    # stopped before)
    with staged_folder(out, force=force) as stage, _settled() as background:
        (stage / "figures").mkdir()
        # forked first, before the tables' thread starts (a fork copies no running thread's locks)
        timeline = (Forked(partial(_timeline, analysis, stage / "timeline.rrd", timeline_worker, os.getpid()),
                           enabled=fork)
                    if analysis.rerun else None)  # fmt: skip
        try:
            data = figure_data(analysis)
            pending = figure_worker.draw(data, stage / "figures") if figure_worker is not None else None
            if pending is not None:
                background.append(pending)
            doc = canonical(audit_analysis(analysis, AuditOptions(command=command)))
            trim_heap()  # the audit's selections, before the tables are encoded (dsec_replay/memory.py)
            head = headline(analysis.metrics, doc)
            metrics = {**analysis.metrics, "verdict": {k: head[k] for k in ("verdict", "sentence", "counts", "worst")}}
            clock.step("audit", head["verdict"])
            if pending is None:
                drawn = [(f.name, f.title, f.caption) for f in figures(data, stage / "figures")]
                clock.step("figures", f"{len(drawn)} drawn")
            # the tables in a thread (Arrow conversion and Parquet encoding release the GIL) while
            # this one writes the JSON, the audit and the pages
            # (leaving the block waits for the thread: the staging is never removed under it)
            with ThreadPoolExecutor(max_workers=1, thread_name_prefix="dsec-replay-tables") as tables:
                with interrupts.deferred():  # the thread started and tracked (then left waits for it)
                    written = tables.submit(_write_tables, analysis, stage)
                (stage / "metrics.json").write_text(json.dumps(_sanitize(metrics), indent=2, allow_nan=False) + "\n")
                (stage / "audit.json").write_text(dumps(doc))
                (stage / "audit.md").write_text(audit_markdown(doc), encoding="utf-8")
                if timeline is not None and not fork:  # serial: here, while the tables are encoded
                    _wait(timeline, clock)
                    timeline = None
                written.result()
            clock.step("tables", "pairs.parquet, robot.parquet (written in a thread: this step is the wait)")
            if pending is not None:
                try:
                    drawn = pending.result()
                except BrokenProcessPool:  # the worker died (killed, out of memory): draw here
                    drawn = [(f.name, f.title, f.caption) for f in figures(data, stage / "figures")]
                clock.step("figures", f"{len(drawn)} drawn (worker process; this step is the wait)")
            pages = [PageFigure(name, title, caption, (stage / "figures" / name).read_bytes())
                     for name, title, caption in drawn]  # fmt: skip
            topics = sorted(analysis.run_table.header.get("time_bases", {}))
            (stage / "report.md").write_text(run_markdown(metrics, head, pages, topics), encoding="utf-8")
            (stage / "report.html").write_text(run_html(metrics, head, pages, topics), encoding="utf-8")
            clock.step("pages")
            if export:
                from dsec_replay.render.export import write_export

                (stage / "export").mkdir()
                files = write_export(analysis, stage / "export")
                clock.step("export", f"{len(files)} files")
            if timeline is not None:
                _wait(timeline, clock)  # the child's file (where no child could run: written here now)
        except BaseException:
            if timeline is not None:
                timeline.cancel()  # before the staging is removed
            if timeline_worker is not None:
                timeline_worker.close()  # killed and joined: nothing of it writes into the staging any more
            raise
    return head


def write_audit(doc: dict[str, Any], out: Path, *, force: bool = False) -> Path:
    """Write ``audit.json`` and ``audit.md`` into ``out`` (each atomically); refuse to overwrite
    an existing ``audit.json``/``audit.md`` without ``force`` (OutputExistsError, exit 2)."""
    from dsec_replay.errors import OutputExistsError
    from dsec_replay.outputs import atomic_write
    from dsec_replay.render.pages import audit_markdown

    targets = [out / "audit.json", out / "audit.md"]
    if not force and any(t.exists() for t in targets):
        msg = f"{out} already holds an audit; use --force to replace it"
        raise OutputExistsError(msg)
    atomic_write(targets[0], dumps(doc))
    atomic_write(targets[1], audit_markdown(canonical(doc)))
    return out

"""``dsec-replay report``: discover, analyze (cached), tabulate (Table II / III), write.

The analysis itself is imported in the runner's worker only (``report --help`` stays light).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pandas as pd

from dsec_replay import __version__
from dsec_replay.batch.cache import clean_json, options_config
from dsec_replay.batch.discover import discover
from dsec_replay.batch.manifest import (
    group_values,
    load_manifest,
    manifest_row,
    options_for_row,
    task_kind,
)
from dsec_replay.batch.runner import ProgressFn, RunResult, run_batch
from dsec_replay.errors import OutputExistsError, UsageError
from dsec_replay.metrics.names import BASES, SOURCES, task_label
from dsec_replay.metrics.tables import RunRow, Tables, build_tables
from dsec_replay.outputs import atomic_write, claim_output

if TYPE_CHECKING:
    from dsec_replay.options import AnalyzeOptions

DEFAULT_GROUP_BY: tuple[str, ...] = ("scenario", "controller")
#: Files written by :func:`write_tables` (an existing one needs ``force``).
OUTPUT_FILES: tuple[str, ...] = (
    "table.md", "table2.csv", "table3.csv", "table.json", "table.tex", "report.html", "fig_peak_force.png",
)  # fmt: skip


@dataclass
class BatchReport:
    """Everything the outputs are written from."""

    group_by: list[str]
    tags: dict[str, str]
    config: dict[str, Any]
    results: list[RunResult]
    tables: Tables
    #: per run, in ``results`` order: its group key values and task kind
    run_keys: list[dict[str, str]] = field(default_factory=list)
    tasks: list[str] = field(default_factory=list)
    #: wall time of the analysis step (s)
    wall_s: float = 0.0


def run_rows(
    results: Sequence[RunResult],
    keys: Sequence[str],
    tags: Mapping[str, str],
    manifest: Mapping[str, Mapping[str, str]],
) -> list[RunRow]:
    """The tables' view of each run: group values, task kind, recorded controller, sources."""
    rows = []
    for r in results:
        info = r.metrics.get("run_info")
        group = group_values(r.path, info, keys, tags, manifest)
        controller = group_values(r.path, info, ["controller"], tags, manifest)["controller"]
        sources = r.metrics.get("sources")
        rows.append(RunRow(r.name, group, task_kind(r.path, info, tags, manifest), controller,
                           sources if isinstance(sources, dict) else {}))  # fmt: skip
    return rows


def aggregate(
    results: Sequence[RunResult],
    group_by: Sequence[str] = DEFAULT_GROUP_BY,
    *,
    tags: Mapping[str, str] | None = None,
    manifest: Mapping[str, Mapping[str, str]] | None = None,
    config: Mapping[str, Any] | None = None,
    wall_s: float = 0.0,
) -> BatchReport:
    """Group the runs and compute Table II and Table III (no file written). Tag keys not in
    ``group_by`` are appended (a constant key labels every row)."""
    tags = dict(tags or {})
    manifest = manifest or {}
    keys = list(dict.fromkeys([*group_by, *(k for k in tags if k != "task")]))
    if not keys:
        msg = "--group-by needs at least one key"
        raise UsageError(msg)
    rows = run_rows(results, keys, tags, manifest)
    return BatchReport(keys, tags, dict(config or {}), list(results), build_tables(rows, keys),
                       [dict(r.group) for r in rows], [r.task for r in rows], wall_s)  # fmt: skip


def runs_frame(report: BatchReport) -> pd.DataFrame:
    """One line per run: file, digest, cache, task, group keys, analysis time."""
    records = []
    for r, key, task in zip(report.results, report.run_keys, report.tasks, strict=True):
        rec = {"File": str(r.path), "sha256": r.sha256[:12], "Cache": "hit" if r.cached else "computed",
               "Task": task_label(task), **key, "Time (s)": f"{r.seconds:.1f}"}  # fmt: skip
        records.append(rec)
    return pd.DataFrame.from_records(records)


def budget(report: BatchReport) -> str:
    """The time budget: analysis time per computed run (mean, max), cache hits, batch wall time."""
    computed = [r.seconds for r in report.results if not r.cached]
    hits = len(report.results) - len(computed)
    if computed:
        per = (f"{len(computed)} run(s) analyzed in {sum(computed):.1f} s (mean {sum(computed) / len(computed):.1f} s,"
               f" max {max(computed):.1f} s per run)")  # fmt: skip
    else:
        per = "no run analyzed"
    return f"{per}, {hits} from cache; batch wall time {report.wall_s:.1f} s"


def meta(report: BatchReport) -> dict[str, Any]:
    """The run list and provenance of ``table.json``."""
    return {
        "tool": {"name": "dsec-replay", "version": __version__},
        "group_by": report.group_by,
        "tags": report.tags,
        "config": report.config,
        "sources": {k: {"label": v[0], "meaning": v[1]} for k, v in SOURCES.items()},
        "bases": {k: {"label": v[0], "meaning": v[1]} for k, v in BASES.items()},
        "runs": [
            {"path": str(r.path), "name": r.name, "sha256": r.sha256, "cached": r.cached, "seconds": r.seconds,
             "metrics_json": f"runs/{r.name}/metrics.json", "group": key, "task": task,
             "run_info": {k: (r.metrics.get("run_info") or {}).get(k) for k in ("scenario", "controller", "trial", "seed")}}
            for r, key, task in zip(report.results, report.run_keys, report.tasks, strict=True)
        ],
        "wall_s": report.wall_s,
    }


def check_outputs(out: Path, *, force: bool = False) -> None:
    """Raise OutputExistsError (exit 2) when a table in ``out`` exists and ``force`` is not set."""
    if force:
        return
    existing = [name for name in OUTPUT_FILES if (out / name).exists()]
    if existing:
        msg = f"{out} already holds {', '.join(existing)}; use --force to replace"
        raise OutputExistsError(msg)


def write_tables(report: BatchReport, out: Path, *, force: bool = False) -> list[Path]:
    """Write every output of :data:`OUTPUT_FILES` into ``out`` (each atomically); return the paths
    (no figure file when Table II is empty)."""
    from dsec_replay.render import batch_figures, tables
    from dsec_replay.render.templating import render

    check_outputs(out, force=force)
    t = report.tables
    frame = runs_frame(report)
    png = batch_figures.peak_force_png(t)
    outputs: dict[str, str | bytes] = {
        "table.md": tables.render_md(t, frame),
        "table2.csv": tables.table2_csv(t),
        "table3.csv": tables.table3_csv(t),
        "table.json": tables.render_json(clean_json(tables.tables_json(t, meta(report)))),
        "table.tex": tables.render_tex(t),
        "report.html": render("batch.html.j2", title="dsec-replay report",
                              subtitle=f"{len(report.results)} recording(s), grouped by {', '.join(report.group_by)}",
                              figure=png, caption=batch_figures.CAPTION, tags=report.tags, budget=budget(report),
                              **tables.html_context(t, frame)),
    }  # fmt: skip
    if png is not None:
        outputs["fig_peak_force.png"] = png
    else:
        (out / "fig_peak_force.png").unlink(missing_ok=True)
    written = []
    for name, content in outputs.items():
        atomic_write(out / name, content)
        written.append(out / name)
    return written


def build_report(
    paths: Sequence[str | Path],
    options: AnalyzeOptions,
    out: Path,
    *,
    group_by: Sequence[str] = DEFAULT_GROUP_BY,
    tags: Mapping[str, str] | None = None,
    manifest: Path | None = None,
    jobs: int = 1,
    force: bool = False,
    progress: ProgressFn | None = None,
    on_discovered: Callable[[int], None] | None = None,
    on_writing: Callable[[], None] | None = None,
    executor: str = "local",
    scheduler: str | None = None,
    columns_cache: bool = True,
) -> BatchReport:
    """The whole ``report`` command: discover, analyze (cached), tabulate, write the outputs.

    Output refusal (``force``) is checked before any analysis runs; ``columns_cache=False``
    reads every recording again (:mod:`dsec_replay.batch.columns`).
    """
    import time

    check_outputs(out, force=force)
    rows = load_manifest(manifest) if manifest is not None else {}
    recordings = discover(paths)
    if on_discovered is not None:
        on_discovered(len(recordings))
    with claim_output(out, recordings, force=force, kind="files"):
        start = time.perf_counter()
        results = run_batch(recordings, options, out, jobs=jobs, progress=progress, executor=executor,
                            scheduler=scheduler, columns_cache=columns_cache,
                            options_for=lambda p: options_for_row(options, manifest_row(rows, p)))  # fmt: skip
        report = aggregate(results, group_by, tags=tags, manifest=rows, config=options_config(options),
                           wall_s=time.perf_counter() - start)  # fmt: skip
        if on_writing is not None:
            on_writing()
        write_tables(report, out, force=force)
    return report

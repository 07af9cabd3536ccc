"""``dsec-replay report``: the paper's Table II and Table III over many recordings."""

from __future__ import annotations

import sys
import threading
import time
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, TextIO

import typer

from dsec_replay.options import AnalyzeOptions
from dsec_replay_cli.options import parse_controllers, run_options

if TYPE_CHECKING:
    from dsec_replay.batch.report import BatchReport
    from dsec_replay.batch.runner import ProgressEvent

#: == :data:`dsec_replay.batch.report.DEFAULT_GROUP_BY` (tested): ``dsec_replay.batch`` imports the
#: analysis stack, which ``--help`` must not pay for.
DEFAULT_GROUP_BY: tuple[str, ...] = ("scenario", "controller")

#: Seconds without a progress line after which a plain "still analyzing" line is printed.
QUIET_S = 30.0


class ProgressLines:
    """Progress on stderr as plain lines (terminal or not): one per finished run and, while a run
    takes long, a line every :data:`QUIET_S`."""

    def __init__(self, stream: TextIO, quiet_s: float = QUIET_S) -> None:
        self.stream = stream
        self.quiet_s = quiet_s
        self.start = time.perf_counter()
        self.last = self.start
        self.done = 0
        self.total = 0
        self.lock = threading.Lock()
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._heartbeat, daemon=True)

    def line(self, text: str) -> None:
        with self.lock:
            self.stream.write(f"report: {text}\n")
            self.stream.flush()
            self.last = time.perf_counter()

    def _heartbeat(self) -> None:
        while not self.stop.wait(1.0):
            now = time.perf_counter()
            if self.total and self.done < self.total and now - self.last >= self.quiet_s:
                self.line(f"{self.done}/{self.total} analyzed, still analyzing ({now - self.start:.0f} s elapsed)")

    def discovered(self, n: int) -> None:
        self.total = n
        self.line(f"{n} recording(s) found")
        self.thread.start()

    def step(self, event: ProgressEvent) -> None:
        self.done = event.done
        if event.kind == "running":
            names = ", ".join(event.running) or "waiting for a worker"
            self.line(f"{event.done}/{event.total} analyzed, running {names} ({event.elapsed_s:.0f} s elapsed)")
            return
        how = "from cache" if event.cached else f"{event.seconds:.0f} s"
        if event.columns == "hit":
            how += ", columns from cache"
        self.line(f"{event.done}/{event.total} analyzed ({event.name}, {how})")

    def writing(self) -> None:
        self.line("writing tables and figure")

    def close(self) -> None:
        self.stop.set()
        if self.thread.is_alive():
            self.thread.join(timeout=2.0)


def _summary(result: BatchReport, out: Path) -> list[str]:
    from dsec_replay.metrics.names import basis_label, metric_header
    from dsec_replay.metrics.tables import TABLE2_METRIC

    t = result.tables
    lines = [f"dsec-replay report: {len(result.results)} run(s) ({sum(r.cached for r in result.results)} from cache), "
             f"Table II {len(t.table2)} row(s), Table III {len(t.table3)} row(s) -> {out}"]  # fmt: skip
    for row in t.table2:
        if row.vs_bec.pct is not None:
            label = ", ".join(f"{k}={v}" for k, v in row.group.items()) or "all"
            lines.append(f"  DSEC-Aware vs BEC, {metric_header(TABLE2_METRIC)}, {basis_label(row.basis)}, {label}: "
                         f"{row.vs_bec.pct:+.1f} %")  # fmt: skip
    return lines


@run_options
def report(
    paths: Annotated[list[str], typer.Argument(help="Recordings: files, folders (searched recursively) or globs.")],
    run: AnalyzeOptions,
    group_by: Annotated[str, typer.Option(help="Group keys, comma separated (run-info, --tag or manifest keys).")] = ",".join(
        DEFAULT_GROUP_BY
    ),
    tag: Annotated[list[str] | None, typer.Option(help="A constant key for every run: KEY=VALUE (repeatable); "
                                                       "task=collision|guidance sets the task kind.")] = None,
    manifest: Annotated[Path | None, typer.Option(help="CSV with columns file,<key>... mapping files to keys.")] = None,
    out: Annotated[Path, typer.Option(help="Output folder (tables, report.html, runs/ cache).")] = Path("reports/batch"),
    jobs: Annotated[int, typer.Option(help="Worker processes for the analyses.")] = 1,
    executor: Annotated[str, typer.Option(help="local (a process pool of --jobs) or dask (a dask.distributed "
                                          "cluster, --scheduler).")] = "local",
    scheduler: Annotated[str | None, typer.Option(help="The Dask scheduler's address, e.g. tcp://host:8786.")] = None,
    controllers: Annotated[str | None, typer.Option(help="Counterfactual controllers, comma separated "
                                                         "(default fi,bec,dsec).")] = None,
    no_counterfactual: Annotated[bool, typer.Option("--no-counterfactual", help="Skip the re-simulations.")] = False,
    force: Annotated[bool, typer.Option(help="Replace existing tables in --out.")] = False,
    no_column_cache: Annotated[bool, typer.Option("--no-column-cache", help="Read every recording again instead of "
                                                  "reusing its run table from --out/runs/.")] = False,
) -> None:
    """Analyze many recordings (cached per run) and write the paper's Table II (peak impact force per
    scenario under FI / BEC / DSEC-Aware) and Table III (BEC against DSEC-Aware per task and metric),
    mean ± std over trials, as Markdown, CSV, JSON, LaTeX (booktabs) and HTML, with the batch figure."""
    from dsec_replay.batch.manifest import parse_tags
    from dsec_replay.batch.report import budget, build_report

    keys = [k.strip() for k in group_by.split(",") if k.strip()]
    tags = parse_tags(tag or [])
    options = replace(run, rerun=False)
    if controllers is not None:
        options = replace(options, controllers=parse_controllers(controllers))
    if no_counterfactual:
        options = replace(options, counterfactual=False)
    lines = ProgressLines(sys.stderr)
    try:
        result = build_report(
            paths, options, out, group_by=keys, tags=tags, manifest=manifest, jobs=jobs, force=force,
            progress=lines.step, on_discovered=lines.discovered, on_writing=lines.writing, executor=executor,
            scheduler=scheduler, columns_cache=not no_column_cache,
        )  # fmt: skip
    finally:
        lines.close()
    lines.line(f"time budget: {budget(result)}")
    for r in result.results:
        lines.line(f"  {r.path.name}: {'cache' if r.cached else f'{r.seconds:.1f} s'}")
    for text in _summary(result, out):
        typer.echo(text)


def register(app: typer.Typer) -> None:
    """Add the command to the application."""
    app.command("report")(report)

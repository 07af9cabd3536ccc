"""``dsec-replay report``: Table II / III-style batch tables over many recordings."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TaskID,
    TextColumn,
    TimeElapsedColumn,
)

from dsec_replay.analysis import AnalyzeOptions
from dsec_replay.report.batch import DEFAULT_GROUP_BY, build_report, fmt_pct, parse_tags
from dsec_replay_cli.options import run_options


@run_options
def report(
    paths: Annotated[list[str], typer.Argument(help="Recordings: files, folders (searched recursively) or globs.")],
    run: AnalyzeOptions,
    group_by: Annotated[str, typer.Option(help="Group keys, comma separated (run-info, --tag or manifest keys).")] = ",".join(
        DEFAULT_GROUP_BY
    ),
    tag: Annotated[list[str] | None, typer.Option(help="A constant key for every run: KEY=VALUE (repeatable).")] = None,
    manifest: Annotated[Path | None, typer.Option(help="CSV with columns file,<key>... mapping files to keys.")] = None,
    out: Annotated[Path, typer.Option(help="Output folder (tables, report.html, runs/ cache).")] = Path("reports/batch"),
    jobs: Annotated[int, typer.Option(help="Worker processes for the analyses.")] = 1,
    controllers: Annotated[str | None, typer.Option(help="Counterfactual controllers, comma separated "
                                                         "(default fi,bec,dsec).")] = None,
    no_counterfactual: Annotated[bool, typer.Option("--no-counterfactual", help="Skip the re-simulations.")] = False,
    force: Annotated[bool, typer.Option(help="Replace existing tables in --out.")] = False,
) -> None:
    """Analyze many recordings (cached per run) and write mean ± std tables per group and controller,
    with the improvement of DSEC-Aware over BEC, as Markdown, CSV, JSON, LaTeX (booktabs) and HTML."""
    keys = [k.strip() for k in group_by.split(",") if k.strip()]
    tags = parse_tags(tag or [])
    options = replace(run, rerun=False)
    if controllers is not None:
        options = replace(options, controllers=tuple(c.strip() for c in controllers.split(",") if c.strip()))
    if no_counterfactual:
        options = replace(options, counterfactual=False)
    console = Console(stderr=True)
    with Progress(
        TextColumn("analyzing {task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
        console=console, transient=True,
    ) as bar:  # fmt: skip
        task: TaskID = bar.add_task("recordings", total=None)

        def discovered(n: int) -> None:
            bar.update(task, total=n)

        def step(done: int, total: int, name: str) -> None:
            bar.update(task, completed=done, total=total, description=name)

        result = build_report(
            paths, options, out, group_by=keys, tags=tags, manifest=manifest, jobs=jobs, force=force,
            progress=step, on_discovered=discovered,
        )  # fmt: skip
    hits = sum(r.cached for r in result.results)
    typer.echo(
        f"dsec-replay report: {len(result.results)} run(s) ({hits} from cache), {len(result.groups)} group(s) -> {out}"
    )
    for imp in result.improvements:
        if imp.metric == "peak_impact_force_n" and imp.pct is not None:
            label = ", ".join(f"{k}={v}" for k, v in imp.group.items())
            typer.echo(f"  DSEC-Aware vs BEC peak force ({imp.basis}, {label}): {fmt_pct(imp.pct)} %")


def register(app: typer.Typer) -> None:
    """Add the command to the application."""
    app.command("report")(report)

"""``dsec-replay report``: Table II / III-style batch tables over many recordings."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from dsec_replay_cli.analyze_cmd import _parse_humans
from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TaskID,
    TextColumn,
    TimeElapsedColumn,
)

from dsec_replay.analysis import AnalyzeOptions, load_config
from dsec_replay.errors import UsageError
from dsec_replay.report.batch import DEFAULT_GROUP_BY, build_report, fmt_pct, parse_tags


def report(
    paths: Annotated[list[str], typer.Argument(help="Recordings: files, folders (searched recursively) or globs.")],
    group_by: Annotated[str, typer.Option(help="Group keys, comma separated (run-info, --tag or manifest keys).")] = ",".join(
        DEFAULT_GROUP_BY
    ),
    tag: Annotated[list[str] | None, typer.Option(help="A constant key for every run: KEY=VALUE (repeatable).")] = None,
    manifest: Annotated[Path | None, typer.Option(help="CSV with columns file,<key>... mapping files to keys.")] = None,
    out: Annotated[Path, typer.Option(help="Output folder (tables, report.html, runs/ cache).")] = Path("reports/batch"),
    jobs: Annotated[int, typer.Option(help="Worker processes for the analyses.")] = 1,
    profile: Annotated[str, typer.Option(help="Profile name or TOML file mapping roles to topics.")] = "ridgeback-6dof",
    config: Annotated[Path | None, typer.Option(help="TOML file of analysis parameters (see docs/analyze.md).")] = None,
    urdf: Annotated[Path | None, typer.Option(help="URDF overriding each recording's /robot_description.")] = None,
    base: Annotated[str, typer.Option(help="planar (mobile base) or fixed.")] = "planar",
    human: Annotated[list[str] | None, typer.Option(help="A body part at a fixed place: PART=X,Y,Z (m).")] = None,
    controllers: Annotated[str, typer.Option(help="Counterfactual controllers, comma separated.")] = "fi,bec,dsec",
    no_counterfactual: Annotated[bool, typer.Option("--no-counterfactual", help="Skip the re-simulations.")] = False,
    force: Annotated[bool, typer.Option(help="Replace existing tables in --out.")] = False,
) -> None:
    """Analyze many recordings (cached per run) and write mean ± std tables per group and controller,
    with the improvement of DSEC-Aware over BEC, as Markdown, CSV, JSON, LaTeX (booktabs) and HTML."""
    if base not in ("planar", "fixed"):
        raise UsageError(f"--base must be planar or fixed, got {base!r}")
    keys = [k.strip() for k in group_by.split(",") if k.strip()]
    tags = parse_tags(tag or [])
    options = AnalyzeOptions(
        profile=profile, urdf=urdf, base=base, humans=_parse_humans(human or []), counterfactual=not no_counterfactual,
        controllers=tuple(c.strip() for c in controllers.split(",") if c.strip()), rerun=False,
    )  # fmt: skip
    if config is not None:
        options = load_config(config, options)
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

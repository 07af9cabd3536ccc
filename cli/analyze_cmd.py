"""``dsec-replay analyze``: physics, counterfactuals and a report for one recording."""

from __future__ import annotations

import shlex
import sys
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer
from rich.table import Table

from dsec_replay.options import AnalyzeOptions
from dsec_replay_cli.console import Console
from dsec_replay_cli.options import parse_controllers, run_options

if TYPE_CHECKING:
    from dsec_replay.render.timeline_worker import TimelineWorker


def _command() -> str:
    """The command line as typed (recorded in audit.json)."""
    return shlex.join(["dsec-replay", *sys.argv[1:]]) if sys.argv else "dsec-replay analyze"


def _default_out(path: Path) -> Path:
    return Path("reports") / path.name.removesuffix(".bag").removesuffix(".mcap")


@run_options
def analyze(
    paths: Annotated[list[Path], typer.Argument(metavar="PATH...",
                     help="A recording (.bag, ROS 2 bag folder, .db3, .mcap), or several files of one run.")],
    run: AnalyzeOptions,
    out: Annotated[Path | None, typer.Option(help="Output folder (default reports/<first recording's name>/).")] = None,
    controllers: Annotated[str | None, typer.Option(help="Counterfactual controllers, comma separated "
                                                         "(default fi,bec,dsec).")] = None,
    no_counterfactual: Annotated[bool, typer.Option("--no-counterfactual", help="Skip the re-simulations.")] = False,
    no_rerun: Annotated[bool, typer.Option("--no-rerun", help="Do not write timeline.rrd.")] = False,
    export: Annotated[bool, typer.Option("--export", help="Also write export/: the run table as Parquet and MCAP "
                                         "with PlotJuggler and Foxglove layouts.")] = False,
    force: Annotated[bool, typer.Option(help="Replace an existing output folder.")] = False,
) -> None:
    """Recompute E_j, Ē_j, damping, impact force and Danger Index per critical pair, replay the run
    under fixed impedance, BEC and DSEC-Aware, and write tables, metrics and figures."""
    import pandas  # noqa: F401  (the worker forked next inherits it, instead of importing it and pyarrow again)

    from dsec_replay.render.timeline_worker import TimelineWorker

    # first, before the analysis imports the rest of its libraries: the timeline's worker imports rerun meanwhile
    with TimelineWorker(enabled=not no_rerun and run.rerun) as timeline_worker:
        _analyze(paths, run, out, controllers, no_counterfactual, no_rerun, export, force, timeline_worker)


def _analyze(paths: list[Path], run: AnalyzeOptions, out: Path | None, controllers: str | None, no_counterfactual: bool,
             no_rerun: bool, export: bool, force: bool, timeline_worker: TimelineWorker) -> None:  # fmt: skip
    from dsec_replay.analysis import analyze_recording
    from dsec_replay.outputs import claim_output
    from dsec_replay.progress import StepClock
    from dsec_replay.render.figure_worker import FigureWorker
    from dsec_replay.run_folder import write_run

    options = run
    if controllers is not None:
        options = replace(options, controllers=parse_controllers(controllers))
    if no_counterfactual:
        options = replace(options, counterfactual=False)
    if no_rerun:
        options = replace(options, rerun=False)
    path = paths[0]
    target = out if out is not None else _default_out(path)
    clock = StepClock(lambda line: typer.echo(line, err=True), prefix="dsec-replay analyze: ")
    with claim_output(target, paths, force=force), FigureWorker() as figure_worker:
        # the worker imports matplotlib while the analysis runs, then draws while the rest is written
        clock.note(f"analyzing {', '.join(p.name for p in paths)} -> {target}")
        analysis = analyze_recording(paths[0] if len(paths) == 1 else paths, options, clock=clock)
        head = write_run(analysis, target, force=force, command=_command(), clock=clock, export=export,
                         figure_worker=figure_worker, timeline_worker=timeline_worker)  # fmt: skip
    table = Table(title=f"dsec-replay analyze {path.name} -> {target} (worst contact per source)")
    for col in ("source", "worst contact", "start (s)", "impact speed (m/s)", "predicted F_imp at impact (N)",
                "peak force (N)", "max E_j/Ē_j before contact"):  # fmt: skip
        table.add_column(col, justify="right")

    def fmt(x: object, spec: str = ".1f") -> str:
        return "n/a" if x is None else format(x, spec)

    for source, s in analysis.metrics["sources"].items():
        worst = s.get("worst_contact") or {}
        peak = worst.get("peak_force_n")
        peak_cell = "n/a" if peak is None else f"{peak:.1f} ({worst.get('force_kind') or 'n/a'})"
        table.add_row(source, str(worst.get("pair") or "none"), fmt(worst.get("start_s"), ".3f"),
                      fmt(worst.get("impact_speed_mps"), ".3f"), fmt(worst.get("predicted_impact_force_n")),
                      peak_cell, fmt(s.get("max_energy_ratio_before_contact"), ".2f"))  # fmt: skip
    Console(width=max(Console().width, 140)).print(table)
    typer.echo(f"verdict: {head['sentence']}")
    typer.echo(f"report: {target / 'report.html'} (audit: {target / 'audit.md'})")
    typer.echo(clock.budget(), err=True)
    for note in analysis.metrics.get("notes", []):
        typer.echo(f"dsec-replay: note: {note}", err=True)
    for warning in analysis.metrics.get("warnings", []):
        typer.echo(f"dsec-replay: warning: {warning}", err=True)


def register(app: typer.Typer) -> None:
    """Add the command to the application."""
    app.command("analyze")(analyze)

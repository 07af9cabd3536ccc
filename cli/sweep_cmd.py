"""``dsec-replay sweep``: the counterfactual replay of one recording over a grid of law parameters."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from dsec_replay.options import AnalyzeOptions
from dsec_replay_cli.console import Console
from dsec_replay_cli.options import parse_controllers, run_options

if TYPE_CHECKING:
    from dsec_replay.sweep import Progress as ProgressCallback


@contextmanager
def _progress(console: Console) -> Iterator[ProgressCallback]:
    """One stderr line per finished replay; with a Rich progress bar when stderr is a terminal."""
    if not console.is_terminal:

        def plain(done: int, total: int, message: str) -> None:
            console.print(f"sweep {done}/{total}: {message}", markup=False, highlight=False, soft_wrap=True)

        yield plain
        return
    with Progress(
        TextColumn("sweep"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(), console=console, transient=True,
    ) as bar:  # fmt: skip
        task = bar.add_task("sweep", total=None)

        def step(done: int, total: int, message: str) -> None:
            bar.console.print(f"sweep {done}/{total}: {message}", markup=False, highlight=False, soft_wrap=True)
            bar.update(task, completed=done, total=total)

        yield step


@run_options
def sweep(
    path: Annotated[Path, typer.Argument(help="A recording: .bag, ROS 2 bag folder, .db3 or .mcap.")],
    run: AnalyzeOptions,
    param: Annotated[
        list[str] | None,
        typer.Option(help="A LawParams field and its values: NAME=v1,v2,... (repeatable; derived/none for optional fields)."),
    ] = None,
    out: Annotated[Path | None, typer.Option(help="Output folder (default reports/<recording name>_sweep/).")] = None,
    controllers: Annotated[str | None, typer.Option(help="Counterfactual controllers, comma separated "
                                                         "(default fi,bec,dsec).")] = None,
    jobs: Annotated[int, typer.Option(help="Worker processes for the replays.")] = 1,
    force: Annotated[bool, typer.Option(help="Replace an existing output folder.")] = False,
) -> None:
    """Replay the run under fixed impedance, BEC and DSEC-Aware for every combination of the given
    law parameters, and write sweep.csv/json/md and sweep.png (see docs/sweep.md)."""
    from dsec_replay.outputs import claim_output
    from dsec_replay.sweep import display_rows, parse_grid, run_sweep, write_sweep

    options = replace(run, rerun=False)
    if controllers is not None:
        options = replace(options, controllers=parse_controllers(controllers))
    grid = parse_grid(param or [], options.law)
    name = path.name.removesuffix(".bag").removesuffix(".mcap")
    target = out if out is not None else Path("reports") / f"{name}_sweep"
    console = Console(stderr=True)
    # as every command: --out apart from the input, replaced only with --force and only when this
    # tool wrote it, one writer at a time (dsec_replay/outputs.py)
    with claim_output(target, [path], force=force):
        with _progress(console) as progress:
            result = run_sweep(path, options, grid, jobs=jobs, progress=progress)
        write_sweep(result, target, force=force)
    header, cells = display_rows(result)
    short = {
        "peak_impact_force_n": "peak F (N)", "first_contact_s": "contact (s)", "impact_speed_mps": "v impact (m/s)",
        "completion_time_s": "done (s)", "time_at_bound_s": "at bound (s)", "max_energy_ratio": "max E/Ē",
        "steps_over_bound": "steps over", "contact_part": "part", "contact_region": "region",
    }  # fmt: skip
    table = Table(title=f"dsec-replay sweep {path.name} -> {target} ({len(cells)} replays, {result.wall_s:.0f} s)")
    titles = [short.get(col, col) for col in header]
    for col, title in zip(header, titles, strict=True):
        left = col in ("controller", "contact_part", "contact_region")
        table.add_column(title, justify="left" if left else "right", no_wrap=True)
    for line in cells:
        table.add_row(*line)
    needed = sum(max(len(t), *(len(c[i]) for c in cells)) + 3 for i, t in enumerate(titles)) + 1 if cells else 80
    Console(width=max(Console().width, needed)).print(table)


def register(app: typer.Typer) -> None:
    """Add the command to the application."""
    app.command("sweep")(sweep)

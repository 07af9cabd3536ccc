"""``dsec-replay simulate`` and ``dsec-replay scenarios``: scenario runs written as real recordings."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Annotated

import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from dsec_replay_cli.console import Console


def simulate(
    scenario: Annotated[str, typer.Argument(help="Scenario id (see `dsec-replay scenarios`).")],
    controller: Annotated[str, typer.Option(help="fi, bec or dsec; a comma list runs several.")] = "dsec",
    trials: Annotated[int, typer.Option(help="Number of randomized trials per controller (1-100000).")] = 1,
    seed: Annotated[int, typer.Option(help="Seed of the trial draws and the sensor noise (>= 0).")] = 0,
    fmt: Annotated[str, typer.Option("--format", help="bag (ROS 1), ros2 (ROS 2 bag, mcap) or mcap.")] = "bag",
    out: Annotated[Path, typer.Option(help="Output folder.")] = Path("reports/sim"),
    force: Annotated[bool, typer.Option(help="Replace existing recordings.")] = False,
    camera: Annotated[bool, typer.Option(help="Add a compressed camera topic (large files).")] = False,
    json_out: Annotated[bool, typer.Option("--json", help="Print the per-trial summary as JSON.")] = False,
) -> None:
    """Simulate a scenario under fixed impedance, BEC or DSEC-Aware and write real recordings."""
    from dsec_replay.sim.campaign import simulate_campaign, summary_rows

    controllers = [c.strip() for c in controller.split(",") if c.strip()]
    console = Console(stderr=True)
    start = time.perf_counter()
    if console.is_terminal:
        with Progress(
            TextColumn("simulating {task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
            console=console, transient=True,
        ) as bar:  # fmt: skip
            task = bar.add_task(scenario, total=trials * len(controllers))
            written = simulate_campaign(
                scenario, controllers, trials, seed, fmt, out, force=force, camera=camera,
                progress=lambda done, total: bar.update(task, completed=done, total=total),
            )  # fmt: skip
    else:  # a log or a pipe: one plain line per finished trial

        def line(done: int, total: int) -> None:
            typer.echo(f"simulate {scenario}: {done}/{total} trial(s) written ({time.perf_counter() - start:.0f} s)",
                       err=True)  # fmt: skip

        written = simulate_campaign(scenario, controllers, trials, seed, fmt, out, force=force, camera=camera,
                                    progress=line)  # fmt: skip
    typer.echo(f"simulate {scenario}: time: {len(written)} recording(s) in {time.perf_counter() - start:.1f} s", err=True)
    rows = summary_rows(written)
    if json_out:
        typer.echo(json.dumps({"schema_version": 1, "runs": rows}, indent=2, default=float))
        return
    table = Table(title=f"dsec-replay simulate {scenario}: {len(rows)} recordings in {out}")
    for col in ("recording", "peak impact force (N)", "impact speed (m/s)", "completed (s)", "max E/Ē"):
        table.add_column(col, justify="right")
    for r in rows:
        speed = r["impact_speed_mps"]
        done = r["completed_s"]
        table.add_row(
            Path(str(r["path"])).name,
            f"{r['peak_impact_force_n']:.1f}",
            "-" if speed is None else f"{speed:.3f}",
            "-" if done is None else f"{done:.2f}",
            f"{r['max_energy_ratio']:.2f}",
        )
    Console(width=max(Console().width, 120)).print(table)


def scenarios(json_out: Annotated[bool, typer.Option("--json", help="Print the definitions as JSON.")] = False) -> None:
    """List the scenarios with their parameters and randomized ranges."""
    from dsec_replay.sim.scenarios import load_scenarios

    specs = load_scenarios()
    if json_out:
        typer.echo(json.dumps(specs, indent=2))
        return
    table = Table(title="dsec-replay scenarios (ranges [lo, hi] are drawn per trial)")
    table.add_column("id")
    table.add_column("title")
    table.add_column("duration (s)", justify="right")
    table.add_column("parameters")
    for sid, spec in specs.items():
        params = []
        for key, val in spec.items():
            if key in ("title", "description", "duration_s", "body"):
                continue
            params.append(f"{key} = {val}")
        for body in spec.get("body", []):
            params.append(f"body {body['name']} ({body.get('region', 'object')}) at {body.get('position_m', 'the tool')}")
        table.add_row(sid, str(spec["title"]), f"{spec['duration_s']}", "\n".join(params))
    Console(width=max(Console().width, 160)).print(table)


def register(app: typer.Typer) -> None:
    """Add the commands to the application."""
    app.command("simulate")(simulate)
    app.command("scenarios")(scenarios)

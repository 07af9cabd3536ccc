"""``dsec-replay demo``: the physics on the default model along a built-in approach run."""

from __future__ import annotations

from typing import Annotated

import typer
from rich.table import Table

from dsec_replay.errors import UsageError
from dsec_replay_cli.console import Console


def demo(
    every_s: Annotated[float, typer.Option("--every", help="Print one row every this many seconds (s).")] = 0.5,
    trigger: Annotated[str, typer.Option(help="Damping trigger: kkt (default) or paper.")] = "kkt",
) -> None:
    """Run the physics on the default model along a built-in approach and print a table."""
    import numpy as np

    from dsec_replay.demo import demo_run
    from dsec_replay.model.collision import default_primitives
    from dsec_replay.model.robot import RobotModel
    from dsec_replay.physics.body_model import load_body_model
    from dsec_replay.physics.params import LawParams
    from dsec_replay.recompute import bec_damping_column, recompute

    if not every_s > 0.0:
        raise UsageError(f"--every must be > 0 s, got {every_s}")
    if trigger not in ("kkt", "paper"):
        raise UsageError(f"--trigger must be kkt or paper, got {trigger!r}")
    model = RobotModel.default()
    run = demo_run(model)
    params = LawParams(trigger=trigger)  # type: ignore[arg-type]
    result = recompute(
        model, run.time_ns, run.coords, run.velocities, default_primitives(), run.humans, load_body_model(), params
    )
    pairs = result.pairs.assign(ratio=result.pairs["energy_j"] / result.pairs["energy_bound_j"])
    worst = pairs.loc[pairs.groupby("time_ns")["ratio"].idxmax()].set_index("time_ns")
    robot = result.robot.set_index("time_ns")
    d_bec = bec_damping_column(params.bec_weighting)
    d_bec_unit = "1/s" if d_bec == "d_bec_per_s" else "N s/m | N m s/rad"
    t0 = int(run.time_ns[0])
    step = max(1, round(float(every_s / ((run.time_ns[1] - run.time_ns[0]) * 1e-9))))
    table = Table(title=f"dsec-replay demo: {model.name} approaching a person (most critical pair per sample)")
    for col in (
        "t (s)", "pair", "d (m)", "v_proj (m/s)", "m_eff (kg)", "E_j (J)", "Ē_j (J)",
        "d_dsec (N s/m)", "KE (J)", f"d_bec ({d_bec_unit})", "F_imp (N)", "f_D (J)",
    ):  # fmt: skip
        table.add_column(col, justify="right")
    for t in run.time_ns[::step]:
        w = worst.loc[t]
        r = robot.loc[t]
        table.add_row(
            f"{(t - t0) * 1e-9:.2f}", str(w["pair"]), f"{w['distance_m']:.3f}", f"{w['v_proj_mps']:.3f}",
            f"{w['m_eff_kg']:.1f}", f"{w['energy_j']:.3f}", f"{w['energy_bound_j']:.3f}",
            f"{w['d_dsec_nspm']:.1f}", f"{r['kinetic_energy_j']:.2f}", f"{r[d_bec]:.1f}",
            f"{w['f_imp_n']:.1f}", f"{w['danger_index_j']:.2f}",
        )  # fmt: skip
    console = Console(width=max(Console().width, 150))
    console.print(table)
    peak = pairs.loc[pairs["f_imp_n"].idxmax()]
    console.print(
        f"peak predicted impact force {peak['f_imp_n']:.1f} N on {peak['pair']} at "
        f"t = {(int(peak['time_ns']) - t0) * 1e-9:.2f} s; "
        f"samples where DSEC would damp: {int((pairs['d_dsec_nspm'] > 0).groupby(pairs['time_ns']).any().sum())}, "
        f"BEC: {int((robot[d_bec] > 0).sum())} of {len(robot)}; max E_j/Ē_j {float(np.max(pairs['ratio'])):.2f}"
    )


def register(app: typer.Typer) -> None:
    """Add the command to the application."""
    app.command("demo")(demo)

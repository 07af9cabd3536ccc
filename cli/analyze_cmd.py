"""``dsec-replay analyze``: physics, counterfactuals and a report for one recording."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.table import Table

from dsec_replay.analysis import AnalyzeOptions, analyze_recording, load_config, write_analysis
from dsec_replay.errors import UsageError


def _parse_humans(items: list[str]) -> dict[str, tuple[float, float, float]]:
    out = {}
    for item in items:
        try:
            name, xyz = item.split("=", 1)
            x, y, z = (float(c) for c in xyz.split(","))
        except ValueError:
            msg = f"--human wants PART=X,Y,Z (m, world frame), got {item!r}"
            raise UsageError(msg) from None
        out[name.strip()] = (x, y, z)
    return out


def analyze(
    path: Annotated[Path, typer.Argument(help="A recording: .bag, ROS 2 bag folder, .db3 or .mcap.")],
    out: Annotated[Path | None, typer.Option(help="Output folder (default reports/<recording name>/).")] = None,
    profile: Annotated[str, typer.Option(help="Profile name or TOML file mapping roles to topics.")] = "ridgeback-6dof",
    config: Annotated[Path | None, typer.Option(help="TOML file of analysis parameters (see docs/analyze.md).")] = None,
    urdf: Annotated[Path | None, typer.Option(help="URDF overriding the recording's /robot_description.")] = None,
    base: Annotated[str, typer.Option(help="planar (mobile base) or fixed.")] = "planar",
    human: Annotated[list[str] | None, typer.Option(help="A body part at a fixed place: PART=X,Y,Z (m).")] = None,
    controllers: Annotated[str, typer.Option(help="Counterfactual controllers, comma separated.")] = "fi,bec,dsec",
    no_counterfactual: Annotated[bool, typer.Option("--no-counterfactual", help="Skip the re-simulations.")] = False,
    no_rerun: Annotated[bool, typer.Option("--no-rerun", help="Do not write timeline.rrd.")] = False,
    force: Annotated[bool, typer.Option(help="Replace an existing output folder.")] = False,
) -> None:
    """Recompute E_j, Ē_j, damping, impact force and Danger Index per critical pair, replay the run
    under fixed impedance, BEC and DSEC-Aware, and write tables, metrics and figures."""
    if base not in ("planar", "fixed"):
        raise UsageError(f"--base must be planar or fixed, got {base!r}")
    options = AnalyzeOptions(
        profile=profile, urdf=urdf, base=base, humans=_parse_humans(human or []),
        controllers=tuple(c.strip() for c in controllers.split(",") if c.strip()), counterfactual=not no_counterfactual,
        rerun=not no_rerun,
    )  # fmt: skip
    if config is not None:
        options = load_config(config, options)
    target = out if out is not None else Path("reports") / path.name.removesuffix(".bag").removesuffix(".mcap")
    if target.exists() and not force:
        raise UsageError(f"{target} exists; use --force to replace it")
    console = Console(stderr=True)
    with console.status(f"analyzing {path.name} ..."):
        analysis = analyze_recording(path, options)
        write_analysis(analysis, target, force=force)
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


def register(app: typer.Typer) -> None:
    """Add the command to the application."""
    app.command("analyze")(analyze)

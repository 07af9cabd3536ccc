"""``dsec-replay audit``: a post-incident ISO/TS 15066 verdict per contact, with the evidence."""

from __future__ import annotations

import shlex
import sys
from dataclasses import replace
from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from dsec_replay.errors import OutputExistsError, ViolationError
from dsec_replay.options import AnalyzeOptions
from dsec_replay_cli.console import Console
from dsec_replay_cli.options import run_options


def _command_line(path: Path, out: Path | None, body_region: str | None, fail_on_violation: bool, force: bool,
                  no_counterfactual: bool, run: AnalyzeOptions | None = None) -> str:  # fmt: skip
    """The command as typed when run as ``dsec-replay``; otherwise (tests, embedding) the
    equivalent canonical command rebuilt from the parsed options."""
    argv0 = Path(sys.argv[0]) if sys.argv else Path()
    module_run = argv0.name == "__main__.py" and argv0.parent.name in ("cli", "dsec_replay_cli")
    if argv0.name.startswith("dsec-replay") or module_run:
        return shlex.join(["dsec-replay", *sys.argv[1:]])
    args = ["dsec-replay", "audit", str(path)]
    if body_region is not None:
        args += ["--body-region", body_region]
    if out is not None:
        args += ["--out", str(out)]
    if no_counterfactual:
        args.append("--no-counterfactual")
    if run is not None:
        defaults = AnalyzeOptions().run_dict()
        for key, flag in (("profile", "--profile"), ("urdf", "--urdf"), ("base", "--base"), ("primitives", "--primitives"),
                          ("time_base", "--time-base"), ("config", "--config")):  # fmt: skip
            value = run.run_dict()[key]
            if value != defaults[key] and value is not None:
                args += [flag, str(value)]
        args += [a for m in run.maps for a in ("--map", m)]
        args += [a for m in run.msg_paths for a in ("--msg-path", str(m))]
        args += [a for k, v in run.humans.items() for a in ("--human", f"{k}={v[0]:g},{v[1]:g},{v[2]:g}")]
    if fail_on_violation:
        args.append("--fail-on-violation")
    if force:
        args.append("--force")
    return shlex.join(args)


@run_options
def audit(
    path: Annotated[Path, typer.Argument(help="A recording: .bag, ROS 2 bag folder, .db3 or .mcap.")],
    run: AnalyzeOptions,
    body_region: Annotated[str | None, typer.Option(
        help="Judge every part as this ISO/TS 15066 region (e.g. hand), or PART=REGION[,PART=REGION].")] = None,
    out: Annotated[Path | None, typer.Option(help="Output folder (default reports/<recording name>/audit/).")] = None,
    fail_on_violation: Annotated[bool, typer.Option(
        "--fail-on-violation", help="Exit 4 when the overall verdict is FAIL.")] = False,
    no_counterfactual: Annotated[bool, typer.Option(
        "--no-counterfactual", help="Skip the BEC / DSEC-Aware re-simulations of the events.")] = False,
    force: Annotated[bool, typer.Option(help="Replace an existing audit.")] = False,
) -> None:
    """Audit every contact of the recorded run against ISO/TS 15066 (force, energy, speed), with the
    Danger Index, the E_j <= Ē_j record before contact and what BEC / DSEC-Aware would have done."""
    from dsec_replay.analysis import analyze_recording
    from dsec_replay.audit import FAIL, AuditOptions, audit_analysis, canonical
    from dsec_replay.outputs import claim_output
    from dsec_replay.progress import StepClock
    from dsec_replay.run_folder import write_audit

    target = out if out is not None else (
        Path("reports") / path.name.removesuffix(".bag").removesuffix(".mcap") / "audit")
    if not force and ((target / "audit.json").exists() or (target / "audit.md").exists()):
        raise OutputExistsError(f"{target} already holds an audit; use --force to replace it")
    command = _command_line(path, out, body_region, fail_on_violation, force, no_counterfactual, run)
    clock = StepClock(lambda line: typer.echo(line, err=True), prefix="dsec-replay audit: ")
    with claim_output(target, [path], force=force, kind="files"):
        clock.note(f"auditing {path.name} -> {target}")
        analysis = analyze_recording(path, replace(run, counterfactual=run.counterfactual and not no_counterfactual,
                                                   rerun=False), clock=clock)  # fmt: skip
        doc = audit_analysis(analysis, AuditOptions(body_region=body_region, command=command))
        write_audit(doc, target, force=force)
        clock.step("audit")
    shown = canonical(doc)
    table = Table(title=f"dsec-replay audit {path.name} -> {target}: {shown['overall']['verdict']}")
    for col in ("#", "body part", "robot link", "start (s)", "kind", "peak force (N)", "limit (N)", "verdict"):
        table.add_column(col, justify="right")
    for e in shown["events"]:
        peak = e["force"].get("peak_n")
        table.add_row(str(e["id"]), f"{e['body_part']} ({e['body_region']})", e["robot_link"], f"{e['start_s']:.3f}",
                      e["classification"]["kind"],
                      "n/a" if peak is None else f"{peak:.1f} ({e['force']['kind']})", f"{e['force']['limit_n']:.1f}",
                      e["verdict"])  # fmt: skip
    Console(width=max(Console().width, 110)).print(table)
    for note in shown["overall"]["notes"]:
        typer.echo(f"note: {note}")
    typer.echo(clock.budget(), err=True)
    if fail_on_violation and shown["overall"]["verdict"] == FAIL:
        raise ViolationError(f"audit FAIL: {shown['overall']['counts'][FAIL]} contact(s) outside ISO/TS 15066 limits")


def register(app: typer.Typer) -> None:
    """Add the command to the application."""
    app.command("audit")(audit)

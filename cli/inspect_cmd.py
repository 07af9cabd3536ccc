"""``dsec-replay inspect PATH...``: what is in each recording (Rich tables or one JSON document).

Exit codes: 0 every input read (possibly with warnings); 2 usage error; 3 at least one input
could not be read (the others are still reported; one stderr line per failed input).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.table import Table

from dsec_replay.errors import EXIT_INPUT
from dsec_replay_cli.console import Console
from dsec_replay_cli.options import RecordingOptions, recording_options


def _fmt(value: Any, spec: str) -> str:
    return "-" if value is None else format(value, spec)


def _size(n: int) -> str:
    size = float(n)
    for unit in ("B", "kB", "MB", "GB"):
        if size < 1000 or unit == "GB":
            return f"{size:.0f} {unit}" if unit == "B" else f"{size:.1f} {unit}"
        size /= 1000
    return f"{n} B"


def _render(console: Console, rep: dict[str, Any]) -> None:
    if rep.get("error"):
        return  # reported on stderr, one line per input
    console.print(
        f"[bold]{rep['path']}[/bold]  {rep['format']}  {_size(rep['size_bytes'])}  "
        f"duration {_fmt(rep['duration_s'], '.3f')} s  {rep['start_iso'] or '-'} -> {rep['end_iso'] or '-'}"
    )
    table = Table(show_edge=False, pad_edge=False)
    for col, just in (
        ("topic", "left"), ("type", "left"), ("count", "right"), ("rate Hz", "right"),
        ("jitter ms", "right"), ("max gap s", "right"), ("conn", "right"), ("time", "left"),
        ("skew med ms", "right"), ("skew max ms", "right"), ("decodable", "left"),
    ):  # fmt: skip
        table.add_column(col, justify=just)  # type: ignore[arg-type]
    for t in rep["topics"]:
        sk = rep["skew"].get(t["topic"], {})
        med = sk.get("skew_median_ns")
        mx = sk.get("skew_max_abs_ns")
        table.add_row(
            t["topic"], t["type"],
            str(t["count"]) if t["decoded"] == t["count"] or not t["decodable"]
            else f"{t['count']} [yellow]({t['decoded']} decoded)[/yellow]", _fmt(t["rate_hz"], ".2f"), _fmt(t["jitter_ms"], ".3f"),
            _fmt(t["max_gap_s"], ".3f"), str(t["connections"]), sk.get("used", "-"),
            _fmt(None if med is None else med / 1e6, ".3f"), _fmt(None if mx is None else mx / 1e6, ".3f"),
            "yes" if t["decodable"] else f"[red]no[/red]: {t['error'] or ''}",
        )  # fmt: skip
    console.print(table)
    roles = Table(show_edge=False, pad_edge=False, title="roles", title_justify="left")
    for col in ("role", "topic / frame", "how", "note"):
        roles.add_column(col)
    for role, m in rep["roles"].items():
        how = m["how"] + (" (--map)" if m.get("overridden") else "")
        style = "yellow" if m["how"] in ("type", "fallback") else ("red" if m["how"] == "missing" else "")
        roles.add_row(role, m["topic"] or m.get("frame") or "-", f"[{style}]{how}[/{style}]" if style else how, m["note"] or "")
    console.print(roles)
    if not rep.get("stamps", True):
        console.print("  time base: rates from log times (index); header stamps not read: --stamps decodes them "
                      "for header rates and skew")  # fmt: skip
    for topic, sk in rep["skew"].items():
        if sk.get("reason"):
            console.print(f"  time base {topic}: {sk['reason']}")
    h = rep["health"]
    state = [
        "indexed" if h["indexed"] else "[yellow]not indexed[/yellow]",
        "[red]truncated[/red]" if h["truncated"] else "complete",
    ]
    if h["recovered"]:
        state.append(f"[yellow]recovered {h['recovered_messages']} messages by linear scan[/yellow]")
    if h["damage_offset"] is not None:
        state.append(f"damage at byte {h['damage_offset']}")
    if h["skipped_chunks"]:
        state.append(f"[yellow]{h['skipped_chunks']} corrupt chunks skipped[/yellow]")
    console.print("  health: " + ", ".join(state))
    for topic, why in h["undecodable"].items():
        console.print(f"  [red]undecodable[/red] {topic}: {why}")
    for line in h["metadata_mismatch"]:
        console.print(f"  [yellow]metadata.yaml mismatch[/yellow]: {line}")
    for line in h["warnings"]:
        console.print(f"  [yellow]warning[/yellow]: {line}")
    console.print()


@recording_options
def inspect(
    paths: Annotated[list[Path], typer.Argument(metavar="PATH", help="Recordings: .bag, .mcap, .db3 files or ROS 2 bag folders.")],
    run: RecordingOptions,
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON document (schema_version 1).")] = False,
    stamps: Annotated[bool, typer.Option("--stamps", help="Decode every message: rates from header stamps and "
                                         "header-vs-log skew (default: counts and rates from the index, no decoding).")
                      ] = False,
) -> None:
    """Show format, topics (count, rate, jitter, gaps), matched roles, time-base skew and health."""
    from dsec_replay.io.inspect import inspect_paths

    result = inspect_paths(
        paths, profile=run.profile, overrides=list(run.maps), msg_paths=list(run.msg_paths) or None,
        time_base=run.time_base, stamps=stamps,
    )
    if as_json:
        typer.echo(json.dumps(result.document, indent=2, allow_nan=False))
    else:
        console = Console(width=max(Console().width, 160))
        for rep in result.document["files"]:
            _render(console, rep)
    for path, err in result.failed:
        del path  # the message names the path
        typer.echo(f"dsec-replay: error: {err}", err=True)
    if result.failed:
        raise typer.Exit(EXIT_INPUT)


def register(app: typer.Typer) -> None:
    """Add the ``inspect`` command to ``app``."""
    app.command("inspect")(inspect)

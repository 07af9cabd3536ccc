"""Group keys of a run: the manifest CSV, ``--tag`` constants and the recording's run info.

Also the task kind of a run (collision or guidance: which of Table II / III it enters) and the
manifest's per-file run options.
"""

from __future__ import annotations

import csv
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from dsec_replay.errors import InputError, UsageError

if TYPE_CHECKING:
    from dsec_replay.options import AnalyzeOptions

MISSING = "n/a"
#: Manifest columns that set a run option for that file (the rest are group keys).
MANIFEST_RUN_OPTIONS = ("profile", "urdf", "base", "primitives", "time_base", "map", "msg_path", "config")
RECORDING_SUFFIXES = (".bag", ".mcap", ".db3", ".active")
#: Run-info scenarios that are guidance tasks (the operator pushes the robot on purpose); every
#: other named scenario is a collision task. A ``task`` key (manifest, ``--tag``, run info)
#: overrides this.
GUIDANCE_SCENARIOS = frozenset({"guidance", "wall_slide"})
TASK_KINDS = ("collision", "guidance", "unknown")


def stem(path: Path) -> str:
    """The file or folder name without a recording suffix (``run.bag`` -> ``run``)."""
    name = path.name
    for suffix in RECORDING_SUFFIXES:
        name = name.removesuffix(suffix)
    return name


def load_manifest(path: Path) -> dict[str, dict[str, str]]:
    """A CSV manifest: column ``file`` (a file name or path) and one column per key.

    Returns ``{file: {key: value}}``. Raises InputError (unreadable) or UsageError (no
    ``file`` column).
    """
    try:
        with path.open(newline="") as fh:
            reader = csv.DictReader(fh)
            fields = [f.strip() for f in (reader.fieldnames or [])]
            rows = list(reader)
    except (OSError, UnicodeDecodeError, csv.Error) as err:
        msg = f"{path}: cannot read the manifest ({err})"
        raise InputError(msg) from err
    if "file" not in fields:
        msg = f"{path}: the manifest needs a 'file' column (columns: {', '.join(fields) or 'none'})"
        raise UsageError(msg)
    out: dict[str, dict[str, str]] = {}
    for row in rows:
        clean = {(k or "").strip(): (v or "").strip() for k, v in row.items()}
        name = clean.pop("file")
        if name:
            out[name] = clean
    return out


def parse_tags(items: Iterable[str]) -> dict[str, str]:
    """``KEY=VALUE`` strings to a dict (UsageError on a malformed one)."""
    tags: dict[str, str] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            msg = f"--tag wants KEY=VALUE, got {item!r}"
            raise UsageError(msg)
        tags[key.strip()] = value.strip()
    return tags


def manifest_row(manifest: Mapping[str, Mapping[str, str]], path: Path) -> Mapping[str, str]:
    """The manifest row of a recording: matched by the path as given, the file name, or the name
    without ``.bag`` / ``.mcap`` / ``.db3``; empty when none matches."""
    for candidate in (str(path), path.as_posix(), path.name, stem(path)):
        if candidate in manifest:
            return manifest[candidate]
    return {}


def lookup(info: Any, key: str) -> Any:
    """A run-info value by key; a dotted key (``drawn.base_speed_mps``) descends into dicts."""
    if not isinstance(info, dict):
        return None
    if key in info:
        return info[key]
    head, _, rest = key.partition(".")
    if rest and isinstance(info.get(head), dict):
        return lookup(info[head], rest)
    return None


def key_value(key: str, row: Mapping[str, str], tags: Mapping[str, str], run_info: Any) -> str | None:
    """One key of one run: the manifest value, else the tag, else the run info (None: nowhere)."""
    if row.get(key):
        return row[key]
    if key in tags:
        return tags[key]
    v = lookup(run_info, key)
    return None if v is None else str(v)


def group_values(
    path: Path,
    run_info: Any,
    group_by: Sequence[str],
    tags: Mapping[str, str],
    manifest: Mapping[str, Mapping[str, str]],
) -> dict[str, str]:
    """The group of one run: per key, the manifest value, else the tag, else the run info
    (``"n/a"`` when found nowhere)."""
    row = manifest_row(manifest, path)
    return {k: v if (v := key_value(k, row, tags, run_info)) is not None else MISSING for k in group_by}


def task_kind(path: Path, run_info: Any, tags: Mapping[str, str], manifest: Mapping[str, Mapping[str, str]]) -> str:
    """``collision``, ``guidance`` or ``unknown``: the ``task`` key (manifest, tag, run info) when it
    names one of them, else ``guidance`` for the scenarios of :data:`GUIDANCE_SCENARIOS`,
    ``collision`` for any other named scenario and ``unknown`` without a scenario."""
    row = manifest_row(manifest, path)
    task = key_value("task", row, tags, run_info)
    if task is not None:
        task = task.strip().lower()
        return task if task in TASK_KINDS else "unknown"
    scenario = key_value("scenario", row, tags, run_info)
    if scenario is None or scenario == MISSING:
        return "unknown"
    return "guidance" if scenario in GUIDANCE_SCENARIOS else "collision"


def options_for_row(options: AnalyzeOptions, row: Mapping[str, str]) -> AnalyzeOptions:
    """The run options of one recording: the command's, with the manifest row's run-option
    columns (``profile``, ``urdf``, ``base``, ``primitives``, ``time_base``, ``map`` and ``msg_path``
    as ``;``-separated lists, ``config`` a TOML file) where they are not empty."""
    from dataclasses import replace

    from dsec_replay.options import load_config

    changes: dict[str, Any] = {}
    for key in ("profile", "base", "time_base"):
        if row.get(key):
            changes[key] = row[key].strip()
    for key in ("urdf", "primitives"):
        if row.get(key):
            changes[key] = Path(row[key].strip())
    if row.get("map"):
        changes["maps"] = tuple(options.maps) + tuple(m.strip() for m in row["map"].split(";") if m.strip())
    if row.get("msg_path"):
        changes["msg_paths"] = tuple(options.msg_paths) + tuple(Path(m.strip()) for m in row["msg_path"].split(";") if m.strip())
    out = replace(options, **changes) if changes else options
    if row.get("config"):
        out = load_config(Path(row["config"].strip()), out)
    return out

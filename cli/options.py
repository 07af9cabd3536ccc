"""The run options, defined once and shared by every command that reads a recording.

:func:`run_options` adds ``--profile``, ``--config``, ``--map``, ``--urdf``, ``--base``,
``--primitives``, ``--human``, ``--msg-path`` and ``--time-base`` to a command and hands it one
validated :class:`dsec_replay.options.AnalyzeOptions` as its ``run`` argument (``--config`` applied);
:func:`recording_options` adds the subset that only reads recordings (``--profile``, ``--map``,
``--msg-path``, ``--time-base``) and hands a :class:`RecordingOptions`. The parameters exist once,
here, so the commands cannot drift apart.
"""

from __future__ import annotations

import functools
import inspect
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any

import typer

from dsec_replay.errors import UsageError
from dsec_replay.options import AnalyzeOptions, load_config

DEFAULT_PROFILE = "ridgeback-6dof"

_RECORDING = [
    ("profile", Annotated[str, typer.Option("--profile", metavar="P",
     help="Role profile: a packaged name or a TOML file mapping roles to topics.")], DEFAULT_PROFILE),
    ("map_", Annotated[list[str] | None, typer.Option("--map", metavar="ROLE=TOPIC[:FIELDS]",
     help="Map a role to a topic (repeatable; humans.<part>=TOPIC too; docs/ingestion.md).")], None),
    ("msg_path", Annotated[list[Path] | None, typer.Option("--msg-path", metavar="DIR",
     help="Folder with extra .msg/.idl definitions (repeatable).")], None),
    ("time_base", Annotated[str, typer.Option("--time-base", metavar="header|log",
     help="header (stamps; log time where a topic has none) or log.")], "header"),
]  # fmt: skip
_MODEL = [
    ("config", Annotated[Path | None, typer.Option("--config", metavar="FILE",
     help="TOML file of run and analysis parameters (docs/analyze.md).")], None),
    ("urdf", Annotated[Path | None, typer.Option("--urdf", metavar="FILE",
     help="URDF overriding the recording's /robot_description.")], None),
    ("base", Annotated[str, typer.Option("--base", metavar="planar|fixed", help="planar (mobile base) or fixed.")],
     "planar"),
    ("primitives", Annotated[Path | None, typer.Option("--primitives", metavar="FILE",
     help="Collision primitives TOML overriding the URDF's geometry (docs/model.md).")], None),
    ("human", Annotated[list[str] | None, typer.Option("--human", metavar="PART=X,Y,Z",
     help="A body part at a fixed place (m, world frame; repeatable).")], None),
    ("strict", Annotated[bool, typer.Option("--strict",
     help="Any lost data (skipped chunk, recovered or cut-short file, dropped samples) is an error (exit 3).")], False),
]  # fmt: skip


@dataclass(frozen=True)
class RecordingOptions:
    """The reading subset of the run options (``inspect``)."""

    profile: str = DEFAULT_PROFILE
    maps: tuple[str, ...] = ()
    msg_paths: tuple[Path, ...] = ()
    time_base: str = "header"


def parse_humans(items: list[str]) -> dict[str, tuple[float, float, float]]:
    """``PART=X,Y,Z`` items (m) -> {part: (x, y, z)}; a malformed item is a usage error."""
    out: dict[str, tuple[float, float, float]] = {}
    for item in items:
        try:
            name, xyz = item.split("=", 1)
            x, y, z = (float(c) for c in xyz.split(","))
        except ValueError:
            msg = f"--human wants PART=X,Y,Z (m, world frame), got {item!r}"
            raise UsageError(msg) from None
        if not all(math.isfinite(c) and abs(c) <= MAX_COORDINATE_M for c in (x, y, z)):
            msg = f"--human {item!r}: coordinates must be finite and within {MAX_COORDINATE_M:g} m of the origin"
            raise UsageError(msg)
        part = name.strip()
        _check_part(part)
        out[part] = (x, y, z)
    return out


#: A fixed body part further than this from the world origin (m) is a typo, not a place.
MAX_COORDINATE_M = 1.0e4


def _check_part(part: str) -> None:
    """A --human part must name an ISO/TS 15066 body region (or an alias): else exit 2."""
    from dsec_replay.errors import DsecReplayError
    from dsec_replay.physics.body_model import load_body_model

    try:
        load_body_model().region(part)
    except DsecReplayError as err:
        msg = f"--human {part}: {err}"
        raise UsageError(msg) from None


def parse_controllers(text: str) -> tuple[str, ...]:
    """``--controllers fi,bec,dsec`` -> a non-empty tuple (unknown names are checked by the options)."""
    names = tuple(c.strip() for c in text.split(",") if c.strip())
    if not names:
        msg = f"--controllers wants a comma-separated list of fi, bec, dsec, got {text!r}"
        raise UsageError(msg)
    return names


def _inject(func: Callable[..., Any], specs: list[tuple[str, Any, Any]], build: Callable[[dict[str, Any]], Any]
            ) -> Callable[..., Any]:  # fmt: skip
    sig = inspect.signature(func, eval_str=True)  # Typer needs the Annotated objects, not strings
    params = [p for p in sig.parameters.values() if p.name != "run"]
    names = {p.name for p in params}
    clash = [n for n, _, _ in specs if n in names]
    if clash:
        msg = f"{func.__name__} already has the shared run options {clash}"
        raise TypeError(msg)
    extra = [inspect.Parameter(n, inspect.Parameter.KEYWORD_ONLY, default=d, annotation=a) for n, a, d in specs]
    keyword = [p.replace(kind=inspect.Parameter.KEYWORD_ONLY) if p.kind == inspect.Parameter.POSITIONAL_OR_KEYWORD
               and p.default is not inspect.Parameter.empty else p for p in params]  # fmt: skip
    positional = [p for p in keyword if p.kind != inspect.Parameter.KEYWORD_ONLY]
    rest = [p for p in keyword if p.kind == inspect.Parameter.KEYWORD_ONLY]

    @functools.wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        shared = {n: kwargs.pop(n) for n, _, _ in specs if n in kwargs}
        return func(*args, run=build(shared), **kwargs)

    wrapper.__signature__ = sig.replace(parameters=[*positional, *rest, *extra])  # type: ignore[attr-defined]
    return wrapper


def _recording(shared: dict[str, Any]) -> RecordingOptions:
    for folder in shared.get("msg_path") or ():
        if not Path(folder).is_dir():
            msg = f"--msg-path {folder}: not a folder (give a folder of .msg/.idl definitions)"
            raise UsageError(msg)
    return RecordingOptions(
        profile=shared.get("profile", DEFAULT_PROFILE), maps=tuple(shared.get("map_") or ()),
        msg_paths=tuple(shared.get("msg_path") or ()), time_base=shared.get("time_base", "header"),
    )  # fmt: skip


def _analyze(shared: dict[str, Any]) -> AnalyzeOptions:
    rec = _recording(shared)
    options = AnalyzeOptions(
        profile=rec.profile, maps=rec.maps, msg_paths=rec.msg_paths, time_base=rec.time_base,
        urdf=shared.get("urdf"), base=shared.get("base", "planar"), primitives=shared.get("primitives"),
        humans=parse_humans(shared.get("human") or []), strict=bool(shared.get("strict", False)),
    )  # fmt: skip
    config = shared.get("config")
    return options if config is None else load_config(config, options)


def run_options(func: Callable[..., Any]) -> Callable[..., Any]:
    """Add the full shared run-option set to a command; it receives ``run: AnalyzeOptions``."""
    return _inject(func, _RECORDING + _MODEL, _analyze)


def recording_options(func: Callable[..., Any]) -> Callable[..., Any]:
    """Add the recording subset to a command; it receives ``run: RecordingOptions``."""
    return _inject(func, _RECORDING, _recording)

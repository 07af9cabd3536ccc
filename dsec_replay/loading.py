"""A recording -> a :class:`LoadedRun`: the run table, the robot model, its collision geometry and the body model.

The first step of ``analyze`` (:mod:`dsec_replay.analysis`), shared with ``sweep`` and the batch
(whose cache of extracted columns replaces :func:`read_run_table`, :data:`ReadTable`): the model
is the recording's ``/robot_description`` (``--urdf`` overrides, the packaged default is the last
fallback; the packaged default's URDF gets the default model with its reflected rotor inertia),
the primitives are resolved from the URDF (its collision meshes as convex hulls through coal
when it has them), and ``--strict`` refuses a run that lost data. No physics here.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from dsec_replay.errors import InputError, ModelError, UsageError
from dsec_replay.io.profile import apply_map, load_profile
from dsec_replay.io.readers import open_recording, open_recordings
from dsec_replay.io.runtable import (
    ABSENT_PARTS,
    BASE_FROM_TF,
    NO_BASE_POSE,
    RunTable,
    absent_parts_warning,
    part_warning_prefix,
)
from dsec_replay.io.runtable_build import build_run_table
from dsec_replay.model.collision import resolve_primitives, scan_urdf_collisions
from dsec_replay.model.primitives import Primitive
from dsec_replay.model.robot import RobotModel
from dsec_replay.options import AnalyzeOptions
from dsec_replay.physics.body_model import load_body_model


@dataclass(frozen=True)
class LoadedRun:
    """A recording read into its run table, with the robot model, primitives and body model."""

    recording: Any
    run_table: RunTable
    model: RobotModel
    model_source: str
    primitives: list[Primitive]
    primitives_source: str
    body_model: Any
    geometry: list[dict[str, Any]] = field(default_factory=list)


def read_run_table(paths: list[Path], options: AnalyzeOptions) -> tuple[Any, RunTable]:
    """Open the recording (or the files of one run) and build its aligned run table."""
    msg_paths = [Path(p) for p in options.msg_paths] or None
    if len(paths) == 1:
        recording = open_recording(paths[0], msg_paths=msg_paths)
    else:
        recording = open_recordings(paths, msg_paths=msg_paths)
    profile = apply_map(load_profile(options.profile), list(options.maps))
    return recording, build_run_table(recording, profile, urdf_override=options.urdf, time_base=options.time_base)


#: ``load_run``'s reader: :func:`read_run_table`, or the batch's cache of extracted columns
#: (:func:`dsec_replay.batch.columns.cached_reader`).
ReadTable = Callable[[list[Path], AnalyzeOptions], tuple[Any, RunTable]]


def load_run(path: Path | Sequence[Path], options: AnalyzeOptions, *, read: ReadTable = read_run_table) -> LoadedRun:
    """Read a recording (or several files of one run) and resolve the robot model and collision
    primitives with the run options (no physics yet)."""
    paths = [Path(path)] if isinstance(path, (str, Path)) else [Path(p) for p in path]
    if not paths:
        msg = "no recording given"
        raise UsageError(msg)
    recording, rt = read(paths, options)
    if options.strict:
        refuse_lost_data(rt)
    model, model_source = resolve_model(rt, options)
    if options.armature:
        model.set_armature({**model.armature, **options.armature})
    primitives, prim_source = resolve_primitives(model.link_names, model.urdf_text, options.primitives)
    geometry: list[dict[str, Any]] = []
    if options.primitives is None and scan_urdf_collisions(model.urdf_text).skipped_meshes:
        primitives, prim_source, geometry = with_meshes(model, options, list(primitives), prim_source, rt)
    return LoadedRun(recording, rt, model, model_source, list(primitives), prim_source, load_body_model(), geometry)


def run_warnings(rt: RunTable, options: AnalyzeOptions, model: RobotModel) -> list[str]:
    """The run table's warnings that still hold for this run (metrics.json ``warnings``; the
    table is read before the run's options apply: the batch caches it for any of them). A part
    ``--human`` places is not listed as without data, nor warned about its recorded track (the
    placement replaces it); a fixed base needs no base pose, from odometry or TF."""
    given = set(options.humans)
    humans = rt.header.get("humans") or {}
    absent = [name for name, info in humans.items() if not info.get("present") and name not in given]
    placed = tuple(part_warning_prefix(name) for name in sorted(given))
    fixed = model.base == "fixed"
    out: list[str] = []
    for warning in rt.header.get("warnings", []):
        if warning.startswith(ABSENT_PARTS):
            if not humans:
                out.append(warning)  # no per-part entries to refine it by: kept as read
            elif absent:
                out.append(absent_parts_warning(absent))
        elif placed and warning.startswith(placed):
            continue
        elif fixed and warning.startswith((NO_BASE_POSE, BASE_FROM_TF)):
            continue
        else:
            out.append(warning)
    return out


def input_sha256(path: Path) -> str:
    """SHA-256 (hex) of a recording: the file's bytes, or a folder's files in sorted path order
    (metrics.json ``input.sha256``; the report cache and the sweep use the same digest)."""
    digest = hashlib.sha256()
    files = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
    for f in files:
        with f.open("rb") as fh:
            while block := fh.read(1 << 20):
                digest.update(block)
    return digest.hexdigest()


def resolve_model(rt: RunTable, options: AnalyzeOptions) -> tuple[RobotModel, str]:
    default = RobotModel.default(base=options.base)
    if options.urdf is not None:
        return RobotModel.from_urdf_file(options.urdf, base=options.base), "file"
    text = rt.urdf_text
    if text is None:
        return default, "default"
    if hashlib.sha256(text.encode()).hexdigest() == default.urdf_sha256:
        return default, "recording"  # the packaged default, with its reflected rotor inertia
    return RobotModel.from_urdf_string(text, base=options.base), "recording"


def package_dirs(urdf: Path | None) -> list[Path]:
    """Where ``package://`` meshes are searched: the URDF file's ancestors (a URDF inside its
    package tree finds its meshes), then ROS_PACKAGE_PATH (in :mod:`dsec_replay.model.meshes`)."""
    if urdf is None:
        return []
    parents = list(Path(urdf).resolve().parents)
    return parents[:8]


def with_meshes(
    model: RobotModel, options: AnalyzeOptions, primitives: list[Primitive], source: str, rt: RunTable
) -> tuple[list[Primitive], str, list[dict[str, Any]]]:
    """Add the URDF's collision meshes (as convex hulls, through coal) to its primitives; where
    the mesh files cannot be found, keep the primitives and say so in the warnings."""
    from dsec_replay.model.meshes import load_collision_geometry, mesh_primitives

    warnings = rt.header.setdefault("warnings", [])
    try:
        geom = load_collision_geometry(model, options.urdf if options.urdf is not None else model.urdf_text,
                                       package_dirs=package_dirs(options.urdf))  # fmt: skip
    except ModelError as err:
        warnings.append(f"collision meshes not used: {err}; give the URDF with its meshes (--urdf FILE) "
                        "or a --primitives file")  # fmt: skip
        return primitives, source, []
    meshes = mesh_primitives(geom)
    mesh_links = {p.link for p in meshes}
    kept = [p for p in primitives if not (source == "fallback" and p.link in mesh_links)]
    warnings.extend(f"collision geometry: {w}" for w in geom.warnings)
    report = [{"link": lk.link, "geometry": list(lk.kinds), "description": lk.summary} for lk in geom.links]
    return kept + meshes, ("urdf+meshes" if source != "fallback" else "meshes+fallback"), report


def refuse_lost_data(rt: RunTable) -> None:
    """``--strict``: any lost or recovered data is an error (exit 3) naming the first loss."""
    h = rt.header.get("health") or {}
    lost = list(h.get("lost") or [])
    problems = [str(x.get("what")) for x in lost]
    if h.get("truncated"):
        problems.append("the recording is cut short (no complete index/footer)")
    if h.get("recovered") and not problems:
        problems.append("messages were recovered by a linear scan (the index was unusable)")
    problems += [str(w) for w in rt.header.get("clock", {}).get("problems", [])]
    if problems:
        msg = f"--strict: the recording lost data ({len(problems)} problem(s)); first: {problems[0]}"
        raise InputError(msg)

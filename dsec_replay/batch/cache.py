"""The per-run cache of ``report``: ``<out>/runs/<name>-<sha8>/{metrics.json,cache_key.json}``.

A cached ``metrics.json`` is reused when its key (:func:`cache_key`: input sha256 + analysis
config + tool version + code digest + the ``metrics.json`` schema version + the versions of the
computing libraries) is unchanged, the file hashes to the digest recorded with it and has that
schema, and the collision meshes the run's URDF named still resolve to the same content. The
run tables (extracted columns) are cached beside it: :mod:`dsec_replay.batch.columns`.
"""

from __future__ import annotations

import functools
import hashlib
import json
import math
import os
import re
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from dsec_replay import __version__
from dsec_replay.batch.manifest import stem
from dsec_replay.outputs import atomic_write

if TYPE_CHECKING:
    from dsec_replay.options import AnalyzeOptions

_CODE_SUFFIXES = (".py", ".toml", ".yaml", ".yml", ".json", ".urdf", ".csv", ".msg", ".stl", ".dae", ".obj", ".so", ".c", ".cpp", ".pyx")
#: Code that only groups, tabulates or draws the batch (it never changes a run's metrics): left
#: out of :func:`code_sha256`, relative to the ``dsec_replay`` package.
TABLE_CODE = ("batch/", "metrics/tables.py", "render/tables.py", "render/batch_figures.py")
#: Message definition files of a ``--msg-path`` folder that enter the key.
MSG_SUFFIXES = (".msg", ".idl")
#: Libraries whose version enters the key (:func:`library_versions`).
RESULT_LIBRARIES = ("pin", "coal", "numpy", "scipy", "pandas", "numba", "rosbags", "mcap", "pyarrow")
#: Environment variables that change a result (where ``package://`` meshes are found).
RESULT_ENVIRONMENT = ("ROS_PACKAGE_PATH",)
_code_digests: dict[tuple[str, ...] | None, str] = {}


def input_sha256(path: Path) -> str:
    """SHA-256 (hex) of a recording (``metrics.json`` ``input.sha256``; see loading.input_sha256)."""
    from dsec_replay.loading import input_sha256 as digest

    return digest(path)


def metrics_schema_version() -> int:
    """Schema version of the per-run ``metrics.json`` (part of the cache key)."""
    from dsec_replay.analysis import SCHEMA_VERSION

    return SCHEMA_VERSION


def _file_entry(path: Path) -> dict[str, str]:
    """A file option by its content: ``{path, sha256}`` (sha256 ``missing`` when no file)."""
    return {"path": str(path), "sha256": input_sha256(path) if path.is_file() else "missing"}


def _msg_folder_sha256(folder: Path) -> str:
    """sha256 of a message-definition folder: the relative names and contents of its ``.msg`` /
    ``.idl`` files, in sorted order (``missing`` when it is no folder)."""
    if not folder.is_dir():
        return "missing"
    digest = hashlib.sha256()
    for f in sorted(p for p in folder.rglob("*") if p.is_file() and p.suffix in MSG_SUFFIXES):
        digest.update(f.relative_to(folder).as_posix().encode() + b"\0" + f.read_bytes() + b"\0")
    return digest.hexdigest()


def reading_config(options: AnalyzeOptions) -> dict[str, Any]:
    """The options that change a run table (the column cache's key), as plain JSON values: the
    profile by name or by file content, the ``--map`` items, the ``--urdf`` file's content, the
    time base and the message-definition folders' content."""
    profile: Any = options.profile
    if Path(options.profile).is_file():
        profile = _file_entry(Path(options.profile))
    return {
        "profile": profile,
        "maps": list(options.maps),
        "urdf": None if options.urdf is None else _file_entry(Path(options.urdf)),
        "time_base": options.time_base,
        "msg_paths": [{"path": str(p), "sha256": _msg_folder_sha256(Path(p))} for p in options.msg_paths],
    }


@functools.cache
def library_versions() -> dict[str, str]:
    """Versions of the libraries that compute or read (part of the key: a new Pinocchio or
    numpy may move a result in its last digits)."""
    from importlib.metadata import PackageNotFoundError, version

    out = {}
    for name in RESULT_LIBRARIES:
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = "absent"
    return out


def options_config(options: AnalyzeOptions) -> dict[str, Any]:
    """The analysis configuration as plain JSON values (part of the cache key).

    Files enter by their content (sha256), not only their path: ``--urdf``, ``--primitives``,
    ``--config``, a profile file and the message-definition folders. The body model is the
    packaged ISO/TS 15066 table (in :func:`code_sha256`); the collision meshes a URDF names are
    checked when a cached result is looked up (:func:`mesh_dependencies`).
    """
    run = options.run_dict()
    for key in ("primitives", "config"):  # files enter by their content too
        if run[key] is not None and Path(run[key]).is_file():
            run[key] = {"path": run[key], "sha256": input_sha256(Path(run[key]))}
    return {
        **run,
        **reading_config(options),
        "humans": {k: list(v) for k, v in sorted(options.humans.items())},
        "controllers": list(options.controllers),
        "counterfactual": options.counterfactual,
        "sensitivity": options.sensitivity,
        "law": options.law.as_dict(),
        "environment": {var: os.environ.get(var) for var in RESULT_ENVIRONMENT},
    }


def _package_dirs(urdf: str | None) -> list[Path]:
    from dsec_replay.loading import package_dirs as dirs

    return dirs(Path(urdf) if urdf is not None else None)


def _resolved_mesh(filename: str, link: str, urdf: str | None) -> dict[str, Any]:
    """One mesh a URDF names: where it resolves now (ROS_PACKAGE_PATH, the URDF's folder) and the
    sha256 of that file (both None when it cannot be found)."""
    from dsec_replay.errors import ModelError
    from dsec_replay.model.meshes import _resolve_mesh

    try:
        path = _resolve_mesh(filename, link, Path(urdf) if urdf is not None else None, _package_dirs(urdf))
    except ModelError:
        return {"filename": filename, "link": link, "path": None, "sha256": None}
    return {"filename": filename, "link": link, "path": str(path), "sha256": input_sha256(path)}


def mesh_dependencies(urdf_text: str | None, urdf: str | None) -> dict[str, Any]:
    """The collision meshes of the URDF a run used, as resolved by the analysis (part of a cached
    result's record: :func:`load_cached` resolves and digests them again)."""
    import xml.etree.ElementTree as ET

    meshes: list[dict[str, Any]] = []
    if urdf_text:
        try:
            root = ET.fromstring(urdf_text)
        except ET.ParseError:
            root = None
        for link_el in root.iter("link") if root is not None else ():
            for mesh in link_el.findall("collision/geometry/mesh"):
                meshes.append(_resolved_mesh(mesh.get("filename", ""), link_el.get("name", ""), urdf))
    return {"urdf": urdf, "meshes": meshes}


def dependencies_unchanged(depends: Any) -> bool:
    """True when every mesh recorded by :func:`mesh_dependencies` resolves to the same file with
    the same content as when the result was computed."""
    if not isinstance(depends, dict) or not isinstance(depends.get("meshes"), list):
        return False
    urdf = depends.get("urdf")
    for entry in depends["meshes"]:
        if not isinstance(entry, dict):
            return False
        now = _resolved_mesh(str(entry.get("filename", "")), str(entry.get("link", "")), urdf)
        if now != entry:
            return False
    return True


def code_sha256(include: tuple[str, ...] | None = None) -> str:
    """SHA-256 (hex) of the installed ``dsec_replay`` package (sources, compiled extensions and
    packaged data).

    Part of the cache key, so a changed analysis (a development checkout) never reuses results
    computed by other code under the same version number. :data:`TABLE_CODE` is left out;
    ``include`` (paths relative to the package, a folder ending in ``/``) keeps only those files
    (the column cache's reading code). Computed once per process and ``include``.
    """
    if include not in _code_digests:
        root = Path(__file__).resolve().parents[1]
        digest = hashlib.sha256()
        for f in sorted(p for p in root.rglob("*") if p.is_file() and p.suffix in _CODE_SUFFIXES):
            rel = f.relative_to(root).as_posix()
            if rel.startswith(TABLE_CODE) or "__pycache__" in rel:
                continue
            if include is not None and not rel.startswith(include):
                continue
            digest.update(rel.encode() + b"\0")
            digest.update(f.read_bytes())
        _code_digests[include] = digest.hexdigest()
    return _code_digests[include]


def cache_key(sha256: str, config: Mapping[str, Any]) -> str:
    """SHA-256 (hex) of the input digest, the analysis config, the tool version, the code digest,
    the ``metrics.json`` schema version and the versions of :data:`RESULT_LIBRARIES`."""
    record = {"input_sha256": sha256, "config": config, "tool_version": __version__, "code_sha256": code_sha256(),
              "metrics_schema_version": metrics_schema_version(), "libraries": library_versions()}  # fmt: skip
    blob = json.dumps(record, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()


def run_name(path: Path, sha256: str) -> str:
    """``<name>-<sha8>``: the cache folder of one recording under ``<out>/runs/``; the name is the
    recording's stem with every character outside ``[A-Za-z0-9._-]`` replaced by ``_`` and no
    leading dot (a file name from a third party never becomes markup, a hidden or a parent folder)."""
    safe = re.sub(r"[^A-Za-z0-9._-]", "_", stem(path)).lstrip(".") or "run"
    return f"{safe[:80]}-{sha256[:8]}"


def clean_json(obj: Any) -> Any:
    """Non-finite floats become null (JSON has no NaN/inf)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: clean_json(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [clean_json(v) for v in obj]
    return obj


def json_default(obj: Any) -> Any:
    """``json.dumps`` fallback: numpy scalars as numbers, anything else as its text."""
    if hasattr(obj, "item"):
        return obj.item()
    return str(obj)


def plain_json(obj: Any) -> Any:
    """``obj`` as plain JSON values (non-finite floats null)."""
    return clean_json(json.loads(json.dumps(clean_json(obj), default=json_default)))


@dataclass
class Job:
    """One recording to analyze: its digest, cache folder and key."""

    path: Path
    sha256: str
    name: str
    key: str
    folder: Path


def load_cached(job: Job) -> dict[str, Any] | None:
    """The cached metrics of ``job`` when its key, schema and content digest match and the
    collision meshes it used are unchanged, else None.

    ``cache_key.json`` records the sha256 of the ``metrics.json`` it was stored with: a cache
    edited by hand (or damaged) no longer matches and the run is analyzed again.
    """
    key_file = job.folder / "cache_key.json"
    metrics_file = job.folder / "metrics.json"
    if not (key_file.is_file() and metrics_file.is_file()):
        return None
    try:
        stored = json.loads(key_file.read_text())
        if not isinstance(stored, dict) or stored.get("key") != job.key:
            return None
        raw = metrics_file.read_bytes()
        if stored.get("metrics_sha256") != hashlib.sha256(raw).hexdigest():
            return None
        metrics: dict[str, Any] = json.loads(raw)
    except (OSError, ValueError):
        return None
    if "depends" in stored and not dependencies_unchanged(stored["depends"]):
        return None
    if not isinstance(metrics, dict) or metrics.get("schema_version") != metrics_schema_version():
        return None
    return metrics


def store(job: Job, metrics: Mapping[str, Any], config: Mapping[str, Any], depends: Mapping[str, Any] | None = None) -> None:
    """Write ``metrics.json`` then ``cache_key.json`` (the key last: a key on disk always matches);
    ``depends``: the run's collision meshes (:func:`mesh_dependencies`), checked on lookup."""
    (job.folder / "cache_key.json").unlink(missing_ok=True)
    text = json.dumps(metrics, indent=2) + "\n"
    atomic_write(job.folder / "metrics.json", text)
    record = {"key": job.key, "input_sha256": job.sha256, "config": config, "tool_version": __version__,
              "metrics_sha256": hashlib.sha256(text.encode()).hexdigest(),
              "code_sha256": code_sha256(), "metrics_schema_version": metrics_schema_version(),
              "libraries": library_versions()}  # fmt: skip
    if depends is not None:
        record["depends"] = dict(depends)
    atomic_write(job.folder / "cache_key.json", json.dumps(record, indent=2, sort_keys=True) + "\n")

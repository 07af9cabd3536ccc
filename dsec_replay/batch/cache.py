"""The per-run cache of ``report``: ``<out>/runs/<name>-<sha8>/{metrics.json,cache_key.json}``.

A cached ``metrics.json`` is reused when its key (input sha256 + analysis config + tool version +
code digest + the ``metrics.json`` schema version) is unchanged and the file has that schema.
"""

from __future__ import annotations

import hashlib
import json
import math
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

_CODE_SUFFIXES = (".py", ".toml", ".yaml", ".yml", ".json", ".urdf", ".csv")
#: Code that only groups, tabulates or draws the batch (it never changes a run's metrics): left
#: out of :func:`code_sha256`, relative to the ``dsec_replay`` package.
TABLE_CODE = ("batch/", "metrics/tables.py", "render/tables.py", "render/batch_figures.py")
_code_digest: str | None = None


def input_sha256(path: Path) -> str:
    """SHA-256 (hex) of a recording (``metrics.json`` ``input.sha256``; see analysis.input_sha256)."""
    from dsec_replay.analysis import input_sha256 as digest

    return digest(path)


def metrics_schema_version() -> int:
    """Schema version of the per-run ``metrics.json`` (part of the cache key)."""
    from dsec_replay.analysis import SCHEMA_VERSION

    return SCHEMA_VERSION


def options_config(options: AnalyzeOptions) -> dict[str, Any]:
    """The analysis configuration as plain JSON values (part of the cache key).

    A ``--urdf`` file enters by its content (sha256), not only its path.
    """
    urdf: dict[str, str] | None = None
    if options.urdf is not None:
        urdf_path = Path(options.urdf)
        urdf = {"path": str(urdf_path), "sha256": input_sha256(urdf_path) if urdf_path.is_file() else "missing"}
    run = options.run_dict()
    for key in ("primitives", "config"):  # files enter by their content too
        if run[key] is not None and Path(run[key]).is_file():
            run[key] = {"path": run[key], "sha256": input_sha256(Path(run[key]))}
    return {
        **run,
        "urdf": urdf,
        "humans": {k: list(v) for k, v in sorted(options.humans.items())},
        "controllers": list(options.controllers),
        "counterfactual": options.counterfactual,
        "sensitivity": options.sensitivity,
        "law": options.law.as_dict(),
    }


def code_sha256() -> str:
    """SHA-256 (hex) of the installed ``dsec_replay`` package (sources and packaged data).

    Part of the cache key, so a changed analysis (a development checkout) never reuses results
    computed by other code under the same version number. :data:`TABLE_CODE` is left out.
    Computed once per process.
    """
    global _code_digest
    if _code_digest is None:
        root = Path(__file__).resolve().parents[1]
        digest = hashlib.sha256()
        for f in sorted(p for p in root.rglob("*") if p.is_file() and p.suffix in _CODE_SUFFIXES):
            rel = f.relative_to(root).as_posix()
            if rel.startswith(TABLE_CODE):
                continue
            digest.update(rel.encode() + b"\0")
            digest.update(f.read_bytes())
        _code_digest = digest.hexdigest()
    return _code_digest


def cache_key(sha256: str, config: Mapping[str, Any]) -> str:
    """SHA-256 (hex) of the input digest, the analysis config, the tool version, the code digest
    and the ``metrics.json`` schema version."""
    record = {"input_sha256": sha256, "config": config, "tool_version": __version__, "code_sha256": code_sha256(),
              "metrics_schema_version": metrics_schema_version()}  # fmt: skip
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
    """The cached metrics of ``job`` when its key, schema and content digest match, else None.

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
    if not isinstance(metrics, dict) or metrics.get("schema_version") != metrics_schema_version():
        return None
    return metrics


def store(job: Job, metrics: Mapping[str, Any], config: Mapping[str, Any]) -> None:
    """Write ``metrics.json`` then ``cache_key.json`` (the key last: a key on disk always matches)."""
    (job.folder / "cache_key.json").unlink(missing_ok=True)
    text = json.dumps(metrics, indent=2) + "\n"
    atomic_write(job.folder / "metrics.json", text)
    record = {"key": job.key, "input_sha256": job.sha256, "config": config, "tool_version": __version__,
              "metrics_sha256": hashlib.sha256(text.encode()).hexdigest(),
              "code_sha256": code_sha256(), "metrics_schema_version": metrics_schema_version()}  # fmt: skip
    atomic_write(job.folder / "cache_key.json", json.dumps(record, indent=2, sort_keys=True) + "\n")

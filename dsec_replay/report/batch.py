"""``dsec-replay report``: the paper's Table II / III over many recordings.

Pipeline:

1. :func:`discover` expands the given paths (files, folders walked recursively, globs) into
   recordings, recognized by content (:func:`dsec_replay.io.readers.sniff`; a folder holding a
   ``metadata.yaml`` is one ROS 2 bag);
2. :func:`run_batch` analyzes each recording with
   :func:`dsec_replay.analysis.analyze_recording` (optionally in a process pool) and caches its
   ``metrics.json`` under ``<out>/runs/<name>-<sha8>/``; a cached result is reused when the cache
   key (input sha256 + analysis config + tool version + code digest + the ``metrics.json``
   schema version) is unchanged and the cached file has that schema version;
3. :func:`aggregate` groups the runs (run-info keys, ``--tag`` constants, manifest columns) and
   computes, per group and source (``recorded``, ``fi``, ``bec``, ``dsec``), the count, mean and
   sample standard deviation (ddof = 1) of every metric of :data:`KNOWN_METRICS`, and the improvement of
   DSEC-Aware over BEC in % (counterfactual sources of the same runs; recorded groups of the
   same scenario run under each controller);
4. :func:`write_tables` writes ``table.md``, ``table.csv``, ``improvement.csv``, ``table.json``,
   ``table.tex`` and ``report.html`` atomically.

Units follow the metric names (``_n`` N, ``_j`` J, ``_s`` s); ratios are dimensionless; the
Danger Index is in J. Nested per-source values are flattened with ``_`` (``hazard`` ->
``peak_danger_index`` is ``hazard_peak_danger_index``).
"""

from __future__ import annotations

import base64
import csv
import glob
import hashlib
import html
import io
import json
import math
import os
import tempfile
from collections.abc import Callable, Iterable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from dsec_replay import __version__
from dsec_replay.analysis import SCHEMA_VERSION as METRICS_SCHEMA_VERSION
from dsec_replay.analysis import AnalyzeOptions, analyze_recording, input_sha256
from dsec_replay.errors import DsecReplayError, InputError, OutputExistsError, UsageError
from dsec_replay.io.readers import sniff

SCHEMA_VERSION = 1
#: Schema version of the per-run ``metrics.json`` the tables read; part of the cache key, and a
#: cached ``metrics.json`` of another schema is recomputed.
RUN_SCHEMA_VERSION: int = METRICS_SCHEMA_VERSION
#: The sources in table order (the recorded run, then the counterfactual controllers).
SOURCES: tuple[str, ...] = ("recorded", "fi", "bec", "dsec")
#: The metrics the tables show, in order (per-source keys of metrics.json; nested keys
#: flattened with ``_``, see :func:`flat_source`). Contact metrics (peak force, predicted F_imp
#: and Danger Index at the impact of the worst contact), then the far-field hazard view, the
#: energy bound before the first contact, and the task / smoothness figures.
KNOWN_METRICS: tuple[str, ...] = (
    "peak_impact_force_n",
    "predicted_impact_force_n",
    "danger_index_at_impact",
    "hazard_peak_predicted_impact_force_n",
    "hazard_peak_danger_index",
    "max_energy_ratio_before_contact",
    "time_over_bound_before_contact_s",
    "max_kinetic_energy_j",
    "completion_time_s",
    "sparc",
    "ldlj",
    "controllable_force_n",
)
#: Nested per-source sections whose numeric values enter as ``<section>_<key>``.
FLATTENED_SECTIONS: tuple[str, ...] = ("hazard",)
#: Metrics where a larger value is better (smoothness, controllable force); every other metric is "lower is better".
HIGHER_IS_BETTER: frozenset[str] = frozenset({"sparc", "ldlj", "controllable_force_n"})
DEFAULT_GROUP_BY: tuple[str, ...] = ("scenario", "controller")
#: Files written by :func:`write_tables` (an existing one needs ``force``).
OUTPUT_FILES: tuple[str, ...] = (
    "table.md",
    "table.csv",
    "improvement.csv",
    "table.json",
    "table.tex",
    "report.html",
)
MISSING = "n/a"
_RECORDING_SUFFIXES = (".bag", ".mcap", ".db3", ".active")


# --------------------------------------------------------------------------- discovery


def _is_bag_folder(path: Path) -> bool:
    return (path / "metadata.yaml").is_file()


def _sniff_file(path: Path) -> str | None:
    try:
        if path.stat().st_size == 0:
            return None
        return sniff(path)
    except OSError:
        return None


def _walk(folder: Path) -> list[Path]:
    found: list[Path] = []
    for root, dirs, files in os.walk(folder):
        here = Path(root)
        dirs.sort()
        keep = []
        for d in dirs:
            if d.startswith("."):
                continue
            if _is_bag_folder(here / d):
                found.append(here / d)
            else:
                keep.append(d)
        dirs[:] = keep
        for name in files:
            if name.startswith(".") or name in ("metrics.json", "cache_key.json"):
                continue
            if _sniff_file(here / name) is not None:
                found.append(here / name)
    return sorted(found)


def discover(paths: Sequence[str | Path]) -> list[Path]:
    """The recordings named by ``paths`` (files, folders, globs), deduplicated, in given order.

    A folder with ``metadata.yaml`` is one ROS 2 bag; any other folder is walked recursively
    and every recording inside (``.bag``, ``.mcap``, ``.db3`` by content, ROS 2 bag folders) is
    taken; files that are not recordings are skipped there. A file named explicitly must be a
    recording.

    Raises:
        InputError: a path does not exist, a glob matches nothing, an explicit file is not a
            recording, or nothing at all was found (exit code 3).
    """
    out: list[Path] = []
    for item in paths:
        text = str(item)
        candidates: list[Path]
        if Path(text).exists():
            candidates = [Path(text)]
        elif any(ch in text for ch in "*?["):
            candidates = [Path(p) for p in sorted(glob.glob(text, recursive=True))]
            if not candidates:
                msg = f"{text}: the pattern matches no file"
                raise InputError(msg)
        else:
            msg = f"{text}: no such file or directory"
            raise InputError(msg)
        for cand in candidates:
            if cand.is_dir():
                if _is_bag_folder(cand):
                    out.append(cand)
                else:
                    out.extend(_walk(cand))
            elif _sniff_file(cand) is not None:
                out.append(cand)
            elif str(cand) == text:
                msg = f"{cand}: not a ROS 1 bag, MCAP or rosbag2 sqlite3 file"
                raise InputError(msg)
    seen: set[Path] = set()
    unique = []
    for p in out:
        key = p.resolve()
        if key not in seen:
            seen.add(key)
            unique.append(p)
    if not unique:
        msg = f"no recording found in {', '.join(str(p) for p in paths)}"
        raise InputError(msg)
    return unique


# --------------------------------------------------------------------------- caching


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


#: Manifest columns that set a run option for that file (the rest are group keys).
MANIFEST_RUN_OPTIONS = ("profile", "urdf", "base", "primitives", "time_base", "map", "msg_path", "config")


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


_CODE_SUFFIXES = (".py", ".toml", ".yaml", ".yml", ".json", ".urdf", ".csv")
_code_digest: str | None = None


def code_sha256() -> str:
    """SHA-256 (hex) of the installed ``dsec_replay`` package (sources and packaged data).

    Part of the cache key, so a changed analysis (a development checkout) never reuses results
    computed by other code under the same version number. This module is left out (it only
    formats tables). Computed once per process.
    """
    global _code_digest
    if _code_digest is None:
        root = Path(__file__).resolve().parents[1]
        digest = hashlib.sha256()
        this = Path(__file__).resolve()  # the tables' code does not change a run's metrics
        for f in sorted(p for p in root.rglob("*") if p.is_file() and p.suffix in _CODE_SUFFIXES and p != this):
            digest.update(f.relative_to(root).as_posix().encode() + b"\0")
            digest.update(f.read_bytes())
        _code_digest = digest.hexdigest()
    return _code_digest


def cache_key(sha256: str, config: Mapping[str, Any]) -> str:
    """SHA-256 (hex) of the input digest, the analysis config, the tool version, the code digest
    and the ``metrics.json`` schema version."""
    record = {"input_sha256": sha256, "config": config, "tool_version": __version__, "code_sha256": code_sha256(),
              "metrics_schema_version": RUN_SCHEMA_VERSION}  # fmt: skip
    blob = json.dumps(record, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()


def run_name(path: Path, sha256: str) -> str:
    """``<name>-<sha8>``: the cache folder of one recording under ``<out>/runs/``."""
    name = path.name
    for suffix in _RECORDING_SUFFIXES:
        name = name.removesuffix(suffix)
    return f"{name}-{sha256[:8]}"


def _atomic_write(target: Path, text: str | bytes) -> None:
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", dir=target.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(text.encode() if isinstance(text, str) else text)
        os.chmod(tmp, 0o644)
        os.replace(tmp, target)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def _json_default(obj: Any) -> Any:
    if hasattr(obj, "item"):
        return obj.item()
    return str(obj)


def _clean_json(obj: Any) -> Any:
    """Non-finite floats become null (JSON has no NaN/inf)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _clean_json(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_clean_json(v) for v in obj]
    return obj


def _analyze_one(path: str, options: AnalyzeOptions) -> dict[str, Any]:
    """Worker: the metrics of one recording (top-level so a process pool can pickle it)."""
    try:
        metrics = analyze_recording(Path(path), options).metrics
    except DsecReplayError as err:
        if str(err).startswith(path):
            raise
        raise type(err)(f"{path}: {err}") from err
    result: dict[str, Any] = json.loads(json.dumps(_clean_json(metrics), default=_json_default))
    return result


@dataclass(frozen=True)
class RunResult:
    """One recording's metrics and where they came from."""

    path: Path
    name: str
    sha256: str
    cached: bool
    metrics: dict[str, Any]


@dataclass
class _Job:
    path: Path
    sha256: str
    name: str
    key: str
    folder: Path


def _load_cached(job: _Job) -> dict[str, Any] | None:
    key_file = job.folder / "cache_key.json"
    metrics_file = job.folder / "metrics.json"
    if not (key_file.is_file() and metrics_file.is_file()):
        return None
    try:
        stored = json.loads(key_file.read_text())
        if stored.get("key") != job.key:
            return None
        metrics: dict[str, Any] = json.loads(metrics_file.read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(metrics, dict) or metrics.get("schema_version") != RUN_SCHEMA_VERSION:
        return None
    return metrics


def _store(job: _Job, metrics: Mapping[str, Any], config: Mapping[str, Any]) -> None:
    # The key goes last (and the old one first): a key on disk always matches its metrics.
    (job.folder / "cache_key.json").unlink(missing_ok=True)
    _atomic_write(job.folder / "metrics.json", json.dumps(metrics, indent=2) + "\n")
    record = {"key": job.key, "input_sha256": job.sha256, "config": config, "tool_version": __version__,
              "code_sha256": code_sha256(), "metrics_schema_version": RUN_SCHEMA_VERSION}  # fmt: skip
    _atomic_write(job.folder / "cache_key.json", json.dumps(record, indent=2, sort_keys=True) + "\n")


ProgressFn = Callable[[int, int, str], None]


def run_batch(
    recordings: Sequence[Path],
    options: AnalyzeOptions,
    out: Path,
    *,
    jobs: int = 1,
    progress: ProgressFn | None = None,
    options_for: Callable[[Path], AnalyzeOptions] | None = None,
) -> list[RunResult]:
    """Analyze every recording (or reuse its cached metrics) and return the results in order.

    Args:
        recordings: recordings from :func:`discover`.
        options: the analysis options (the same for every run unless ``options_for`` gives a
            recording its own, e.g. from the manifest's run-option columns).
        out: the report folder; per-run caches go to ``out/runs/<name>-<sha8>/``
            (``metrics.json`` and ``cache_key.json``).
        jobs: worker processes (1: in this process).
        progress: called as ``progress(done, total, name)`` after each run.

    Raises:
        UsageError: ``jobs < 1``.
        InputError / RecordingError: a recording cannot be analyzed (the file is named).
    """
    if jobs < 1:
        msg = f"--jobs must be >= 1, got {jobs}"
        raise UsageError(msg)
    per_run = [options if options_for is None else options_for(p) for p in recordings]
    configs = [options_config(o) for o in per_run]
    planned: list[_Job] = []
    for path, config in zip(recordings, configs, strict=True):
        sha = input_sha256(path)
        name = run_name(path, sha)
        planned.append(_Job(path, sha, name, cache_key(sha, config), out / "runs" / name))
    results: dict[int, RunResult] = {}
    todo: list[int] = []
    done = 0
    for i, job in enumerate(planned):
        cached = _load_cached(job)
        if cached is None:
            todo.append(i)
            continue
        results[i] = RunResult(job.path, job.name, job.sha256, True, cached)
        done += 1
        if progress is not None:
            progress(done, len(planned), job.name)

    def finish(i: int, metrics: dict[str, Any]) -> None:
        nonlocal done
        job = planned[i]
        _store(job, metrics, configs[i])
        results[i] = RunResult(job.path, job.name, job.sha256, False, metrics)
        done += 1
        if progress is not None:
            progress(done, len(planned), job.name)

    if jobs == 1 or len(todo) <= 1:
        for i in todo:
            finish(i, _analyze_one(str(planned[i].path), per_run[i]))
    else:
        with ProcessPoolExecutor(max_workers=min(jobs, len(todo))) as pool:
            futures = {pool.submit(_analyze_one, str(planned[i].path), per_run[i]): i for i in todo}
            for fut in as_completed(futures):
                finish(futures[fut], fut.result())
    return [results[i] for i in range(len(planned))]


# --------------------------------------------------------------------------- grouping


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


def _manifest_row(manifest: Mapping[str, Mapping[str, str]], path: Path) -> Mapping[str, str]:
    for candidate in (str(path), path.as_posix(), path.name, run_name(path, "")[:-1]):
        if candidate in manifest:
            return manifest[candidate]
    return {}


def _lookup(info: Any, key: str) -> Any:
    """A run-info value by key; a dotted key (``drawn.base_speed_mps``) descends into dicts."""
    if not isinstance(info, dict):
        return None
    if key in info:
        return info[key]
    head, _, rest = key.partition(".")
    if rest and isinstance(info.get(head), dict):
        return _lookup(info[head], rest)
    return None


def group_values(
    result: RunResult,
    group_by: Sequence[str],
    tags: Mapping[str, str],
    manifest: Mapping[str, Mapping[str, str]],
) -> dict[str, str]:
    """The group of one run: per key, the manifest value, else the tag, else the run info.

    A key found nowhere is ``"n/a"``.
    """
    row = _manifest_row(manifest, result.path)
    info = result.metrics.get("run_info")
    values: dict[str, str] = {}
    for key in group_by:
        if key in row:
            values[key] = row[key]
        elif key in tags:
            values[key] = tags[key]
        else:
            v = _lookup(info, key)
            values[key] = MISSING if v is None else str(v)
    return values


# --------------------------------------------------------------------------- statistics


@dataclass(frozen=True)
class Stat:
    """Count, mean and sample standard deviation (ddof = 1; None for n < 2) of one metric."""

    n: int
    mean: float | None
    std: float | None


def describe(values: Sequence[float]) -> Stat:
    """:class:`Stat` of finite values (None / NaN / inf are left out of the count)."""
    xs = [float(x) for x in values if x is not None and math.isfinite(float(x))]
    n = len(xs)
    if n == 0:
        return Stat(0, None, None)
    mean = math.fsum(xs) / n
    if n < 2:
        return Stat(n, mean, None)
    var = math.fsum((x - mean) ** 2 for x in xs) / (n - 1)
    return Stat(n, mean, math.sqrt(var))


def improvement_pct(metric: str, bec: float | None, dsec: float | None) -> float | None:
    """Improvement of DSEC-Aware over BEC in %.

    ``100 (bec - dsec) / |bec|`` for lower-is-better metrics (peak force, Danger Index, energy
    ratio, time over bound, completion time...), ``100 (dsec - bec) / |bec|`` for
    :data:`HIGHER_IS_BETTER`; positive means DSEC-Aware is better. None when a value is missing
    or the BEC value is 0 (no relative change is defined).
    """
    if bec is None or dsec is None or bec == 0.0:
        return None
    diff = dsec - bec if metric in HIGHER_IS_BETTER else bec - dsec
    return 100.0 * diff / abs(bec)


def _numeric(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def flat_source(src: Mapping[str, Any]) -> dict[str, Any]:
    """One source's block of metrics.json with the :data:`FLATTENED_SECTIONS` flattened.

    ``{"hazard": {"peak_danger_index": 3.4}}`` gives ``hazard_peak_danger_index: 3.4``; the
    top-level keys are kept as they are (lists and dicts other than those sections too).
    """
    out = dict(src)
    for section in FLATTENED_SECTIONS:
        block = src.get(section)
        if isinstance(block, Mapping):
            for k, v in block.items():
                if _numeric(v) or v is None:
                    out.setdefault(f"{section}_{k}", v)
    return out


def metric_names(results: Sequence[RunResult]) -> list[str]:
    """The :data:`KNOWN_METRICS` any source of any run has (a number, or null), in that order."""
    found: set[str] = set()
    for r in results:
        for src in (r.metrics.get("sources") or {}).values():
            if isinstance(src, dict):
                flat = flat_source(src)
                found.update(k for k in KNOWN_METRICS if k in flat and (_numeric(flat[k]) or flat[k] is None))
    return [m for m in KNOWN_METRICS if m in found]


@dataclass
class Group:
    """The runs of one group and their statistics per source and metric."""

    key: dict[str, str]
    runs: list[RunResult]
    stats: dict[str, dict[str, Stat]] = field(default_factory=dict)


@dataclass(frozen=True)
class Improvement:
    """DSEC-Aware against BEC for one metric.

    ``basis`` is ``"counterfactual"`` (sources ``bec`` and ``dsec`` of the same runs, ``group``
    is the group) or ``"recorded"`` (source ``recorded`` of the group recorded under BEC against
    the group recorded under DSEC-Aware; ``group`` holds the other keys).
    """

    basis: str
    group: dict[str, str]
    metric: str
    bec: Stat
    dsec: Stat
    pct: float | None


@dataclass
class BatchReport:
    """Everything the tables are written from."""

    group_by: list[str]
    tags: dict[str, str]
    config: dict[str, Any]
    metrics: list[str]
    results: list[RunResult]
    groups: list[Group]
    improvements: list[Improvement]
    #: The group key values of each run, in ``results`` order.
    run_keys: list[dict[str, str]] = field(default_factory=list)


def _source_value(result: RunResult, source: str, metric: str) -> float | None:
    src = (result.metrics.get("sources") or {}).get(source)
    if not isinstance(src, dict):
        return None
    v = flat_source(src).get(metric)
    return float(v) if v is not None and _numeric(v) else None


def aggregate(
    results: Sequence[RunResult],
    group_by: Sequence[str] = DEFAULT_GROUP_BY,
    *,
    tags: Mapping[str, str] | None = None,
    manifest: Mapping[str, Mapping[str, str]] | None = None,
    config: Mapping[str, Any] | None = None,
    controller_key: str = "controller",
) -> BatchReport:
    """Group the runs and compute the statistics and improvements (no files written).

    Tag keys not in ``group_by`` are appended (a constant key labels every row). Groups are
    sorted by their key values. The recorded-basis improvement needs ``controller_key`` among
    the group keys and both a ``bec`` and a ``dsec`` group with otherwise equal keys.
    """
    tags = dict(tags or {})
    manifest = manifest or {}
    keys = list(dict.fromkeys([*group_by, *tags]))
    if not keys:
        msg = "--group-by needs at least one key"
        raise UsageError(msg)
    names = metric_names(results)
    by_key: dict[tuple[str, ...], Group] = {}
    run_keys: list[dict[str, str]] = []
    for r in results:
        values = group_values(r, keys, tags, manifest)
        run_keys.append(values)
        tup = tuple(values[k] for k in keys)
        by_key.setdefault(tup, Group(values, [])).runs.append(r)
    groups = [by_key[k] for k in sorted(by_key)]
    improvements: list[Improvement] = []
    for g in groups:
        for source in SOURCES:
            if not any(isinstance((r.metrics.get("sources") or {}).get(source), dict) for r in g.runs):
                continue
            g.stats[source] = {m: describe([v for r in g.runs if (v := _source_value(r, source, m)) is not None])
                               for m in names}  # fmt: skip
        if "bec" in g.stats and "dsec" in g.stats:
            for m in names:
                b, d = g.stats["bec"][m], g.stats["dsec"][m]
                improvements.append(Improvement("counterfactual", dict(g.key), m, b, d, improvement_pct(m, b.mean, d.mean)))
    if controller_key in keys:
        others = [k for k in keys if k != controller_key]
        index = {tuple(g.key[k] for k in keys): g for g in groups}
        for g in groups:
            if g.key[controller_key] != "bec":
                continue
            partner_key = tuple("dsec" if k == controller_key else g.key[k] for k in keys)
            partner = index.get(partner_key)
            if partner is None or "recorded" not in g.stats or "recorded" not in partner.stats:
                continue
            label = {k: g.key[k] for k in others}
            for m in names:
                b, d = g.stats["recorded"][m], partner.stats["recorded"][m]
                improvements.append(Improvement("recorded", label, m, b, d, improvement_pct(m, b.mean, d.mean)))
    return BatchReport(keys, tags, dict(config or {}), names, list(results), groups, improvements, run_keys)


# --------------------------------------------------------------------------- formatting


def fmt_number(x: float | None) -> str:
    """A number for a table: 1 decimal from 100 up, 2 from 1 up, else 3 significant digits."""
    if x is None:
        return ""
    a = abs(x)
    if a >= 100.0:
        return f"{x:.1f}"
    if a >= 1.0 or a == 0.0:
        return f"{x:.2f}"
    return f"{x:.3g}"


def fmt_stat(s: Stat, pm: str = " ± ") -> str:
    """``mean ± std`` (``mean`` alone for n = 1, empty for n = 0)."""
    if s.mean is None:
        return ""
    if s.std is None:
        return fmt_number(s.mean)
    return f"{fmt_number(s.mean)}{pm}{fmt_number(s.std)}"


def fmt_pct(x: float | None) -> str:
    """A signed percentage with one decimal, empty when undefined."""
    return "" if x is None else f"{x:+.1f}"


def _md_cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def _improvement_rows(report: BatchReport) -> list[tuple[str, dict[str, str], dict[str, Improvement]]]:
    rows: dict[tuple[str, tuple[str, ...]], tuple[str, dict[str, str], dict[str, Improvement]]] = {}
    for imp in report.improvements:
        k = (imp.basis, tuple(f"{a}={b}" for a, b in imp.group.items()))
        rows.setdefault(k, (imp.basis, imp.group, {}))[2][imp.metric] = imp
    return list(rows.values())


def _group_label(group: Mapping[str, str]) -> str:
    return ", ".join(f"{k}={v}" for k, v in group.items()) or "all"


def render_md(report: BatchReport) -> str:
    """``table.md``: statistics (rows group × source) and improvements (rows group × basis)."""
    lines = [
        "# dsec-replay report",
        "",
        (f"{len(report.results)} recording(s), grouped by {', '.join(report.group_by)}. "
        "Cells: mean ± sample std (ddof = 1; std blank for n = 1); n = runs with a value."),
        "",
        "## Metrics per group and source",
        "",
    ]
    head = [*report.group_by, "source", "runs", *(f"{m} (n)" for m in report.metrics)]
    lines += ["| " + " | ".join(_md_cell(h) for h in head) + " |", "|" + "---|" * len(head)]
    for g in report.groups:
        for source, stats in g.stats.items():
            cells = [*(g.key[k] for k in report.group_by), source, str(len(g.runs))]
            cells += [f"{fmt_stat(stats[m])} ({stats[m].n})" if stats[m].n else "" for m in report.metrics]
            lines.append("| " + " | ".join(_md_cell(c) for c in cells) + " |")
    lines += ["", "## Improvement of DSEC-Aware over BEC (%)", ""]
    rows = _improvement_rows(report)
    if not rows:
        lines.append("No group has both BEC and DSEC-Aware results.")
    else:
        lines.append(
            "Positive: DSEC-Aware lower (better); `(bec - dsec) / bec` of the group means"
            " (`(dsec - bec) / |bec|` for smoothness). Basis `counterfactual`: the re-simulations of the"
            " same runs; `recorded`: the runs recorded under each controller."
        )
        lines.append("")
        head = ["basis", "group", *report.metrics]
        lines += ["| " + " | ".join(_md_cell(h) for h in head) + " |", "|" + "---|" * len(head)]
        for basis, group, by_metric in rows:
            cells = [basis, _group_label(group), *(fmt_pct(by_metric[m].pct) if m in by_metric else "" for m in report.metrics)]
            lines.append("| " + " | ".join(_md_cell(c) for c in cells) + " |")
    lines += ["", "## Runs", "", "| file | sha256 | cache | " + " | ".join(report.group_by) + " |",
              "|" + "---|" * (3 + len(report.group_by))]  # fmt: skip
    for r, key in zip(report.results, report.run_keys, strict=True):
        cells = [str(r.path), r.sha256[:12], "hit" if r.cached else "computed", *key.values()]
        lines.append("| " + " | ".join(_md_cell(c) for c in cells) + " |")
    return "\n".join(lines) + "\n"


def _csv_num(x: float | None) -> str:
    return "" if x is None else repr(float(x))


def render_csv(report: BatchReport) -> str:
    """``table.csv``: one row per group, source and metric (columns documented in docs/report.md)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow([*report.group_by, "source", "metric", "n", "mean", "std"])
    for g in report.groups:
        for source, stats in g.stats.items():
            for m in report.metrics:
                s = stats[m]
                w.writerow([*(g.key[k] for k in report.group_by), source, m, s.n, _csv_num(s.mean), _csv_num(s.std)])
    return buf.getvalue()


def render_improvement_csv(report: BatchReport) -> str:
    """``improvement.csv``: one row per basis, group and metric."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["basis", *report.group_by, "metric", "bec_n", "bec_mean", "dsec_n", "dsec_mean", "improvement_pct"])
    for imp in report.improvements:
        keys = [imp.group.get(k, "") for k in report.group_by]
        w.writerow([imp.basis, *keys, imp.metric, imp.bec.n, _csv_num(imp.bec.mean), imp.dsec.n,
                    _csv_num(imp.dsec.mean), _csv_num(imp.pct)])  # fmt: skip
    return buf.getvalue()


def _stat_json(s: Stat) -> dict[str, Any]:
    return {"n": s.n, "mean": s.mean, "std": s.std}


def render_json(report: BatchReport) -> str:
    """``table.json`` (``schema_version`` 1; keys documented in docs/report.md)."""

    def rel(r: RunResult) -> str:
        return f"runs/{r.name}/metrics.json"

    doc = {
        "schema_version": SCHEMA_VERSION,
        "tool": {"name": "dsec-replay", "version": __version__},
        "group_by": report.group_by,
        "tags": report.tags,
        "config": report.config,
        "metrics": report.metrics,
        "sources": [s for s in SOURCES if any(s in g.stats for g in report.groups)],
        "runs": [
            {"path": str(r.path), "name": r.name, "sha256": r.sha256, "cached": r.cached, "metrics_json": rel(r),
             "group": key,
             "run_info": {k: (r.metrics.get("run_info") or {}).get(k) for k in ("scenario", "controller", "trial", "seed")}}
            for r, key in zip(report.results, report.run_keys, strict=True)
        ],
        "groups": [
            {"key": g.key, "runs": [r.name for r in g.runs],
             "sources": {src: {m: _stat_json(s) for m, s in stats.items()} for src, stats in g.stats.items()}}
            for g in report.groups
        ],
        "improvements": [
            {"basis": i.basis, "group": i.group, "metric": i.metric, "bec": _stat_json(i.bec),
             "dsec": _stat_json(i.dsec), "improvement_pct": i.pct}
            for i in report.improvements
        ],
    }
    return json.dumps(_clean_json(doc), indent=2) + "\n"


_TEX_ESCAPES = {
    "\\": r"\textbackslash{}",
    "&": r"\&",
    "%": r"\%",
    "$": r"\$",
    "#": r"\#",
    "_": r"\_",
    "{": r"\{",
    "}": r"\}",
    "~": r"\textasciitilde{}",
    "^": r"\textasciicircum{}",
    "<": r"\textless{}",
    ">": r"\textgreater{}",
}


def tex_escape(text: str) -> str:
    """Escape LaTeX special characters (``_`` -> ``\\_`` ...)."""
    return "".join(_TEX_ESCAPES.get(ch, ch) for ch in text)


_TEX_HEADS = {
    "peak_impact_force_n": r"$F_\mathrm{peak}$ (N)",
    "predicted_impact_force_n": r"$\hat F_\mathrm{imp}$ (N)",
    "danger_index_at_impact": r"DI (J)",
    "hazard_peak_predicted_impact_force_n": r"$\hat F_\mathrm{imp}^\mathrm{hz}$ (N)",
    "hazard_peak_danger_index": r"$\mathrm{DI}^\mathrm{hz}$ (J)",
    "max_energy_ratio_before_contact": r"$\max_{t<t_c} E_j/\bar E_j$",
    "time_over_bound_before_contact_s": r"$t_{E>\bar E}^{t<t_c}$ (s)",
    "max_kinetic_energy_j": r"$K_\mathrm{max}$ (J)",
    "completion_time_s": r"$t_\mathrm{task}$ (s)",
    "controllable_force_n": r"$F_\mathrm{ctrl}$ (N)",
    "sparc": "SPARC",
    "ldlj": "LDLJ",
}
_TEX_LEGEND = (
    "$F_\\mathrm{peak}$: peak contact force; $\\hat F_\\mathrm{imp}$, DI: predicted impact force and Danger Index"
    " at the impact of the worst contact; hz: peak over the hazard horizon; $t_c$: first contact."
)
_SOURCE_NAMES = {"recorded": "recorded", "fi": "FI", "bec": "BEC", "dsec": "DSEC-Aware"}


def render_tex(report: BatchReport) -> str:
    """``table.tex``: a booktabs ``table`` float (needs ``\\usepackage{booktabs}``)."""

    def stat_cell(s: Stat) -> str:
        if s.mean is None:
            return "--"
        if s.std is None:
            return f"${fmt_number(s.mean)}$"
        return f"${fmt_number(s.mean)} \\pm {fmt_number(s.std)}$"

    heads = [*(tex_escape(k) for k in report.group_by), "source", "runs",
             *(_TEX_HEADS.get(m, tex_escape(m)) for m in report.metrics)]  # fmt: skip
    spec = "l" * (len(report.group_by) + 1) + "r" * (1 + len(report.metrics))
    lines = [
        "% dsec-replay report: mean $\\pm$ sample std (ddof = 1) per group and source; needs \\usepackage{booktabs}",
        "\\begin{table}[t]",
        "\\centering",
        "\\scriptsize",
        f"\\caption{{Metrics per group and controller (mean $\\pm$ std, {len(report.results)} runs). {_TEX_LEGEND}}}",
        "\\label{tab:dsec-replay-metrics}",
        f"\\begin{{tabular}}{{{spec}}}",
        "\\toprule",
        " & ".join(heads) + " \\\\",
        "\\midrule",
    ]
    for gi, g in enumerate(report.groups):
        if gi:
            lines.append("\\midrule")
        for source, stats in g.stats.items():
            cells = [*(tex_escape(g.key[k]) for k in report.group_by), tex_escape(_SOURCE_NAMES.get(source, source)),
                     str(len(g.runs)), *(stat_cell(stats[m]) for m in report.metrics)]  # fmt: skip
            lines.append(" & ".join(cells) + " \\\\")
    rows = _improvement_rows(report)
    if rows:
        lines.append("\\midrule")
        width = len(report.group_by) + 2
        lines.append(f"\\multicolumn{{{width}}}{{l}}{{DSEC-Aware vs.\\ BEC (\\%)}} & " +
                     " & ".join("" for _ in report.metrics) + " \\\\")  # fmt: skip
        for basis, group, by_metric in rows:
            label = tex_escape(f"{basis}: {_group_label(group)}")
            pcts = [f"${fmt_pct(by_metric[m].pct)}$" if m in by_metric and by_metric[m].pct is not None else "--"
                    for m in report.metrics]  # fmt: skip
            lines.append(f"\\multicolumn{{{width}}}{{l}}{{{label}}} & " + " & ".join(pcts) + " \\\\")
    lines += ["\\bottomrule", "\\end{tabular}", "\\end{table}", ""]
    return "\n".join(lines)


_PLOT_LABELS = {
    "peak_impact_force_n": "peak impact force (N)",
    "predicted_impact_force_n": "predicted impact force F_imp at impact (N)",
    "danger_index_at_impact": "Danger Index at impact (J)",
    "hazard_peak_predicted_impact_force_n": "hazard: peak predicted impact force F_imp (N)",
    "hazard_peak_danger_index": "hazard: peak Danger Index (J)",
    "max_energy_ratio_before_contact": "max E_j/Ē_j before contact (-)",
    "time_over_bound_before_contact_s": "time over bound before contact (s)",
}


def bar_chart_png(report: BatchReport, metric: str = "peak_impact_force_n") -> bytes:
    """PNG of ``metric`` mean ± std (error bars) per group, one bar per source."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = [" / ".join(g.key.values()) or "all" for g in report.groups]
    present = [s for s in SOURCES if any(s in g.stats for g in report.groups)]
    fig, ax = plt.subplots(figsize=(max(6.0, 1.2 * len(labels) + 2.0), 4.2), dpi=100)
    width = 0.8 / max(len(present), 1)
    for j, source in enumerate(present):
        xs, means, stds = [], [], []
        for i, g in enumerate(report.groups):
            s = g.stats.get(source, {}).get(metric)
            if s is None or s.mean is None:
                continue
            xs.append(i + (j - (len(present) - 1) / 2) * width)
            means.append(s.mean)
            stds.append(s.std or 0.0)
        if xs:
            ax.bar(xs, means, width, yerr=stds, capsize=3, label=_SOURCE_NAMES.get(source, source))
    ax.set_xticks(range(len(labels)))
    ax.set_xticklabels(labels, rotation=30, ha="right", fontsize=8)
    ax.set_xlabel(" / ".join(report.group_by))
    label = _PLOT_LABELS.get(metric, metric.replace("_", " "))
    ax.set_ylabel(label)
    ax.set_title(f"{label}: mean ± sample std per group and source (no bar: no value)", fontsize=10)
    if present:
        ax.legend(fontsize=8)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    return buf.getvalue()


def render_html(report: BatchReport) -> str:
    """``report.html``: self-contained (inline CSS, the chart as a base64 PNG); texts escaped."""
    e = html.escape
    png = base64.b64encode(bar_chart_png(report)).decode("ascii")
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8"><title>dsec-replay report</title>',
        ("<style>body{font-family:sans-serif;margin:1.5em}table{border-collapse:collapse;font-size:0.85em}"
        "td,th{border:1px solid #bbb;padding:3px 6px;text-align:right}th{background:#eee}"
        "td.l{text-align:left}img{max-width:100%;height:auto}div.wide{overflow-x:auto}</style></head><body>"),
        "<h1>dsec-replay report</h1>",
        (f"<p>{len(report.results)} recording(s), grouped by {e(', '.join(report.group_by))}. "
        "Cells: mean ± sample std (ddof = 1), n in parentheses.</p>"),
        f'<img alt="peak impact force per group and source" src="data:image/png;base64,{png}">',
        "<h2>Metrics per group and source</h2>",
        '<div class="wide"><table><tr>'
        + "".join(f"<th>{e(h)}</th>" for h in [*report.group_by, "source", "runs", *report.metrics])
        + "</tr>",
    ]
    for g in report.groups:
        for source, stats in g.stats.items():
            cells = "".join(f'<td class="l">{e(g.key[k])}</td>' for k in report.group_by)
            cells += f'<td class="l">{e(source)}</td><td>{len(g.runs)}</td>'
            cells += "".join(f"<td>{e(fmt_stat(stats[m]))} ({stats[m].n})</td>" if stats[m].n else "<td></td>"
                             for m in report.metrics)  # fmt: skip
            parts.append(f"<tr>{cells}</tr>")
    parts.append("</table></div>")
    parts.append("<h2>Improvement of DSEC-Aware over BEC (%)</h2>")
    rows = _improvement_rows(report)
    if rows:
        heads = "".join(f"<th>{e(h)}</th>" for h in ["basis", "group", *report.metrics])
        parts.append(f'<div class="wide"><table><tr>{heads}</tr>')
        for basis, group, by_metric in rows:
            cells = f'<td class="l">{e(basis)}</td><td class="l">{e(_group_label(group))}</td>'
            cells += "".join(f"<td>{e(fmt_pct(by_metric[m].pct)) if m in by_metric else ''}</td>" for m in report.metrics)
            parts.append(f"<tr>{cells}</tr>")
        parts.append("</table></div>")
    else:
        parts.append("<p>No group has both BEC and DSEC-Aware results.</p>")
    parts.append("<h2>Runs</h2><table><tr><th>file</th><th>sha256</th><th>cache</th></tr>")
    for r in report.results:
        parts.append(f'<tr><td class="l">{e(str(r.path))}</td><td class="l">{e(r.sha256[:12])}</td>'
                     f'<td class="l">{"hit" if r.cached else "computed"}</td></tr>')  # fmt: skip
    parts += ["</table>", "</body></html>", ""]
    return "\n".join(parts)


def check_outputs(out: Path, *, force: bool = False) -> None:
    """Raise OutputExistsError (exit 2) when a table in ``out`` exists and ``force`` is not set."""
    if force:
        return
    existing = [name for name in OUTPUT_FILES if (out / name).exists()]
    if existing:
        msg = f"{out} already holds {', '.join(existing)}; use --force to replace"
        raise OutputExistsError(msg)


def write_tables(report: BatchReport, out: Path, *, force: bool = False) -> list[Path]:
    """Write every output of :data:`OUTPUT_FILES` into ``out`` (each atomically); return the paths."""
    check_outputs(out, force=force)
    texts: dict[str, str] = {
        "table.md": render_md(report),
        "table.csv": render_csv(report),
        "improvement.csv": render_improvement_csv(report),
        "table.json": render_json(report),
        "table.tex": render_tex(report),
        "report.html": render_html(report),
    }
    written = []
    for name, text in texts.items():
        _atomic_write(out / name, text)
        written.append(out / name)
    return written


def build_report(
    paths: Sequence[str | Path],
    options: AnalyzeOptions,
    out: Path,
    *,
    group_by: Sequence[str] = DEFAULT_GROUP_BY,
    tags: Mapping[str, str] | None = None,
    manifest: Path | None = None,
    jobs: int = 1,
    force: bool = False,
    progress: ProgressFn | None = None,
    on_discovered: Callable[[int], None] | None = None,
) -> BatchReport:
    """The whole ``report`` command: discover, analyze (cached), aggregate, write the tables.

    Output refusal (``force``) is checked before any analysis runs.
    """
    check_outputs(out, force=force)
    rows = load_manifest(manifest) if manifest is not None else {}
    recordings = discover(paths)
    if on_discovered is not None:
        on_discovered(len(recordings))
    results = run_batch(recordings, options, out, jobs=jobs, progress=progress,
                        options_for=lambda p: options_for_row(options, _manifest_row(rows, p)))  # fmt: skip
    report = aggregate(results, group_by, tags=tags, manifest=rows, config=options_config(options))
    write_tables(report, out, force=force)
    return report

"""Building the run table (:class:`~dsec_replay.io.runtable.RunTable`) from an opened recording.

:func:`build_run_table` reads the topics the profile's roles match (one pass), picks the time
base, resamples every stream onto the grid (the joint-state times, or a uniform ``rate_hz``
grid) with :mod:`dsec_replay.io.align`, resolves TF for the base pose (when there is no
odometry topic) and for human parts given as frames or in frames other than the world
(:mod:`dsec_replay.io.human_parts`), and records what it did in :attr:`RunTable.header`: the
source and its digest (:func:`source_info`), the model (``--urdf``, ``/robot_description`` or
the packaged default), the grid, the shift of log-time topics onto the header clock
(:data:`CLOCK_OFFSET_LIMIT_NS`), the wrench sensor link, the health and the warnings.
"""

from __future__ import annotations

import hashlib
import json
from importlib.resources import files
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from dsec_replay.errors import ModelError, RecordingError
from dsec_replay.io.align import Aligned, Gap, align_columns, quat_to_yaw, uniform_grid
from dsec_replay.io.human_parts import _apply_run_info_humans, _human_from_tf, _to_world
from dsec_replay.io.profile import Profile
from dsec_replay.io.recording import Recording
from dsec_replay.io.roles import RoleMatch, resolve_roles, role_hint
from dsec_replay.io.runtable import (
    BASE_COORDINATES,
    BASE_FROM_TF,
    BASE_VELOCITIES,
    NO_BASE_POSE,
    SCHEMA_VERSION,
    RunTable,
    absent_parts_warning,
    consolidated,
    gap_column,
)
from dsec_replay.io.streams import StreamSet, extract_streams, frame_id_counts
from dsec_replay.io.tf import quat_conjugate, quat_rotate
from dsec_replay.io.timebase import check_time_base

IntArray = NDArray[np.int64]


def sha256_of_path(path: Path) -> str:
    """SHA-256 of a file, or of a directory's files (relative names and contents, sorted)."""
    h = hashlib.sha256()
    p = Path(path)
    paths = [p] if p.is_file() else sorted(q for q in p.rglob("*") if q.is_file())
    for q in paths:
        if p.is_dir():
            h.update(str(q.relative_to(p)).encode() + b"\0")
        with q.open("rb") as fh:
            while chunk := fh.read(1 << 20):
                h.update(chunk)
    return h.hexdigest()


def source_info(recording: Recording, source_sha256: str | None = None) -> dict[str, Any]:
    """The run table header's ``source``: ``{path, sha256, format, size_bytes}``; for a
    multi-file run (format ``multi``) also ``parts`` = the same per file, in order, and
    ``sha256`` = SHA-256 of the parts' digests (hex, one per line, in order)."""
    parts = getattr(recording, "parts", None)
    if not parts:
        return {
            "path": str(recording.path),
            "sha256": source_sha256 or sha256_of_path(recording.path),
            "format": recording.format,
            "size_bytes": recording.size_bytes,
        }
    files = [
        {"path": str(p.path), "sha256": sha256_of_path(p.path), "format": p.format, "size_bytes": p.size_bytes}
        for p in parts
    ]
    digest = hashlib.sha256("".join(f"{f['sha256']}\n" for f in files).encode()).hexdigest()
    return {
        "path": str(recording.path),
        "sha256": source_sha256 or digest,
        "format": recording.format,
        "size_bytes": recording.size_bytes,
        "parts": files,
    }


def _default_urdf_text() -> str | None:
    try:
        return files("dsec_replay.model").joinpath("data/ridgeback_6dof.urdf").read_text(encoding="utf-8")
    except (FileNotFoundError, OSError):
        return None


def _choose_model(urdf_override: Path | None, texts: dict[str, str]) -> tuple[str | None, dict[str, Any]]:
    text: str | None
    if urdf_override is not None:
        try:
            text = Path(urdf_override).read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as err:
            msg = f"cannot read URDF {urdf_override}: {err}"
            raise ModelError(msg) from err
        source, where = "file", str(urdf_override)
    elif texts.get("robot_description", "").strip():
        text, source, where = texts["robot_description"], "recording", "/robot_description"
    else:
        text, source, where = _default_urdf_text(), "default", "package:ridgeback_6dof"
    digest = hashlib.sha256(text.encode()).hexdigest() if text is not None else None
    return text, {"source": source, "where": where, "urdf_sha256": digest}


def _grid(
    streams: StreamSet, rate_hz: float | None, profile: Profile, hint: str | None = None
) -> tuple[IntArray, dict[str, Any]]:
    js = streams.streams.get("joint_states")
    if js is not None and len(js):
        if rate_hz is None:
            return js.times_ns.copy(), {"source": "joint_states", "rate_hz": None}
        return uniform_grid(int(js.times_ns[0]), int(js.times_ns[-1]), rate_hz), {"source": "rate", "rate_hz": rate_hz}
    spans = [s for s in streams.streams.values() if len(s) > 1]
    if not spans:
        tf_times = (
            streams.tf.sample_times(profile.world_frame, profile.base_frame)
            if streams.tf.can_transform(profile.world_frame, profile.base_frame)
            else np.zeros(0, dtype=np.int64)
        )
        if tf_times.size > 1:
            label = f"tf {profile.world_frame} -> {profile.base_frame} (no joint states)"
            if rate_hz is None:
                return tf_times, {"source": label, "rate_hz": None}
            return uniform_grid(int(tf_times[0]), int(tf_times[-1]), rate_hz), {"source": label, "rate_hz": rate_hz}
        msg = "recording has no joint states and no other stream to build a run table from"
        if hint:
            msg += f" (joint_states: {hint})"
        raise RecordingError(msg)
    if rate_hz is None:
        fastest = min(spans, key=lambda s: float(np.median(np.diff(s.times_ns))))
        return fastest.times_ns.copy(), {"source": f"{fastest.name} (no joint states)", "rate_hz": None}
    start = min(int(s.times_ns[0]) for s in spans)
    stop = max(int(s.times_ns[-1]) for s in spans)
    return uniform_grid(start, stop, rate_hz), {"source": "rate (no joint states)", "rate_hz": rate_hz}


#: Header and log clocks further apart than this (ns) are different clocks (e.g. sim time).
CLOCK_OFFSET_LIMIT_NS = 1_000_000_000


def _align_log_fallbacks(ss: StreamSet, time_base: str, warnings: list[str]) -> int | None:
    """Put log-time streams on the header clock when the two clocks differ by > 1 s.

    With the header time base, a topic without header stamps (Twist, String) falls back to
    log time. When the header stamps run on another clock (simulated time, an unsynchronized
    robot PC) the median header-minus-log skew of the header-stamped topics is far from 0, and
    the fallback streams would not overlap the others at all: they are shifted by that median
    skew (ns) and a warning says so. Returns the shift applied, or None.
    """
    if time_base != "header":
        return None
    skews = [ch.skew.median_ns for ch in ss.time_choices.values() if ch.used == "header" and ch.skew is not None]
    if not skews:
        return None
    offset = int(np.median(np.asarray(skews, dtype=np.float64)))
    if abs(offset) <= CLOCK_OFFSET_LIMIT_NS:
        return None
    shifted = [s for s in ss.streams.values() if s.time is not None and s.time.used == "log"]
    for s in shifted:
        s.times_ns = s.times_ns + offset
    if shifted:
        topics = ", ".join(sorted(str(s.topic) for s in shifted))
        warnings.append(
            f"header stamps and log times differ by {offset / 1e9:.3f} s (another clock, e.g. sim time): "
            f"log-time topics {topics} shifted by that median skew onto the header clock"
        )
    return offset if shifted else None


def build_run_table(
    recording: Recording,
    profile: Profile,
    *,
    time_base: str = "header",
    rate_hz: float | None = None,
    gap_factor: float = 5.0,
    urdf_override: Path | None = None,
    matches: dict[str, RoleMatch] | None = None,
    source_sha256: str | None = None,
) -> RunTable:
    """Build the aligned run table of an opened recording.

    Args:
        recording: an opened :class:`~dsec_replay.io.recording.Recording`.
        profile: the role profile (after ``apply_overrides``).
        time_base: ``header`` (default) or ``log``.
        rate_hz: uniform grid rate (Hz); None = the joint-state times.
        gap_factor: no interpolation across gaps longer than this many median periods.
        urdf_override: a URDF file that wins over ``/robot_description`` and the default.
        matches: precomputed role matches (default: :func:`resolve_roles`).
        source_sha256: the source's digest when already known (default: computed).

    Raises:
        RecordingError: nothing to build a table from.
        ModelError: ``urdf_override`` cannot be read.
    """
    check_time_base(time_base)
    matches = matches if matches is not None else resolve_roles(profile, recording)
    indices: dict[str, int] = {}
    for part in profile.humans:
        if part.index is not None:
            indices[f"humans.{part.name}"] = part.index
        if part.index_b is not None:
            indices[f"humans.{part.name}.b"] = part.index_b
    ss = extract_streams(recording, matches, time_base=time_base, tf_gap_factor=gap_factor, indices=indices)
    urdf_text, model_info = _choose_model(urdf_override, ss.texts)
    warnings: list[str] = list(ss.notes)
    clock_offset = _align_log_fallbacks(ss, time_base, warnings)
    role_hints: dict[str, str] = {}
    for role in ("joint_states", "odometry", "wrench"):
        m = matches.get(role)
        if role in profile.roles and (m is None or m.how == "missing" or role not in ss.streams):
            role_hints[role] = role_hint(role, recording, profile)
    if "joint_states" in role_hints:
        warnings.append(f"role joint_states cannot be filled: {role_hints['joint_states']}")
    # Recorded data the run cannot use is lost data (the audit cannot PASS over it), said once:
    # a role's own topic declaring another type (issue 12 corpus: a wrench topic declared as
    # JointState used to drop the wrench silently), and messages holding NaN/inf values.
    data_lost: list[dict[str, Any]] = list(ss.lost)
    for role, m in matches.items():
        if m.how == "missing" and m.note and " has type " in m.note:
            data_lost.append({"start_ns": None, "end_ns": None, "what": f"role {role} not filled: {m.note}"})
            if role != "joint_states":
                warnings.append(f"role {role} not filled: {m.note}")
    for s in ss.streams.values():
        if s.bad_values is not None:
            count, lo, hi = s.bad_values
            data_lost.append({"start_ns": lo, "end_ns": hi, "what": f"{s.topic}: {count} messages with NaN/inf or missing values"})
    grid, grid_info = _grid(ss, rate_hz, profile, role_hints.get("joint_states"))
    n = grid.size
    data: dict[str, Any] = {}
    flags: dict[str, NDArray[np.bool_]] = {}
    gaps: list[Gap] = []
    stream_info: dict[str, dict[str, Any]] = {}

    for part in profile.humans:
        for key, prefix in ((f"humans.{part.name}", part.name), (f"humans.{part.name}.b", f"{part.name}_b")):
            if key in ss.streams:
                _to_world(ss.streams[key], part.name, prefix, profile, ss.tf, warnings)

    order = ["joint_states", "odometry", "base_cmd", "wrench", "imu"]
    names = [s for s in order if s in ss.streams]
    names += [s for s in ss.streams if s.startswith("humans.")]
    names += [s for s in ss.streams if s not in names]
    for name in names:
        s = ss.streams[name]
        al: Aligned = align_columns(
            name, s.times_ns, s.columns, grid, methods=s.methods, quaternions=s.quaternions, gap_factor=gap_factor
        )
        for ycol, group in s.yaw_from.items():
            q = np.stack([al.columns[c] for c in group], axis=-1)
            al.columns[ycol] = quat_to_yaw(q)
        for c in s.columns:
            if c not in s.internal:
                data[c] = al.columns[c]
        flags[gap_column(name)] = al.flag
        gaps.extend(al.gaps)
        stream_info[name] = {
            "topic": s.topic,
            "msgtype": s.msgtype,
            "samples": len(s),
            "median_period_ns": al.median_period_ns,
            "max_gap_ns": None if not np.isfinite(al.max_gap_ns) else al.max_gap_ns,
            "time_base": s.time.used if s.time else None,
            "flagged_rows": int(al.flag.sum()),
        }

    base_source = "odometry" if "odometry" in ss.streams else "none"
    if base_source == "none" and ss.tf.can_transform(profile.world_frame, profile.base_frame):
        base_source = "tf"
        tr = ss.tf.lookup(profile.world_frame, profile.base_frame, grid)
        yaw = quat_to_yaw(tr.rotation)
        pos = tr.translation_m
        data["base_x"], data["base_y"], data["base_yaw"] = pos[:, 0], pos[:, 1], yaw
        # Base-frame velocities by central differences of the pose (m/s, rad/s).
        t_s = (grid - grid[0]).astype(np.float64) / 1e9
        if n >= 2:
            v_world = np.stack([np.gradient(pos[:, 0], t_s), np.gradient(pos[:, 1], t_s), np.zeros(n)], axis=-1)
            v_base = quat_rotate(quat_conjugate(tr.rotation), v_world)
            wz = np.gradient(np.unwrap(np.where(np.isfinite(yaw), yaw, 0.0)), t_s)
        else:
            v_base = np.full((n, 3), np.nan)
            wz = np.full(n, np.nan)
        data["v_base_x"], data["v_base_y"], data["v_base_yaw"] = v_base[:, 0], v_base[:, 1], wz
        bad = ~tr.valid
        # A difference quotient needs both neighbours (one-sided at the ends): rows next to an
        # invalid one have no velocity either, and are flagged rather than left silently NaN.
        vbad = bad.copy()
        if n >= 2:
            vbad[1:] |= bad[:-1]
            vbad[:-1] |= bad[1:]
        for c in BASE_COORDINATES:
            data[c] = np.where(bad, np.nan, data[c])
        for c in BASE_VELOCITIES:
            data[c] = np.where(vbad, np.nan, data[c])
        flags[gap_column("odometry")] = vbad
        warnings.append(
            f"{BASE_FROM_TF} {profile.world_frame} -> {profile.base_frame}; base velocities by finite differences"
        )
    elif base_source == "none":
        warnings.append(f"{NO_BASE_POSE} {profile.world_frame} -> {profile.base_frame}: no base pose")

    humans_info: dict[str, dict[str, Any]] = {}
    for part in profile.humans:
        humans_info[part.name] = _human_from_tf(part, profile, ss, grid, data, flags, warnings)

    absent = [name for name, info in humans_info.items() if not info["present"]]
    if absent:
        warnings.append(absent_parts_warning(absent))

    index = pd.Index(grid, dtype="int64", name="time_ns")
    frame = pd.DataFrame(data, index=index)
    for c, f in flags.items():
        frame[c] = f
    frame = consolidated(frame)

    health = recording.health
    part_health = getattr(recording, "part_health", None)
    index_span = _index_span_problem(recording, grid)
    if index_span is not None:
        warnings.append(index_span)
    run_info: Any = None
    if "run_info" in ss.texts:
        try:
            run_info = json.loads(ss.texts["run_info"])
        except json.JSONDecodeError:
            warnings.append("run_info is not valid JSON; kept as text")
            run_info = ss.texts["run_info"]
    _apply_run_info_humans(humans_info, profile, run_info, warnings)
    ctrl = ss.streams.get("controller_state")
    header: dict[str, Any] = {
        "schema_version": SCHEMA_VERSION,
        "source": source_info(recording, source_sha256),
        "time_base": time_base,
        "time_bases": {topic: ch.as_dict() for topic, ch in sorted(ss.time_choices.items())},
        "profile": {"name": profile.name, "source": profile.source},
        "roles": {k: m.as_dict() for k, m in matches.items()},
        "model": model_info,
        "grid": {**grid_info, "rows": int(n), "start_ns": int(grid[0]) if n else None, "end_ns": int(grid[-1]) if n else None},
        "gap_factor": gap_factor,
        "clock_offset_ns": clock_offset,
        "gaps": [g.as_dict() for g in gaps],
        "streams": stream_info,
        "base_source": base_source,
        "joints": {
            "names": [c.removeprefix("q_") for c in data if c.startswith("q_")],
            "extra": list(ss.joint_extra),
        },
        "humans": humans_info,
        "controller_labels": ctrl.labels if ctrl is not None else {},
        "wrench": _wrench_info(profile, ss),
        "role_hints": role_hints,
        "run_info": run_info,
        "recovered": bool(health.recovered),
        "health": {
            "indexed": health.indexed,
            "truncated": health.truncated,
            "recovered": health.recovered,
            "recovered_messages": health.recovered_messages,
            "damage_offset": health.damage_offset,
            "skipped_chunks": health.skipped_chunks,
            "lost": [*(dict(x) for x in health.lost), *data_lost],
            "reader_warnings": list(health.warnings),
            **({"files": part_health()} if callable(part_health) else {}),
        },
        "clock": {"problems": [w for w in warnings if w.startswith("clock: ")]},
        "warnings": [*(f"recording: {w}" for w in health.warnings), *warnings],
    }
    return RunTable(frame, header, urdf_text)


def _index_span_problem(recording: Recording, grid: IntArray) -> str | None:
    """A ``clock:`` warning when the run table lasts longer than the file's own index says its
    messages do (log times; beyond max(1 s, 10 %)): stamps the clock check could not place."""
    start, end = getattr(recording, "start_ns", None), getattr(recording, "end_ns", None)
    if grid.size < 2 or not isinstance(start, int) or not isinstance(end, int) or end <= start:
        return None
    table_s = float(grid[-1] - grid[0]) * 1e-9
    index_s = float(end - start) * 1e-9
    if table_s > index_s + max(1.0, 0.1 * index_s):
        return (f"clock: the run table spans {table_s:.3f} s but the file's index holds {index_s:.3f} s of "
                "messages: some stamps are wrong")  # fmt: skip
    return None


def _wrench_info(profile: Profile, ss: StreamSet) -> dict[str, Any] | None:
    """The header's ``wrench``: ``{topic, msgtype, link, link_source, frame_id}``, None without a
    wrench stream. ``link`` is the sensor link: the profile's ``roles.wrench.link`` (``--map
    wrench.link=LINK``, ``link_source = "profile"``), else the messages' header frame
    (``"frame_id"``), else None (``"none"``); ``frame_id`` is the most common header frame."""
    s = ss.streams.get("wrench")
    if s is None:
        return None
    counts = frame_id_counts(s)
    frame_id = counts.most_common(1)[0][0] if counts else None
    spec = profile.roles.get("wrench")
    link = spec.link if spec is not None else None
    if link:
        source = "profile"
    elif frame_id:
        link, source = frame_id, "frame_id"
    else:
        link, source = None, "none"
    return {"topic": s.topic, "msgtype": s.msgtype, "link": link, "link_source": source, "frame_id": frame_id or None}


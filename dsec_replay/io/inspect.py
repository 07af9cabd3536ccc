"""``dsec-replay inspect``: what is in a recording, as plain data (rendered by the CLI).

The report of one file (JSON keys stable, ``schema_version`` 1, documented in
docs/ingestion.md "inspect")::

    {path, format, size_bytes, duration_s, start_ns, end_ns, start_iso, end_iso,
     topics: [{topic, type, count, decoded, rate_hz, jitter_ms, max_gap_s, rate_source, connections,
               decodable, error}],
     roles: {role: {topic, how, msgtype, overridden, note, frame}},
     skew: {topic: {requested, used, reason, skew_median_ns, skew_max_abs_ns, skew_n}},
     health: {indexed, truncated, recovered, recovered_messages, damage_offset, skipped_chunks,
              undecodable, metadata_mismatch, warnings},
     stamps, error: null}

A file that cannot be read has only ``path`` and ``error`` (a one-line message). A multi-file
run (several paths read as one, format ``multi``) also has ``parts``: ``[{path, format,
size_bytes}]``.

Two ways to get the times (``stamps`` in the report says which was used):

* ``stamps=False`` (``dsec-replay inspect``'s default): no payload is decoded. The log times of
  every message come from the file's index (:meth:`~dsec_replay.io.readers.FileRecording.log_times`:
  ROS 1 index data records, MCAP message indexes, the sqlite3 ``timestamp`` column; a recovered
  file's chunks are read, still without decoding). Rates are from log times (``rate_source``
  ``log``), ``decoded`` is the number of messages found (not decoded) and ``skew`` is empty.
* ``stamps=True`` (``--stamps``): every decodable message is decoded; rates come from the header
  stamps where every message has one (TF: every transform), else from the log times
  (``rate_source`` says which), and ``skew`` holds the header-vs-log skew per topic.

``rate_hz`` = 1 / median period, ``jitter_ms`` = standard deviation of the periods,
``max_gap_s`` = the largest period. Zero periods (messages received in one burst, several
transforms of one stamp) are ignored, so a bursty receiver does not distort the rate. Counts
(``count``) come from the index either way.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from dsec_replay.errors import DsecReplayError
from dsec_replay.io.profile import Profile, apply_overrides, load_profile
from dsec_replay.io.recording import Recording
from dsec_replay.io.roles import resolve_roles
from dsec_replay.io.timebase import check_time_base, choose_times, header_stamp_ns, time_to_ns

SCHEMA_VERSION = 1


def iso_utc(ns: int | None) -> str | None:
    """ISO 8601 UTC with nanoseconds, e.g. ``2023-11-14T22:13:20.000000001Z``."""
    if ns is None:
        return None
    sec, frac = divmod(int(ns), 1_000_000_000)
    base = datetime.fromtimestamp(sec, tz=UTC).strftime("%Y-%m-%dT%H:%M:%S")
    return f"{base}.{frac:09d}Z"


@dataclass
class _TopicTimes:
    log: list[int] = field(default_factory=list)  # per message
    hdr_log: list[int] = field(default_factory=list)  # per stamp (TF: per transform)
    hdr: list[int] = field(default_factory=list)
    has_header: bool = True


def period_stats(times_ns: Sequence[int]) -> dict[str, float | None]:
    """Median rate (Hz), jitter (std of periods, ms) and largest gap (s) of sample times (ns).

    The times are sorted first; zero periods (equal times: a burst, or several transforms of
    one stamp) are ignored. None everywhere with fewer than two distinct times.
    """
    t = np.sort(np.asarray(times_ns, dtype=np.int64))
    d = np.diff(t).astype(np.float64) if t.size >= 2 else np.zeros(0)
    d = d[d > 0]
    if d.size == 0:
        return {"rate_hz": None, "jitter_ms": None, "max_gap_s": None}
    med = float(np.median(d))
    rate = 1e9 / med if med > 0 else None
    return {"rate_hz": rate, "jitter_ms": float(np.std(d)) / 1e6, "max_gap_s": float(d.max()) / 1e9}


def _log_times(recording: Recording, topics: list[str]) -> dict[str, _TopicTimes]:
    """Per topic the log times only (no payload decoded when the recording can list them)."""
    lister = getattr(recording, "log_times", None)
    if lister is not None:
        found = lister(topics)
    else:  # another Recording implementation: read the messages, use their log times only
        found = {}
        for m in recording.messages(topics=topics):
            found.setdefault(m.topic, []).append(m.log_time_ns)
    return {t: _TopicTimes(log=list(v), has_header=False) for t, v in found.items() if v}


def inspect_recording(
    recording: Recording, profile: Profile, *, time_base: str = "header", stamps: bool = True
) -> dict[str, Any]:
    """The report of one opened recording: with ``stamps`` one pass decoding its decodable
    messages (header stamps, skew), without it log times from the index only (module docstring)."""
    check_time_base(time_base)
    times: dict[str, _TopicTimes] = {}
    warnings: list[str] = []
    decodable = [t for t, info in recording.topics.items() if info.decodable]
    if decodable and not stamps:
        try:
            times = _log_times(recording, sorted(decodable))
        except DsecReplayError as err:
            warnings.append(f"reading stopped early: {err}")
    elif decodable:
        try:
            for m in recording.messages(topics=sorted(decodable)):
                tt = times.get(m.topic)
                if tt is None:
                    tt = times[m.topic] = _TopicTimes()
                tt.log.append(m.log_time_ns)
                transforms = getattr(m.msg, "transforms", None)
                if transforms is not None and m.msgtype.endswith("TFMessage"):
                    for ts in transforms:
                        stamp = time_to_ns(ts.header.stamp)
                        tt.hdr_log.append(m.log_time_ns)
                        tt.hdr.append(-1 if stamp is None else stamp)
                    continue
                stamp = header_stamp_ns(m.msg)
                if stamp is None:
                    tt.has_header = False
                else:
                    tt.hdr_log.append(m.log_time_ns)
                    tt.hdr.append(stamp)
        except DsecReplayError as err:
            warnings.append(f"reading stopped early: {err}")
    topics: list[dict[str, Any]] = []
    skew: dict[str, Any] = {}
    for name in sorted(recording.topics):
        info = recording.topics[name]
        tt = times.get(name)
        has_stamps = tt is not None and tt.has_header and bool(tt.hdr) and min(tt.hdr) > 0
        if tt is not None and has_stamps:
            stats: dict[str, Any] = {**period_stats(tt.hdr), "rate_source": "header"}
        else:
            stats = {**period_stats(tt.log if tt else []), "rate_source": "log" if tt and tt.log else None}
        topics.append(
            {
                "topic": name,
                "type": info.msgtype,
                "count": int(info.count),
                "decoded": len(tt.log) if tt else 0,
                **stats,
                "connections": int(info.connections),
                "decodable": bool(info.decodable),
                "error": info.error,
            }
        )
        if stamps and tt is not None and tt.log:
            if tt.has_header and tt.hdr:
                _, choice = choose_times(
                    name, np.asarray(tt.hdr_log, dtype=np.int64), np.asarray(tt.hdr, dtype=np.int64), time_base
                )
            else:
                _, choice = choose_times(name, np.asarray(tt.log, dtype=np.int64), None, time_base)
            skew[name] = choice.as_dict()
    stamped = [v["skew_median_ns"] for v in skew.values() if v["used"] == "header" and v["skew_median_ns"] is not None]
    if stamped:
        # runtable_build imports pandas: only when stamps were read
        from dsec_replay.io.runtable_build import CLOCK_OFFSET_LIMIT_NS

        offset = float(np.median(np.asarray(stamped, dtype=np.float64)))
        if abs(offset) > CLOCK_OFFSET_LIMIT_NS:
            warnings.append(
                f"header stamps run {offset / 1e9:.3f} s from log times (median over stamped topics): "
                "another clock (sim time?); topics without header are shifted onto it in run tables"
            )
    roles = {k: m.as_dict() for k, m in resolve_roles(profile, recording).items()}
    h = recording.health
    start, end = recording.start_ns, recording.end_ns
    parts = getattr(recording, "parts", None)
    extra: dict[str, Any] = {}
    if parts:
        extra["parts"] = [{"path": str(p.path), "format": p.format, "size_bytes": int(p.size_bytes)} for p in parts]
    return {
        "path": str(recording.path),
        "format": recording.format,
        "size_bytes": int(recording.size_bytes),
        "duration_s": (end - start) / 1e9 if start is not None and end is not None else None,
        "start_ns": start,
        "end_ns": end,
        "start_iso": iso_utc(start),
        "end_iso": iso_utc(end),
        "topics": topics,
        "roles": roles,
        "skew": skew,
        "health": {
            "indexed": h.indexed,
            "truncated": h.truncated,
            "recovered": h.recovered,
            "recovered_messages": h.recovered_messages,
            "damage_offset": h.damage_offset,
            "skipped_chunks": h.skipped_chunks,
            "undecodable": dict(h.undecodable),
            "metadata_mismatch": list(h.metadata_mismatch),
            "warnings": [*h.warnings, *warnings],
        },
        "stamps": bool(stamps),
        "error": None,
        **extra,
    }


@dataclass
class InspectResult:
    """Reports of several inputs.

    Attributes:
        document: ``{"schema_version": 1, "files": [...]}``.
        failed: (path, one-line error) of inputs that could not be read.
    """

    document: dict[str, Any]
    failed: list[tuple[str, str]]


def inspect_paths(
    paths: Sequence[Path],
    *,
    profile: str | Path = "ridgeback-6dof",
    overrides: Sequence[str] = (),
    msg_paths: Sequence[Path] | None = None,
    time_base: str = "header",
    one_run: bool = False,
    stamps: bool = True,
) -> InspectResult:
    """Inspect every path; an input that cannot be read is reported and the others go on.

    With ``one_run`` the paths are read together as ONE multi-file run
    (:func:`~dsec_replay.io.readers.open_recordings`) and reported as one entry. A folder of
    recordings is always one run. ``stamps`` as :func:`inspect_recording` (the command line's
    default is ``stamps=False``, ``--stamps`` sets it).

    Raises:
        UsageError: bad time base, profile name or ``--map`` item (before any file is read).
        InputError: the profile file cannot be read.
    """
    check_time_base(time_base)
    prof = apply_overrides(load_profile(profile), list(overrides))
    from dsec_replay.io.readers import open_recordings

    files: list[dict[str, Any]] = []
    failed: list[tuple[str, str]] = []
    groups: list[list[Path]] = [[Path(p) for p in paths]] if one_run and paths else [[Path(p)] for p in paths]
    for group in groups:
        p = group[0] if len(group) == 1 else ", ".join(str(g) for g in group)
        try:
            kwargs: dict[str, Any] = {}
            if msg_paths:
                kwargs["msg_paths"] = [Path(m) for m in msg_paths]
            with open_recordings(group, **kwargs) as rec:
                files.append(inspect_recording(rec, prof, time_base=time_base, stamps=stamps))
        except DsecReplayError as err:
            if err.exit_code != 3:
                raise
            line = str(err) if str(p) in str(err) else f"{p}: {err}"
            failed.append((str(p), line))
            files.append({"path": str(p), "error": line})
    return InspectResult({"schema_version": SCHEMA_VERSION, "files": files}, failed)

"""The reader front: :func:`open_recording` opens any supported recording by its content.

Detection (the extension is only a hint; a mismatch is reported in ``Health.warnings``):

* ``#ROSBAG V2.0\\n`` -> ROS 1 bag (``ros1-bag``; also ``.bag.active``);
* ``\\x89MCAP0\\r\\n`` -> bare MCAP, format by profile/encoding (``mcap-ros2`` / ``mcap-ros1`` /
  ``mcap-other``);
* ``SQLite format 3\\0`` -> bare rosbag2 sqlite3 file (``ros2-db3``);
* a directory with ``metadata.yaml`` or with ``.db3`` / ``.mcap`` files -> ROS 2 bag folder
  (``ros2-bag``; split bags; a folder without metadata.yaml is read file by file).

Anything else (missing path, zero-length file, random bytes, a folder without a recording)
raises :class:`~dsec_replay.errors.RecordingError` (exit code 3) with a one-line message.

:func:`open_recordings` opens several recordings (any mix of formats, or a folder of
recordings) as ONE run: a :class:`MultiRecording` (format ``multi``) whose messages are those
of every file merged in log-time order. A topic recorded in more than one file is refused.
"""

from __future__ import annotations

import heapq
import os
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

from dsec_replay.errors import InputError, RecordingError
from dsec_replay.io.mcap_reader import McapSource
from dsec_replay.io.recording import FORMATS, Health, Message, TopicInfo
from dsec_replay.io.recovery import DEFAULT_MAX_CHUNK_BYTES
from dsec_replay.io.recovery_mcap import MCAP_MAGIC
from dsec_replay.io.recovery_ros1 import ROS1_MAGIC
from dsec_replay.io.ros1 import Ros1Source
from dsec_replay.io.ros2 import SQLITE_MAGIC, Db3Source, compare_metadata, read_metadata
from dsec_replay.io.typestore import Decoder, Source, TypeResolver, UndecodableError

#: What :meth:`FileRecording.decode` returns for a message that cannot be decoded.
_FAILED = object()

_EXPECTED_EXT = {"ros1": (".bag", ".active", ".orig"), "mcap": (".mcap",), "db3": (".db3",)}


def sniff(path: Path) -> str | None:
    """``ros1`` / ``mcap`` / ``db3`` from a file's first bytes, None when unknown."""
    with open(path, "rb") as fh:
        head = fh.read(16)
    if head.startswith(ROS1_MAGIC):
        return "ros1"
    if head.startswith(MCAP_MAGIC):
        return "mcap"
    if head.startswith(SQLITE_MAGIC):
        return "db3"
    return None


class FileRecording:
    """A recording made of one or more :class:`~dsec_replay.io.typestore.Source` files.

    Implements :class:`dsec_replay.io.recording.Recording`. Topics recorded over several
    connections/channels (or files) are one :class:`TopicInfo` with the summed count.
    """

    def __init__(
        self,
        path: Path,
        fmt: str,
        sources: list[Source],
        health: Health,
        resolver: TypeResolver,
        metadata: dict[str, dict[str, str]] | None = None,
    ) -> None:
        assert fmt in FORMATS
        self.path = path
        self.format = fmt
        self.health = health
        self._sources = sources
        self._resolver = resolver
        self.metadata: dict[str, dict[str, str]] = dict(metadata or {})
        for s in sources:
            self.metadata.update(s.metadata)
        self.size_bytes = sum(s.path.stat().st_size for s in sources) if path.is_dir() else path.stat().st_size
        starts = [s.start_ns for s in sources if s.start_ns is not None]
        ends = [s.end_ns for s in sources if s.end_ns is not None]
        self.start_ns: int | None = min(starts) if starts else None
        self.end_ns: int | None = max(ends) if ends else None
        self._decoders: dict[tuple[int, int], Decoder] = {}
        self._types: dict[tuple[int, int], str] = {}
        self.decode_failures: dict[str, int] = {}
        self._decode_lost: dict[str, dict[str, Any]] = {}
        grouped: dict[str, dict[str, Any]] = {}
        for si, src in enumerate(sources):
            for cid, ch in src.channels.items():
                g = grouped.setdefault(ch.topic, {"types": [], "count": 0, "conns": 0, "errors": []})
                g["count"] += ch.count
                g["conns"] += 1
                if ch.definition.msgtype not in g["types"]:
                    g["types"].append(ch.definition.msgtype)
                try:
                    dec = resolver.decoder(ch.definition)
                    if getattr(dec, "empty_guess", False):
                        _check_empty(src, cid, ch.definition.msgtype)
                    self._decoders[(si, cid)] = dec
                    self._types[(si, cid)] = ch.definition.msgtype
                except UndecodableError as err:
                    if str(err) not in g["errors"]:
                        g["errors"].append(str(err))
                except Exception as err:
                    g["errors"].append(f"{type(err).__name__}: {err}"[:160])
        self.topics: dict[str, TopicInfo] = {}
        for topic in sorted(grouped):
            g = grouped[topic]
            problem = "; ".join(g["errors"]) or None
            if len(g["types"]) > 1:
                self.health.warnings.append(f"topic {topic} is recorded with several types: {', '.join(g['types'])}")
            self.topics[topic] = TopicInfo(
                topic=topic,
                msgtype=g["types"][0],
                count=int(g["count"]),
                connections=int(g["conns"]),
                decodable=problem is None,
                error=problem,
            )
            if problem is not None:
                self.health.undecodable[topic] = problem

    def messages(
        self,
        topics: list[str] | None = None,
        start_ns: int | None = None,
        stop_ns: int | None = None,
    ) -> Iterator[Message]:
        """Decoded messages of ``topics`` (all decodable ones when None) in log-time order,
        ``start_ns <= log_time_ns < stop_ns``. Undecodable topics (and single messages that fail
        to decode, counted in ``decode_failures`` with a warning) are skipped."""
        wanted = set(self.topics) if topics is None else set(topics)
        iters = []
        for si, src in enumerate(self._sources):
            cids = {
                cid
                for cid, ch in src.channels.items()
                if ch.topic in wanted and (si, cid) in self._decoders
            }
            if not cids:
                continue
            iters.append(((t, si, cid, data) for t, cid, data in src.raw(cids, start_ns, stop_ns)))
        stream = iters[0] if len(iters) == 1 else heapq.merge(*iters, key=lambda x: (x[0], x[1]))
        for t, si, cid, data in stream:
            msg = self.decode(si, cid, t, data)
            if msg is not _FAILED:
                yield Message(self._sources[si].channels[cid].topic, self._types[(si, cid)], t, msg)

    def decode(self, si: int, cid: int, t: int, data: bytes | memoryview) -> Any:
        """One message of source ``si``'s channel ``cid`` decoded with rosbags; ``_FAILED`` (and
        the failure counted in ``decode_failures``, ``health.warnings`` and ``health.lost``) when
        it cannot be decoded."""
        topic = self._sources[si].channels[cid].topic
        try:
            msg = self._decoders[(si, cid)](data)
        except Exception as err:
            n = self.decode_failures.get(topic, 0)
            self.decode_failures[topic] = n + 1
            if n == 0:
                self.health.warnings.append(
                    f"topic {topic}: message at {t} ns could not be decoded ({str(err)[:100]}); "
                    "such messages are skipped"
                )
            # A skipped message is lost data (issue 12 corpus: an absurd length inside
            # joint states used to drop messages without a lost-data record).
            lost = self._decode_lost.get(topic)
            if lost is None:
                lost = {"start_ns": t, "end_ns": t, "what": f"topic {topic}: messages that cannot be decoded"}
                self._decode_lost[topic] = lost
                self.health.lost.append(lost)
            lost["start_ns"], lost["end_ns"] = min(lost["start_ns"], t), max(lost["end_ns"], t)
            return _FAILED
        if self._resolver.notes:
            self.health.warnings.extend(f"topic {topic}: {n}" for n in self._resolver.notes)
            self._resolver.notes.clear()
        return msg

    def channels_of(self, topic: str) -> list[tuple[int, int]]:
        """``(source index, channel id)`` of every decodable channel of ``topic``."""
        return [
            (si, cid)
            for si, src in enumerate(self._sources)
            for cid, ch in src.channels.items()
            if ch.topic == topic and (si, cid) in self._decoders
        ]

    def log_times(self, topics: list[str] | None = None) -> dict[str, list[int]]:
        """Log times (ns, sorted) of every message of ``topics`` (all decodable ones when None),
        without decoding any payload: from each file's index (ROS 1 index data records, MCAP
        message indexes, the sqlite3 ``timestamp`` column), else by reading the chunks' records
        (recovered files: corrupt chunks skipped as :meth:`messages` does). Undecodable topics
        are left out, as :meth:`messages` leaves them out. ``log_time_sources`` says, per file,
        ``index`` or ``scan``."""
        wanted = set(self.topics) if topics is None else set(topics)
        out: dict[str, list[int]] = {}
        self.log_time_sources: list[str] = []
        for si, src in enumerate(self._sources):
            cids = {cid for cid, ch in src.channels.items() if ch.topic in wanted and (si, cid) in self._decoders}
            if not cids:
                continue
            index = getattr(src, "index_log_times", None)
            per_cid = index(cids) if index is not None else None
            self.log_time_sources.append("scan" if per_cid is None else "index")
            if per_cid is None:
                per_cid = {cid: [] for cid in cids}
                for t, cid, _data in src.raw(cids, None, None):
                    per_cid[cid].append(int(t))
            for cid, times in per_cid.items():
                out.setdefault(src.channels[cid].topic, []).extend(times)
        return {topic: sorted(times) for topic, times in out.items() if times}

    def close(self) -> None:
        for s in self._sources:
            s.close()

    def __enter__(self) -> FileRecording:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _check_empty(src: Source, cid: int, msgtype: str) -> None:
    """A channel whose schema is empty: accept it as a field-less message type only if its
    first message is as small as an empty message (ROS 1: 0 bytes; CDR: header + <= 4 bytes).

    Raises:
        UndecodableError: the messages carry data, so the definition is missing.
    """
    for _t, _c, data in src.raw({cid}, None, None):
        if len(data) > 8:
            raise UndecodableError(
                f"the file's definition of {msgtype} is empty but its messages carry {len(data)} bytes "
                "(add the definition with --msg-path DIR)"
            )
        break


def _open_file(path: Path, kind: str, limit: int, health: Health, message_compression: str = "") -> Source:
    if kind == "ros1":
        return Ros1Source(path, limit, health)
    if kind == "mcap":
        return McapSource(path, limit, health)
    return Db3Source(path, limit, health, message_compression)


def _storage_files(folder: Path) -> list[tuple[Path, str]]:
    out = []
    for f in sorted(folder.iterdir(), key=lambda p: _natural(p.name)):
        if f.is_file() and f.suffix in (".db3", ".mcap") and f.stat().st_size > 0:
            kind = sniff(f)
            if kind in ("db3", "mcap"):
                out.append((f, kind))
    return out


def _natural(name: str) -> tuple[Any, ...]:
    import re

    return tuple(int(p) if p.isdigit() else p for p in re.split(r"(\d+)", name))


def _open_folder(path: Path, limit: int, resolver: TypeResolver) -> FileRecording:
    health = Health()
    meta_file = path / "metadata.yaml"
    sources: list[Source] = []
    metadata: dict[str, dict[str, str]] = {}
    try:
        if meta_file.is_file():
            info = read_metadata(path)
            listed = [str(p) for p in (info.get("relative_file_paths") or [])]
            if not listed:
                listed = [str(f.get("path")) for f in (info.get("files") or []) if isinstance(f, dict)]
            comp_fmt = str(info.get("compression_format") or "")
            comp_mode = str(info.get("compression_mode") or "").lower()
            if comp_fmt and comp_mode == "file":
                raise RecordingError(f"{path}: file-compressed bags ({comp_fmt}) are not supported; decompress first")
            msg_comp = comp_fmt if comp_fmt and comp_mode == "message" else ""
            present: list[str] = []
            for rel in listed:
                f = path / rel
                if not f.is_file():
                    f = path / Path(rel).name
                if not f.is_file() or f.stat().st_size == 0:
                    continue
                kind = sniff(f)
                if kind not in ("db3", "mcap"):
                    health.warnings.append(f"{rel}: not a sqlite3 or MCAP file, skipped")
                    continue
                sources.append(_open_file(f, kind, limit, health, msg_comp if kind == "db3" else ""))
                present.append(rel)
            extra = [f.name for f, _ in _storage_files(path) if f.name not in {Path(p).name for p in listed}]
            health.metadata_mismatch.extend(compare_metadata(info, sources, listed, present))
            if extra:
                health.metadata_mismatch.append(f"storage files not listed in metadata.yaml: {', '.join(extra)}")
            metadata["metadata.yaml"] = {
                k: str(info.get(k)) for k in ("version", "storage_identifier", "ros_distro", "message_count") if k in info
            }
        else:
            files = _storage_files(path)
            if not files:
                raise RecordingError(f"{path}: directory holds no recording (no metadata.yaml, .db3 or .mcap files)")
            for f, kind in files:
                sources.append(_open_file(f, kind, limit, health))
            n = sum(ch.count for s in sources for ch in s.channels.values())
            health.indexed = False
            health.recovered = True
            health.recovered_messages = (health.recovered_messages or 0) + n
            health.warnings.append(f"no metadata.yaml: {len(files)} storage file(s) read directly")
        if not sources:
            raise RecordingError(f"{path}: metadata.yaml lists no readable storage file")
    except BaseException:
        for s in sources:
            s.close()
        raise
    return FileRecording(path, "ros2-bag", sources, health, resolver, metadata)


def open_recording(
    path: Path,
    *,
    msg_paths: list[Path] | None = None,
    max_chunk_bytes: int = DEFAULT_MAX_CHUNK_BYTES,
) -> FileRecording | MultiRecording:
    """Open a recording by content (see the module docstring).

    Args:
        path: a file or a ROS 2 bag folder; a folder of recordings (ROS 1 bags or ROS 2 bag
            sub-folders, no metadata.yaml) is opened with :func:`open_recordings` as one run.
        msg_paths: directories (or files) with extra ``.msg`` / ``.idl`` definitions, used for
            types whose definition the file does not embed (``--msg-path``).
        max_chunk_bytes: largest accepted decompressed chunk, bytes (larger chunks are
            skipped with a warning: decompression-bomb guard).

    Raises:
        RecordingError: the path does not hold a readable recording (exit code 3).
    """
    path = Path(path)
    try:
        if is_folder_of_recordings(path):
            return open_recordings([path], msg_paths=msg_paths, max_chunk_bytes=max_chunk_bytes)
    except OSError as err:
        raise RecordingError(f"{path}: cannot be read ({err.strerror or err})") from err
    resolver = TypeResolver(msg_paths)
    try:
        if not path.exists():
            raise RecordingError(f"{path}: no such file or directory")
        if path.is_dir():
            return _open_folder(path, max_chunk_bytes, resolver)
        if path.stat().st_size == 0:
            raise RecordingError(f"{path}: file is empty (0 bytes)")
        kind = sniff(path)
        if kind is None:
            raise RecordingError(f"{path}: not a ROS 1 bag, MCAP or rosbag2 sqlite3 file (unknown content)")
        health = Health()
        name = path.name.lower()
        if not any(name.endswith(ext) for ext in _EXPECTED_EXT[kind]):
            health.warnings.append(f"{path.name}: extension does not match the content ({kind}); opened by content")
        if name.endswith(".active"):
            health.warnings.append(f"{path.name}: recording was still active (not closed by the recorder)")
        src = _open_file(path, kind, max_chunk_bytes, health)
        if kind == "ros1":
            fmt = "ros1-bag"
        elif kind == "db3":
            fmt = "ros2-db3"
        else:
            fmt = {"ros1": "mcap-ros1", "ros2": "mcap-ros2"}.get(src.kind, "mcap-other")
        try:
            return FileRecording(path, fmt, [src], health, resolver)
        except BaseException:
            src.close()
            raise
    except RecordingError:
        raise
    except PermissionError as err:
        raise RecordingError(f"{path}: permission denied") from err
    except OSError as err:
        raise RecordingError(f"{path}: cannot be read ({err.strerror or err})") from err
    except Exception as err:
        raise RecordingError(f"{path}: cannot be read ({type(err).__name__}: {str(err)[:120]})") from err



# ----------------------------------------------------------------------------- several files


def _is_recording_dir(path: Path) -> bool:
    """A ROS 2 bag folder: metadata.yaml, or .db3 / .mcap storage files directly inside."""
    return (path / "metadata.yaml").is_file() or bool(_storage_files(path))


def _folder_entries(folder: Path) -> list[Path]:
    """The recordings inside a folder of recordings, in natural name order: files whose content
    is a ROS 1 bag, MCAP or sqlite3 file, and sub-folders that are ROS 2 bags."""
    out: list[Path] = []
    for f in sorted(folder.iterdir(), key=lambda p: _natural(p.name)):
        if f.name.startswith("."):
            continue
        if f.is_dir():
            if _is_recording_dir(f):
                out.append(f)
        elif f.is_file() and f.stat().st_size > 0 and sniff(f) is not None:
            out.append(f)
    return out


def is_folder_of_recordings(path: Path) -> bool:
    """A directory without ``metadata.yaml`` that holds ROS 1 bags or ROS 2 bag sub-folders.

    A directory holding only ``.db3`` / ``.mcap`` files (no metadata.yaml) stays a ROS 2 bag
    whose metadata.yaml is lost (docs/ingestion.md "Recordings cut short").
    """
    p = Path(path)
    if not p.is_dir() or (p / "metadata.yaml").is_file():
        return False
    return any(e.is_dir() or sniff(e) == "ros1" for e in _folder_entries(p))


def expand_paths(paths: Sequence[Path]) -> list[Path]:
    """Every recording of ``paths``: files and ROS 2 bag folders as given, a folder of
    recordings replaced by its recordings (natural order). Duplicates are dropped.

    Raises:
        RecordingError: a missing path, or a folder that holds no recording.
    """
    out: list[Path] = []
    for raw in paths:
        p = Path(raw)
        if not p.exists():
            raise RecordingError(f"{p}: no such file or directory")
        if is_folder_of_recordings(p):
            out.extend(_folder_entries(p))
        elif p.is_dir() and not _is_recording_dir(p):
            entries = _folder_entries(p)
            if not entries:
                raise RecordingError(f"{p}: directory holds no recording (no metadata.yaml, .bag, .db3 or .mcap files)")
            out.extend(entries)
        else:
            out.append(p)
    seen: set[Path] = set()
    unique = []
    for p in out:
        key = p.resolve()
        if key not in seen:
            seen.add(key)
            unique.append(p)
    return unique


class MultiRecording:
    """Several recordings read as ONE run on one clock (format ``multi``).

    Implements :class:`dsec_replay.io.recording.Recording`: ``topics`` is the union of the
    parts' topics (each topic lives in exactly one file), ``messages()`` merges the parts'
    messages in log-time order (ties: the order of the parts), ``health`` merges the parts'
    health (warnings and metadata mismatches prefixed with the file's name; ``indexed`` only if
    every file was; counts summed), ``start_ns`` / ``end_ns`` span all files.

    Attributes:
        parts: the opened recordings, in the order given.
        path: the folder given, or the deepest folder holding every part.
    """

    format = "multi"

    def __init__(self, parts: list[FileRecording], path: Path | None = None) -> None:
        self.parts = parts
        if path is None:
            common = os.path.commonpath([str(p.path.resolve()) for p in parts])
            path = Path(common)
            if path.is_file():
                path = path.parent
        self.path = path
        self.size_bytes = sum(p.size_bytes for p in parts)
        starts = [p.start_ns for p in parts if p.start_ns is not None]
        ends = [p.end_ns for p in parts if p.end_ns is not None]
        self.start_ns: int | None = min(starts) if starts else None
        self.end_ns: int | None = max(ends) if ends else None
        owners: dict[str, list[str]] = {}
        self.topics: dict[str, TopicInfo] = {}
        self._owner: dict[str, int] = {}
        for i, part in enumerate(parts):
            for topic, info in part.topics.items():
                owners.setdefault(topic, []).append(part.path.name)
                self.topics.setdefault(topic, info)
                self._owner.setdefault(topic, i)
        dup = {t: fs for t, fs in owners.items() if len(fs) > 1}
        if dup:
            listed = "; ".join(f"{t} in {', '.join(fs)}" for t, fs in sorted(dup.items()))
            msg = (
                f"topics recorded in more than one file of a multi-file run: {listed} "
                "(each topic must come from one file: leave the duplicate files out)"
            )
            raise InputError(msg)
        self.topics = dict(sorted(self.topics.items()))
        self.metadata: dict[str, dict[str, str]] = {}
        for part in parts:
            for key, val in part.metadata.items():
                self.metadata.setdefault(key, val)
                self.metadata[f"{part.path.name}:{key}"] = val
        self.decode_failures: dict[str, int] = {}
        self._extra_warnings: list[str] = []
        spans = [(p.start_ns, p.end_ns, p.path.name) for p in parts if p.start_ns is not None and p.end_ns is not None]
        for s0, e0, name in spans:
            others = [(s, e) for s, e, n in spans if n != name]
            if others and all(e0 < s or s0 > e for s, e in others):
                self._extra_warnings.append(
                    f"{name}: its time range overlaps no other file of the run (another clock, or another run?)"
                )
        self._health = Health()
        self._merge_health()

    @property
    def health(self) -> Health:
        """The parts' health merged now (chunks skipped while reading show up as they are met)."""
        self._merge_health()
        return self._health

    def _merge_health(self) -> None:
        h = self._health
        parts = self.parts
        h.indexed = all(p.health.indexed for p in parts)
        h.truncated = any(p.health.truncated for p in parts)
        h.recovered = any(p.health.recovered for p in parts)
        rec = [p.health.recovered_messages for p in parts if p.health.recovered_messages is not None]
        h.recovered_messages = sum(rec) if rec else None
        offsets = [p.health.damage_offset for p in parts if p.health.damage_offset is not None]
        h.damage_offset = offsets[0] if offsets else None
        h.skipped_chunks = sum(p.health.skipped_chunks for p in parts)
        h.undecodable = {t: why for p in parts for t, why in p.health.undecodable.items()}
        h.metadata_mismatch = [f"{p.path.name}: {m}" for p in parts for m in p.health.metadata_mismatch]
        h.warnings = [f"{p.path.name}: {w}" for p in parts for w in p.health.warnings] + list(self._extra_warnings)
        h.lost = [{**lost, "what": f"{p.path.name}: {lost['what']}"} for p in parts for lost in p.health.lost]
        self.decode_failures = {t: n for p in parts for t, n in p.decode_failures.items()}

    def part_health(self) -> list[dict[str, Any]]:
        """Per file: ``{path, format, indexed, truncated, recovered, recovered_messages,
        damage_offset, skipped_chunks, warnings}``."""
        return [
            {
                "path": str(p.path),
                "format": p.format,
                "indexed": p.health.indexed,
                "truncated": p.health.truncated,
                "recovered": p.health.recovered,
                "recovered_messages": p.health.recovered_messages,
                "damage_offset": p.health.damage_offset,
                "skipped_chunks": p.health.skipped_chunks,
                "warnings": list(p.health.warnings),
            }
            for p in self.parts
        ]

    def messages(
        self,
        topics: list[str] | None = None,
        start_ns: int | None = None,
        stop_ns: int | None = None,
    ) -> Iterator[Message]:
        """Decoded messages of ``topics`` (all decodable ones when None) of every file, merged
        in log-time order, ``start_ns <= log_time_ns < stop_ns``."""
        wanted = list(self.topics) if topics is None else [t for t in topics if t in self.topics]
        per_part: dict[int, list[str]] = {}
        for t in wanted:
            per_part.setdefault(self._owner[t], []).append(t)
        iters = [
            ((m.log_time_ns, i, m) for m in self.parts[i].messages(ts, start_ns, stop_ns))
            for i, ts in sorted(per_part.items())
        ]
        try:
            for _t, _i, m in heapq.merge(*iters, key=lambda x: (x[0], x[1])):
                yield m
        finally:
            self._merge_health()

    def log_times(self, topics: list[str] | None = None) -> dict[str, list[int]]:
        """Log times (ns, sorted) per topic of every file, without decoding (see
        :meth:`FileRecording.log_times`)."""
        wanted = list(self.topics) if topics is None else [t for t in topics if t in self.topics]
        out: dict[str, list[int]] = {}
        try:
            for i, part in enumerate(self.parts):
                mine = [t for t in wanted if self._owner[t] == i]
                if mine:
                    out.update(part.log_times(mine))
        finally:
            self._merge_health()
        return out

    def close(self) -> None:
        for p in self.parts:
            p.close()

    def __enter__(self) -> MultiRecording:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def open_recordings(
    paths: Sequence[Path],
    *,
    msg_paths: list[Path] | None = None,
    max_chunk_bytes: int = DEFAULT_MAX_CHUNK_BYTES,
) -> FileRecording | MultiRecording:
    """Open several recordings (any mix of formats) or a folder of recordings as ONE run.

    Args:
        paths: files, ROS 2 bag folders, and folders of recordings (every recording inside,
            natural name order; see :func:`expand_paths`).
        msg_paths: as :func:`open_recording`.
        max_chunk_bytes: as :func:`open_recording`.

    Returns:
        the :class:`FileRecording` itself when the paths hold one recording, else a
        :class:`MultiRecording` (``format == "multi"``, ``parts`` in order).

    Raises:
        RecordingError: a path does not hold a readable recording (exit code 3).
        InputError: a topic is recorded in more than one file (one line naming the topics and
            the files; exit code 3).
    """
    given = [Path(p) for p in paths]
    if not given:
        raise RecordingError("no recording given")
    files = expand_paths(given)
    opened: list[FileRecording] = []
    try:
        for f in files:
            rec = open_recording(f, msg_paths=msg_paths, max_chunk_bytes=max_chunk_bytes)
            assert isinstance(rec, FileRecording)  # expand_paths left no folder of recordings
            opened.append(rec)
        if len(opened) == 1:
            return opened[0]
        parts = opened
        folder = given[0] if len(given) == 1 and given[0].is_dir() else None
        return MultiRecording(parts, folder)
    except BaseException:
        for p in opened:
            p.close()
        raise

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
"""

from __future__ import annotations

import heapq
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from dsec_replay.errors import RecordingError
from dsec_replay.io.mcap_reader import McapSource
from dsec_replay.io.recording import FORMATS, Health, Message, TopicInfo
from dsec_replay.io.recovery import DEFAULT_MAX_CHUNK_BYTES, MCAP_MAGIC, ROS1_MAGIC
from dsec_replay.io.ros1 import Ros1Source
from dsec_replay.io.ros2 import SQLITE_MAGIC, Db3Source, compare_metadata, read_metadata
from dsec_replay.io.typestore import Decoder, Source, TypeResolver, UndecodableError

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
                continue
            if self._resolver.notes:
                self.health.warnings.extend(f"topic {topic}: {n}" for n in self._resolver.notes)
                self._resolver.notes.clear()
            yield Message(topic, self._types[(si, cid)], t, msg)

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
) -> FileRecording:
    """Open a recording by content (see the module docstring).

    Args:
        path: a file or a ROS 2 bag folder.
        msg_paths: directories (or files) with extra ``.msg`` / ``.idl`` definitions, used for
            types whose definition the file does not embed (``--msg-path``).
        max_chunk_bytes: largest accepted decompressed chunk, bytes (larger chunks are
            skipped with a warning: decompression-bomb guard).

    Raises:
        RecordingError: the path does not hold a readable recording (exit code 3).
    """
    path = Path(path)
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

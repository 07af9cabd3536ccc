"""ROS 2 backends: bare rosbag2 sqlite3 files (``.db3``) and ROS 2 bag folders.

sqlite3 files are opened read-only (``mode=ro&immutable=1``: sqlite writes nothing, not even
``-shm``). When a non-empty ``-wal`` file sits beside the database (a recorder that died before
checkpointing), database and WAL are copied to a temporary directory and the copy is read, so
the messages still in the WAL are not lost and the user's files are left untouched.

A bag folder's ``metadata.yaml`` lists its storage files; each file is opened by its content
(sqlite3 or MCAP) and read directly (not through rosbags' folder reader, whose QoS matching
can silently yield 0 messages, see ../shared/data/SOURCES.md §3.1). The declared counts,
duration and file list are compared with what the files hold; disagreements go to
``Health.metadata_mismatch``. A folder without ``metadata.yaml`` is read file by file.
"""

from __future__ import annotations

import shutil
import sqlite3
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any
from urllib.parse import quote

from dsec_replay.errors import RecordingError
from dsec_replay.io.recording import Health
from dsec_replay.io.recovery import decompress
from dsec_replay.io.typestore import Definition, Source, SourceChannel, norm_type

SQLITE_MAGIC = b"SQLite format 3\x00"


class Db3Source(Source):
    """One rosbag2 sqlite3 file."""

    def __init__(
        self,
        path: Path,
        max_chunk_bytes: int,
        health: Health | None = None,
        message_compression: str = "",
    ) -> None:
        self.path = path
        self.kind = "ros2"
        self.limit = max_chunk_bytes
        self.health = health if health is not None else Health()
        self.metadata: dict[str, dict[str, str]] = {}
        self._tmp: tempfile.TemporaryDirectory[str] | None = None
        self._compression = message_compression
        db = path
        wal = path.with_name(path.name + "-wal")
        if wal.exists() and wal.stat().st_size > 0:
            self._tmp = tempfile.TemporaryDirectory(prefix="dsec_replay_db3_")
            db = Path(self._tmp.name) / path.name
            shutil.copyfile(path, db)
            shutil.copyfile(wal, db.with_name(db.name + "-wal"))
            self.health.warnings.append(f"{path.name}: uncheckpointed WAL read from a temporary copy")
            uri = f"file:{quote(str(db))}?mode=ro"
        else:
            uri = f"file:{quote(str(db))}?mode=ro&immutable=1"
        try:
            self._con = sqlite3.connect(uri, uri=True)
            tables = {r[0] for r in self._con.execute("SELECT name FROM sqlite_master WHERE type='table'")}
            if not {"topics", "messages"} <= tables:
                raise RecordingError(f"{path}: sqlite3 file is not a rosbag2 database (no topics/messages)")
            defs: dict[str, tuple[str, str]] = {}
            if "message_definitions" in tables:
                for ttype, enc, text in self._con.execute(
                    "SELECT topic_type, encoding, encoded_message_definition FROM message_definitions"
                ):
                    if text:
                        defs[str(ttype)] = (str(enc), str(text))
            stats = {
                int(tid): (int(n), int(t0), int(t1))
                for tid, n, t0, t1 in self._con.execute(
                    "SELECT topic_id, COUNT(*), MIN(timestamp), MAX(timestamp) FROM messages GROUP BY topic_id"
                )
            }
            self.channels = {}
            for tid, name, ttype, ser in self._con.execute(
                "SELECT id, name, type, serialization_format FROM topics"
            ):
                fmt, text = defs.get(str(ttype), ("", ""))
                d = Definition(norm_type(str(ttype)), str(ser), fmt, text)
                self.channels[int(tid)] = SourceChannel(int(tid), str(name), d, stats.get(int(tid), (0, 0, 0))[0])
        except sqlite3.DatabaseError as err:
            self.close()
            raise RecordingError(f"{path}: unreadable sqlite3 database ({err})") from err
        except BaseException:
            self.close()
            raise
        used = [v for v in stats.values() if v[0]]
        self.start_ns = min(v[1] for v in used) if used else None
        self.end_ns = max(v[2] for v in used) if used else None

    def raw(
        self, cids: set[int] | None, start_ns: int | None, stop_ns: int | None
    ) -> Iterator[tuple[int, int, bytes]]:
        """Rows of the wanted topics in the window, ordered by timestamp (uses timestamp_idx)."""
        where, args = [], []
        if cids is not None:
            if not cids:
                return
            where.append(f"topic_id IN ({','.join('?' * len(cids))})")
            args.extend(sorted(cids))
        if start_ns is not None:
            where.append("timestamp >= ?")
            args.append(start_ns)
        if stop_ns is not None:
            where.append("timestamp < ?")
            args.append(stop_ns)
        sql = "SELECT timestamp, topic_id, data FROM messages"
        if where:
            sql += " WHERE " + " AND ".join(where)
        sql += " ORDER BY timestamp, id"
        try:
            for t, tid, data in self._con.execute(sql, args):
                if self._compression:
                    data = decompress(self._compression, data, None, self.limit)
                yield int(t), int(tid), data
        except sqlite3.DatabaseError as err:
            self.health.warnings.append(f"{self.path.name}: reading stopped, database error ({err})")

    def index_log_times(self, cids: set[int]) -> dict[int, list[int]] | None:
        """Log times (ns) of the wanted topics from the ``timestamp`` column (the ``data`` column
        is not read). None on a database error (the caller then reads the rows)."""
        out: dict[int, list[int]] = {cid: [] for cid in cids}
        if not cids:
            return out
        sql = (f"SELECT topic_id, timestamp FROM messages WHERE topic_id IN ({','.join('?' * len(cids))}) "
               "ORDER BY timestamp, id")  # fmt: skip
        try:
            for tid, t in self._con.execute(sql, sorted(cids)):
                out[int(tid)].append(int(t))
        except sqlite3.DatabaseError:
            return None
        return out

    def close(self) -> None:
        con = getattr(self, "_con", None)
        if con is not None:
            con.close()
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None


def read_metadata(folder: Path) -> dict[str, Any]:
    """The ``rosbag2_bagfile_information`` mapping of ``folder/metadata.yaml``.

    Raises:
        RecordingError: unreadable YAML or missing key.
    """
    import yaml

    try:
        doc = yaml.safe_load((folder / "metadata.yaml").read_text(encoding="utf-8"))
        info = doc["rosbag2_bagfile_information"]
        if not isinstance(info, dict):
            raise TypeError("not a mapping")
    except Exception as err:
        raise RecordingError(f"{folder}/metadata.yaml is not a rosbag2 metadata file ({type(err).__name__})") from err
    return info


def _ns(node: Any, key: str) -> int | None:
    try:
        return int(node[key])
    except (KeyError, TypeError, ValueError):
        return None


def compare_metadata(info: dict[str, Any], sources: list[Source], listed: list[str], present: list[str]) -> list[str]:
    """Disagreements between metadata.yaml and the storage files (one line each)."""
    out: list[str] = []
    missing = [p for p in listed if p not in present]
    if missing:
        out.append(f"files listed in metadata.yaml but missing: {', '.join(missing)}")
    counts: dict[str, int] = {}
    for s in sources:
        for ch in s.channels.values():
            counts[ch.topic] = counts.get(ch.topic, 0) + ch.count
    declared: dict[str, int] = {}
    for entry in info.get("topics_with_message_count") or []:
        try:
            declared[str(entry["topic_metadata"]["name"])] = int(entry["message_count"])
        except (KeyError, TypeError, ValueError):
            continue
    for topic in sorted(set(declared) | set(counts)):
        if topic not in counts:
            out.append(f"topic {topic}: in metadata.yaml ({declared[topic]} messages), not in the files")
        elif topic not in declared:
            out.append(f"topic {topic}: {counts[topic]} messages in the files, not in metadata.yaml")
        elif declared[topic] != counts[topic]:
            out.append(f"topic {topic}: metadata.yaml declares {declared[topic]} messages, files hold {counts[topic]}")
    total = sum(counts.values())
    if "message_count" in info and int(info.get("message_count") or 0) != total:
        out.append(f"message_count: metadata.yaml declares {info.get('message_count')}, files hold {total}")
    starts = [s.start_ns for s in sources if s.start_ns is not None]
    ends = [s.end_ns for s in sources if s.end_ns is not None]
    if starts and ends:
        dur = _ns(info.get("duration") or {}, "nanoseconds")
        if dur is not None and dur != max(ends) - min(starts):
            out.append(f"duration: metadata.yaml declares {dur} ns, files span {max(ends) - min(starts)} ns")
        t0 = _ns(info.get("starting_time") or {}, "nanoseconds_since_epoch")
        if t0 is not None and t0 != min(starts):
            out.append(f"starting_time: metadata.yaml declares {t0} ns, first message at {min(starts)} ns")
    return out

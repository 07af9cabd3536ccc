"""ROS 1 bag (format 2.0) backend: index from the bag's chunk infos, recovery by linear scan.

The index (connection and chunk-info records at ``index_pos``) gives, per chunk, its time range
and per-connection message counts, so :meth:`Ros1Source.raw` decompresses only the chunks that
hold a wanted connection inside the time window. Messages are decoded with rosbags' typesys
(:mod:`dsec_replay.io.typestore`), from the definitions in the connection records.

A bag without index (``index_pos`` 0, ``.bag.active``), with a torn end or an unreadable index
is read by :func:`dsec_replay.io.recovery_ros1.scan_ros1`. A chunk that turns out corrupt while
reading is skipped (``Health.skipped_chunks``, a warning) and reading goes on.
"""

from __future__ import annotations

import os
import struct
from collections.abc import Iterator
from pathlib import Path
from typing import Any, BinaryIO

from dsec_replay.errors import RecordingError
from dsec_replay.io.recording import Health
from dsec_replay.io.recovery import ChunkError, TornRecord, note_recovery, stream_messages
from dsec_replay.io.recovery_ros1 import (
    ROS1_MAGIC,
    Ros1Chunk,
    Ros1Conn,
    ros1_connection,
    ros1_load_chunk,
    ros1_read_chunk_header,
    ros1_record,
    scan_ros1,
)
from dsec_replay.io.typestore import Definition, Source, SourceChannel, norm_type

_TIME = struct.Struct("<II")
#: md5sum of a ROS 1 message without fields (its definition text is empty).
_EMPTY_MD5 = "d41d8cd98f00b204e9800998ecf8427e"


def _read_index(f: BinaryIO, size: int) -> tuple[dict[int, Ros1Conn], list[Ros1Chunk]]:
    """Connections and chunks from the bag header and the index section.

    Raises:
        ChunkError / TornRecord: no index or an unreadable one (caller falls back to a scan).
    """
    f.seek(len(ROS1_MAGIC))
    head = f.read(8192)
    fields, _d, _l, _e = ros1_record(head, 0)
    if fields.get("op") != b"\x03":
        raise ChunkError("first record is not the bag header")
    try:
        (index_pos,) = struct.unpack("<Q", fields["index_pos"])
        (conn_count,) = struct.unpack("<I", fields["conn_count"])
        (chunk_count,) = struct.unpack("<I", fields["chunk_count"])
    except (KeyError, struct.error) as err:
        raise ChunkError("bag header fields are malformed") from err
    if index_pos == 0:
        raise ChunkError("the bag has no index (index_pos 0)")
    if index_pos >= size:
        raise ChunkError("the index position is past the end of the file (file cut short)")
    if fields.get("encryptor"):
        raise ChunkError("encrypted bags are not supported")
    f.seek(index_pos)
    buf = memoryview(f.read(size - index_pos))
    conns: dict[int, Ros1Conn] = {}
    chunks: list[Ros1Chunk] = []
    pos = 0
    while pos < len(buf) and (len(conns) < conn_count or len(chunks) < chunk_count):
        rec, dpos, dlen, end = ros1_record(buf, pos)
        op = rec.get("op")
        if op == b"\x07":
            c = ros1_connection(rec, buf[dpos:end])
            conns.setdefault(c.conn_id, c)
        elif op == b"\x06":
            try:
                (chunk_pos,) = struct.unpack("<Q", rec["chunk_pos"])
                s_sec, s_ns = _TIME.unpack(rec["start_time"])
                e_sec, e_ns = _TIME.unpack(rec["end_time"])
                (count,) = struct.unpack("<I", rec["count"])
            except (KeyError, struct.error) as err:
                raise ChunkError("chunk info record is malformed") from err
            if dlen != 8 * count:
                raise ChunkError("chunk info record has a wrong size")
            counts = {}
            for i in range(count):
                cid, n = struct.unpack_from("<II", buf, dpos + 8 * i)
                counts[int(cid)] = int(n)
            ch = ros1_read_chunk_header(f, int(chunk_pos), size)
            ch.start_ns = s_sec * 1_000_000_000 + s_ns
            ch.end_ns = e_sec * 1_000_000_000 + e_ns
            ch.counts = counts
            chunks.append(ch)
        else:
            raise ChunkError(f"unexpected record in the index at byte {index_pos + pos}")
        pos = end
    if len(conns) < conn_count or len(chunks) < chunk_count:
        raise ChunkError("the index is incomplete")
    return conns, chunks


class Ros1Source(Source):
    """One ROS 1 bag file (see the module docstring)."""

    def __init__(self, path: Path, max_chunk_bytes: int, health: Health | None = None) -> None:
        self.path = path
        self.kind = "ros1"
        self.limit = max_chunk_bytes
        self.health = health if health is not None else Health()
        self.metadata = {}
        self._fh = open(path, "rb")  # read-only: never written
        size = path.stat().st_size
        try:
            if self._fh.read(len(ROS1_MAGIC)) != ROS1_MAGIC:
                raise RecordingError(f"{path}: not a ROS 1 bag (bad magic)")
            try:
                conns, chunks = _read_index(self._fh, size)
            except (ChunkError, TornRecord, UnicodeDecodeError) as err:
                reason = str(err) if isinstance(err, ChunkError) else "the index is cut short"
                res, conns = scan_ros1(self._fh, size, max_chunk_bytes)
                chunks = [c for c in res.chunks if isinstance(c, Ros1Chunk)]
                note_recovery(
                    self.health,
                    path,
                    res,
                    sum(sum(c.counts.values()) for c in chunks),
                    f"index not usable ({reason}): read by a linear scan",
                )
        except BaseException:
            self._fh.close()
            raise
        self._conns = conns
        self._chunks = sorted(chunks, key=lambda c: c.start_ns)
        counts: dict[int, int] = {}
        for ch in self._chunks:
            for cid, n in ch.counts.items():
                counts[cid] = counts.get(cid, 0) + n
        self.channels = {}
        for cid, c in conns.items():
            has_def = bool(c.msgdef.strip()) or c.md5sum == _EMPTY_MD5
            d = Definition(norm_type(c.msgtype), "ros1", "ros1msg" if has_def else "", c.msgdef)
            self.channels[cid] = SourceChannel(cid, c.topic, d, counts.get(cid, 0))
        with_msgs = [c for c in self._chunks if c.counts]
        self.start_ns = min(c.start_ns for c in with_msgs) if with_msgs else None
        self.end_ns = max(c.end_ns for c in with_msgs) if with_msgs else None

    def raw(
        self, cids: set[int] | None, start_ns: int | None, stop_ns: int | None
    ) -> Iterator[tuple[int, int, bytes]]:
        """Messages of the wanted connections in the window, chunk by chunk, in time order."""
        chunks = [
            c
            for c in self._chunks
            if c.counts
            and (cids is None or not cids.isdisjoint(c.counts))
            and (start_ns is None or c.end_ns >= start_ns)
            and (stop_ns is None or c.start_ns < stop_ns)
        ]
        yield from stream_messages(
            chunks,
            lambda c: c.start_ns,
            lambda ch: ros1_load_chunk(self._fh, ch, self.limit, None, cids, start_ns, stop_ns),
            self.health,
            lambda ch: f"chunk at byte {ch.pos}",
        )

    def index_log_times(self, cids: set[int]) -> dict[int, list[int]] | None:
        """Log times (ns) of the wanted connections from the index data records that follow each
        chunk (one ``(time, offset)`` entry per message): no chunk is decompressed, no message
        decoded. None when the file was recovered by a scan or an index record is missing, torn
        or disagrees with the chunk's counts (the caller then reads the chunks)."""
        if self.health.recovered:
            return None
        out: dict[int, list[int]] = {cid: [] for cid in cids}
        try:
            for ch in self._chunks:
                if not ch.counts or cids.isdisjoint(ch.counts):
                    continue
                if ch.partial:
                    return None
                for cid, times in _chunk_index(self._fh, ch).items():
                    if cid in out:
                        out[cid].extend(times)
        except (ChunkError, TornRecord, KeyError, struct.error, UnicodeDecodeError):
            return None
        return out

    def close(self) -> None:
        self._fh.close()


def _chunk_index(f: BinaryIO, chunk: Ros1Chunk) -> dict[int, list[int]]:
    """The index data records (op 0x04, version 1) after ``chunk``: connection -> log times (ns).

    Raises:
        ChunkError: a record is not an index data record or disagrees with ``chunk.counts``.
        TornRecord: the records run past the end of the file.
    """
    return {cid: times.tolist() for cid, (times, _offs) in chunk_index_entries(f, chunk).items()}


def chunk_index_entries(f: BinaryIO, chunk: Ros1Chunk) -> dict[int, tuple[Any, Any]]:
    """The index data records after ``chunk``: connection -> (log times ns, offsets of the
    message records in the decompressed chunk), both int64 arrays.

    Raises:
        ChunkError: a record is not an index data record or disagrees with ``chunk.counts``.
        TornRecord: the records run past the end of the file.
    """
    import numpy as np

    start = chunk.data_pos + chunk.data_len
    need = sum(12 * n + 64 for n in chunk.counts.values())
    left = os.fstat(f.fileno()).st_size - start
    if need - 64 * len(chunk.counts) > left:
        # counts that cannot fit in the rest of the file (a damaged chunk info): never
        # allocate what they claim (fuzzing found a 2^32 count)
        raise ChunkError("chunk info counts more index entries than the file holds")
    f.seek(start)
    want = len(chunk.counts)
    buf = f.read(min(need, max(left, 0)))
    out: dict[int, tuple[Any, Any]] = {}
    pos = 0
    while len(out) < want:
        rec, dpos, dlen, end = ros1_record(buf, pos)
        if rec.get("op") != b"\x04" or struct.unpack("<I", rec["ver"])[0] != 1:
            raise ChunkError("no index data record after the chunk")
        (cid,) = struct.unpack("<I", rec["conn"])
        (count,) = struct.unpack("<I", rec["count"])
        if count != chunk.counts.get(cid) or dlen != 12 * count:
            raise ChunkError("index data record disagrees with the chunk info")
        entries = np.frombuffer(buf, dtype=np.dtype([("sec", "<u4"), ("nsec", "<u4"), ("off", "<u4")]),
                                count=count, offset=dpos)  # fmt: skip
        times = entries["sec"].astype(np.int64) * 1_000_000_000 + entries["nsec"]
        out[int(cid)] = (times, entries["off"].astype(np.int64))
        pos = end
    return out

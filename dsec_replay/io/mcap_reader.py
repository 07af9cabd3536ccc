"""MCAP backend (bare ``.mcap`` files and the storage files of ROS 2 bag folders).

With a summary section (read with ``mcap.reader.make_reader(...).get_summary()``), channels,
schemas and per-channel counts come from the summary and the chunk indexes tell which chunks
hold which channels and times: :meth:`McapSource.raw` reads only those chunks. Chunks are read
and decompressed here (with a size bound against decompression bombs, CRC checked) so that a
corrupt chunk is skipped with a warning instead of ending the read.

Without a summary/footer (a recorder that died) or with a torn last chunk, the file is read by
:func:`dsec_replay.io.recovery_mcap.scan_mcap`.

Profiles: ``ros2`` (cdr messages, ``ros2msg``/``ros2idl`` schemas), ``ros1`` (``ros1``
messages, ``ros1msg`` schemas, which rosbags' own MCAP reader refuses: decoded here with rosbags'
ROS 1 deserializer and the schema text) and anything else (json, protobuf...: listed, not
decoded).
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from dsec_replay.errors import RecordingError
from dsec_replay.io.recording import Health
from dsec_replay.io.recovery import note_recovery, stream_messages
from dsec_replay.io.recovery_mcap import (
    MCAP_MAGIC,
    McapSegment,
    McapTables,
    mcap_load_segment,
    scan_mcap,
)
from dsec_replay.io.typestore import Definition, Source, SourceChannel, norm_type


class _Capped:
    """A read-only view of an open file whose ``read(n)`` never asks for more than what is left.

    The mcap library reads a record with ``stream.read(declared_length)``, and a buffered
    file's ``read(n)`` allocates ``n`` bytes before reading: a damaged length of 2^31 in a 20 kB
    file would allocate 2 GiB. Capped, it reads what is there and the record fails to parse.
    """

    def __init__(self, fh: Any, size: int) -> None:
        self._fh = fh
        self._size = size
        self._pos = int(fh.tell())  # tracked here: the library reads field by field

    def read(self, n: int | None = -1) -> bytes:
        left = max(0, self._size - self._pos)
        data = bytes(self._fh.read(left if n is None or n < 0 else min(n, left)))
        self._pos += len(data)
        return data

    def seek(self, offset: int, whence: int = 0) -> int:
        self._pos = int(self._fh.seek(offset, whence))
        return self._pos

    def tell(self) -> int:
        return self._pos

    def seekable(self) -> bool:
        return True


def _definition(channel: Any, schema: Any) -> Definition:
    if schema is None:
        return Definition("", str(channel.message_encoding))
    data = schema.data
    text = bytes(data).decode("utf-8", "replace") if isinstance(data, (bytes, bytearray, memoryview)) else str(data)
    name = str(schema.name)
    enc = str(channel.message_encoding)
    if enc in ("ros1", "cdr"):
        name = norm_type(name)
    return Definition(name, enc, str(schema.encoding), text)


class McapSource(Source):
    """One MCAP file (see the module docstring)."""

    def __init__(self, path: Path, max_chunk_bytes: int, health: Health | None = None) -> None:
        self.path = path
        self.limit = max_chunk_bytes
        self.health = health if health is not None else Health()
        self.metadata: dict[str, dict[str, str]] = {}
        self._summary: Any = None  # the mcap library's Summary, when the file has a usable one
        self._fh = open(path, "rb")  # read-only: never written
        size = path.stat().st_size
        try:
            if self._fh.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
                raise RecordingError(f"{path}: not an MCAP file (bad magic)")
            tables, segments = self._from_summary(size)
            if tables is None:
                res, tables, footer = scan_mcap(self._fh, size, max_chunk_bytes)
                segments = [s for s in res.chunks if isinstance(s, McapSegment)]
                why = "summary section missing or unreadable" if footer else "no footer (file cut short)"
                note_recovery(self.health, path, res, sum(tables.counts.values()), f"{why}: read by a linear scan")
        except BaseException:
            self._fh.close()
            raise
        self.profile = tables.profile
        self.metadata.update(tables.metadata)
        self._segments = sorted(segments, key=lambda s: s.start_ns)
        self.channels = {}
        encodings = set()
        for cid, ch in tables.channels.items():
            schema = tables.schemas.get(ch.schema_id) if ch.schema_id else None
            d = _definition(ch, schema)
            encodings.add(d.encoding)
            self.channels[cid] = SourceChannel(cid, str(ch.topic), d, tables.counts.get(cid, 0))
        if self.profile == "ros1" or (encodings and encodings <= {"ros1"}):
            self.kind = "ros1"
        elif self.profile == "ros2" or (encodings and encodings <= {"cdr"}):
            self.kind = "ros2"
        else:
            self.kind = "other"
        with_msgs = [s for s in self._segments if s.channels]
        self.start_ns = min(s.start_ns for s in with_msgs) if with_msgs else None
        self.end_ns = max(s.end_ns for s in with_msgs) if with_msgs else None

    def _summary_crc_ok(self, size: int) -> bool:
        """The footer's summary CRC (0: not written) matches the summary section. A flipped bit
        there used to rename a field or hide a topic's messages silently (issue 12 corpus)."""
        foot = size - len(MCAP_MAGIC) - 29
        if foot < len(MCAP_MAGIC):
            return True
        self._fh.seek(foot)
        rec = self._fh.read(29)
        if len(rec) < 29 or rec[0] != 0x02:
            return True
        start, _offsets, crc = struct.unpack_from("<QQI", rec, 9)
        if not crc or not 0 < start <= foot:
            return True
        self._fh.seek(start)
        return zlib.crc32(self._fh.read(foot + 25 - start)) == crc

    def _from_summary(self, size: int) -> tuple[McapTables | None, list[McapSegment]]:
        """Tables and chunk segments from the summary; (None, []) when it cannot be used."""
        from mcap.reader import make_reader

        try:
            self._fh.seek(0)
            reader = make_reader(_Capped(self._fh, size))  # type: ignore[arg-type]  # duck-typed IO
            header = reader.get_header()
            summary = reader.get_summary()
        except Exception as err:
            self.health.warnings.append(f"{self.path.name}: summary not readable ({type(err).__name__})")
            return None, []
        if summary is None:
            return None, []
        if not self._summary_crc_ok(size):
            self.health.warnings.append(f"{self.path.name}: summary CRC mismatch (damaged index)")
            return None, []
        self._summary = summary
        tables = McapTables(profile=str(header.profile))
        tables.schemas = dict(summary.schemas)
        tables.channels = dict(summary.channels)
        segments = [
            McapSegment(
                int(ci.chunk_start_offset),
                int(ci.chunk_length),
                int(ci.message_start_time),
                int(ci.message_end_time),
                set(ci.message_index_offsets) or None,
                chunk=True,
                index_offsets={int(k): int(v) for k, v in ci.message_index_offsets.items()},
                index_length=int(ci.message_index_length),
            )
            for ci in summary.chunk_indexes
            if ci.chunk_start_offset + ci.chunk_length <= size
        ]
        if len(segments) < len(summary.chunk_indexes):
            return None, []
        stats = summary.statistics
        if stats is not None and (segments or stats.message_count == 0):
            tables.counts = {int(k): int(v) for k, v in stats.channel_message_counts.items()}
            for cid in tables.channels:
                tables.counts.setdefault(cid, 0)
        else:
            # No statistics or messages outside chunks: count (and locate) by a scan.
            res, scanned, _footer = scan_mcap(self._fh, size, self.limit)
            tables.counts = scanned.counts
            for k, v in scanned.channels.items():
                tables.channels.setdefault(k, v)
            for k, v in scanned.schemas.items():
                tables.schemas.setdefault(k, v)
            segments = [s for s in res.chunks if isinstance(s, McapSegment)]
            self.health.skipped_chunks += res.skipped_chunks
            self.health.warnings.extend(res.warnings)
            self.health.lost.extend(res.lost)
        if summary.metadata_indexes:
            try:
                for md in reader.iter_metadata():  # the summary read above (cached by the reader)
                    tables.metadata[str(md.name)] = dict(md.metadata)
            except Exception:
                self.health.warnings.append(f"{self.path.name}: metadata records not readable")
        return tables, segments

    def raw(
        self, cids: set[int] | None, start_ns: int | None, stop_ns: int | None
    ) -> Iterator[tuple[int, int, bytes]]:
        """Messages of the wanted channels in the window, segment by segment, in time order."""
        segs = [
            s
            for s in self._segments
            if (s.channels is None or cids is None or not cids.isdisjoint(s.channels))
            and (start_ns is None or s.end_ns >= start_ns)
            and (stop_ns is None or s.start_ns < stop_ns)
        ]
        yield from stream_messages(
            segs,
            lambda s: s.start_ns,
            lambda seg: mcap_load_segment(self._fh, seg, self.limit, None, cids, start_ns, stop_ns),
            self.health,
            lambda seg: f"{self.path.name}: chunk at byte {seg.offset}",
        )

    def index_log_times(self, cids: set[int]) -> dict[int, list[int]] | None:
        """Log times (ns) of the wanted channels from the chunks' message index records (one
        ``(log_time, offset)`` entry per message): no chunk is read, no message decoded. None when
        the file has no usable summary / message indexes or they disagree with the channel counts
        (the caller then reads the chunks)."""
        import numpy as np

        if self.health.recovered:
            return None
        summary = self._summary  # read (CRC checked) when the file was opened
        if summary is None or summary.statistics is None:
            return None
        out: dict[int, list[int]] = {cid: [] for cid in cids}
        entry = np.dtype([("t", "<u8"), ("off", "<u8")])
        for ci in summary.chunk_indexes:
            offsets = {c: o for c, o in ci.message_index_offsets.items() if c in out}
            if not offsets:
                continue
            for cid, off in offsets.items():
                self._fh.seek(off)
                head = self._fh.read(15)
                if len(head) < 15 or head[0] != 0x07 or int.from_bytes(head[9:11], "little") != cid:
                    return None
                n = int.from_bytes(head[11:15], "little")
                if n > self.path.stat().st_size - off - 15:  # damaged length: no huge read
                    return None
                data = self._fh.read(n)
                if len(data) != n or n % 16:
                    return None
                out[cid].extend(np.frombuffer(data, dtype=entry)["t"].astype(np.int64).tolist())
        if any(len(out[cid]) != self.channels[cid].count for cid in out if cid in self.channels):
            return None
        return out

    def close(self) -> None:
        self._fh.close()

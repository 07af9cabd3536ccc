"""MCAP records: the record parser (chunks, schemas, channels, messages) and the linear scan
that recovers MCAP files that are torn or corrupt (:func:`scan_mcap`).

MCAP (https://mcap.dev/spec): after the 8-byte magic come records ``opcode:u8 | length:u64 |
body``; chunks (opcode 6) hold schema, channel and message records, compressed with lz4 or zstd.

Errors, decompression, :class:`~dsec_replay.io.recovery.ScanResult` and the health notes are
shared with ROS 1 in :mod:`dsec_replay.io.recovery`.
"""

from __future__ import annotations

import io
import struct
import zlib
from dataclasses import dataclass, field
from typing import Any, BinaryIO

from dsec_replay.io.recovery import _U32, ChunkError, ScanResult, _lost, decompress

MCAP_MAGIC = b"\x89MCAP0\r\n"
_U64 = struct.Struct("<Q")

OP_HEADER = 0x01
OP_FOOTER = 0x02
OP_SCHEMA = 0x03
OP_CHANNEL = 0x04
OP_MESSAGE = 0x05
OP_CHUNK = 0x06
OP_DATA_END = 0x0F
OP_METADATA = 0x0C
_MSG_HEAD = struct.Struct("<HIQQ")  # channel_id, sequence, log_time, publish_time


@dataclass
class McapSegment:
    """A byte range of MCAP records: one chunk (``chunk`` True) or a run of top-level records.

    Attributes:
        offset: file offset of the chunk record / first top-level record, bytes.
        length: bytes available from ``offset``.
        start_ns, end_ns: first / last message log time, ns.
        channels: channel ids with messages inside (None: unknown).
        chunk: whether this is a chunk record.
        partial: cut short by the end of the file (complete records inside are kept).
        index_offsets: channel id -> file offset of its message index record after the chunk
            (from the summary's chunk index; None when unknown).
        index_length: bytes of the chunk's message index records, which follow the chunk
            (summary's chunk index; 0 when unknown).
    """

    offset: int
    length: int
    start_ns: int
    end_ns: int
    channels: set[int] | None
    chunk: bool = True
    partial: bool = False
    index_offsets: dict[int, int] | None = None
    index_length: int = 0


@dataclass
class McapTables:
    """Schemas, channels, metadata and counts collected while reading MCAP records."""

    profile: str = ""
    schemas: dict[int, Any] = field(default_factory=dict)  # mcap.records.Schema
    channels: dict[int, Any] = field(default_factory=dict)  # mcap.records.Channel
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    counts: dict[int, int] = field(default_factory=dict)


def _mcap_parse(opcode: int, body: bytes | memoryview) -> Any:
    from mcap.data_stream import ReadDataStream
    from mcap.records import Channel, Header, Metadata, Schema

    stream = ReadDataStream(io.BytesIO(bytes(body)))
    cls: Any = {OP_SCHEMA: Schema, OP_CHANNEL: Channel, OP_HEADER: Header, OP_METADATA: Metadata}[opcode]
    return cls.read(stream)


def mcap_records(
    buf: bytes | memoryview,
    tables: McapTables | None,
    wanted: set[int] | None,
    start_ns: int | None,
    stop_ns: int | None,
    salvage: bool,
) -> tuple[list[tuple[int, int, memoryview]], int]:
    """Messages ``[(log_time_ns, channel_id, data)]`` of a run of MCAP records (a chunk's
    content or a top-level range) and the offset after the last complete record.

    Schema / channel / metadata records are added to ``tables``. With ``salvage`` a record cut
    short stops the parse; otherwise it raises :class:`ChunkError`.
    """
    view = memoryview(buf)
    out: list[tuple[int, int, memoryview]] = []
    pos = 0
    size = len(view)
    while pos < size:
        if pos + 9 > size:
            if salvage:
                break
            raise ChunkError(f"record at offset {pos} is cut short")
        opcode = view[pos]
        (length,) = _U64.unpack_from(view, pos + 1)
        body = pos + 9
        end = body + length
        if end > size:
            if salvage:
                break
            raise ChunkError(f"record at offset {pos} overruns its container")
        if opcode == OP_MESSAGE:
            if length < _MSG_HEAD.size:
                raise ChunkError(f"message record at offset {pos} is too short")
            chan, _seq, log_time, _pub = _MSG_HEAD.unpack_from(view, body)
            if tables is not None:
                tables.counts[chan] = tables.counts.get(chan, 0) + 1
            if (wanted is None or chan in wanted) and (start_ns is None or log_time >= start_ns) and (
                stop_ns is None or log_time < stop_ns
            ):
                out.append((int(log_time), int(chan), view[body + _MSG_HEAD.size : end]))
        elif opcode in (OP_SCHEMA, OP_CHANNEL, OP_METADATA) and tables is not None:
            try:
                rec = _mcap_parse(opcode, view[body:end])
            except Exception as err:
                raise ChunkError(f"malformed record at offset {pos}") from err
            if opcode == OP_SCHEMA:
                tables.schemas.setdefault(rec.id, rec)
            elif opcode == OP_CHANNEL:
                tables.channels.setdefault(rec.id, rec)
            else:
                tables.metadata[rec.name] = dict(rec.metadata)
        elif opcode == 0 or (0x10 <= opcode < 0x80):
            raise ChunkError(f"invalid opcode {opcode:#x} at offset {pos}")
        pos = end
    return out, pos


_CHUNK_HEAD = struct.Struct("<QQQI")  # start, end, uncompressed_size, uncompressed_crc


def mcap_chunk_content(body: bytes | memoryview, limit: int, salvage: bool) -> bytes | memoryview:
    """The decompressed records of a chunk record's body (CRC checked when present).

    With ``salvage`` (a chunk cut short) an uncompressed chunk's available bytes are returned.

    Raises:
        ChunkError: corrupt, over ``limit``, or a compressed chunk cut short.
    """
    view = memoryview(body)
    if len(view) < _CHUNK_HEAD.size + 4:
        raise ChunkError("chunk header is cut short")
    _s, _e, usize, crc = _CHUNK_HEAD.unpack_from(view, 0)
    pos = _CHUNK_HEAD.size
    (clen,) = _U32.unpack_from(view, pos)
    pos += 4
    if clen > 64 or pos + clen + 8 > len(view):
        raise ChunkError("chunk compression field is malformed")
    comp = bytes(view[pos : pos + clen]).decode("ascii", "replace")
    pos += clen
    (rlen,) = _U64.unpack_from(view, pos)
    pos += 8
    records = view[pos : pos + rlen]
    if len(records) < rlen:
        if not salvage or comp:
            raise ChunkError("chunk is cut short" + (f" ({comp} data cannot be salvaged)" if comp else ""))
        return records
    if not comp:
        if usize > limit:
            raise ChunkError(f"chunk of {usize} B exceeds the limit of {limit} B")
        out: bytes | memoryview = records
    else:
        out = decompress(comp, records, usize, limit)
    if crc and zlib.crc32(out) != crc:
        raise ChunkError("chunk CRC mismatch")
    return out


def mcap_load_segment(
    fh: BinaryIO,
    seg: McapSegment,
    limit: int,
    tables: McapTables | None = None,
    wanted: set[int] | None = None,
    start_ns: int | None = None,
    stop_ns: int | None = None,
) -> list[tuple[int, int, memoryview]]:
    """Messages of one segment (see :class:`McapSegment`).

    Raises:
        ChunkError: corrupt chunk or over ``limit``.
    """
    fh.seek(seg.offset)
    raw = fh.read(seg.length)
    if not seg.chunk:
        msgs, _ = mcap_records(raw, tables, wanted, start_ns, stop_ns, salvage=seg.partial)
        return msgs
    if len(raw) < 9 or raw[0] != OP_CHUNK:
        raise ChunkError(f"no chunk record at byte {seg.offset}")
    content = mcap_chunk_content(memoryview(raw)[9:], limit, salvage=seg.partial)
    msgs, _ = mcap_records(content, tables, wanted, start_ns, stop_ns, salvage=seg.partial)
    return msgs


def scan_mcap(fh: BinaryIO, file_size: int, limit: int) -> tuple[ScanResult, McapTables, bool]:
    """Linear scan of an MCAP file: (result, tables, footer_found).

    Every chunk is decompressed once to find its channels, times and message counts; a corrupt
    chunk is skipped; an uncompressed chunk cut short keeps its complete records; the scan stops
    at the footer or at the first record that overruns the file.
    """
    res = ScanResult()
    tables = McapTables()
    pos = len(MCAP_MAGIC)
    loose: McapSegment | None = None
    footer = False

    def close_loose() -> None:
        nonlocal loose
        if loose is not None and loose.channels:
            res.chunks.append(loose)
        loose = None

    while pos < file_size:
        fh.seek(pos)
        head = fh.read(9)
        if len(head) < 9:
            res.truncated, res.damage_offset = True, pos
            break
        opcode = head[0]
        (length,) = _U64.unpack_from(head, 1)
        end = pos + 9 + length
        if opcode == 0 or (0x10 <= opcode < 0x80):
            res.truncated, res.damage_offset = True, pos
            res.warnings.append(f"invalid MCAP record at byte {pos}: the rest of the file is skipped")
            break
        if end > file_size:
            res.truncated, res.damage_offset = True, pos
            if opcode == OP_CHUNK and length <= file_size * 4 + (1 << 20):
                seg = McapSegment(pos, file_size - pos, 0, 0, None, chunk=True, partial=True)
                _mcap_fill(fh, seg, limit, tables, res, quiet=True)
                if seg.channels:
                    close_loose()
                    res.chunks.append(seg)
            break
        if opcode == OP_CHUNK:
            close_loose()
            seg = McapSegment(pos, 9 + length, 0, 0, None, chunk=True)
            if _mcap_fill(fh, seg, limit, tables, res):
                res.chunks.append(seg)
        elif opcode in (OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_METADATA, OP_HEADER):
            body = fh.read(length)
            if opcode == OP_HEADER:
                try:
                    tables.profile = str(_mcap_parse(OP_HEADER, body).profile)
                except Exception:
                    res.warnings.append("unreadable MCAP header record")
            elif opcode == OP_MESSAGE:
                if loose is None:
                    loose = McapSegment(pos, 0, 0, 0, set(), chunk=False)
                loose.length = end - loose.offset
                if len(body) >= _MSG_HEAD.size:
                    chan, _seq, t, _p = _MSG_HEAD.unpack_from(body, 0)
                    tables.counts[chan] = tables.counts.get(chan, 0) + 1
                    assert loose.channels is not None
                    if not loose.channels:
                        loose.start_ns = loose.end_ns = int(t)
                    loose.channels.add(int(chan))
                    loose.start_ns, loose.end_ns = min(loose.start_ns, t), max(loose.end_ns, t)
                if loose.length > 4 << 20:
                    close_loose()
            else:
                try:
                    mcap_records(head + body, tables, set(), None, None, salvage=False)
                except ChunkError as err:
                    res.warnings.append(f"unreadable record at byte {pos} skipped: {err}")
                if loose is not None:
                    loose.length = end - loose.offset
        elif opcode == OP_FOOTER:
            footer = res.data_complete = True
            fh.seek(end)
            if fh.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
                res.truncated, res.damage_offset = True, end
                res.warnings.append("the closing magic after the footer is missing (file cut short)")
            break
        elif opcode == OP_DATA_END:
            close_loose()
            res.data_complete = True
        pos = end
    close_loose()
    if not footer:
        res.truncated = True
        if res.damage_offset is None:
            res.damage_offset = file_size
    return res, tables, footer


def _mcap_fill(
    fh: BinaryIO, seg: McapSegment, limit: int, tables: McapTables, res: ScanResult, quiet: bool = False
) -> bool:
    """Read a chunk found by the scan: fill times/channels; False (and a warning) if corrupt."""
    tmp = McapTables()
    try:
        msgs = mcap_load_segment(fh, seg, limit, tmp)
    except ChunkError as err:
        if not quiet:
            res.skipped_chunks += 1
            res.warnings.append(f"chunk at byte {seg.offset} skipped: {err}")
            res.lost.append(_lost(seg, f"chunk at byte {seg.offset} skipped: {err}"))
        else:
            res.warnings.append(f"last chunk at byte {seg.offset} is cut short: {err}")
        return False
    for k, v in tmp.schemas.items():
        tables.schemas.setdefault(k, v)
    for k, v in tmp.channels.items():
        tables.channels.setdefault(k, v)
    tables.metadata.update(tmp.metadata)
    for k, n in tmp.counts.items():
        tables.counts[k] = tables.counts.get(k, 0) + n
    seg.channels = {m[1] for m in msgs}
    if msgs:
        seg.start_ns = min(m[0] for m in msgs)
        seg.end_ns = max(m[0] for m in msgs)
    return True

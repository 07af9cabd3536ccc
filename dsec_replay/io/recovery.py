"""Low-level record parsing, bounded decompression and linear-scan recovery.

Used by the ROS 1 and MCAP readers both for indexed reading (chunk by chunk, a corrupt chunk is
skipped with a warning) and for recordings cut short (no index, no summary, torn last chunk):
the file is scanned record by record from the start, every complete message before the damage is
kept and the damage offset is recorded.

The user's file is only ever opened read-only; nothing is repaired in place.

ROS 1 bag format 2.0 (http://wiki.ros.org/Bags/Format/2.0): after the 13-byte magic
``#ROSBAG V2.0\\n`` come records ``header_len:u32 | header | data_len:u32 | data``; a header is a
sequence of ``field_len:u32 | name=value``. Ops: 2 message data, 3 bag header, 4 index data,
5 chunk, 6 chunk info, 7 connection. A chunk's data (compression none / bz2 / lz4) holds
connection and message records.

MCAP (https://mcap.dev/spec): after the 8-byte magic come records ``opcode:u8 | length:u64 |
body``; chunks (opcode 6) hold schema, channel and message records, compressed with lz4 or zstd.
"""

from __future__ import annotations

import bz2
import heapq
import io
import struct
import zlib
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO, TypeVar, cast

from dsec_replay.io.recording import Health

ROS1_MAGIC = b"#ROSBAG V2.0\n"
MCAP_MAGIC = b"\x89MCAP0\r\n"

#: Default upper bound for one decompressed chunk, bytes (512 MiB).
DEFAULT_MAX_CHUNK_BYTES = 512 * 1024 * 1024

_U32 = struct.Struct("<I")
_U64 = struct.Struct("<Q")
_TIME = struct.Struct("<II")

T = TypeVar("T")


class ChunkError(Exception):
    """A chunk that cannot be used (corrupt, unsupported compression, over the size limit)."""


class TornRecord(Exception):
    """A record that ends past the end of the available bytes."""


# --------------------------------------------------------------------------- decompression


def _read_bounded(read: Callable[[int], bytes], bound: int) -> bytes:
    """``read(n)`` pieces (64 KiB doubling to 16 MiB) until the end or more than ``bound`` bytes."""
    parts: list[bytes] = []
    total, step = 0, 1 << 16
    while total <= bound:
        piece = read(min(step, bound + 1 - total))
        if not piece:
            break
        parts.append(piece)
        total += len(piece)
        step = min(step * 2, 1 << 24)
    return b"".join(parts)


def decompress(compression: str, data: bytes | memoryview, declared: int | None, limit: int) -> bytes:
    """Decompress one chunk with an output bound (against decompression bombs).

    Args:
        compression: ``none`` / ``""``, ``bz2``, ``lz4``, ``zstd``.
        data: the compressed bytes.
        declared: the uncompressed size the file declares (bytes), when known.
        limit: largest accepted uncompressed size, bytes.

    Raises:
        ChunkError: unsupported compression, corrupt data, or more than ``limit`` bytes.
    """
    if declared is not None and declared > limit:
        raise ChunkError(f"declared uncompressed size {declared} B exceeds the limit of {limit} B")
    comp = compression.lower()
    # lz4's max_length and zstd's read(n) allocate n bytes up front: read in growing pieces up
    # to the declared size (one byte more detects a chunk larger than declared) or the limit.
    bound = limit if declared is None else declared
    try:
        if comp in ("", "none"):
            out = data if isinstance(data, bytes) else bytes(data)
        elif comp == "bz2":
            dec = bz2.BZ2Decompressor()
            out = dec.decompress(bytes(data), max_length=limit + 1)
            if len(out) <= limit and not dec.eof:
                raise ChunkError("bz2 stream is incomplete")
        elif comp == "lz4":
            import lz4.frame

            ldec = lz4.frame.LZ4FrameDecompressor()
            pending = [data]  # any buffer: no copy of the compressed bytes

            def lz4_read(n: int) -> bytes:
                if ldec.eof:
                    return b""
                return bytes(ldec.decompress(pending.pop() if pending else b"", max_length=n))

            out = _read_bounded(lz4_read, bound)
            if len(out) <= bound and not ldec.eof:
                raise ChunkError("lz4 frame is incomplete")
        elif comp == "zstd":
            import zstandard

            raw = data  # any buffer: no copy of the compressed bytes (a memoryview of the chunk)
            out = b""
            size = zstandard.frame_content_size(raw)  # -1: not in the frame header
            if 0 <= size <= bound and (declared is None or size == declared):
                # One shot, 4x faster than the stream (measured on MCAP chunks): the output is
                # allocated at the frame's declared size, already checked against the bound.
                out = zstandard.ZstdDecompressor().decompress(raw, max_output_size=bound + 1)
            if len(out) != size:  # unknown size, or more than one frame: read in pieces
                with zstandard.ZstdDecompressor().stream_reader(io.BytesIO(raw)) as reader:
                    out = _read_bounded(reader.read, bound)
        else:
            raise ChunkError(f"compression {compression!r} is not supported")
    except ChunkError:
        raise
    except Exception as err:
        raise ChunkError(f"{comp} data is corrupt ({type(err).__name__})") from err
    if len(out) > limit:
        raise ChunkError(f"decompressed size exceeds the limit of {limit} B (decompression bomb?)")
    if declared is not None and comp not in ("", "none") and len(out) != declared:
        raise ChunkError(f"decompressed {len(out)} B, header declares {declared} B")
    return out


# --------------------------------------------------------------------------- chunk merging


def merge_chunks(
    chunks: Sequence[T],
    start_of: Callable[[T], int],
    load: Callable[[T], list[tuple[int, int, object]]],
) -> Iterator[tuple[int, int, object]]:
    """Yield ``(time_ns, seq, item)`` of all chunks in time order.

    ``chunks`` must be sorted by their first message time ``start_of``; ``load`` returns a
    chunk's items. Chunks may overlap in time: items are held in a heap until no later chunk can
    hold an earlier one, so memory stays at about one chunk.
    """
    heap: list[tuple[int, int, object]] = []
    for i, chunk in enumerate(chunks):
        for item in load(chunk):
            heapq.heappush(heap, item)
        horizon = start_of(chunks[i + 1]) if i + 1 < len(chunks) else None
        while heap and (horizon is None or heap[0][0] < horizon):
            yield heapq.heappop(heap)


def _lost(chunk: object, what: str) -> dict[str, Any]:
    """A lost-data record of a skipped chunk: its messages' time span when known (index)."""
    start, end = getattr(chunk, "start_ns", None), getattr(chunk, "end_ns", None)
    known = isinstance(start, int) and isinstance(end, int) and 0 < start <= end
    return {"start_ns": start if known else None, "end_ns": end if known else None, "what": what}


def note_skipped(health: Health, chunk: object, where: str, err: Exception) -> None:
    """Count a corrupt chunk that is skipped: ``skipped_chunks``, a warning, a lost-data record."""
    health.skipped_chunks += 1
    health.warnings.append(f"{where} skipped: {err}")
    health.lost.append(_lost(chunk, f"{where} skipped: {err}"))


def stream_messages(
    chunks: Sequence[T],
    start_of: Callable[[T], int],
    load_raw: Callable[[T], Iterable[tuple[int, int, bytes | memoryview]]],
    health: Health,
    where: Callable[[T], str],
) -> Iterator[tuple[int, int, bytes]]:
    """``(time_ns, channel id, bytes)`` of chunked messages in time order, chunk by chunk.

    A chunk whose ``load_raw`` raises :class:`ChunkError` is skipped, counted in
    ``health.skipped_chunks`` and named in a warning (``where(chunk)`` says where it is); the
    other chunks are read on. Each message is copied out of its chunk: decoders keep numpy
    views on their input, which must not pin the whole decompressed chunk in memory.
    """
    seq = 0

    def load(chunk: T) -> list[tuple[int, int, object]]:
        nonlocal seq
        try:
            msgs = load_raw(chunk)
        except ChunkError as err:
            note_skipped(health, chunk, where(chunk), err)
            return []
        out: list[tuple[int, int, object]] = []
        for t, cid, data in msgs:
            item: object = (cid, data)
            out.append((t, seq, item))
            seq += 1
        return out

    for t, _s, item in merge_chunks(chunks, start_of, load):
        cid, data = cast(tuple[int, bytes], item)
        yield t, cid, bytes(data)


# --------------------------------------------------------------------------- ROS 1


@dataclass
class Ros1Conn:
    """A ROS 1 connection record (topic, type, md5, embedded definition)."""

    conn_id: int
    topic: str
    msgtype: str
    md5sum: str
    msgdef: str


@dataclass
class Ros1Chunk:
    """Where a ROS 1 chunk's data is and what it holds.

    Attributes:
        pos: offset of the chunk record in the file, bytes.
        data_pos: offset of the chunk data, bytes.
        data_len: length of the (compressed) data available, bytes.
        compression: ``none``, ``bz2`` or ``lz4``.
        size: declared uncompressed size, bytes (None when unknown).
        start_ns, end_ns: first / last message time in the chunk, ns.
        counts: connection id -> messages in the chunk.
        partial: the chunk is cut short (recovery reads its complete records only).
    """

    pos: int
    data_pos: int
    data_len: int
    compression: str
    size: int | None
    start_ns: int = 0
    end_ns: int = 0
    counts: dict[int, int] = field(default_factory=dict)
    partial: bool = False


def ros1_header(buf: bytes | memoryview, pos: int, length: int) -> dict[str, bytes]:
    """Parse a ROS 1 record header (``field_len | name=value`` ...) of ``length`` bytes at ``pos``.

    Raises:
        ChunkError: a field overruns the header or has no ``=``.
    """
    fields: dict[str, bytes] = {}
    end = pos + length
    while pos < end:
        if pos + 4 > end:
            raise ChunkError("header field size overruns the header")
        (flen,) = _U32.unpack_from(buf, pos)
        pos += 4
        if pos + flen > end:
            raise ChunkError("header field overruns the header")
        raw = bytes(buf[pos : pos + flen])
        name, sep, value = raw.partition(b"=")
        if not sep:
            raise ChunkError("header field without '='")
        fields[name.decode("latin-1")] = value
        pos += flen
    return fields


def ros1_record(buf: bytes | memoryview, pos: int) -> tuple[dict[str, bytes], int, int, int]:
    """The record at ``pos``: (header fields, data offset, data length, end offset).

    Raises:
        TornRecord: the record ends past ``len(buf)``.
        ChunkError: the header is malformed.
    """
    size = len(buf)
    if pos + 4 > size:
        raise TornRecord(pos)
    (hlen,) = _U32.unpack_from(buf, pos)
    if pos + 4 + hlen + 4 > size:
        raise TornRecord(pos)
    fields = ros1_header(buf, pos + 4, hlen)
    dpos = pos + 4 + hlen + 4
    (dlen,) = _U32.unpack_from(buf, dpos - 4)
    if dpos + dlen > size:
        raise TornRecord(pos)
    return fields, dpos, dlen, dpos + dlen


def _u32(fields: dict[str, bytes], name: str) -> int:
    try:
        return int(_U32.unpack(fields[name])[0])
    except (KeyError, struct.error) as err:
        raise ChunkError(f"record field {name!r} missing or malformed") from err


def _time(fields: dict[str, bytes], name: str) -> int:
    try:
        sec, nsec = _TIME.unpack(fields[name])
    except (KeyError, struct.error) as err:
        raise ChunkError(f"record field {name!r} missing or malformed") from err
    return int(sec) * 1_000_000_000 + int(nsec)


def ros1_connection(fields: dict[str, bytes], data: bytes | memoryview) -> Ros1Conn:
    """A connection record (header fields + data header) -> :class:`Ros1Conn`."""
    inner = ros1_header(data, 0, len(data))
    return Ros1Conn(
        conn_id=_u32(fields, "conn"),
        topic=fields.get("topic", b"").decode("utf-8", "replace"),
        msgtype=inner.get("type", b"").decode("utf-8", "replace"),
        md5sum=inner.get("md5sum", b"").decode("ascii", "replace"),
        msgdef=inner.get("message_definition", b"").decode("utf-8", "replace"),
    )


def ros1_chunk_records(
    buf: bytes | memoryview,
    conns: dict[int, Ros1Conn] | None,
    wanted: set[int] | None,
    start_ns: int | None,
    stop_ns: int | None,
    salvage: bool,
) -> tuple[list[tuple[int, int, bytes]], bool]:
    """Messages of one decompressed chunk: ([(time_ns, conn_id, data)], torn).

    Connection records found are added to ``conns`` (when given). With ``salvage`` a record cut
    short at the end stops the parse (``torn`` True) instead of raising. Message headers are
    parsed inline (op, conn, time): this loop is the hot path of ROS 1 reading.

    Raises:
        ChunkError: malformed record (or torn record without ``salvage``).
    """
    data = bytes(buf)
    out: list[tuple[int, int, bytes]] = []
    unpack_u32 = _U32.unpack_from
    unpack_time = _TIME.unpack_from
    find = data.find
    pos = 0
    size = len(data)
    while pos < size:
        hstart = pos + 4
        if hstart > size:
            if salvage:
                return out, True
            raise ChunkError(f"record at chunk offset {pos} overruns the chunk")
        hend = hstart + unpack_u32(data, pos)[0]
        if hend + 4 > size:
            if salvage:
                return out, True
            raise ChunkError(f"record at chunk offset {pos} overruns the chunk")
        op = conn = t = -1
        p = hstart
        while p < hend:
            if p + 4 > hend:
                raise ChunkError(f"header field size overruns the header at chunk offset {pos}")
            fend = p + 4 + unpack_u32(data, p)[0]
            p += 4
            if fend > hend:
                raise ChunkError(f"header field overruns the header at chunk offset {pos}")
            eq = find(b"=", p, fend)
            if eq < 0:
                raise ChunkError(f"header field without '=' at chunk offset {pos}")
            name = data[p:eq]
            if name == b"op" and fend == eq + 2:
                op = data[eq + 1]
            elif name == b"conn" and fend == eq + 5:
                conn = unpack_u32(data, eq + 1)[0]
            elif name == b"time" and fend == eq + 9:
                sec, nsec = unpack_time(data, eq + 1)
                t = sec * 1_000_000_000 + nsec
            p = fend
        dpos = hend + 4
        end = dpos + unpack_u32(data, hend)[0]
        if end > size:
            if salvage:
                return out, True
            raise ChunkError(f"record at chunk offset {pos} overruns the chunk")
        if op == 2:
            if conn < 0 or t < 0:
                raise ChunkError(f"message record without conn/time at chunk offset {pos}")
            if (wanted is None or conn in wanted) and (start_ns is None or t >= start_ns) and (
                stop_ns is None or t < stop_ns
            ):
                out.append((t, conn, data[dpos:end]))
        elif op == 7:
            if conns is not None:
                c = ros1_connection(ros1_header(data, hstart, hend - hstart), data[dpos:end])
                conns.setdefault(c.conn_id, c)
        elif op not in (3, 4, 5, 6):
            raise ChunkError(f"unknown record op at chunk offset {pos}")
        pos = end
    return out, False


def ros1_read_chunk_header(fh: BinaryIO, pos: int, file_size: int) -> Ros1Chunk:
    """Read the chunk record header at ``pos`` (indexed files: positions from the chunk infos).

    Raises:
        ChunkError: not a chunk record or a malformed header.
    """
    fh.seek(pos)
    head = fh.read(4)
    if len(head) < 4:
        raise ChunkError(f"chunk at {pos} is past the end of the file")
    (hlen,) = _U32.unpack(head)
    if hlen > 1 << 16 or pos + 8 + hlen > file_size:
        raise ChunkError(f"chunk header at {pos} is malformed")
    raw = fh.read(hlen + 4)
    fields = ros1_header(raw, 0, hlen)
    if fields.get("op") != b"\x05":
        raise ChunkError(f"record at {pos} is not a chunk")
    (dlen,) = _U32.unpack_from(raw, hlen)
    comp = fields.get("compression", b"none").decode("ascii", "replace")
    size = _u32(fields, "size") if "size" in fields else None
    dpos = pos + 8 + hlen
    avail = min(dlen, max(0, file_size - dpos))
    return Ros1Chunk(pos, dpos, avail, comp, size, partial=avail < dlen)


def ros1_load_chunk(
    fh: BinaryIO,
    chunk: Ros1Chunk,
    limit: int,
    conns: dict[int, Ros1Conn] | None = None,
    wanted: set[int] | None = None,
    start_ns: int | None = None,
    stop_ns: int | None = None,
) -> list[tuple[int, int, bytes]]:
    """Decompress and parse one chunk (see :func:`ros1_chunk_records`).

    Raises:
        ChunkError: corrupt chunk or over ``limit`` bytes.
    """
    fh.seek(chunk.data_pos)
    data = fh.read(chunk.data_len)
    if chunk.partial:
        if chunk.compression != "none":
            raise ChunkError("compressed chunk is cut short")
        msgs, _torn = ros1_chunk_records(data, conns, wanted, start_ns, stop_ns, salvage=True)
        return msgs
    raw = decompress(chunk.compression, data, chunk.size, limit)
    msgs, _ = ros1_chunk_records(raw, conns, wanted, start_ns, stop_ns, salvage=False)
    return msgs


@dataclass
class ScanResult:
    """What a linear scan found.

    Attributes:
        chunks: usable chunks (ROS 1: :class:`Ros1Chunk`; MCAP: :class:`McapSegment`).
        damage_offset: where the file stops being readable, bytes (None: read to the end).
        truncated: the file ends inside a record or without its index/footer.
        skipped_chunks: corrupt chunks skipped.
        warnings: one-line warnings.
        lost: lost-data records (skipped chunks; the data cut off by a truncation).
        data_complete: the data section was read to its end (MCAP DataEnd/footer, ROS 1 chunk
            infos): a truncation after it loses no message.
    """

    chunks: list[object] = field(default_factory=list)
    damage_offset: int | None = None
    truncated: bool = False
    skipped_chunks: int = 0
    warnings: list[str] = field(default_factory=list)
    lost: list[dict[str, Any]] = field(default_factory=list)
    data_complete: bool = False


def note_recovery(health: Health, path: Path, res: ScanResult, recovered: int, why: str) -> None:
    """Record a linear scan's outcome in a (possibly shared, multi-file) ``Health``."""
    health.indexed = False
    health.recovered = True
    health.truncated = health.truncated or res.truncated
    if health.damage_offset is None and res.damage_offset is not None:
        health.damage_offset = res.damage_offset
    health.skipped_chunks += res.skipped_chunks
    if res.truncated and not res.data_complete:
        # What followed the cut is unknown (a contact may be there): lost data, not just a flag
        # (issue 12 corpus: an MCAP cut inside its last chunk used to audit PASS).
        at = res.damage_offset if res.damage_offset is not None else "?"
        res.lost.append(_lost(None, f"the file is cut short at byte {at}: the messages after it are lost"))
    health.lost.extend({**lost, "what": f"{path.name}: {lost['what']}"} for lost in res.lost)
    health.recovered_messages = (health.recovered_messages or 0) + recovered
    where = f", damage at byte {res.damage_offset}" if res.damage_offset is not None else ""
    health.warnings.append(f"{path.name}: {why}; {recovered} messages recovered{where}")
    health.warnings.extend(f"{path.name}: {w}" for w in res.warnings)


def scan_ros1(fh: BinaryIO, file_size: int, limit: int) -> tuple[ScanResult, dict[int, Ros1Conn]]:
    """Linear scan of a ROS 1 bag: every chunk and connection record up to the damage.

    Each chunk is decompressed once to count its messages (``Ros1Chunk.counts``); a chunk
    whose data is corrupt is skipped (``skipped_chunks``); an uncompressed chunk cut short by the
    end of the file (or still open: data length 0, as rosbag leaves a ``.bag.active``) keeps its
    complete records.
    """
    res = ScanResult()
    conns: dict[int, Ros1Conn] = {}
    pos = len(ROS1_MAGIC)
    saw_index = False
    while pos < file_size:
        fh.seek(pos)
        head = fh.read(min(8 + 65536, file_size - pos))
        if len(head) < 4:
            res.damage_offset, res.truncated = pos, True
            break
        (hlen,) = _U32.unpack_from(head, 0)
        if hlen > 65536:
            res.damage_offset = pos
            res.truncated = True
            res.warnings.append(f"unreadable record at byte {pos}: the rest of the file is skipped")
            break
        if 4 + hlen + 4 > len(head):
            res.damage_offset, res.truncated = pos, True
            break
        try:
            fields = ros1_header(head, 4, hlen)
        except ChunkError:
            res.damage_offset, res.truncated = pos, True
            res.warnings.append(f"unreadable record header at byte {pos}: the rest is skipped")
            break
        (dlen,) = _U32.unpack_from(head, 4 + hlen)
        dpos = pos + 8 + hlen
        op = fields.get("op", b"")
        avail = file_size - dpos
        if op == b"\x05":
            comp = fields.get("compression", b"none").decode("ascii", "replace")
            try:
                size = _u32(fields, "size")
            except ChunkError:
                size = None
            open_chunk = dlen == 0 and comp == "none" and avail > 0
            if dlen > avail or open_chunk:
                # Torn or never-closed last chunk.
                res.truncated = True
                res.damage_offset = pos
                chunk = Ros1Chunk(pos, dpos, avail, comp, size, partial=True)
                if comp == "none":
                    if _fill_counts(fh, chunk, limit, conns, res) and chunk.counts:
                        res.chunks.append(chunk)
                    fh.seek(dpos)
                    res.damage_offset = dpos + _end_of_complete_records(memoryview(fh.read(avail)))
                else:
                    res.warnings.append(f"{comp} chunk at byte {pos} is cut short: its messages are lost")
                break
            chunk = Ros1Chunk(pos, dpos, dlen, comp, size)
            if _fill_counts(fh, chunk, limit, conns, res):
                res.chunks.append(chunk)
            pos = dpos + dlen
            continue
        if dlen > avail:
            res.truncated = True
            res.damage_offset = pos
            break
        if op == b"\x07":
            fh.seek(dpos)
            try:
                c = ros1_connection(fields, fh.read(dlen))
                conns.setdefault(c.conn_id, c)
            except ChunkError:
                res.warnings.append(f"unreadable connection record at byte {pos}")
        elif op in (b"\x04", b"\x06"):
            saw_index = saw_index or op == b"\x06"
            res.data_complete = saw_index
        elif op not in (b"\x03", b"\x02"):
            res.damage_offset, res.truncated = pos, True
            res.warnings.append(f"unknown record at byte {pos}: the rest of the file is skipped")
            break
        pos = dpos + dlen
    if not saw_index and res.damage_offset is None:
        res.truncated = True
        res.damage_offset = file_size
    return res, conns


def _fill_counts(
    fh: BinaryIO, chunk: Ros1Chunk, limit: int, conns: dict[int, Ros1Conn], res: ScanResult
) -> bool:
    """Decompress and count a chunk found by the scan; False (and a warning) when corrupt."""
    try:
        msgs = ros1_load_chunk(fh, chunk, limit, conns)
    except ChunkError as err:
        res.skipped_chunks += 1
        res.warnings.append(f"chunk at byte {chunk.pos} skipped: {err}")
        res.lost.append(_lost(chunk, f"chunk at byte {chunk.pos} skipped: {err}"))
        return False
    for _t, conn, _ in msgs:
        chunk.counts[conn] = chunk.counts.get(conn, 0) + 1
    if msgs:
        chunk.start_ns = min(m[0] for m in msgs)
        chunk.end_ns = max(m[0] for m in msgs)
    return True


def _end_of_complete_records(view: memoryview) -> int:
    pos = 0
    while pos < len(view):
        try:
            _f, _d, _l, end = ros1_record(view, pos)
        except (TornRecord, ChunkError):
            break
        pos = end
    return pos


# --------------------------------------------------------------------------- MCAP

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

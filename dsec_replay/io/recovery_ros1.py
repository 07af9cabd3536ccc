"""ROS 1 bag records: the record parser (headers, connections, chunks) and the linear scan that
recovers bags that are torn or corrupt (:func:`scan_ros1`).

ROS 1 bag format 2.0 (http://wiki.ros.org/Bags/Format/2.0): after the 13-byte magic
``#ROSBAG V2.0\\n`` come records ``header_len:u32 | header | data_len:u32 | data``; a header is a
sequence of ``field_len:u32 | name=value``. Ops: 2 message data, 3 bag header, 4 index data,
5 chunk, 6 chunk info, 7 connection. A chunk's data (compression none / bz2 / lz4) holds
connection and message records.

Errors, decompression, :class:`~dsec_replay.io.recovery.ScanResult` and the health notes are
shared with MCAP in :mod:`dsec_replay.io.recovery`.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from typing import BinaryIO

from dsec_replay.io.recovery import _U32, ChunkError, ScanResult, TornRecord, _lost, decompress

ROS1_MAGIC = b"#ROSBAG V2.0\n"
_TIME = struct.Struct("<II")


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

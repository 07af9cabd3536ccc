"""Raw messages in bulk: one :class:`RawBatch` (numpy arrays of times, channels and payload
positions inside one buffer) per chunk, for :mod:`dsec_replay.io.bulk`.

:meth:`Source.raw` hands out one ``bytes`` per message, parsed record by record in Python
(about 4 us a message, measured: bench/bench_extract.py). Indexed files say where every message
is without that parse:

* ROS 1 bags: the index data records after each chunk list ``(time, offset)`` of every message
  of a connection in the decompressed chunk; the record's header and data lengths are read
  at those offsets vectorized, and the header bytes are checked against the first message's
  (the same op and connection, the time the index gives);
* MCAP: the message index records after each chunk list ``(log_time, offset)`` per channel;
  each message record's opcode, channel and log time are checked vectorized.

A chunk whose index disagrees with its records (or a recovered file, a partial chunk, a sqlite3
file) is read by the record parsers of :mod:`dsec_replay.io.recovery_ros1` and
:mod:`dsec_replay.io.recovery_mcap`, exactly as :meth:`Source.raw` reads it. A corrupt chunk is
skipped and counted as :meth:`Source.raw` does. Only the wanted channels' payloads are located;
a camera topic in the same chunk is decompressed with it (one chunk at a time) but never copied
or decoded.
"""

from __future__ import annotations

import os
import struct
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dsec_replay.io.recovery import ChunkError, TornRecord, decompress, note_skipped
from dsec_replay.io.recovery_mcap import OP_CHUNK, mcap_chunk_content, mcap_records
from dsec_replay.io.recovery_ros1 import ros1_chunk_records, ros1_header

IntArray = NDArray[np.int64]

#: Messages per batch when a source is read message by message (sqlite3, recovered files).
GENERIC_BATCH = 4096


@dataclass
class RawBatch:
    """Messages of one chunk (or a run of messages), in record order (``by_cid`` None) or grouped
    by channel, in record order inside each channel.

    Attributes:
        data: the buffer that holds the payloads (uint8).
        times: (n,) log times, ns.
        cids: (n,) channel / connection ids.
        starts: (n,) payload offsets in ``data``, bytes (increasing in record order).
        lengths: (n,) payload lengths, bytes.
        by_cid: channel id -> ``(first, stop)`` rows of its messages, when grouped by channel.
    """

    data: NDArray[np.uint8]
    times: IntArray
    cids: IntArray
    starts: IntArray
    lengths: IntArray
    by_cid: dict[int, tuple[int, int]] | None = None


def from_records(msgs: Iterable[tuple[int, int, bytes | memoryview]]) -> RawBatch:
    """A batch of ``(time_ns, cid, payload)`` records (payloads copied into one buffer)."""
    items = list(msgs)
    lengths = np.fromiter((len(d) for _t, _c, d in items), dtype=np.int64, count=len(items))
    starts = np.zeros(len(items), dtype=np.int64)
    if len(items) > 1:
        np.cumsum(lengths[:-1], out=starts[1:])
    data = np.frombuffer(b"".join(bytes(d) if isinstance(d, memoryview) else d for _t, _c, d in items), dtype=np.uint8)
    times = np.fromiter((t for t, _c, _d in items), dtype=np.int64, count=len(items))
    cids = np.fromiter((c for _t, c, _d in items), dtype=np.int64, count=len(items))
    return RawBatch(data, times, cids, starts, lengths)


class _Mismatch(Exception):
    """The index does not describe the chunk's records: read them one by one."""


def _ros1_locate(raw: bytes, entries: dict[int, tuple[IntArray, IntArray]], cids: set[int]) -> RawBatch:
    """Payload positions of the wanted connections' messages from the chunk's index entries,
    all connections at once (one strided take of the record headers).

    Raises:
        _Mismatch: an entry does not point at a message record of its connection and time.
    """
    arr = np.frombuffer(raw, dtype=np.uint8)
    size = arr.size
    want = [(cid, t, o) for cid, (t, o) in entries.items() if cid in cids and o.size]
    if not want:
        z = np.zeros(0, dtype=np.int64)
        return RawBatch(arr, z, z, z, z)
    times = np.concatenate([t for _c, t, _o in want])
    offs = np.concatenate([o for _c, _t, o in want])
    conn = np.concatenate([np.full(o.size, c, dtype=np.int64) for c, _t, o in want])
    if offs.min() < 0 or offs.max() + 8 > size:
        raise _Mismatch("offset past the chunk")
    o0 = int(offs[0])
    h0 = int.from_bytes(raw[o0 : o0 + 4], "little")
    if offs.max() + 8 + h0 > size:
        raise _Mismatch("record past the chunk")
    rec = _take_rows(arr, offs, 8 + h0)
    if not (rec[:, :4].copy().view("<u4")[:, 0] == h0).all():
        raise _Mismatch("headers of different lengths")
    fields = ros1_header(raw, o0 + 4, h0)
    if fields.get("op") != b"\x02" or len(fields.get("conn", b"")) != 4 or len(fields.get("time", b"")) != 8:
        raise _Mismatch("first entry is not a message record")
    head = rec[:, 4 : 4 + h0]
    tpos = raw.find(b"time=", o0 + 4, o0 + 4 + h0) - (o0 + 4) + 5
    cpos = raw.find(b"conn=", o0 + 4, o0 + 4 + h0) - (o0 + 4) + 5
    if tpos < 5 or cpos < 5:
        raise _Mismatch("no time / conn field")
    same = head == head[0]
    same[:, tpos : tpos + 8] = True
    same[:, cpos : cpos + 4] = True
    if not same.all():
        raise _Mismatch("headers differ")
    if not (head[:, cpos : cpos + 4].copy().view("<u4")[:, 0] == conn).all():
        raise _Mismatch("header connection differs from the index")
    tt = head[:, tpos : tpos + 8].copy().view("<u4")
    if not ((tt[:, 0].astype(np.int64) * 1_000_000_000 + tt[:, 1]) == times).all():
        raise _Mismatch("header time differs from the index")
    dlen = rec[:, 4 + h0 :].copy().view("<u4")[:, 0].astype(np.int64)
    starts = offs + 8 + h0
    if (starts + dlen > size).any():
        raise _Mismatch("data past the chunk")
    return _assemble(arr, [times], [conn], [starts], [dlen], [offs])


def _assemble(
    arr: NDArray[np.uint8],
    parts_t: list[IntArray],
    parts_c: list[IntArray],
    parts_s: list[IntArray],
    parts_l: list[IntArray],
    parts_o: list[IntArray],
) -> RawBatch:
    if not parts_t:
        z = np.zeros(0, dtype=np.int64)
        return RawBatch(arr, z, z, z, z)
    order = np.argsort(np.concatenate(parts_o), kind="stable")  # record order
    return RawBatch(
        arr,
        np.concatenate(parts_t)[order],
        np.concatenate(parts_c)[order],
        np.concatenate(parts_s)[order],
        np.concatenate(parts_l)[order],
    )


def ros1_batches(src: Any, cids: set[int]) -> Iterator[RawBatch]:
    """Batches of a :class:`~dsec_replay.io.ros1.Ros1Source`, chunk by chunk."""
    from dsec_replay.io.ros1 import chunk_index_entries

    fh = src._fh
    for ch in src._chunks:
        if not ch.counts or cids.isdisjoint(ch.counts):
            continue
        entries = None
        if not src.health.recovered and not ch.partial:
            try:
                entries = chunk_index_entries(fh, ch)
            except (ChunkError, TornRecord, KeyError, struct.error, UnicodeDecodeError):
                entries = None
        try:
            fh.seek(ch.data_pos)
            data = fh.read(ch.data_len)
            if ch.partial:
                if ch.compression != "none":
                    raise ChunkError("compressed chunk is cut short")
                raw = data
            else:
                raw = decompress(ch.compression, data, ch.size, src.limit)
            del data
            raw = bytes(raw)
            if entries is not None:
                try:
                    yield _ros1_locate(raw, entries, cids)
                    continue
                except _Mismatch:
                    pass
            msgs, _torn = ros1_chunk_records(raw, None, cids, None, None, salvage=ch.partial)
        except ChunkError as err:
            note_skipped(src.health, ch, f"chunk at byte {ch.pos}", err)
            continue
        yield from_records(msgs)


def _mcap_index(fh: Any, offsets: dict[int, int], cids: set[int]) -> dict[int, tuple[IntArray, IntArray]]:
    """Message index records of the wanted channels: cid -> (log times, record offsets).

    Raises:
        _Mismatch: a record is not the message index of its channel.
    """
    out: dict[int, tuple[IntArray, IntArray]] = {}
    entry = np.dtype([("t", "<u8"), ("off", "<u8")])
    size = os.fstat(fh.fileno()).st_size
    for cid, off in offsets.items():
        if cid not in cids:
            continue
        fh.seek(off)
        head = fh.read(15)
        if len(head) < 15 or head[0] != 0x07 or int.from_bytes(head[9:11], "little") != cid:
            raise _Mismatch("no message index record")
        n = int.from_bytes(head[11:15], "little")
        if n > size - off - 15:  # a damaged length: never allocate what it claims
            raise _Mismatch("message index record past the end of the file")
        body = fh.read(n)
        if len(body) != n or n % 16:
            raise _Mismatch("message index record cut short")
        e = np.frombuffer(body, dtype=entry)
        out[cid] = (e["t"].astype(np.int64), e["off"].astype(np.int64))
    return out


_MCAP_HEAD = np.dtype({"names": ["op", "len", "chan", "log"], "formats": ["u1", "<u8", "<u2", "<u8"],
                       "offsets": [0, 1, 9, 15], "itemsize": 31})  # fmt: skip


def _take_rows(arr: NDArray[np.uint8], offs: IntArray, width: int) -> NDArray[np.uint8]:
    """(n, width) bytes starting at each offset (bounds already checked): one strided take."""
    windows = np.lib.stride_tricks.as_strided(arr, shape=(arr.size - width + 1, width), strides=(1, 1))
    return np.ascontiguousarray(windows[offs])


def _mcap_locate(content: bytes | memoryview, entries: dict[int, tuple[IntArray, IntArray]]) -> RawBatch:
    """Payload positions of the indexed messages in a chunk's decompressed records, all
    channels at once (one strided take of the record heads).

    Raises:
        _Mismatch: an entry does not point at a message record of its channel and log time.
    """
    arr = np.frombuffer(content, dtype=np.uint8)
    size = arr.size
    want = [(cid, t, o) for cid, (t, o) in entries.items() if o.size]
    if not want:
        z = np.zeros(0, dtype=np.int64)
        return RawBatch(arr, z, z, z, z)
    times = np.concatenate([t for _c, t, _o in want])
    offs = np.concatenate([o for _c, _t, o in want])
    chan = np.concatenate([np.full(o.size, c, dtype=np.int64) for c, _t, o in want])
    if offs.min() < 0 or offs.max() + 31 > size:
        raise _Mismatch("offset past the chunk")
    head = _take_rows(arr, offs, 31).view(_MCAP_HEAD)[:, 0]
    length = head["len"].astype(np.int64)
    if not ((head["op"] == 0x05).all() and (head["chan"] == chan).all()
            and (head["log"].astype(np.int64) == times).all() and (length >= 22).all()):  # fmt: skip
        raise _Mismatch("message record disagrees with the index")
    if (offs + 9 + length > size).any():
        raise _Mismatch("message record past the chunk")
    return _assemble(arr, [times], [chan], [offs + 31], [length - 22], [offs])


def _mcap_index_block(buf: bytes, base: int, offsets: dict[int, int], cids: set[int]) -> list[tuple[int, IntArray]]:
    """The wanted channels' message index entries: (k, 2) int64 ``(log_time, offset)`` views of
    ``buf`` (the file bytes from offset ``base``: the chunk's index records, read with the chunk
    in one read; the uint64 fields read as int64, the bits of ``astype(np.int64)``).

    Raises:
        _Mismatch: a record is not the message index of its channel or lies outside ``buf``.
    """
    out: list[tuple[int, IntArray]] = []
    size = len(buf)
    for cid, off in sorted(offsets.items()):
        if cid not in cids:
            continue
        pos = off - base
        if pos < 0 or pos + 15 > size or buf[pos] != 0x07:
            raise _Mismatch("no message index record")
        chan, n = _INDEX_HEAD.unpack_from(buf, pos + 9)
        if chan != cid or n % 16 or pos + 15 + n > size:
            raise _Mismatch("message index record cut short")
        out.append((cid, np.frombuffer(buf, dtype="<i8", count=n // 8, offset=pos + 15).reshape(-1, 2)))
    return out


_INDEX_HEAD = struct.Struct("<HI")


def _mcap_locate_grouped(content: bytes, entries: list[tuple[int, IntArray]]) -> RawBatch:
    """:func:`_mcap_locate` grouped by channel (no sort into record order, no split by channel
    afterwards): all channels' record heads checked in one strided take. Plain int64 arrays
    and few numpy calls per chunk (a structured-dtype concatenation alone took 40 us, measured).

    Raises:
        _Mismatch: an entry does not point at a message record of its channel and log time.
    """
    arr = np.frombuffer(content, dtype=np.uint8)
    size = arr.size
    want = [(cid, e) for cid, e in entries if e.size]
    if not want:
        z = np.zeros(0, dtype=np.int64)
        return RawBatch(arr, z, z, z, z, {})
    # a copy (n x 16 bytes): the views of the read bytes must not pin the compressed chunk
    ents = np.concatenate([e for _c, e in want]) if len(want) > 1 else want[0][1].copy()
    counts = [e.shape[0] for _c, e in want]
    ends = np.cumsum(counts)
    times, offs = ents[:, 0], ents[:, 1]
    chan = np.repeat(np.asarray([c for c, _e in want], dtype=np.int64), counts)
    if int(offs.min()) < 0 or int(offs.max()) + 31 > size:
        raise _Mismatch("offset past the chunk")
    if offs.size > 1:
        step = offs[1:] <= offs[:-1]
        step[ends[:-1] - 1] = False  # a new channel may start anywhere
        if step.any():  # entries not in record order: sort each channel's by offset
            order = np.lexsort((offs, np.repeat(np.arange(len(want)), counts)))
            times, offs, chan = times[order], offs[order], chan[order]
    n = offs.size
    head = np.ndarray((size - 30, 31), np.uint8, arr, 0, (1, 1))[offs]  # (n, 31) record heads
    # the fields as strided views (the ndarray constructor: no structured-dtype field lookups)
    length = np.ndarray((n,), "<i8", head, 1, (31,))
    ok = head[:, 0] == 0x05
    ok &= np.ndarray((n,), "<u2", head, 9, (31,)) == chan
    ok &= np.ndarray((n,), "<i8", head, 15, (31,)) == times
    ok &= length >= 22
    ok &= length <= size - 9 - offs  # the record inside the chunk (no int64 overflow)
    if not ok.all():
        raise _Mismatch("message record disagrees with the index or lies past the chunk")
    bounds = [0, *ends.tolist()]
    by_cid = {c: (bounds[i], bounds[i + 1]) for i, (c, _e) in enumerate(want)}
    return RawBatch(arr, times, chan, offs + 31, length - 22, by_cid)


def mcap_batches(src: Any, cids: set[int]) -> Iterator[RawBatch]:
    """Batches of a :class:`~dsec_replay.io.mcap_reader.McapSource`, segment by segment."""
    fh = src._fh
    fsize = os.fstat(fh.fileno()).st_size
    for seg in src._segments:
        if seg.channels is not None and cids.isdisjoint(seg.channels):
            continue
        indexed = seg.index_offsets is not None and not seg.partial and not src.health.recovered
        mine = {c: o for c, o in (seg.index_offsets or {}).items() if c in cids}
        end = seg.offset + seg.length
        # the message index records follow the chunk: one read for both when they lie there
        # (and inside the file: a damaged length is never allocated)
        joint = (indexed and 0 < seg.index_length <= fsize - end
                 and all(end <= o < end + seg.index_length for o in mine.values()))  # fmt: skip
        try:
            fh.seek(seg.offset)
            raw = fh.read(seg.length + seg.index_length if joint else seg.length)
            if joint:
                try:
                    block = _mcap_index_block(raw, seg.offset, mine, cids)
                    if len(raw) < seg.length + seg.index_length:
                        raise _Mismatch("message index records cut short")
                except _Mismatch:
                    joint = False
            if not seg.chunk:
                msgs, _ = mcap_records(raw, None, cids, None, None, salvage=seg.partial)
                yield from_records(msgs)
                continue
            if len(raw) < 9 or raw[0] != OP_CHUNK:
                raise ChunkError(f"no chunk record at byte {seg.offset}")
            content = mcap_chunk_content(memoryview(raw)[9 : seg.length], src.limit, salvage=seg.partial)
            if joint:
                try:
                    yield _mcap_locate_grouped(bytes(content), block)
                    continue
                except _Mismatch:
                    pass
            elif indexed:
                try:
                    entries = _mcap_index(fh, seg.index_offsets, cids)
                    yield _mcap_locate(bytes(content), entries)
                    continue
                except _Mismatch:
                    pass
            msgs, _ = mcap_records(content, None, cids, None, None, salvage=seg.partial)
        except ChunkError as err:
            note_skipped(src.health, seg, f"{src.path.name}: chunk at byte {seg.offset}", err)
            continue
        yield from_records(msgs)


def generic_batches(src: Any, cids: set[int]) -> Iterator[RawBatch]:
    """Batches from :meth:`Source.raw` (sqlite3 files, anything without chunk indexes)."""
    pending: list[tuple[int, int, bytes | memoryview]] = []
    for rec in src.raw(cids, None, None):
        pending.append(rec)
        if len(pending) >= GENERIC_BATCH:
            yield from_records(pending)
            pending = []
    if pending:
        yield from_records(pending)


def source_batches(src: Any, cids: set[int]) -> Iterator[RawBatch]:
    """The batches of one source's wanted channels (see the module docstring)."""
    from dsec_replay.io.mcap_reader import McapSource
    from dsec_replay.io.ros1 import Ros1Source

    if isinstance(src, Ros1Source):
        return ros1_batches(src, cids)
    if isinstance(src, McapSource):
        return mcap_batches(src, cids)
    return generic_batches(src, cids)

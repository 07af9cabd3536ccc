"""What the ROS 1 and MCAP record-level readers share: errors, bounded decompression, chunk
merging, message streaming, scan results and health notes.

Used by the ROS 1 and MCAP readers both for indexed reading (chunk by chunk, a corrupt chunk is
skipped with a warning) and for recordings cut short (no index, no summary, torn last chunk):
the file is scanned record by record from the start, every complete message before the damage is
kept and the damage offset is recorded.

The user's file is only ever opened read-only; nothing is repaired in place.

The record parsers and linear scanners of each format are in :mod:`dsec_replay.io.recovery_ros1`
(ROS 1 bags) and :mod:`dsec_replay.io.recovery_mcap` (MCAP).
"""

from __future__ import annotations

import bz2
import heapq
import io
import struct
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar, cast

from dsec_replay.io.recording import Health

#: Default upper bound for one decompressed chunk, bytes (512 MiB).
DEFAULT_MAX_CHUNK_BYTES = 512 * 1024 * 1024

#: Record length fields of both formats (ROS 1 headers and data, MCAP chunk compression).
_U32 = struct.Struct("<I")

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


# --------------------------------------------------------------------------- scan results


@dataclass
class ScanResult:
    """What a linear scan found.

    Attributes:
        chunks: usable chunks (ROS 1: :class:`~dsec_replay.io.recovery_ros1.Ros1Chunk`; MCAP:
            :class:`~dsec_replay.io.recovery_mcap.McapSegment`).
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


"""Bulk decoding of ROS 1 and CDR (little-endian) messages straight from their wire bytes.

rosbags' deserializers build one Python object per message (tens of microseconds each); the
physics topics hold hundreds of thousands of messages whose layout repeats: a WrenchStamped
of one recorder always has the same ``frame_id`` length, a JointState the same joint names.
:func:`decode_batch` exploits that:

1. the messages of a batch (one topic) are grouped by byte length;
2. the first message of a group is walked once in Python (:func:`walk`), mirroring rosbags'
   generated deserializers (``rosbags.serde.ros1`` / ``rosbags.serde.cdr``: CDR alignment of
   every primitive to its size relative to the payload after the 4-byte encapsulation header,
   4-byte aligned string and sequence lengths, the ``if size:`` alignment of primitive
   sequences), which gives a :class:`Layout`: the offset of every leaf and every length prefix;
3. every message of the group whose length prefixes (and CDR encapsulation bytes, string
   terminators) equal the first's has the same layout: checked vectorized, its numbers read as
   strided numpy views of the (messages x length) byte matrix, its strings decoded once per
   distinct value;
4. the messages that fit no layout (at most :data:`MAX_LAYOUTS` per length) are returned as
   ``rest``: the caller decodes those with rosbags (the reference, and the error messages).

Values equal rosbags' decoding bit for bit (tests/test_fastdecode.py checks random messages,
NaN, empty arrays and several layouts per topic against ``deserialize_ros1`` /
``deserialize_cdr``). Why own code: rosbags has no bulk decoder, and per-message decoding was
the measured bottleneck (bench/bench_extract.py; docs/reading.md).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray
from rosbags.typesys.base import Nodetype

#: Distinct layouts tried per message length before the rest goes to rosbags.
MAX_LAYOUTS = 16

_SIZE = {
    "bool": 1, "byte": 1, "char": 1, "int8": 1, "uint8": 1, "octet": 1,
    "int16": 2, "uint16": 2, "int32": 4, "uint32": 4, "int64": 8, "uint64": 8,
    "float32": 4, "float64": 8,
}  # fmt: skip
_DTYPE = {
    "bool": "u1", "byte": "i1", "char": "u1", "int8": "i1", "uint8": "u1", "octet": "u1",
    "int16": "<i2", "uint16": "<u2", "int32": "<i4", "uint32": "<u4", "int64": "<i8",
    "uint64": "<u8", "float32": "<f4", "float64": "<f8",
}  # fmt: skip


class Unsupported(Exception):
    """The message cannot be walked here (unknown type, bad bytes): decode it with rosbags."""


@dataclass
class Layout:
    """Where everything is in one message of a group (offsets in the message's bytes).

    Attributes:
        nums: (path, offset, dtype name, count or -1 for a scalar, is_bool).
        strs: (path, offset, byte length) of scalar strings.
        strseqs: (path, [(offset, byte length), ...]) of string arrays / sequences.
        prefixes: (offset, value) of every length prefix (strings, sequences).
        terminators: offsets of CDR string terminators (must be 0).
        seqlen: sequence path -> element count.
    """

    nums: list[tuple[str, int, str, int, bool]] = field(default_factory=list)
    strs: list[tuple[str, int, int]] = field(default_factory=list)
    strseqs: list[tuple[str, list[tuple[int, int]]]] = field(default_factory=list)
    prefixes: list[tuple[int, int]] = field(default_factory=list)
    terminators: list[int] = field(default_factory=list)
    seqlen: dict[str, int] = field(default_factory=dict)


@dataclass
class Group:
    """Decoded messages of one layout.

    Attributes:
        rows: (n,) positions of the messages in the batch.
        num: path -> (n,) scalar values or (n, k) array values (wire dtype; bool as bool).
        text: path -> n strings.
        texts: path -> n tuples of strings.
        seqlen: sequence path -> element count (the same for every message of the group).
    """

    rows: NDArray[np.intp]
    num: dict[str, NDArray[Any]]
    text: dict[str, list[str]]
    texts: dict[str, list[tuple[str, ...]]]
    seqlen: dict[str, int]


class _Walker:
    """One message walked like rosbags' generated deserializer (see the module docstring)."""

    def __init__(self, store: Any, data: bytes, cdr: bool) -> None:
        self.store = store
        self.cdr = cdr
        self.base = 4 if cdr else 0
        self.data = data
        self.view = memoryview(data)[self.base :]
        self.layout = Layout()
        self.max_seq = int(getattr(store, "max_sequence_length", 1 << 31))

    def u32(self, pos: int) -> int:
        if pos < 0 or pos + 4 > len(self.view):
            raise Unsupported("length prefix past the end")
        val = int.from_bytes(self.view[pos : pos + 4], "little")
        self.layout.prefixes.append((pos + self.base, val))
        return val

    def string(self, pos: int) -> tuple[int, int, int]:
        """(content offset, content length, position after) of the string at ``pos``."""
        n = self.u32(pos)
        end = pos + 4 + n
        if end > len(self.view) or (self.cdr and n < 1):
            raise Unsupported("string past the end")
        if self.cdr:
            self.layout.terminators.append(end - 1 + self.base)
            return pos + 4 + self.base, n - 1, end
        return pos + 4 + self.base, n, end

    def align(self, pos: int, n: int) -> int:
        return (pos + n - 1) & -n if self.cdr else pos

    def fields(self, msgtype: str) -> list[tuple[str, tuple[Any, Any]]]:
        try:
            return list(self.store.fielddefs[msgtype][1])
        except KeyError as err:
            raise Unsupported(f"no definition of {msgtype}") from err

    def align_of(self, desc: tuple[Any, Any]) -> int:
        """rosbags.serde.utils.align."""
        kind, detail = desc
        if kind == Nodetype.BASE:
            return 4 if detail[0] == "string" else _SIZE[detail[0]]
        if kind == Nodetype.NAME:
            f = self.fields(detail)
            if not f:
                raise Unsupported("empty struct")
            return self.align_of(f[0][1])
        if kind == Nodetype.ARRAY:
            return self.align_of(detail[0])
        return 4

    def align_after(self, desc: tuple[Any, Any]) -> int:
        """rosbags.serde.utils.align_after."""
        kind, detail = desc
        if kind == Nodetype.BASE:
            return 1 if detail[0] == "string" else _SIZE[detail[0]]
        if kind == Nodetype.NAME:
            f = self.fields(detail)
            if not f:
                raise Unsupported("empty struct")
            return self.align_after(f[-1][1])
        if kind == Nodetype.ARRAY:
            return self.align_after(detail[0])
        return min(4, self.align_after(detail[0]))

    def walk(self, msgtype: str, pos: int, path: str) -> int:
        """Walk ``msgtype`` at ``pos`` (relative to the payload start); position after it."""
        lay = self.layout
        fdefs = self.fields(msgtype)
        if not fdefs:
            raise Unsupported("empty struct")
        aligned = 8
        for i, (name, desc) in enumerate(fdefs):
            if name == "structure_needs_at_least_one_member" and not self.cdr:
                continue
            p = f"{path}{name}"
            kind, detail = desc
            if kind == Nodetype.NAME:
                pos = self.walk(detail, pos, f"{p}.")
                aligned = self.align_after(desc)
            elif kind == Nodetype.BASE:
                typ = detail[0]
                if typ == "string":
                    off, n, pos = self.string(pos)
                    lay.strs.append((p, off, n))
                    aligned = 1
                else:
                    if typ not in _SIZE:
                        raise Unsupported(f"type {typ}")
                    lay.nums.append((p, pos + self.base, _DTYPE[typ], -1, typ == "bool"))
                    pos += _SIZE[typ]
                    aligned = _SIZE[typ]
            elif kind == Nodetype.ARRAY:
                sub, count = detail
                if sub[0] == Nodetype.BASE and sub[1][0] == "string":
                    items = []
                    for k in range(count):
                        if k and self.cdr:
                            pos = self.align(pos, 4)
                        off, n, pos = self.string(pos)
                        items.append((off, n))
                    lay.strseqs.append((p, items))
                    aligned = 1
                elif sub[0] == Nodetype.BASE:
                    typ = sub[1][0]
                    if typ not in _SIZE:
                        raise Unsupported(f"type {typ}")
                    lay.nums.append((p, pos + self.base, _DTYPE[typ], count, typ == "bool"))
                    pos += _SIZE[typ] * count
                    aligned = _SIZE[typ]
                else:
                    before, after = self.align_of(sub), self.align_after(sub)
                    for k in range(count):
                        if before > after:
                            pos = self.align(pos, before)
                        pos = self.walk(sub[1], pos, f"{p}[{k}].")
                    aligned = after
            else:  # sequence
                sub = detail[0]
                size = self.u32(pos)
                pos += 4
                aligned = 4
                if size > self.max_seq:
                    raise Unsupported("sequence too long")
                lay.seqlen[p] = size
                if sub[0] == Nodetype.BASE and sub[1][0] == "string":
                    items = []
                    for _ in range(size):
                        pos = self.align(pos, 4)
                        off, n, pos = self.string(pos)
                        items.append((off, n))
                    lay.strseqs.append((p, items))
                    aligned = 1
                elif sub[0] == Nodetype.BASE:
                    typ = sub[1][0]
                    if typ not in _SIZE:
                        raise Unsupported(f"type {typ}")
                    before = _SIZE[typ]
                    if aligned < before and size:
                        pos = self.align(pos, before)
                    lay.nums.append((p, pos + self.base, _DTYPE[typ], size, typ == "bool"))
                    pos += size * before
                    aligned = before
                else:
                    before = self.align_of(sub)
                    for k in range(size):
                        pos = self.align(pos, before)
                        pos = self.walk(sub[1], pos, f"{p}[{k}].")
                    aligned = self.align_after(sub)
                aligned = min(4, aligned)
            if pos > len(self.view):
                raise Unsupported("message shorter than its layout")
            if i + 1 < len(fdefs):
                nxt = self.align_of(fdefs[i + 1][1])
                if aligned < nxt:
                    pos = self.align(pos, nxt)
                    aligned = nxt
        return pos


def walk(store: Any, msgtype: str, data: bytes, cdr: bool) -> Layout:
    """The :class:`Layout` of one serialized message (ROS 1, or CDR with its 4-byte header).

    Raises:
        Unsupported: the message cannot be walked (the caller decodes it with rosbags).
    """
    if cdr and (len(data) < 4 or data[:2] != b"\x00\x01"):
        raise Unsupported("not little-endian CDR")
    w = _Walker(store, data, cdr)
    end = w.walk(msgtype, 0, "")
    size = len(data) - w.base
    if (cdr and end + 3 < size) or (not cdr and end != size) or end > size:
        raise Unsupported("message size does not match its layout")
    return w.layout


def _strings(mat: NDArray[np.uint8], same: bool, off: int, n: int) -> list[str]:
    """The string of ``n`` bytes at ``off`` of every row (``same``: all rows hold the same),
    decoded once per distinct value. Distinct values are found on the ``S{n}`` view of the
    column: comparing equal-length byte strings as ``S`` is exact (only trailing NULs are
    stripped, and both sides have ``n`` bytes)."""
    rows = mat.shape[0]
    if n == 0:
        return [""] * rows
    if same:
        return [mat[0, off : off + n].tobytes().decode()] * rows
    view = _view(mat, [(off, f"S{n}", -1)])[0]
    _u, first, inv = np.unique(view, return_index=True, return_inverse=True)
    names = [mat[int(i), off : off + n].tobytes().decode() for i in first]
    return [names[i] for i in inv.reshape(-1).tolist()]


def _span_fields(spans: list[tuple[int, int]]) -> list[tuple[int, str, int]]:
    """``(offset, dtype, count)`` integer fields (:func:`_view` specs) covering the byte spans:
    8-byte words (count k: a (rows, k) view), then a 4-, 2-, 1-byte tail."""
    out: list[tuple[int, str, int]] = []
    for off, n in spans:
        k = n // 8
        if k:
            out.append((off, "<u8", k))
        pos = off + 8 * k
        for size, code in ((4, "<u4"), (2, "<u2"), (1, "u1")):
            if (off + n - pos) >= size:
                out.append((pos, code, -1))
                pos += size
    return out


def _all_same(mat: NDArray[np.uint8], spans: list[tuple[int, int]], ref: int) -> bool:
    """Whether the bytes of every ``(offset, length)`` span are row ``ref``'s in every row:
    spans viewed as integer words (strided views, no copy), one comparison and one flat
    reduction per word column: 5-10x faster than comparing byte slices row by row, measured."""
    if not spans or not mat.shape[0]:
        return True
    for v in _view(np.ascontiguousarray(mat), _span_fields(spans)):
        if (v != v[ref]).any():
            return False
    return True


def _same_columns(mat: NDArray[np.uint8], spans: list[tuple[int, int]], ref: int) -> NDArray[np.bool_]:
    """(rows,) True where the bytes of every ``(offset, length)`` span equal row ``ref``'s
    (the spans as integer words, see :func:`_all_same`)."""
    ok = np.ones(mat.shape[0], dtype=bool)
    if not spans or not mat.shape[0]:
        return ok
    for v in _view(np.ascontiguousarray(mat), _span_fields(spans)):
        ok &= (v == v[ref]) if v.ndim == 1 else (v == v[ref]).all(axis=1)
    return ok


def _view(mat: NDArray[np.uint8], specs: list[tuple[int, str, int]]) -> list[NDArray[Any]]:
    """Strided views of a C-contiguous (rows, length) byte matrix: one per ``(offset, dtype,
    count)`` (count -1: a scalar column (rows,), else (rows, count)); no copy."""
    if not specs:
        return []
    names = [f"f{i}" for i in range(len(specs))]
    formats: list[Any] = [np.dtype(dt) if count < 0 else (np.dtype(dt), (count,)) for _off, dt, count in specs]
    out: list[NDArray[Any]] = []
    # Structured dtypes refuse overlapping fields: views of overlapping specs are made apart.
    order = sorted(range(len(specs)), key=lambda i: specs[i][0])
    end = -1
    batch: list[int] = []
    views: dict[int, NDArray[Any]] = {}

    def emit(idx: list[int]) -> None:
        dt = np.dtype({"names": [names[i] for i in idx], "formats": [formats[i] for i in idx],
                       "offsets": [specs[i][0] for i in idx], "itemsize": mat.shape[1]})  # fmt: skip
        rec = mat.reshape(-1).view(dt) if mat.size else np.zeros(0, dtype=dt)
        for i in idx:
            views[i] = rec[names[i]]

    for i in order:
        off, dt, count = specs[i]
        size = np.dtype(dt).itemsize * (1 if count < 0 else count)
        if off < end:
            emit(batch)
            batch = []
        batch.append(i)
        end = max(end, off + size)
    emit(batch)
    for i in range(len(specs)):
        out.append(views[i])
    return out


def _matches(mat: NDArray[np.uint8], lay: Layout, cdr: bool, ref: int) -> NDArray[np.bool_]:
    """(rows,) True where a message has the layout ``lay`` of row ``ref``: the same length
    prefixes (and CDR encapsulation bytes, NUL string terminators)."""
    if any(mat[ref, off] != 0 for off in lay.terminators):
        return np.zeros(mat.shape[0], dtype=bool)
    spans = [(off, 4) for off, _v in lay.prefixes] + [(off, 1) for off in lay.terminators]
    if cdr:
        spans.append((0, 2))
    return _same_columns(mat, spans, ref)


def _structure(lay: Layout, cdr: bool, length: int) -> list[tuple[int, int]]:
    """Every non-numeric byte span of a layout (length prefixes, string bytes and terminators,
    the CDR header), merged where only non-numeric bytes (padding) lie between two spans:
    messages equal there share the layout AND every string, checked in a few passes."""
    spans = [(off, 4) for off, _v in lay.prefixes] + [(off, 1) for off in lay.terminators]
    spans += [(off, n) for _p, off, n in lay.strs if n > 0]
    spans += [(off, n) for _p, items in lay.strseqs for off, n in items if n > 0]
    if cdr:
        spans.append((0, 2))
    numeric = np.zeros(length + 1, dtype=bool)
    for _p, off, dt, count, _b in lay.nums:
        numeric[off : off + np.dtype(dt).itemsize * (1 if count < 0 else count)] = True
    merged: list[tuple[int, int]] = []
    for off, n in sorted(spans):
        if merged:
            o0, n0 = merged[-1]
            end0 = o0 + n0
            if off <= end0 or not numeric[end0:off].any():
                merged[-1] = (o0, max(end0, off + n) - o0)
                continue
        merged.append((off, n))
    return merged


def _group(mat: NDArray[np.uint8], rows: NDArray[np.intp], lay: Layout, uniform: bool = False) -> Group:
    mat = np.ascontiguousarray(mat)
    m = mat.shape[0]
    num: dict[str, NDArray[Any]] = {}
    views = _view(mat, [(off, dt, count) for _p, off, dt, count, _b in lay.nums])
    for (path, _off, _dt, _count, is_bool), v in zip(lay.nums, views, strict=True):
        num[path] = v != 0 if is_bool else v
    spans = [(off, n) for _p, off, n in lay.strs] + [it for _p, items in lay.strseqs for it in items]
    spans = [(off, n) for off, n in spans if n > 0]
    # all strings the same in every row (the usual case): one comparison pass
    every = uniform or _all_same(mat, spans, 0)

    def same(off: int, n: int) -> bool:
        return every or n == 0 or _all_same(mat, [(off, n)], 0)

    text = {path: _strings(mat, same(off, n), off, n) for path, off, n in lay.strs}
    texts: dict[str, list[tuple[str, ...]]] = {}
    for path, items in lay.strseqs:
        flags = [same(off, n) for off, n in items]
        cols = [_strings(mat, f, off, n) for f, (off, n) in zip(flags, items, strict=True)]
        if all(flags):
            texts[path] = [tuple(c[0] for c in cols)] * m if m else []
        else:
            texts[path] = list(zip(*cols, strict=True)) if cols else [()] * m
    return Group(rows, num, text, texts, dict(lay.seqlen))


def decode_batch(
    store: Any,
    msgtype: str,
    buf: bytes | memoryview,
    offsets: NDArray[np.int64],
    lengths: NDArray[np.int64],
    cdr: bool,
) -> tuple[list[Group], NDArray[np.intp]]:
    """Decode the messages ``buf[offsets[i] : offsets[i] + lengths[i]]`` of one type.

    Args:
        store: the rosbags typestore that holds ``msgtype``'s definition.
        msgtype: ``pkg/msg/Name``.
        buf: the concatenated serialized messages.
        offsets, lengths: (n,) where each message is, bytes.
        cdr: CDR (ROS 2, with the 4-byte encapsulation header) rather than ROS 1.

    Returns:
        (groups, rest): the decoded groups (their ``rows`` index the batch) and the sorted
        positions of the messages left to rosbags.
    """
    arr = np.frombuffer(buf, dtype=np.uint8)
    offsets = np.asarray(offsets, dtype=np.int64)
    lengths = np.asarray(lengths, dtype=np.int64)
    groups: list[Group] = []
    rest: list[NDArray[np.intp]] = []
    one = lengths.size > 0 and int(lengths.min()) == int(lengths.max())  # the usual case: no sort
    for length in [int(lengths[0])] if one else np.unique(lengths).tolist():
        rows = np.arange(lengths.size) if one else np.flatnonzero(lengths == length)
        starts = offsets[rows]
        if length == 0:
            rest.append(rows)
            continue
        if rows.size > 1 and bool((np.diff(starts) == length).all()):
            mat = arr[int(starts[0]) : int(starts[0]) + length * rows.size].reshape(rows.size, length)
        else:
            mat = arr[starts[:, None] + np.arange(length, dtype=np.int64)]
        left = np.ones(rows.size, dtype=bool)
        for _ in range(MAX_LAYOUTS):
            first = int(np.argmax(left))
            try:
                lay = walk(store, msgtype, mat[first].tobytes(), cdr)
                # usual case first: every remaining row equals this one outside its numbers
                if any(mat[first, off] != 0 for off in lay.terminators):
                    raise Unsupported("string without its NUL terminator")
                structure = _structure(lay, cdr, length)
                if _all_same(mat, structure, first):  # the usual case: no row differs
                    ok, uniform = left.copy(), True
                else:
                    ok = left & _same_columns(mat, structure, first)
                    uniform = bool((ok == left).all())
                if not uniform:
                    ok = left & _matches(mat, lay, cdr, first)
                if not ok[first]:
                    raise Unsupported("layout does not match its own message")
                whole = bool(ok.all())
                groups.append(_group(mat if whole else mat[ok], rows if whole else rows[ok], lay, uniform))
            except (Unsupported, UnicodeDecodeError, ValueError):
                ok = np.zeros(rows.size, dtype=bool)
                ok[first] = True  # rosbags decodes it (or reports why it cannot)
                rest.append(rows[ok])
            left &= ~ok
            if not left.any():
                break
        if left.any():
            rest.append(rows[left])
    out_rest = np.sort(np.concatenate(rest)) if rest else np.zeros(0, dtype=np.intp)
    return groups, out_rest.astype(np.intp)

"""Topics read in bulk: raw batches (:mod:`dsec_replay.io.batches`) decoded into numpy columns
(:mod:`dsec_replay.io.fastdecode`), handed to a sink per topic in message order.

:func:`read_bulk` is what :func:`dsec_replay.io.streams.extract_streams` reads the physics
topics with. Per topic, the sink receives :class:`Piece` objects whose concatenation is the
topic's messages in the order :meth:`Recording.messages` yields them: a piece is either a
fast-decoded :class:`~dsec_replay.io.fastdecode.Group` of consecutive messages or a list of
messages decoded by rosbags (those that fit no layout; failures are counted exactly as
:meth:`FileRecording.messages` counts them).

A topic is read in bulk when it lives in one file with one definition (several connections of
one topic, i.e. several publishers in a ROS 1 bag, are one stream in record order); a topic
spread over several files or definitions, or whose log times turn out not to be in file order
(chunks that overlap in time), is returned to the caller, which reads it with
:meth:`Recording.messages` (merged in time order there).
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dsec_replay.io.batches import RawBatch, source_batches
from dsec_replay.io.fastdecode import Group, decode_batch
from dsec_replay.io.recording import Message

IntArray = NDArray[np.int64]

#: Messages of one topic decoded together (bounds the raw bytes held per topic).
FLUSH_MESSAGES = 16384
FLUSH_BYTES = 8 << 20


@dataclass
class Piece:
    """Consecutive messages of one topic: ``group`` (bulk-decoded) or ``messages`` (rosbags).

    Attributes:
        log_ns: (n,) log times, ns.
        group: the decoded columns of all n messages, or None.
        messages: the n messages decoded by rosbags, or None.
        first: decodes the group's first message with rosbags (for plans made from an object).
    """

    log_ns: IntArray
    group: Group | None = None
    messages: list[Message] | None = None
    first: Callable[[], Any] = field(default=lambda: None)


def _slice_group(g: Group, a: int, b: int) -> Group:
    return Group(
        g.rows[a:b],
        {k: v[a:b] for k, v in g.num.items()},
        {k: v[a:b] for k, v in g.text.items()},
        {k: v[a:b] for k, v in g.texts.items()},
        g.seqlen,
    )


@dataclass
class _Pending:
    topic: str
    si: int
    cids: list[int]
    msgtype: str
    dec: Any
    payloads: list[NDArray[np.uint8]] = field(default_factory=list)
    chans: list[IntArray] = field(default_factory=list)
    lengths: list[IntArray] = field(default_factory=list)
    times: list[IntArray] = field(default_factory=list)
    count: int = 0
    nbytes: int = 0
    last_ns: int = -(1 << 62)
    unsorted: bool = False


def _rows(batch: RawBatch, cids: list[int]) -> slice | NDArray[np.intp]:
    """The rows of the batch that hold channels ``cids``, in record order."""
    if batch.by_cid is None:
        if len(cids) == 1:
            return np.flatnonzero(batch.cids == cids[0])
        return np.flatnonzero(np.isin(batch.cids, np.asarray(cids)))
    spans = [batch.by_cid[c] for c in cids if c in batch.by_cid]
    if len(spans) == 1:
        return slice(*spans[0])  # one channel: its rows are consecutive, no index needed
    rows = np.concatenate([np.arange(a, b) for a, b in spans])
    return rows[np.argsort(batch.starts[rows], kind="stable")]  # record order across channels


def _gather(batch: RawBatch, rows: slice | NDArray[np.intp]) -> tuple[NDArray[np.uint8], IntArray]:
    """The payloads of ``rows`` copied out of the batch buffer into one array, and their lengths
    (bytes slices joined: faster than a numpy gather, measured)."""
    st = batch.starts[rows]
    ln = batch.lengths[rows]
    if ln.size > 1 and int(ln[0]) > 0 and bool((ln == ln[0]).all()):
        # One length (fixed-layout topics): one strided take of whole rows (the ndarray
        # constructor: a third of as_strided's overhead, measured).
        n = int(ln[0])
        windows = np.ndarray((batch.data.size - n + 1, n), np.uint8, batch.data, 0, (1, 1))
        return windows[st].reshape(-1), ln
    mv = memoryview(batch.data.data)
    joined = b"".join([mv[s : s + n] for s, n in zip(st.tolist(), ln.tolist(), strict=True)])
    return np.frombuffer(joined, dtype=np.uint8), ln


def read_bulk(
    recording: Any,
    topics: set[str],
    sink: Callable[[str, Piece], bool],
) -> set[str]:
    """Read ``topics`` in bulk, calling ``sink(topic, piece)`` in message order per topic.

    ``sink`` returns False when it cannot take the piece (a collector without a bulk path for
    those columns): the topic is then given up. Returns the topics NOT (completely) read here:
    not a file recording, in several files or with several definitions, not in file order,
    or refused by the sink; the
    caller reads those (again, from scratch) with ``recording.messages``.
    """
    parts = getattr(recording, "parts", None)
    if parts is not None:
        left: set[str] = set()
        for part in parts:
            mine = {t for t in topics if t in part.topics}
            left |= read_bulk(part, mine, sink)
        return left | {t for t in topics if not any(t in p.topics for p in parts)}
    sources = getattr(recording, "_sources", None)
    channels_of = getattr(recording, "channels_of", None)
    if sources is None or channels_of is None:
        return set(topics)
    slow: set[str] = set()
    by_source: dict[int, dict[int, _Pending]] = {}
    for topic in topics:
        chans = channels_of(topic)
        decs = {id(recording._decoders[c]) for c in chans}
        if not chans or len({si for si, _c in chans}) != 1 or len(decs) != 1:
            slow.add(topic)  # several files or several definitions: merged by messages()
            continue
        si = chans[0][0]
        dec = recording._decoders[chans[0]]
        if getattr(dec, "store", None) is None or getattr(dec, "empty_guess", False):
            slow.add(topic)
            continue
        pending = _Pending(topic, si, [c for _s, c in chans], recording._types[chans[0]], dec)
        for _s, cid in chans:  # several connections of one topic (publishers): one stream
            by_source.setdefault(si, {})[cid] = pending
    for si, pend in by_source.items():
        src = sources[si]
        for batch in source_batches(src, set(pend)):
            if batch.times.size == 0:
                continue
            present = list(batch.by_cid) if batch.by_cid is not None else np.unique(batch.cids).tolist()
            for p in {id(pend[c]): pend[c] for c in present if c in pend}.values():
                if p.unsorted:
                    continue
                rows = _rows(batch, p.cids)
                data, ln = _gather(batch, rows)
                p.payloads.append(data)
                p.chans.append(batch.cids[rows])
                p.lengths.append(ln)
                p.times.append(batch.times[rows])
                p.count += ln.size
                p.nbytes += data.size
                if p.count >= FLUSH_MESSAGES or p.nbytes >= FLUSH_BYTES:
                    _flush(recording, p, sink)
            del batch
        for p in {id(q): q for q in pend.values()}.values():
            if not p.unsorted:
                _flush(recording, p, sink)
            if p.unsorted:
                slow.add(p.topic)
    return slow


def _flush(recording: Any, p: _Pending, sink: Callable[[str, Piece], bool]) -> None:
    """Decode the pending messages of one topic and hand them to the sink in order."""
    if not p.count:
        return
    buf = np.concatenate(p.payloads) if len(p.payloads) > 1 else p.payloads[0]
    lengths = np.concatenate(p.lengths)
    times = np.concatenate(p.times)
    chans = np.concatenate(p.chans)
    p.payloads, p.lengths, p.times, p.chans, p.count, p.nbytes = [], [], [], [], 0, 0
    if (times.size > 1 and bool((np.diff(times) < 0).any())) or int(times[0]) < p.last_ns:
        p.unsorted = True
        return
    p.last_ns = int(times[-1])
    offsets = np.zeros(lengths.size, dtype=np.int64)
    if lengths.size > 1:
        np.cumsum(lengths[:-1], out=offsets[1:])
    groups, _rest = decode_batch(p.dec.store, p.dec.msgtype, buf.data, offsets, lengths, p.dec.cdr)
    label = np.full(lengths.size, -1, dtype=np.int64)
    for gi, g in enumerate(groups):
        label[g.rows] = gi
    cuts = np.flatnonzero(np.diff(label)) + 1
    bounds = [0, *cuts.tolist(), int(lengths.size)]
    raw = buf.tobytes() if (label < 0).any() else b""
    for a, b in itertools.pairwise(bounds):
        gi = int(label[a])
        if gi >= 0:
            g = groups[gi]
            pos = int(np.searchsorted(g.rows, a))
            o0, l0 = int(offsets[a]), int(lengths[a])

            def first(o0: int = o0, l0: int = l0) -> Any:
                return p.dec(buf[o0 : o0 + l0].tobytes())

            piece = Piece(times[a:b], group=_slice_group(g, pos, pos + (b - a)), first=first)
        else:
            msgs = []
            keep = []
            for r in range(a, b):
                o = int(offsets[r])
                t = int(times[r])
                m = recording.decode(p.si, int(chans[r]), t, raw[o : o + int(lengths[r])])
                if m is not _failed():
                    msgs.append(Message(p.topic, p.msgtype, t, m))
                    keep.append(t)
            if not msgs:
                continue
            piece = Piece(np.asarray(keep, dtype=np.int64), messages=msgs)
        if not sink(p.topic, piece):
            p.unsorted = True
            return


def _failed() -> object:
    from dsec_replay.io.readers import _FAILED

    return _FAILED

"""The collectors of :func:`dsec_replay.io.streams.extract_streams`: per role, the values of
one topic's messages (rosbags objects via :meth:`add`, bulk-decoded groups via :meth:`add_group`)
gathered as blocks and built into a :class:`Stream` once (:meth:`finish`). Split from
streams.py (size); the columns each role gives are listed there.

This module holds what every collector shares: :class:`Stream` (what :meth:`finish` builds), the
numeric helpers and the base :class:`_Collector`. The role collectors built on it are in
:mod:`dsec_replay.io.field_collectors` (fixed fields, points, flattened controller state) and
:mod:`dsec_replay.io.joint_collectors` (joint states); TF topics in
:mod:`dsec_replay.io.tf_collector`; the role -> collector choice is
:func:`dsec_replay.io.streams._make_collector`.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from array import array
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, is_dataclass
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from dsec_replay.io.fastdecode import Group
from dsec_replay.io.recording import Message
from dsec_replay.io.timebase import (
    TimeChoice,
    choose_times,
    clock_outliers,
    header_stamp_ns,
)

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


@dataclass
class Stream:
    """One role's samples.

    Attributes:
        name: stream name (the role, or ``humans.<part>`` / ``humans.<part>.b``).
        topic: source topic.
        msgtype: its message type.
        times_ns: (N,) sorted unique sample times (ns) in the time base ``time.used``.
        columns: column -> (N,) float64 values.
        methods: column -> ``"linear"`` | ``"hold"`` for alignment (default linear).
        quaternions: groups of 4 columns (x, y, z, w) slerped together.
        yaw_from: yaw column -> the quaternion group it is computed from (after slerp).
        internal: columns used for alignment only (not copied into the run table).
        time: the time base used and the header-vs-log skew.
        frame_ids: (N,) ``header.frame_id`` per sample (None for unstamped types).
        labels: string fields of the first message (e.g. a controller's pair names).
        notes: one-line remarks (duplicates dropped, missing joints...).
        bad_values: (messages, first_ns, last_ns) of the kept messages whose recorded values
            are NaN/inf (None: none); the run table reports them as lost data.
    """

    name: str
    topic: str | None
    msgtype: str | None
    times_ns: IntArray
    columns: dict[str, FloatArray]
    methods: dict[str, str] = field(default_factory=dict)
    quaternions: tuple[tuple[str, str, str, str], ...] = ()
    yaw_from: dict[str, tuple[str, str, str, str]] = field(default_factory=dict)
    internal: tuple[str, ...] = ()
    time: TimeChoice | None = None
    frame_ids: list[str] | None = None
    labels: dict[str, list[str]] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    bad_values: tuple[int, int, int] | None = None

    @property
    def frame(self) -> pd.DataFrame:
        """The public columns as a DataFrame with an int64 ``time_ns`` index."""
        cols = {k: v for k, v in self.columns.items() if k not in self.internal}
        index = pd.Index(self.times_ns, dtype="int64", name="time_ns")
        return pd.DataFrame(cols, index=index)

    def __len__(self) -> int:
        return int(self.times_ns.size)


# ----------------------------------------------------------------------------- helpers


def _num(x: Any) -> float:
    try:
        return float(x)
    except (TypeError, ValueError):
        return math.nan


def _field_names(obj: Any) -> list[str]:
    if is_dataclass(obj):
        return [f for f in obj.__dataclass_fields__ if not f.startswith("_")]
    slots = getattr(type(obj), "__slots__", None)
    if slots:
        return [s for s in slots if not s.startswith("_")]
    try:
        return [k for k in vars(obj) if not k.startswith("_")]
    except TypeError:
        return []


def _is_number(x: Any) -> bool:
    return isinstance(x, (bool, int, float, np.integer, np.floating, np.bool_))


def _is_numeric_seq(x: Any) -> bool:
    if isinstance(x, np.ndarray):
        return x.dtype.kind in "biuf" and x.ndim == 1
    if isinstance(x, (list, tuple)) and not isinstance(x, str):
        return all(_is_number(v) for v in x) and len(x) > 0
    return False


def _is_string_seq(x: Any) -> bool:
    return isinstance(x, (list, tuple)) and len(x) > 0 and all(isinstance(v, str) for v in x)


def _floats(x: Any) -> NDArray[np.float64]:
    """A numeric sequence as a 1-D float array; a non-numeric one (strings...) as empty."""
    try:
        return np.asarray(x, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        return np.zeros(0)


def _no_inf(cols: dict[str, FloatArray]) -> None:
    """inf values become NaN (missing): no inf reaches the run table."""
    for k, v in cols.items():
        a = np.asarray(v, dtype=np.float64)
        if np.isinf(a).any():
            cols[k] = np.where(np.isinf(a), np.nan, a)


def _row_not_finite(rows: Sequence[Any]) -> NDArray[np.bool_]:
    """(N,) True where a message's recorded values hold a NaN/inf (rows: tuples or arrays)."""
    out = np.zeros(len(rows), dtype=bool)
    for i, r in enumerate(rows):
        a = np.asarray(r, dtype=np.float64)
        out[i] = a.size > 0 and not np.isfinite(a).all()
    return out


def _in_order(idx: NDArray[np.intp], n: int) -> bool:
    """``idx`` is ``arange(n)``: every row, in order."""
    return idx.size == n and (n == 0 or (idx[0] == 0 and (n < 2 or bool((np.diff(idx) == 1).all()))))


def _take(values: Any, idx: NDArray[np.intp]) -> FloatArray:
    """``values[idx]`` as a new float64 array (a plain copy when ``idx`` keeps every row in order)."""
    v = np.asarray(values, dtype=np.float64)
    return v.copy() if _in_order(idx, v.shape[0]) else v[idx]


def _sorted_unique(times: IntArray) -> tuple[NDArray[np.intp], int, bool]:
    """Index that sorts ``times`` (stable) and keeps the last of equal times.

    Returns (index, dropped duplicates, was already sorted).
    """
    t = np.asarray(times, dtype=np.int64)
    was_sorted = bool(t.size < 2 or np.all(np.diff(t) >= 0))
    order = np.argsort(t, kind="stable")
    ts = t[order]
    keep = np.ones(ts.size, dtype=bool)
    if ts.size > 1:
        keep[:-1] = ts[1:] != ts[:-1]
    return order[keep], int((~keep).sum()), was_sorted


# ----------------------------------------------------------------------------- collectors


class _Collector(ABC):
    """Gathers per-message values of one topic; builds arrays once in :meth:`finish`.

    A collector defines :meth:`take` (one message's values) and :meth:`columns` (the arrays)."""

    #: Has an :meth:`add_group` (bulk-decoded messages); the others read message by message.
    bulk = False

    def __init__(self, name: str, topic: str, msgtype: str) -> None:
        self.name = name
        self.topic = topic
        self.msgtype = msgtype
        # int64 arrays (not lists of ints): bulk groups extend them without a Python int each
        self.log = array("q")
        self.hdr = array("q")
        self.has_header = True
        self.frame_ids: list[str] = []

    def add(self, m: Message) -> None:
        self._stamp(m.log_time_ns, m.msg)
        self.take(m.msg)

    def _stamp(self, log_time_ns: int, holder: Any) -> None:
        """One sample's log time, header stamp and frame id (``holder``: what carries the header)."""
        self.log.append(log_time_ns)
        stamp = header_stamp_ns(holder)
        if stamp is None:
            self.has_header = False
        else:
            self.hdr.append(stamp)
            self.frame_ids.append(str(getattr(holder.header, "frame_id", "")).lstrip("/"))

    @abstractmethod
    def take(self, msg: Any) -> None:
        """Keep the values of one message (its time is recorded by :meth:`add`)."""

    def add_group(self, log_ns: IntArray, g: Group, first: Callable[[], Any]) -> bool:
        """Messages decoded in bulk (:mod:`dsec_replay.io.bulk`): False when this collector
        cannot take them (the topic is then read message by message). ``first`` decodes the
        group's first message with rosbags."""
        return False

    def _add_header(self, log_ns: IntArray, g: Group) -> None:
        """:meth:`add`'s log time / header stamp / frame id bookkeeping for a group."""
        self.log.frombytes(np.ascontiguousarray(log_ns, dtype=np.int64).tobytes())
        sec, nsec = g.num.get("header.stamp.sec"), g.num.get("header.stamp.nanosec")
        if sec is None or nsec is None:
            self.has_header = False
            return
        self.hdr.frombytes((sec.astype(np.int64) * 1_000_000_000 + nsec.astype(np.int64)).tobytes())
        frames = g.text.get("header.frame_id") or [""] * len(log_ns)
        first = frames[0] if frames else ""
        if frames.count(first) == len(frames):
            self.frame_ids.extend([first.lstrip("/")] * len(frames))
        else:
            self.frame_ids.extend(f.lstrip("/") for f in frames)

    @abstractmethod
    def columns(self) -> dict[str, FloatArray]:
        """The collected values as named arrays (one entry per sample)."""

    def not_finite(self) -> NDArray[np.bool_]:
        """(messages,) True where the recorded values hold a NaN/inf (not a value filled in)."""
        return np.zeros(len(self.log), dtype=bool)

    def finish(self, time_base: str) -> Stream:
        log = np.asarray(self.log, dtype=np.int64)
        hdr = np.asarray(self.hdr, dtype=np.int64) if self.has_header and len(self.hdr) == len(self.log) else None
        times, choice = choose_times(self.topic, log, hdr, time_base)
        cols = self.columns()
        _no_inf(cols)
        notes: list[str] = []
        bad, clock_note = clock_outliers(self.topic, log, times, choice.used)
        if clock_note is not None:
            notes.append(clock_note)
            times = np.where(bad, -1, times)  # sorted first, then cut below
        idx, dropped, was_sorted = _sorted_unique(times)
        if clock_note is not None:
            idx = idx[times[idx] >= 0]
        if dropped:
            notes.append(f"{self.topic}: {dropped} messages with a repeated {choice.used} time dropped (last kept)")
        if not was_sorted:
            notes.append(f"{self.topic}: {choice.used} times are not in log order; sorted")
        stream = Stream(
            name=self.name,
            topic=self.topic,
            msgtype=self.msgtype,
            times_ns=times[idx],
            columns={k: _take(v, idx) for k, v in cols.items()},
            time=choice,
            frame_ids=(list(self.frame_ids) if _in_order(idx, len(self.frame_ids))
                       else [self.frame_ids[i] for i in idx]) if hdr is not None else None,
            notes=notes,
        )
        # A recorded NaN/inf used to reach the run table silently (issue 12 corpus): say so, and
        # carry the span so the audit counts it as lost data.
        nf = self.not_finite()
        if len(nf) == len(times) and nf[idx].any():
            kept = stream.times_ns[nf[idx]]
            stream.bad_values = (int(kept.size), int(kept.min()), int(kept.max()))
            notes.append(f"{self.topic}: {kept.size} of {idx.size} messages hold NaN/inf or lack values (missing there)")
        self.decorate(stream)
        return stream

    def decorate(self, stream: Stream) -> None:  # noqa: B027  # an optional hook: no decoration by default
        """Set interpolation methods, quaternion groups... (per type)."""

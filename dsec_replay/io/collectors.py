"""The collectors of :func:`dsec_replay.io.streams.extract_streams`: per role, the values of
one topic's messages (rosbags objects via :meth:`add`, bulk-decoded groups via :meth:`add_group`)
gathered as blocks and built into a :class:`Stream` once (:meth:`finish`). Split from
streams.py (size); the columns each role gives are listed there.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from array import array
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, is_dataclass
from operator import attrgetter
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from dsec_replay.errors import InputError
from dsec_replay.io.align import normalize_quaternions, quat_to_yaw
from dsec_replay.io.colblocks import Rows, map_joint_blocks, runs
from dsec_replay.io.fastdecode import Group
from dsec_replay.io.profile import (
    JOINT_TRAJECTORY_STATE,
    normalize_msgtype,
)
from dsec_replay.io.recording import Message
from dsec_replay.io.roles import RoleMatch
from dsec_replay.io.tf import TfBuffer
from dsec_replay.io.timebase import (
    TimeChoice,
    choose_times,
    clock_outliers,
    header_stamp_ns,
    time_to_ns,
)

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

WRENCH_COLUMNS = ("wrench_fx_n", "wrench_fy_n", "wrench_fz_n", "wrench_tx_nm", "wrench_ty_nm", "wrench_tz_nm")
ODOM_COLUMNS = ("base_x", "base_y", "base_yaw", "v_base_x", "v_base_y", "v_base_yaw")
CMD_COLUMNS = ("cmd_vx_mps", "cmd_vy_mps", "cmd_wz_radps")
BASE_QUAT = ("_base_qx", "_base_qy", "_base_qz", "_base_qw")
IMU_QUAT = ("imu_qx", "imu_qy", "imu_qz", "imu_qw")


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


class _Fields(_Collector):
    """Fixed numeric fields read with dotted attribute paths."""

    bulk = True

    def __init__(self, name: str, topic: str, msgtype: str, spec: Sequence[tuple[str, str]]) -> None:
        super().__init__(name, topic, msgtype)
        self.names = [c for c, _ in spec]
        self.paths = [p for _, p in spec]
        self.get: Callable[[Any], Any] = attrgetter(*self.paths)
        self.rows: list[tuple[Any, ...]] = []
        self.blocks: list[FloatArray] = []

    def take(self, msg: Any) -> None:
        vals = self.get(msg)
        self.rows.append(vals if isinstance(vals, tuple) else (vals,))

    def _pending(self) -> None:
        if self.rows:
            self.blocks.append(np.asarray(self.rows, dtype=np.float64).reshape(len(self.rows), len(self.names)))
            self.rows = []

    def add_group(self, log_ns: IntArray, g: Group, first: Callable[[], Any]) -> bool:
        vals = [g.num.get(p) for p in self.paths]
        if any(v is None or v.ndim != 1 for v in vals):
            return False
        self._add_header(log_ns, g)
        self._pending()
        self.blocks.append(np.stack([np.asarray(v, dtype=np.float64) for v in vals], axis=1))  # type: ignore[union-attr]
        return True

    def _matrix(self) -> FloatArray:
        self._pending()
        if not self.blocks:
            return np.zeros((0, len(self.names)))
        if len(self.blocks) > 1:
            self.blocks = [np.concatenate(self.blocks)]
        return self.blocks[0]

    def columns(self) -> dict[str, FloatArray]:
        arr = self._matrix()
        return {c: arr[:, k] for k, c in enumerate(self.names)}

    def not_finite(self) -> NDArray[np.bool_]:
        arr = self._matrix()
        return np.asarray(~np.isfinite(arr).all(axis=1), dtype=bool)


class _Wrench(_Fields):
    """WrenchStamped / Wrench, or a custom message through ``fields`` (FORCE,TORQUE Vector3
    fields or six scalar paths)."""

    def __init__(self, name: str, topic: str, msgtype: str, fields: Sequence[str] = ()) -> None:
        if len(fields) == 2:
            paths = [f"{fields[0]}.{a}" for a in "xyz"] + [f"{fields[1]}.{a}" for a in "xyz"]
        elif len(fields) == 6:
            paths = list(fields)
        else:
            pre = "wrench." if normalize_msgtype(msgtype) == "geometry_msgs/msg/WrenchStamped" else ""
            paths = [f"{pre}force.{a}" for a in "xyz"] + [f"{pre}torque.{a}" for a in "xyz"]
        super().__init__(name, topic, msgtype, list(zip(WRENCH_COLUMNS, paths, strict=True)))

    def take(self, msg: Any) -> None:
        try:
            super().take(msg)
        except AttributeError as err:
            msg_ = f"role wrench: topic {self.topic} ({self.msgtype}) has no field {err.name or err}"
            raise InputError(msg_) from err


class _Cmd(_Fields):
    def __init__(self, name: str, topic: str, msgtype: str) -> None:
        pre = "twist." if normalize_msgtype(msgtype) == "geometry_msgs/msg/TwistStamped" else ""
        paths = [f"{pre}linear.x", f"{pre}linear.y", f"{pre}angular.z"]
        super().__init__(name, topic, msgtype, list(zip(CMD_COLUMNS, paths, strict=True)))

    def decorate(self, stream: Stream) -> None:
        stream.methods = {c: "hold" for c in CMD_COLUMNS}


class _Odom(_Fields):
    def __init__(self, name: str, topic: str, msgtype: str) -> None:
        spec = [
            ("base_x", "pose.pose.position.x"),
            ("base_y", "pose.pose.position.y"),
            ("_base_qx", "pose.pose.orientation.x"),
            ("_base_qy", "pose.pose.orientation.y"),
            ("_base_qz", "pose.pose.orientation.z"),
            ("_base_qw", "pose.pose.orientation.w"),
            ("v_base_x", "twist.twist.linear.x"),
            ("v_base_y", "twist.twist.linear.y"),
            ("v_base_yaw", "twist.twist.angular.z"),
        ]
        super().__init__(name, topic, msgtype, spec)

    def columns(self) -> dict[str, FloatArray]:
        cols = super().columns()
        q = normalize_quaternions(np.stack([cols[c] for c in BASE_QUAT], axis=-1))
        for k, c in enumerate(BASE_QUAT):
            cols[c] = q[:, k]
        yaw = quat_to_yaw(q)
        out = {c: cols[c] for c in ("base_x", "base_y")}
        out["base_yaw"] = yaw
        out.update({c: cols[c] for c in ("v_base_x", "v_base_y", "v_base_yaw", *BASE_QUAT)})
        return out

    def decorate(self, stream: Stream) -> None:
        stream.quaternions = (BASE_QUAT,)
        stream.yaw_from = {"base_yaw": BASE_QUAT}
        stream.internal = BASE_QUAT
        bad = int(np.isnan(stream.columns["_base_qw"]).sum())
        if bad:
            stream.notes.append(f"{self.topic}: {bad} odometry orientations of zero norm (NaN)")


class _Imu(_Fields):
    def __init__(self, name: str, topic: str, msgtype: str) -> None:
        spec = [
            ("imu_qx", "orientation.x"),
            ("imu_qy", "orientation.y"),
            ("imu_qz", "orientation.z"),
            ("imu_qw", "orientation.w"),
            ("imu_wx_radps", "angular_velocity.x"),
            ("imu_wy_radps", "angular_velocity.y"),
            ("imu_wz_radps", "angular_velocity.z"),
            ("imu_ax_mps2", "linear_acceleration.x"),
            ("imu_ay_mps2", "linear_acceleration.y"),
            ("imu_az_mps2", "linear_acceleration.z"),
        ]
        super().__init__(name, topic, msgtype, spec)

    def columns(self) -> dict[str, FloatArray]:
        cols = super().columns()
        q = normalize_quaternions(np.stack([cols[c] for c in IMU_QUAT], axis=-1))
        for k, c in enumerate(IMU_QUAT):
            cols[c] = q[:, k]
        return cols

    def decorate(self, stream: Stream) -> None:
        stream.quaternions = (IMU_QUAT,)
        bad = int(np.isnan(stream.columns["imu_qw"]).sum())
        if bad:
            stream.notes.append(f"{self.topic}: {bad} IMU orientations of zero norm (no orientation estimate): NaN")


_POINT_PATHS = {
    "geometry_msgs/msg/PoseStamped": "pose.position",
    "geometry_msgs/msg/PointStamped": "point",
    "geometry_msgs/msg/PoseWithCovarianceStamped": "pose.pose.position",
    "geometry_msgs/msg/TransformStamped": "transform.translation",
}


class _Point(_Fields):
    def __init__(self, name: str, topic: str, msgtype: str, prefix: str) -> None:
        base = _POINT_PATHS[normalize_msgtype(msgtype)]
        spec = [(f"{prefix}_{a}", f"{base}.{a}") for a in "xyz"]
        super().__init__(name, topic, msgtype, spec)


class _IndexedPoint(_Collector):
    """One element of a PoseArray (``poses[index]``) or MarkerArray (marker ``id == index``).

    A message without that element gives no sample (so the alignment flags the hole); the
    count is reported. A MarkerArray has no header of its own: the marker's header is used.
    """

    def __init__(self, name: str, topic: str, msgtype: str, prefix: str, index: int, ns: str | None = None) -> None:
        super().__init__(name, topic, msgtype)
        self.prefix = prefix
        self.index = index
        self.ns = ns
        self.rows: list[tuple[float, float, float]] = []
        self.skipped = 0
        self._xyz = attrgetter("position.x", "position.y", "position.z")

    def add(self, m: Message) -> None:
        if self.msgtype == "geometry_msgs/msg/PoseArray":
            poses = m.msg.poses
            holder = m.msg
            element = poses[self.index] if self.index < len(poses) else None
        else:
            element = next(
                (
                    mk
                    for mk in m.msg.markers
                    if int(mk.id) == self.index and (self.ns is None or str(mk.ns) == self.ns)
                ),
                None,
            )
            holder = element
            element = getattr(element, "pose", None)
        if element is None or holder is None:
            self.skipped += 1
            return
        self._stamp(m.log_time_ns, holder)
        self.take(element)

    def take(self, msg: Any) -> None:
        """``msg``: the selected pose (``add`` finds it in the array)."""
        self.rows.append(self._xyz(msg))

    def columns(self) -> dict[str, FloatArray]:
        arr = np.asarray(self.rows, dtype=np.float64).reshape(len(self.rows), 3)
        return {f"{self.prefix}_{a}": arr[:, k] for k, a in enumerate("xyz")}

    def not_finite(self) -> NDArray[np.bool_]:
        return _row_not_finite(self.rows)

    def finish(self, time_base: str) -> Stream:
        stream = super().finish(time_base)
        if self.skipped:
            what = "poses" if self.msgtype.endswith("PoseArray") else "markers with id"
            ns = f" in namespace {self.ns!r}" if self.ns is not None else ""
            stream.notes.append(f"{self.topic}: {self.skipped} messages without {what} {self.index}{ns} (no sample)")
        return stream


class _JointStates(_Collector):
    bulk = True

    def __init__(self, name: str, topic: str, msgtype: str, joint_names: Sequence[str] | None) -> None:
        super().__init__(name, topic, msgtype)
        self.joint_names = list(joint_names) if joint_names is not None else None
        self.names: list[tuple[str, ...]] = []
        self.pos = Rows()
        self.vel = Rows()
        self.eff = Rows()
        self.missing: tuple[str, ...] = ()
        self.extra: tuple[str, ...] = ()

    def take(self, msg: Any) -> None:
        self.names.append(tuple(msg.name))
        self.pos.append(msg.position)
        self.vel.append(msg.velocity)
        self.eff.append(msg.effort)

    def add_group(self, log_ns: IntArray, g: Group, first: Callable[[], Any]) -> bool:
        if type(self) is not _JointStates or "name" not in g.texts:
            return False
        vals = [g.num.get(p) for p in ("position", "velocity", "effort")]
        if any(v is None or v.ndim != 2 for v in vals):
            return False
        self._add_header(log_ns, g)
        self.names.extend(g.texts["name"])
        for rows, v in zip((self.pos, self.vel, self.eff), vals, strict=True):
            rows.extend_block(v)  # type: ignore[arg-type]
        return True

    def columns(self) -> dict[str, FloatArray]:
        if self.joint_names is None:
            order: dict[str, None] = {}
            for key, _n in runs(self.names):
                order.update(dict.fromkeys(key))
            targets = list(order)
        else:
            targets = self.joint_names
        out: dict[str, FloatArray] = {}
        for prefix, values in (("q", self.pos), ("v", self.vel), ("tau", self.eff)):
            mapped = map_joint_blocks(self.names, values, targets)
            for j, n in enumerate(targets):
                out[f"{prefix}_{n}"] = mapped.values[:, j]
            if prefix == "q":
                self.missing, self.extra = mapped.missing, mapped.extra
        return out

    def not_finite(self) -> NDArray[np.bool_]:
        """Also messages without positions or without a joint the usual messages have (a damaged
        name): their rows are NaN (issue 12 corpus)."""
        bad = self.pos.not_finite() | self.vel.not_finite() | self.eff.not_finite()
        bad |= self.pos.sizes() == 0
        if self.names:
            counted: Counter[tuple[str, ...]] = Counter()
            spans = runs(self.names)
            for key, n in spans:
                counted[key] += n  # = Counter(self.names), same first-seen order for ties
            usual = set(counted.most_common(1)[0][0])
            odd = {k: not usual <= set(k) for k in counted}
            bad |= np.repeat([odd[k] for k, _n in spans], [n for _k, n in spans]).astype(bool)
        return bad

    def finish(self, time_base: str) -> Stream:
        stream = super().finish(time_base)
        if self.missing:
            stream.notes.append(f"{self.topic}: model joints never published: {', '.join(self.missing)}")
        if self.extra:
            stream.notes.append(f"{self.topic}: joints not in the model (ignored): {', '.join(self.extra)}")
        for what, values in (("position", self.pos), ("velocity", self.vel), ("effort", self.eff)):
            empty = int((values.sizes() == 0).sum())
            if empty:
                stream.notes.append(f"{self.topic}: {empty} of {len(values)} messages have no {what} (NaN)")
        return stream


class _TrajectoryState(_JointStates):
    """``control_msgs/JointTrajectoryControllerState``: one trajectory point (``feedback``, ROS 2;
    ``actual``, ROS 1; or the point named in ``fields``) with ``joint_names``."""

    bulk = False

    def __init__(
        self, name: str, topic: str, msgtype: str, joint_names: Sequence[str] | None, point: str | None
    ) -> None:
        super().__init__(name, topic, msgtype, joint_names)
        self.point = point

    def take(self, msg: Any) -> None:
        if self.point is None:
            fb = getattr(msg, "feedback", None)
            self.point = "feedback" if fb is not None and len(fb.positions) else "actual"
        pt = getattr(msg, self.point, None)
        if pt is None:
            err = f"role joint_states: topic {self.topic} ({self.msgtype}) has no point {self.point!r}"
            raise InputError(err)
        self.names.append(tuple(msg.joint_names))
        self.pos.append(pt.positions)
        self.vel.append(pt.velocities)
        self.eff.append(pt.effort)


_NAME_FIELDS = ("joint_names", "names", "name")


class _FieldJoints(_JointStates):
    """A custom message's float arrays (position, velocity, effort fields) as joint states.

    Joint names: the role's ``names`` (profile / ``--map joint_states.names=``), else a
    string-array field ``joint_names`` / ``names`` / ``name`` of the message.
    """

    bulk = False

    def __init__(
        self,
        name: str,
        topic: str,
        msgtype: str,
        joint_names: Sequence[str] | None,
        fields: Sequence[str],
        names: Sequence[str],
    ) -> None:
        super().__init__(name, topic, msgtype, joint_names)
        padded = [*fields, "", "", ""][:3]
        self.getters: list[Callable[[Any], Any] | None] = [attrgetter(f) if f else None for f in padded]
        self.fields = tuple(fields)
        self.given = tuple(names)
        self.name_field: str | None = None

    def take(self, msg: Any) -> None:
        if not self.given and self.name_field is None:
            self.name_field = next(
                (f for f in _NAME_FIELDS if _is_string_seq(getattr(msg, f, None))), ""
            )
            if not self.name_field:
                err = (
                    f"role joint_states: {self.topic}:{','.join(self.fields)} needs joint names: give them with "
                    "--map joint_states.names=J1,J2,... or names = [...] under [roles.joint_states]"
                )
                raise InputError(err)
        names = self.given or tuple(getattr(msg, self.name_field or "name"))
        vals: list[Any] = []
        for g in self.getters:
            if g is None:
                vals.append(np.zeros(0))
                continue
            try:
                arr = _floats(g(msg))
            except AttributeError as e:
                err = f"role joint_states: topic {self.topic} ({self.msgtype}) has no field {e.name or e}"
                raise InputError(err) from e
            if arr.size and arr.size != len(names):
                err = (
                    f"role joint_states: {self.topic}: a field holds {arr.size} values for "
                    f"{len(names)} joint names ({', '.join(names)})"
                )
                raise InputError(err)
            vals.append(arr)
        self.names.append(tuple(names))
        self.pos.append(vals[0])
        self.vel.append(vals[1])
        self.eff.append(vals[2])


class _Flatten(_Collector):
    """A custom message (controller state): numeric fields flattened to columns."""

    bulk = True

    def __init__(self, name: str, topic: str, msgtype: str, prefix: str = "ctrl") -> None:
        super().__init__(name, topic, msgtype)
        self.prefix = prefix
        self.scalars: list[str] | None = None
        self.arrays: list[str] = []
        self.scalar_rows = Rows()
        self.array_rows: list[Rows] = []
        self.labels: dict[str, list[str]] = {}
        self._get_scalars: Callable[[Any], Any] | None = None
        self._get_arrays: list[Callable[[Any], Any]] = []
        self.skipped: list[str] = []

    def _plan(self, obj: Any, path: str) -> None:
        assert self.scalars is not None
        for fname in _field_names(obj):
            if not path and fname == "header":
                continue
            val = getattr(obj, fname)
            p = f"{path}.{fname}" if path else fname
            if _is_number(val):
                self.scalars.append(p)
            elif _is_numeric_seq(val) or (isinstance(val, (list, tuple, np.ndarray)) and len(val) == 0):
                self.arrays.append(p)
            elif _is_string_seq(val):
                self.labels[p.replace(".", "_")] = list(val)
            elif isinstance(val, str):
                self.labels[p.replace(".", "_")] = [val]
            elif _field_names(val) and time_to_ns(val) is None:
                self._plan(val, p)
            elif time_to_ns(val) is not None:
                self.scalars.append(p)  # a time field: stored as ns (float64)
            else:
                self.skipped.append(p)

    def _start(self, msg: Any) -> None:
        self.scalars = []
        self._plan(msg, "")
        self._get_scalars = attrgetter(*self.scalars) if self.scalars else None
        self._get_arrays = [attrgetter(p) for p in self.arrays]
        self.array_rows = [Rows() for _ in self.arrays]

    def take(self, msg: Any) -> None:
        if self.scalars is None:
            self._start(msg)
        if self._get_scalars is not None:
            vals = self._get_scalars(msg)
            row = vals if isinstance(vals, tuple) else (vals,)
            self.scalar_rows.append([_num(v) if _is_number(v) else float(time_to_ns(v) or math.nan) for v in row])
        for rows, g in zip(self.array_rows, self._get_arrays, strict=True):
            rows.append(_floats(g(msg)))

    def add_group(self, log_ns: IntArray, g: Group, first: Callable[[], Any]) -> bool:
        if self.scalars is None:
            self._start(first())
        n = len(log_ns)
        cols: list[FloatArray] = []
        for p in self.scalars or []:
            v = g.num.get(p)
            if v is not None and v.ndim == 1:
                cols.append(np.asarray(v, dtype=np.float64))
                continue
            sec, nsec = g.num.get(f"{p}.sec"), g.num.get(f"{p}.nanosec")
            if sec is None or nsec is None or sec.ndim != 1:
                return False
            ns = sec.astype(np.int64) * 1_000_000_000 + nsec.astype(np.int64)
            cols.append(np.where(ns == 0, math.nan, ns.astype(np.float64)))  # take(): `or nan`
        arrays: list[FloatArray] = []
        for p in self.arrays:
            v = g.num.get(p)
            if v is not None and v.ndim == 2:
                arrays.append(np.asarray(v, dtype=np.float64))
            elif p in g.texts and g.seqlen.get(p) == 0:
                arrays.append(np.zeros((n, 0)))
            else:
                return False
        self._add_header(log_ns, g)
        if cols:
            self.scalar_rows.extend_block(np.stack(cols, axis=1))
        for rows, a in zip(self.array_rows, arrays, strict=True):
            rows.extend_block(a)
        return True

    def columns(self) -> dict[str, FloatArray]:
        out: dict[str, FloatArray] = {}
        if self.scalars:
            mat = self.scalar_rows.matrix(len(self.scalars))
            for k, p in enumerate(self.scalars):
                out[f"{self.prefix}_{p.replace('.', '_')}"] = mat[:, k]
        for p, rows in zip(self.arrays, self.array_rows, strict=True):
            mat = rows.matrix()
            for j in range(mat.shape[1]):
                out[f"{self.prefix}_{p.replace('.', '_')}_{j}"] = mat[:, j]
        return out

    def decorate(self, stream: Stream) -> None:
        stream.labels = dict(self.labels)
        if self.skipped:
            stream.notes.append(
                f"{self.topic}: fields not flattened (not numeric): {', '.join(self.skipped)}"
            )


class _Tf:
    """TFMessage topics into a TfBuffer, with per-transform time choice and skew."""

    def __init__(self, topic: str, static: bool) -> None:
        self.topic = topic
        self.static = static
        # int64 arrays (not lists of ints): bulk groups extend them without a Python int each
        self.log = array("q")
        self.hdr = array("q")
        self.items: list[tuple[str, str, tuple[float, float, float], tuple[float, float, float, float]]] = []
        self._tr = attrgetter("translation.x", "translation.y", "translation.z")
        self._rot = attrgetter("rotation.x", "rotation.y", "rotation.z", "rotation.w")

    def add(self, m: Message) -> None:
        for ts in m.msg.transforms:
            self.log.append(m.log_time_ns)
            stamp = time_to_ns(ts.header.stamp)
            self.hdr.append(-1 if stamp is None else stamp)
            self.items.append(
                (str(ts.header.frame_id), str(ts.child_frame_id), self._tr(ts.transform), self._rot(ts.transform))
            )

    def add_group(self, log_ns: IntArray, g: Group, first: Callable[[], Any]) -> bool:
        k = g.seqlen.get("transforms")
        if k is None:
            return False
        per: list[list[Any]] = []
        hdr: list[IntArray] = []
        for j in range(k):
            pre = f"transforms[{j}]."
            try:
                sec, nsec = g.num[f"{pre}header.stamp.sec"], g.num[f"{pre}header.stamp.nanosec"]
                tr = [g.num[f"{pre}transform.translation.{a}"].tolist() for a in "xyz"]
                rot = [g.num[f"{pre}transform.rotation.{a}"].tolist() for a in "xyzw"]
                parent, child = g.text[f"{pre}header.frame_id"], g.text[f"{pre}child_frame_id"]
            except KeyError:
                return False
            hdr.append(sec.astype(np.int64) * 1_000_000_000 + nsec.astype(np.int64))
            per.append(list(zip(parent, child, zip(*tr, strict=True), zip(*rot, strict=True), strict=True)))
        if k == 0:
            return True
        self.log.frombytes(np.repeat(np.asarray(log_ns, dtype=np.int64), k).tobytes())
        self.hdr.frombytes(np.ascontiguousarray(np.stack(hdr, axis=1).reshape(-1), dtype=np.int64).tobytes())
        self.items.extend(per[0] if k == 1 else [it for msg in zip(*per, strict=True) for it in msg])
        return True

    def finish(self, time_base: str, buffer: TfBuffer) -> TimeChoice:
        log = np.asarray(self.log, dtype=np.int64)
        hdr = np.asarray(self.hdr, dtype=np.int64)
        times, choice = choose_times(self.topic, log, hdr, time_base)
        bad = np.zeros(times.size, dtype=bool)
        if not self.static:
            bad, clock_note = clock_outliers(self.topic, log, times, choice.used)
            if clock_note is not None:
                buffer.warnings.append(clock_note)
        for t, b, (parent, child, tr, rot) in zip(times.tolist(), bad.tolist(), self.items, strict=True):
            if not b:
                buffer.add(parent, child, t, tr, rot, static=self.static)
        return choice


# ----------------------------------------------------------------------------- factory



def _make_collector(
    name: str, match: RoleMatch, joint_names: Sequence[str] | None, index: int | None = None
) -> _Collector | None:
    assert match.topic is not None and match.msgtype is not None
    mt = normalize_msgtype(match.msgtype)
    topic = match.topic
    if name == "joint_states" and mt == JOINT_TRAJECTORY_STATE:
        return _TrajectoryState(name, topic, mt, joint_names, match.fields[0] if match.fields else None)
    if name == "joint_states" and match.fields:
        return _FieldJoints(name, topic, mt, joint_names, match.fields, match.names)
    if name == "joint_states" and mt == "sensor_msgs/msg/JointState":
        return _JointStates(name, topic, mt, joint_names)
    if name == "wrench" and (match.fields or mt in ("geometry_msgs/msg/WrenchStamped", "geometry_msgs/msg/Wrench")):
        return _Wrench(name, topic, mt, match.fields)
    if name == "odometry" and mt == "nav_msgs/msg/Odometry":
        return _Odom(name, topic, mt)
    if name == "base_cmd" and mt in ("geometry_msgs/msg/Twist", "geometry_msgs/msg/TwistStamped"):
        return _Cmd(name, topic, mt)
    if name == "imu" and mt == "sensor_msgs/msg/Imu":
        return _Imu(name, topic, mt)
    if name == "controller_state":
        return _Flatten(name, topic, mt)
    if name == "ee_goal" and mt in _POINT_PATHS:
        return _Point(name, topic, mt, "ee_goal")
    if name.startswith("humans."):
        part, _, end = name.removeprefix("humans.").partition(".")
        prefix = f"{part}_b" if end == "b" else part
        if mt in _POINT_PATHS:
            return _Point(name, topic, mt, prefix)
        if mt in ("geometry_msgs/msg/PoseArray", "visualization_msgs/msg/MarkerArray") and index is not None:
            return _IndexedPoint(name, topic, mt, prefix, index, match.ns)
    return None

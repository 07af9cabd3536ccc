"""Field collectors of :func:`dsec_replay.io.streams.extract_streams` (base in
:mod:`dsec_replay.io.collectors`): fixed numeric fields read with dotted paths (wrench, base
command, odometry, IMU, points), one element of a PoseArray / MarkerArray, and a custom message
(controller state) with every numeric field flattened to a column; the column names of the
fixed-field roles.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from operator import attrgetter
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dsec_replay.errors import InputError
from dsec_replay.io.align import normalize_quaternions, quat_to_yaw
from dsec_replay.io.colblocks import Rows
from dsec_replay.io.collectors import (
    FloatArray,
    IntArray,
    Stream,
    _Collector,
    _field_names,
    _floats,
    _is_number,
    _is_numeric_seq,
    _is_string_seq,
    _num,
    _row_not_finite,
)
from dsec_replay.io.fastdecode import Group
from dsec_replay.io.profile import normalize_msgtype
from dsec_replay.io.recording import Message
from dsec_replay.io.timebase import time_to_ns

WRENCH_COLUMNS = ("wrench_fx_n", "wrench_fy_n", "wrench_fz_n", "wrench_tx_nm", "wrench_ty_nm", "wrench_tz_nm")
ODOM_COLUMNS = ("base_x", "base_y", "base_yaw", "v_base_x", "v_base_y", "v_base_yaw")
CMD_COLUMNS = ("cmd_vx_mps", "cmd_vy_mps", "cmd_wz_radps")
BASE_QUAT = ("_base_qx", "_base_qy", "_base_qz", "_base_qw")
IMU_QUAT = ("imu_qx", "imu_qy", "imu_qz", "imu_qw")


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

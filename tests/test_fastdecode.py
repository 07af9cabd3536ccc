"""The bulk wire decoder (dsec_replay.io.fastdecode) against rosbags' deserializers (the
reference): random values, NaN/inf, empty arrays, several layouts in one batch, ROS 1 and CDR."""

from __future__ import annotations

import re
from typing import Any

import numpy as np
import pytest
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from dsec_replay.io.fastdecode import decode_batch, walk
from dsec_replay.sim.recorder_messages import CONTROLLER_STATE_TYPE, controller_state_msg

TYPES = [
    "sensor_msgs/msg/JointState",
    "geometry_msgs/msg/WrenchStamped",
    "nav_msgs/msg/Odometry",
    "sensor_msgs/msg/Imu",
    "tf2_msgs/msg/TFMessage",
    "geometry_msgs/msg/PoseStamped",
    "geometry_msgs/msg/Twist",
    "geometry_msgs/msg/TwistStamped",
    CONTROLLER_STATE_TYPE,
]


def _store(ros: int) -> Any:
    store = get_typestore(Stores.ROS1_NOETIC if ros == 1 else Stores.ROS2_HUMBLE)
    extra: dict[str, Any] = dict(get_types_from_msg(controller_state_msg(), CONTROLLER_STATE_TYPE))
    if "tf2_msgs/msg/TFMessage" not in store.fielddefs:
        extra.update(get_types_from_msg("geometry_msgs/TransformStamped[] transforms\n", "tf2_msgs/msg/TFMessage"))
    store.register(extra)
    return store


_SPECIAL = [np.nan, np.inf, -np.inf, 0.0, -0.0, 1e308, 5e-324]
_INT_RANGE = {"int8": (-128, 127), "uint8": (0, 255), "int16": (-32768, 32767), "uint16": (0, 65535),
              "int32": (-(2**31), 2**31 - 1), "uint32": (0, 2**32 - 1), "int64": (-(2**63), 2**63 - 1),
              "uint64": (0, 2**64 - 1)}  # fmt: skip


def _value(store: Any, desc: tuple[Any, Any], rng: np.random.Generator, layout: int) -> Any:
    kind, detail = desc
    if kind == 2:  # NAME
        return _random(store, detail, rng, layout)
    if kind == 1:  # BASE
        typ = detail[0]
        if typ == "string":
            return "".join(rng.choice(list("abc_/é9"), size=int(rng.integers(0, 4)) + layout))
        if typ == "bool":
            return bool(rng.integers(0, 2))
        if typ in ("float32", "float64"):
            v = float(rng.choice(_SPECIAL)) if rng.random() < 0.2 else float(rng.normal() * 100)
            return float(np.float32(v)) if typ == "float32" else v
        lo, hi = _INT_RANGE.get(typ, (0, 255))
        return int(rng.integers(lo, hi, endpoint=True, dtype=np.int64 if typ != "uint64" else np.uint64))
    sub, count = detail
    n = count if kind == 3 else int(rng.integers(0, 3)) + (layout % 3)
    if sub[0] == 1 and sub[1][0] not in ("string",):
        typ = sub[1][0]
        if typ in ("float32", "float64"):
            vals = rng.normal(size=n) * 10
            vals[rng.random(n) < 0.2] = np.nan
            return vals.astype(np.float32 if typ == "float32" else np.float64)
        lo, hi = _INT_RANGE.get(typ, (0, 1) if typ == "bool" else (0, 255))
        dt = {"bool": np.bool_, "uint8": np.uint8, "int8": np.int8, "char": np.uint8, "byte": np.uint8}.get(typ, np.int64)
        return rng.integers(lo, hi, size=n, endpoint=True).astype(dt)
    return [_value(store, sub, rng, layout) for _ in range(n)]


def _random(store: Any, msgtype: str, rng: np.random.Generator, layout: int) -> Any:
    cls = store.types[msgtype]
    kw = {name: _value(store, desc, rng, layout) for name, desc in store.fielddefs[msgtype][1]}
    return cls(**kw)


def _get(obj: Any, path: str) -> Any:
    for part in re.split(r"\.|(?=\[)", path):
        if not part:
            continue
        obj = obj[int(part[1:-1])] if part.startswith("[") else getattr(obj, part)
    return obj


def _serialize(store: Any, msg: Any, msgtype: str, ros: int) -> bytes:
    return bytes(store.serialize_ros1(msg, msgtype) if ros == 1 else store.serialize_cdr(msg, msgtype))


def _check(store: Any, msgtype: str, datas: list[bytes], ros: int) -> tuple[int, int]:
    lengths = np.array([len(d) for d in datas], dtype=np.int64)
    offsets = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64)
    groups, rest = decode_batch(store, msgtype, b"".join(datas), offsets, lengths, ros == 2)
    covered = np.concatenate([g.rows for g in groups] + [rest])
    assert np.array_equal(np.sort(covered), np.arange(len(datas)))  # every message exactly once
    deser = store.deserialize_ros1 if ros == 1 else store.deserialize_cdr
    for g in groups:
        for k, r in enumerate(g.rows.tolist()):
            ref = deser(datas[r], msgtype)
            for path, arr in g.num.items():
                want = np.asarray(_get(ref, path))
                got = np.asarray(arr[k])
                assert want.shape == got.shape, path
                assert np.array_equal(want.astype(np.float64), got.astype(np.float64), equal_nan=True), path
                if want.dtype.kind == "f":
                    w8 = want.reshape(-1).view(np.uint8)
                    assert np.array_equal(w8, got.astype(want.dtype).reshape(-1).view(np.uint8)), path  # bits
            for path, vals in g.text.items():
                assert vals[k] == _get(ref, path), path
            for path, tvals in g.texts.items():
                assert tvals[k] == tuple(_get(ref, path)), path
            for path, n in g.seqlen.items():
                assert len(_get(ref, path)) == n, path
    return sum(g.rows.size for g in groups), int(rest.size)


@pytest.mark.parametrize("ros", [1, 2])
@pytest.mark.parametrize("msgtype", TYPES)
def test_random_messages_equal_rosbags(msgtype: str, ros: int) -> None:
    store = _store(ros)
    rng = np.random.default_rng(abs(hash((msgtype, ros))) % 2**32)
    # a few layouts interleaved (string lengths and sequence sizes differ between them)
    msgs = [_random(store, msgtype, rng, layout=int(rng.integers(0, 3))) for _ in range(60)]
    datas = [_serialize(store, m, msgtype, ros) for m in msgs]
    fast, rest = _check(store, msgtype, datas, ros)
    assert fast + rest == len(datas)
    assert fast >= len(datas) // 2  # most messages take the fast path


def test_fixed_layout_batch_is_one_group() -> None:
    store = _store(2)
    rng = np.random.default_rng(1)
    T = store.types
    msgs = []
    for i in range(500):
        m = _random(store, "geometry_msgs/msg/WrenchStamped", rng, 0)
        m.header.frame_id = "ft_sensor"
        m.header.stamp = T["builtin_interfaces/msg/Time"](sec=i, nanosec=7 * i)
        msgs.append(m)
    datas = [_serialize(store, m, "geometry_msgs/msg/WrenchStamped", 2) for m in msgs]
    lengths = np.full(len(datas), len(datas[0]), dtype=np.int64)
    groups, rest = decode_batch(store, "geometry_msgs/msg/WrenchStamped", b"".join(datas),
                                np.arange(len(datas)) * lengths[0], lengths, True)  # fmt: skip
    assert len(groups) == 1 and rest.size == 0
    g = groups[0]
    # independent computation: the float64 at its CDR offset (4-byte header; 8-aligned after it)
    # header: sec(4) nanosec(4) len(4) "ft_sensor\0"(10) -> 22, padded to 24 -> force.x at 4 + 24
    fx = np.array([np.frombuffer(d, dtype="<f8", count=1, offset=4 + 24)[0] for d in datas])
    assert np.array_equal(g.num["wrench.force.x"], fx, equal_nan=True)
    assert g.num["header.stamp.sec"].tolist() == list(range(500))
    assert g.text["header.frame_id"] == ["ft_sensor"] * 500


def test_bad_messages_go_to_rosbags() -> None:
    """Big-endian CDR, a truncated message, trailing garbage: left to rosbags (rest)."""
    store = _store(2)
    rng = np.random.default_rng(2)
    mt = "sensor_msgs/msg/JointState"
    good = [_serialize(store, _random(store, mt, rng, 1), mt, 2) for _ in range(5)]
    big = bytearray(good[0])
    big[1] = 0  # big-endian flag: rosbags reads it as BE
    datas = [*good, bytes(big), good[1][:-9], good[2] + b"\x00" * 16]
    lengths = np.array([len(d) for d in datas], dtype=np.int64)
    offsets = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64)
    groups, rest = decode_batch(store, mt, b"".join(datas), offsets, lengths, True)
    assert set(rest.tolist()) == {5, 6, 7}
    assert sorted(r for g in groups for r in g.rows.tolist()) == [0, 1, 2, 3, 4]


def test_walk_offsets_ros1() -> None:
    """ROS 1 has no alignment: a Twist is six consecutive float64 from byte 0."""
    store = _store(1)
    lay = walk(store, "geometry_msgs/msg/Twist", bytes(48), cdr=False)
    assert [(p, off) for p, off, _d, _c, _b in lay.nums] == [
        ("linear.x", 0), ("linear.y", 8), ("linear.z", 16), ("angular.x", 24), ("angular.y", 32), ("angular.z", 40)
    ]  # fmt: skip

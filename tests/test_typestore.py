"""TypeResolver: an embedded definition identical to the standard store's is decoded with that
store (no classes generated again); anything else gets its own store, as before."""

from __future__ import annotations

import numpy as np
from rosbags.typesys import Stores, get_typestore

from dsec_replay.io.typestore import Definition, TypeResolver, parse_definition


def _joint_state_cdr() -> tuple[str, bytes]:
    store = get_typestore(Stores.ROS2_HUMBLE)
    T = store.types
    mt = "sensor_msgs/msg/JointState"
    h = T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=3, nanosec=4), frame_id="base")
    msg = T[mt](header=h, name=["a", "b"], position=np.array([1.0, 2.0]), velocity=np.zeros(0), effort=np.ones(2))
    return store.generate_msgdef(mt, ros_version=2)[0], bytes(store.serialize_cdr(msg, mt))


def test_standard_definition_uses_the_standard_store() -> None:
    text, raw = _joint_state_cdr()
    res = TypeResolver()
    dec = res.decoder(Definition("sensor_msgs/msg/JointState", "cdr", "ros2msg", text))
    assert dec.store is res._fallback["cdr"]  # type: ignore[attr-defined]
    assert not res._embedded  # nothing registered
    msg = dec(raw)
    assert list(msg.name) == ["a", "b"] and msg.header.frame_id == "base" and msg.position.tolist() == [1.0, 2.0]


def test_other_definitions_get_their_own_store() -> None:
    text, _raw = _joint_state_cdr()
    res = TypeResolver()
    extra = text.replace("float64[] effort", "float64[] effort\nuint8 mode", 1)
    assert extra != text
    dec = res.decoder(Definition("sensor_msgs/msg/JointState", "cdr", "ros2msg", extra))
    assert dec.store is not res._fallback["cdr"]  # type: ignore[attr-defined]
    assert [n for n, _d in dec.store.fielddefs["sensor_msgs/msg/JointState"][1]][-1] == "mode"  # type: ignore[attr-defined]
    custom = "float64 x\nstring label\n"
    dec2 = res.decoder(Definition("my_pkg/msg/Custom", "cdr", "ros2msg", custom))
    assert "my_pkg/msg/Custom" in dec2.store.fielddefs  # type: ignore[attr-defined]


def test_parse_definition_returns_a_fresh_copy() -> None:
    text, _raw = _joint_state_cdr()
    a = parse_definition("sensor_msgs/msg/JointState", "ros2msg", text)
    a["sensor_msgs/msg/JointState"][1].clear()  # a caller mutating its result
    b = parse_definition("sensor_msgs/msg/JointState", "ros2msg", text)
    assert b["sensor_msgs/msg/JointState"][1]

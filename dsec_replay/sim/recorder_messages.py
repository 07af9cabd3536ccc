"""The recorder's messages: rosbags message objects, static transforms, run-info metadata.

:class:`_Factory` builds and serializes the message objects of one typestore (ROS 1 Noetic or
ROS 2 Humble), with the packaged ``dsec_replay_msgs/ControllerState`` definition
(:func:`controller_state_msg`, :data:`CONTROLLER_STATE_TYPE`) and tf2's TFMessage registered;
:func:`static_transforms` gives the URDF's fixed joints (``/tf_static``); :func:`metadata_strings`
the run-info object as an MCAP metadata map.
"""

from __future__ import annotations

import json
import math
import xml.etree.ElementTree as ET
from importlib.resources import files
from typing import Any

import numpy as np
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from dsec_replay.errors import UsageError

CONTROLLER_STATE_TYPE = "dsec_replay_msgs/msg/ControllerState"
#: tf2_msgs/TFMessage is missing from rosbags' ROS 1 Noetic store: its .msg text.
_TF_MESSAGE_MSG = "geometry_msgs/TransformStamped[] transforms\n"


def controller_state_msg() -> str:
    """The packaged ``dsec_replay_msgs/ControllerState`` message definition (.msg text)."""
    return files("dsec_replay.sim").joinpath("data/ControllerState.msg").read_text(encoding="utf-8")


class _Factory:
    """Builds rosbags message objects for one typestore (ROS 1 Noetic or ROS 2 Humble)."""

    def __init__(self, ros: int) -> None:
        self.ros = ros
        store: Typestore = get_typestore(Stores.ROS1_NOETIC if ros == 1 else Stores.ROS2_HUMBLE)
        extra = dict(get_types_from_msg(controller_state_msg(), CONTROLLER_STATE_TYPE))
        if "tf2_msgs/msg/TFMessage" not in store.fielddefs:
            extra.update(get_types_from_msg(_TF_MESSAGE_MSG, "tf2_msgs/msg/TFMessage"))
        store.register(extra)
        self.store = store
        t = store.types
        self.Time = t["builtin_interfaces/msg/Time"]
        self.Header = t["std_msgs/msg/Header"]
        self.Vector3 = t["geometry_msgs/msg/Vector3"]
        self.Point = t["geometry_msgs/msg/Point"]
        self.Quaternion = t["geometry_msgs/msg/Quaternion"]
        self.Pose = t["geometry_msgs/msg/Pose"]
        self.Twist = t["geometry_msgs/msg/Twist"]
        self.Transform = t["geometry_msgs/msg/Transform"]
        self.types = t
        self._seq: dict[str, int] = {}

    def header(self, stamp_ns: int, frame: str, topic: str) -> Any:
        sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
        stamp = self.Time(sec=sec, nanosec=nsec)
        if self.ros == 1:
            seq = self._seq.get(topic, 0)
            self._seq[topic] = seq + 1
            return self.Header(seq=seq, stamp=stamp, frame_id=frame)
        return self.Header(stamp=stamp, frame_id=frame)

    def vec(self, x: float, y: float, z: float) -> Any:
        return self.Vector3(x=float(x), y=float(y), z=float(z))

    def quat_yaw(self, yaw_rad: float) -> Any:
        return self.Quaternion(x=0.0, y=0.0, z=math.sin(0.5 * yaw_rad), w=math.cos(0.5 * yaw_rad))

    def serialize(self, msg: Any, msgtype: str) -> bytes:
        if self.ros == 1:
            return bytes(self.store.serialize_ros1(msg, msgtype))
        return bytes(self.store.serialize_cdr(msg, msgtype))


def _rpy_to_quat(r: float, p: float, y: float) -> tuple[float, float, float, float]:
    """URDF roll-pitch-yaw (rad, fixed axes X then Y then Z) -> quaternion (x, y, z, w)."""
    cr, sr = math.cos(r / 2), math.sin(r / 2)
    cp, sp = math.cos(p / 2), math.sin(p / 2)
    cy, sy = math.cos(y / 2), math.sin(y / 2)
    return (
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
        cr * cp * cy + sr * sp * sy,
    )


def static_transforms(urdf_text: str) -> list[tuple[str, str, tuple[float, float, float], tuple[float, float, float, float]]]:
    """The URDF's fixed joints as (parent, child, translation (m), quaternion xyzw).

    Raises:
        UsageError: the URDF text is not XML.
    """
    try:
        root = ET.fromstring(urdf_text)
    except ET.ParseError as err:
        msg = f"urdf_text is not valid XML: {err}"
        raise UsageError(msg) from err
    out = []
    for joint in root.iter("joint"):
        if joint.get("type") != "fixed":
            continue
        parent, child = joint.find("parent"), joint.find("child")
        if parent is None or child is None:
            continue
        origin = joint.find("origin")
        xyz = [float(v) for v in (origin.get("xyz", "0 0 0") if origin is not None else "0 0 0").split()]
        rpy = [float(v) for v in (origin.get("rpy", "0 0 0") if origin is not None else "0 0 0").split()]
        out.append((str(parent.get("link")), str(child.get("link")), (xyz[0], xyz[1], xyz[2]), _rpy_to_quat(*rpy)))
    return out


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (np.integer, np.floating, np.bool_)):
        return obj.item()
    return str(obj)


def metadata_strings(info: dict[str, Any]) -> dict[str, str]:
    """The run-info object as an MCAP metadata map (string values; non-strings as JSON)."""
    return {str(k): v if isinstance(v, str) else json.dumps(v, sort_keys=True, default=_json_default) for k, v in info.items()}

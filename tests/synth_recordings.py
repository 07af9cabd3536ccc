"""Small synthetic recordings in every supported format, from ONE in-memory description.

``write_recording(path, fmt, spec)`` writes the same messages (same values, same log times) as

* ``"ros1-bag"``      -- ROS 1 ``.bag`` (rosbags.rosbag1.Writer)
* ``"ros2-sqlite3"``  -- ROS 2 bag folder, sqlite3 storage (rosbags.rosbag2.Writer)
* ``"ros2-mcap"``     -- ROS 2 bag folder, mcap storage (rosbags.rosbag2.Writer)
* ``"mcap-ros2"``     -- bare ``.mcap``, ros2 profile (mcap.writer.Writer, ros2msg schemas, cdr)
* ``"mcap-ros1"``     -- bare ``.mcap``, ros1 profile (mcap.writer.Writer, ros1msg schemas, ros1)

The message values are closed-form functions of time, so tests can compute what a reader must
return: :func:`expected_messages` (topic -> list of :class:`Expected`) and
:func:`expected_counts`. :func:`plain` turns a decoded message (rosbags dataclass, mcap_ros2
object, numpy arrays...) into plain Python values for comparison with ``Expected.values``.

Header stamps are ``log time + spec.header_offset_ns`` (so header-vs-log skew is testable);
``spec.gaps`` removes the messages of one topic inside time windows.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

FORMATS = ("ros1-bag", "ros2-sqlite3", "ros2-mcap", "mcap-ros2", "mcap-ros1")

#: The custom controller message (ROS 1 / ROS 2 .msg text; ``Header`` resolves to std_msgs).
CONTROLLER_STATE_MSG = """\
std_msgs/Header header
float64[] energy
float64[] energy_bound
float64[] damping
float64 danger_index
string[] pair_names
"""
CONTROLLER_STATE_TYPE = "dsec_msgs/msg/ControllerState"

#: tf2_msgs/TFMessage is missing from rosbags' ROS 1 store: its .msg text.
TF_MESSAGE_MSG = "geometry_msgs/TransformStamped[] transforms\n"

JOINT_NAMES = tuple(
    ["front_rocker"] + [f"arm_joint_{i}" for i in range(1, 7)] + ["finger_left", "finger_right"]
)
PAIR_NAMES = ("tool-right_hand", "forearm-torso")


@dataclass(frozen=True)
class TopicSpec:
    """One topic of the synthetic recording."""

    topic: str
    msgtype: str
    rate_hz: float


DEFAULT_TOPICS = (
    TopicSpec("/joint_states", "sensor_msgs/msg/JointState", 500.0),
    TopicSpec("/wrist_ft", "geometry_msgs/msg/WrenchStamped", 1000.0),
    TopicSpec("/odometry/filtered", "nav_msgs/msg/Odometry", 50.0),
    TopicSpec("/human/right_hand", "geometry_msgs/msg/PoseStamped", 30.0),
    TopicSpec("/cmd_vel", "geometry_msgs/msg/Twist", 20.0),
    TopicSpec("/tf", "tf2_msgs/msg/TFMessage", 50.0),
    TopicSpec("/tf_static", "tf2_msgs/msg/TFMessage", 0.0),  # one message at start
    TopicSpec("/controller_state", CONTROLLER_STATE_TYPE, 100.0),
    TopicSpec("/robot_description", "std_msgs/msg/String", 0.0),  # one message at start
)


@dataclass(frozen=True)
class SynthSpec:
    """What to write.

    Attributes:
        duration_s: length of the recording.
        start_ns: log time of the first messages.
        header_offset_ns: header stamp = log time + this (constant skew).
        topics: the topics (rate 0 = a single message at ``start_ns``).
        gaps: topic -> ((t0_s, t1_s), ...) windows (relative to start) without messages.
        joint_names: JointState names.
        no_definition: topics written WITHOUT an embedded message definition.
        robot_description: the URDF text of ``/robot_description``.
    """

    duration_s: float = 2.0
    start_ns: int = 1_700_000_000_000_000_000
    header_offset_ns: int = 0
    topics: tuple[TopicSpec, ...] = DEFAULT_TOPICS
    gaps: dict[str, tuple[tuple[float, float], ...]] = field(default_factory=dict)
    joint_names: tuple[str, ...] = JOINT_NAMES
    no_definition: frozenset[str] = frozenset()
    robot_description: str = '<robot name="synth"><link name="base_link"/></robot>'

    def only(self, *topics: str) -> SynthSpec:
        """The same spec restricted to some topics."""
        return replace(self, topics=tuple(t for t in self.topics if t.topic in topics))


@dataclass(frozen=True)
class Expected:
    """One expected message: log time and plain values (see :func:`plain`)."""

    topic: str
    msgtype: str
    log_time_ns: int
    values: dict[str, Any]


# --------------------------------------------------------------------------- values


def _time(ns: int) -> dict[str, int]:
    return {"sec": ns // 1_000_000_000, "nanosec": ns % 1_000_000_000}


def _header(ns: int, frame: str) -> dict[str, Any]:
    return {"stamp": _time(ns), "frame_id": frame}


def _quat_z(yaw: float) -> dict[str, float]:
    return {"x": 0.0, "y": 0.0, "z": math.sin(yaw / 2), "w": math.cos(yaw / 2)}


def joint_values(t: float, n: int) -> tuple[list[float], list[float], list[float]]:
    """Closed-form joint positions/velocities/efforts at time t (s since start)."""
    pos = [0.3 * math.sin(2 * math.pi * 0.5 * t + i) + 0.1 * i for i in range(n)]
    vel = [0.3 * 2 * math.pi * 0.5 * math.cos(2 * math.pi * 0.5 * t + i) for i in range(n)]
    eff = [5.0 * math.cos(2 * math.pi * 0.25 * t + 0.5 * i) + i for i in range(n)]
    return pos, vel, eff


def _values(ts: TopicSpec, spec: SynthSpec, log_ns: int) -> dict[str, Any]:
    t = (log_ns - spec.start_ns) / 1e9
    stamp = log_ns + spec.header_offset_ns
    name = ts.msgtype
    if name == "sensor_msgs/msg/JointState":
        pos, vel, eff = joint_values(t, len(spec.joint_names))
        return {
            "header": _header(stamp, "base_link"),
            "name": list(spec.joint_names),
            "position": pos,
            "velocity": vel,
            "effort": eff,
        }
    if name == "geometry_msgs/msg/WrenchStamped":
        return {
            "header": _header(stamp, "ft_sensor"),
            "wrench": {
                "force": {"x": 2.0 * math.sin(t), "y": math.cos(3 * t), "z": -9.81 + 0.5 * t},
                "torque": {"x": 0.1 * t, "y": -0.2 * math.sin(t), "z": 0.05},
            },
        }
    if name == "nav_msgs/msg/Odometry":
        return {
            "header": _header(stamp, "odom"),
            "child_frame_id": "base_link",
            "pose": {
                "pose": {
                    "position": {"x": 0.2 * t, "y": 0.05 * t * t, "z": 0.0},
                    "orientation": _quat_z(0.1 * t),
                },
                "covariance": [0.01 * (i % 7 == 0) for i in range(36)],
            },
            "twist": {
                "twist": {
                    "linear": {"x": 0.2, "y": 0.1 * t, "z": 0.0},
                    "angular": {"x": 0.0, "y": 0.0, "z": 0.1},
                },
                "covariance": [0.02 * (i % 7 == 0) for i in range(36)],
            },
        }
    if name == "geometry_msgs/msg/PoseStamped":
        return {
            "header": _header(stamp, "map"),
            "pose": {
                "position": {"x": 1.0 + 0.1 * math.sin(t), "y": 0.5, "z": 1.2 - 0.05 * t},
                "orientation": _quat_z(0.2 * t),
            },
        }
    if name == "geometry_msgs/msg/Twist":
        return {
            "linear": {"x": 0.2, "y": 0.1 * t, "z": 0.0},
            "angular": {"x": 0.0, "y": 0.0, "z": 0.1},
        }
    if name == "tf2_msgs/msg/TFMessage":
        if ts.topic == "/tf_static":
            child, frame = "ft_sensor", "arm_link_6"
            trans = {"x": 0.0, "y": 0.0, "z": 0.05}
            rot = _quat_z(0.0)
        else:
            child, frame = "base_link", "odom"
            trans = {"x": 0.2 * t, "y": 0.05 * t * t, "z": 0.0}
            rot = _quat_z(0.1 * t)
        return {
            "transforms": [
                {
                    "header": _header(stamp, frame),
                    "child_frame_id": child,
                    "transform": {"translation": trans, "rotation": rot},
                }
            ]
        }
    if name == CONTROLLER_STATE_TYPE:
        return {
            "header": _header(stamp, "base_link"),
            "energy": [1.0 + t, 0.5 * t],
            "energy_bound": [2.0, 2.5],
            "damping": [10.0 + math.sin(t), 12.0],
            "danger_index": 0.25 * t,
            "pair_names": list(PAIR_NAMES),
        }
    if name == "std_msgs/msg/String":
        return {"data": spec.robot_description}
    raise ValueError(f"no value generator for {name}")


def _log_times(ts: TopicSpec, spec: SynthSpec) -> list[int]:
    if ts.rate_hz <= 0:
        return [spec.start_ns]
    period_ns = round(1e9 / ts.rate_hz)
    n = round(spec.duration_s * ts.rate_hz)
    out = []
    for i in range(n):
        t_ns = spec.start_ns + i * period_ns
        rel = (t_ns - spec.start_ns) / 1e9
        if any(a <= rel < b for a, b in spec.gaps.get(ts.topic, ())):
            continue
        out.append(t_ns)
    return out


def expected_messages(spec: SynthSpec) -> dict[str, list[Expected]]:
    """topic -> expected messages (log-time order)."""
    return {
        ts.topic: [Expected(ts.topic, ts.msgtype, t, _values(ts, spec, t)) for t in _log_times(ts, spec)]
        for ts in spec.topics
    }


def expected_counts(spec: SynthSpec) -> dict[str, int]:
    """topic -> number of messages."""
    return {ts.topic: len(_log_times(ts, spec)) for ts in spec.topics}


def all_messages(spec: SynthSpec) -> list[Expected]:
    """Every message of every topic in write order (log time, then topic order; stable)."""
    msgs = [m for lst in expected_messages(spec).values() for m in lst]
    order = {ts.topic: i for i, ts in enumerate(spec.topics)}
    msgs.sort(key=lambda m: (m.log_time_ns, order[m.topic]))
    return msgs


# --------------------------------------------------------------------------- plain values


def plain(obj: Any) -> Any:
    """A decoded message as plain Python values (dicts, lists, floats, ints, str).

    Drops ROS 1 ``Header.seq`` and rosbags' ``__msgtype__``; turns ROS 1 time (``secs``/
    ``nsecs``) into ``sec``/``nanosec``; numpy arrays become lists.
    """
    if isinstance(obj, np.ndarray):
        return [plain(x) for x in obj.tolist()]
    if isinstance(obj, (list, tuple)):
        return [plain(x) for x in obj]
    if isinstance(obj, (bool, int, float, str)) or obj is None:
        return obj
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (np.floating,)):
        return float(obj)
    if isinstance(obj, (bytes, bytearray)):
        return list(obj)
    if isinstance(obj, dict):
        items = obj.items()
    else:
        slots = getattr(obj, "__slots__", None)
        names = list(slots) if slots else [k for k in vars(obj) if not k.startswith("_")]
        items = ((k, getattr(obj, k)) for k in names)
    out = {}
    for k, v in items:
        if k in ("__msgtype__", "seq") or k.startswith("_"):
            continue
        if k == "secs":
            k = "sec"
        elif k == "nsecs":
            k = "nanosec"
        out[k] = plain(v)
    return out


def assert_close(got: Any, want: Any, path: str = "msg", tol: float = 1e-9) -> None:
    """Recursive equality with a float tolerance (raises AssertionError with the path)."""
    if isinstance(want, dict):
        assert isinstance(got, dict), f"{path}: {got!r} is not a mapping"
        for k, v in want.items():
            assert k in got, f"{path}.{k} missing (have {sorted(got)})"
            assert_close(got[k], v, f"{path}.{k}", tol)
    elif isinstance(want, list):
        assert isinstance(got, list) and len(got) == len(want), f"{path}: {got!r} != {want!r}"
        for i, (g, w) in enumerate(zip(got, want, strict=False)):
            assert_close(g, w, f"{path}[{i}]", tol)
    elif isinstance(want, float):
        assert isinstance(got, (int, float)) and abs(got - want) <= tol * max(1.0, abs(want)), (
            f"{path}: {got!r} != {want!r}"
        )
    else:
        assert got == want, f"{path}: {got!r} != {want!r}"


# --------------------------------------------------------------------------- typestores


def typestore(ros: int) -> Typestore:
    """rosbags typestore for ROS 1 (noetic) or ROS 2 (humble) with the custom types added."""
    if ros == 1:
        store = get_typestore(Stores.ROS1_NOETIC)
        add = dict(get_types_from_msg(TF_MESSAGE_MSG, "tf2_msgs/msg/TFMessage"))
    else:
        store = get_typestore(Stores.ROS2_HUMBLE)
        add = {}
    add.update(get_types_from_msg(CONTROLLER_STATE_MSG, CONTROLLER_STATE_TYPE))
    store.register(add)
    return store


def _build(store: Typestore, msgtype: str, values: dict[str, Any]) -> Any:
    """Instantiate a rosbags message class from plain values (missing fields get defaults)."""
    from rosbags.typesys.base import Nodetype

    cls = store.types[msgtype]
    _, fields = store.fielddefs[msgtype]
    kwargs = {}
    for fname, (ntype, desc) in fields:
        val = values.get(fname)
        kwargs[fname] = _build_field(store, ntype, desc, val, Nodetype)
    return cls(**kwargs)


_NP = {
    "float64": np.float64, "float32": np.float32, "int8": np.int8, "uint8": np.uint8,
    "int16": np.int16, "uint16": np.uint16, "int32": np.int32, "uint32": np.uint32,
    "int64": np.int64, "uint64": np.uint64, "byte": np.uint8, "char": np.uint8,
}


def _default_base(tname: str) -> Any:
    if tname == "string":
        return ""
    if tname == "bool":
        return False
    if tname.startswith("float"):
        return 0.0
    return 0


def _build_field(store: Typestore, ntype: Any, desc: Any, val: Any, Nodetype: Any) -> Any:
    if ntype == Nodetype.BASE:
        return _default_base(desc[0]) if val is None else val
    if ntype == Nodetype.NAME:
        return _build(store, desc, val or {})
    # ARRAY / SEQUENCE
    (etype, edesc), length = desc
    items = list(val) if val is not None else ([] if ntype == Nodetype.SEQUENCE else [None] * length)
    if etype == Nodetype.BASE and edesc[0] in _NP:
        arr = [(_default_base(edesc[0]) if x is None else x) for x in items]
        return np.array(arr, dtype=_NP[edesc[0]])
    return [_build_field(store, etype, edesc, x, Nodetype) for x in items]


def _ros1_name(msgtype: str) -> str:
    pkg, _, name = msgtype.split("/")
    return f"{pkg}/{name}"


# --------------------------------------------------------------------------- writers


def write_recording(
    path: Path,
    fmt: str,
    spec: SynthSpec | None = None,
    *,
    chunk_size: int | None = None,
    compression: str = "none",
) -> Path:
    """Write ``spec`` as ``fmt`` at/under ``path`` and return the recording's path.

    ``path`` is a directory: the recording is created inside it as ``synth.bag``,
    ``synth_sqlite3/`` (bag folder), ``synth_mcap/`` (bag folder) or ``synth_ros2.mcap`` /
    ``synth_ros1.mcap``. ``chunk_size`` (bytes) sets the ROS 1 chunk threshold / MCAP chunk
    size (None: library default); ``compression`` is ``none`` | ``bz2`` | ``lz4`` (ROS 1),
    ``none`` | ``lz4`` | ``zstd`` (MCAP).
    """
    spec = spec or SynthSpec()
    path = Path(path)
    path.mkdir(parents=True, exist_ok=True)
    if fmt == "ros1-bag":
        return _write_ros1(path / "synth.bag", spec, chunk_size, compression)
    if fmt == "ros2-sqlite3":
        return _write_ros2(path / "synth_sqlite3", spec, "sqlite3")
    if fmt == "ros2-mcap":
        return _write_ros2(path / "synth_mcap", spec, "mcap")
    if fmt == "mcap-ros2":
        return _write_mcap(path / "synth_ros2.mcap", spec, 2, chunk_size, compression)
    if fmt == "mcap-ros1":
        return _write_mcap(path / "synth_ros1.mcap", spec, 1, chunk_size, compression)
    raise ValueError(f"unknown format {fmt!r}; expected one of {FORMATS}")


def _serialized(spec: SynthSpec, store: Typestore, ros: int) -> Iterator[tuple[str, int, bytes]]:
    ser: Callable[[Any, str], Any] = store.serialize_ros1 if ros == 1 else store.serialize_cdr
    for m in all_messages(spec):
        yield m.topic, m.log_time_ns, bytes(ser(_build(store, m.msgtype, m.values), m.msgtype))


def _write_ros1(dst: Path, spec: SynthSpec, chunk_size: int | None, compression: str) -> Path:
    from rosbags.rosbag1 import Writer

    store = typestore(1)
    writer = Writer(dst)
    if compression != "none":
        writer.set_compression(Writer.CompressionFormat[compression.upper()])
    if chunk_size is not None:
        writer.chunk_threshold = chunk_size
    conns = {}
    with writer:
        for ts in spec.topics:
            msgdef, md5 = store.generate_msgdef(ts.msgtype)
            if ts.topic in spec.no_definition:
                msgdef = ""
            conns[ts.topic] = writer.add_connection(ts.topic, ts.msgtype, msgdef=msgdef, md5sum=md5)
        for topic, t, data in _serialized(spec, store, 1):
            writer.write(conns[topic], t, data)
    return dst


def _write_ros2(dst: Path, spec: SynthSpec, storage: str) -> Path:
    from rosbags.rosbag2 import StoragePlugin, Writer

    store = typestore(2)
    plugin = StoragePlugin.SQLITE3 if storage == "sqlite3" else StoragePlugin.MCAP
    conns = {}
    with Writer(dst, version=9, storage_plugin=plugin) as writer:
        for ts in spec.topics:
            msgdef, _ = store.generate_msgdef(ts.msgtype, ros_version=2)
            rihs = store.hash_rihs01(ts.msgtype)
            if ts.topic in spec.no_definition:
                msgdef = ""
            conns[ts.topic] = writer.add_connection(ts.topic, ts.msgtype, msgdef=msgdef, rihs01=rihs)
        for topic, t, data in _serialized(spec, store, 2):
            writer.write(conns[topic], t, data)
    return dst


def _write_mcap(dst: Path, spec: SynthSpec, ros: int, chunk_size: int | None, compression: str) -> Path:
    from mcap.writer import CompressionType, Writer

    store = typestore(ros)
    comp = {"none": CompressionType.NONE, "lz4": CompressionType.LZ4, "zstd": CompressionType.ZSTD}[compression]
    with open(dst, "wb") as fh:
        kwargs: dict[str, Any] = {"compression": comp}
        if chunk_size is not None:
            kwargs["chunk_size"] = chunk_size
        writer = Writer(fh, **kwargs)
        writer.start(profile="ros1" if ros == 1 else "ros2", library="dsec-replay synth")
        chans = {}
        for ts in spec.topics:
            msgdef, _ = store.generate_msgdef(ts.msgtype, ros_version=ros)
            if ts.topic in spec.no_definition:
                msgdef = ""
            name = _ros1_name(ts.msgtype) if ros == 1 else ts.msgtype
            sid = writer.register_schema(
                name=name, encoding="ros1msg" if ros == 1 else "ros2msg", data=msgdef.encode()
            )
            chans[ts.topic] = writer.register_channel(
                topic=ts.topic, message_encoding="ros1" if ros == 1 else "cdr", schema_id=sid
            )
        seq: dict[str, int] = {}
        for topic, t, data in _serialized(spec, store, ros):
            seq[topic] = seq.get(topic, 0) + 1
            writer.add_message(chans[topic], log_time=t, data=data, publish_time=t, sequence=seq[topic])
        writer.finish()
    return dst

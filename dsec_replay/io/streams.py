"""Streams: decoded messages of the matched roles as columns keyed by int64 ns times.

One pass over the recording reads only the topics the roles matched; per topic a collector
gathers plain Python/numpy values in lists and builds its arrays once at the end (no
per-message DataFrame appends). Each :class:`Stream` then holds sorted, unique sample times
in the chosen time base (see :mod:`dsec_replay.io.timebase`) and its columns:

========================  =============================================================
role                      columns (units)
========================  =============================================================
joint_states              ``q_<joint>`` (rad | m), ``v_<joint>`` (rad/s | m/s),
                          ``tau_<joint>`` (N m | N), by joint name
odometry                  ``base_x, base_y`` (m, world), ``base_yaw`` (rad),
                          ``v_base_x, v_base_y`` (m/s, base frame), ``v_base_yaw`` (rad/s)
base_cmd                  ``cmd_vx_mps, cmd_vy_mps, cmd_wz_radps`` (zero-order hold)
wrench                    ``wrench_fx_n, wrench_fy_n, wrench_fz_n`` (N),
                          ``wrench_tx_nm, wrench_ty_nm, wrench_tz_nm`` (N m)
imu                       ``imu_qx..imu_qw`` (slerped), ``imu_wx_radps..`` (rad/s),
                          ``imu_ax_mps2..`` (m/s^2)
humans.<part>[.b]         ``<part>_x, _y, _z`` (m; ``<part>_b_x``... for a capsule's 2nd point)
controller_state          numeric fields flattened: ``ctrl_<field>`` / ``ctrl_<field>_<i>``
========================  =============================================================

TF messages fill a :class:`~dsec_replay.io.tf.TfBuffer`; ``robot_description`` and
``run_info`` (std_msgs/String) are kept as text.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from dsec_replay.errors import InputError
from dsec_replay.io.bulk import Piece, read_bulk
from dsec_replay.io.collectors import Stream, _Collector
from dsec_replay.io.field_collectors import (
    _POINT_PATHS,
    BASE_QUAT,
    CMD_COLUMNS,
    IMU_QUAT,
    ODOM_COLUMNS,
    WRENCH_COLUMNS,
    _Cmd,
    _Flatten,
    _Imu,
    _IndexedPoint,
    _Odom,
    _Point,
    _Wrench,
)
from dsec_replay.io.joint_collectors import _FieldJoints, _JointStates, _TrajectoryState
from dsec_replay.io.profile import JOINT_TRAJECTORY_STATE, normalize_msgtype
from dsec_replay.io.recording import Message, Recording
from dsec_replay.io.roles import RoleMatch
from dsec_replay.io.tf import TfBuffer
from dsec_replay.io.tf_collector import _Tf
from dsec_replay.io.timebase import TimeChoice, check_time_base

# The collectors live in dsec_replay.io.collectors (base, Stream), .field_collectors,
# .joint_collectors and .tf_collector (split for size); Stream and the column names are
# re-exported here.
__all__ = ["BASE_QUAT", "CMD_COLUMNS", "IMU_QUAT", "ODOM_COLUMNS", "WRENCH_COLUMNS", "Stream", "StreamSet",
           "extract_streams", "frame_id_counts"]  # fmt: skip


@dataclass
class StreamSet:
    """Everything extracted from one recording.

    Attributes:
        streams: stream name -> :class:`Stream`.
        tf: the transform buffer (``/tf`` + ``/tf_static``).
        texts: role -> text of the first message (``robot_description``, ``run_info``).
        time_choices: topic -> time base used and skew.
        joint_missing: model joints found in no JointState message.
        joint_extra: JointState names that are not model joints.
        notes: one-line remarks.
        lost: lost-data records (``{start_ns, end_ns, what}``) of role topics that gave fewer
            messages than the recording declares for them (damaged index).
    """

    streams: dict[str, Stream]
    tf: TfBuffer
    texts: dict[str, str]
    time_choices: dict[str, TimeChoice]
    joint_missing: tuple[str, ...] = ()
    joint_extra: tuple[str, ...] = ()
    notes: list[str] = field(default_factory=list)
    lost: list[dict[str, Any]] = field(default_factory=list)


# ----------------------------------------------------------------------------- extraction

TEXT_ROLES = ("robot_description", "run_info")
TF_ROLES = ("tf", "tf_static")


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


def extract_streams(
    recording: Recording,
    matches: dict[str, RoleMatch],
    *,
    time_base: str = "header",
    joint_names: Sequence[str] | None = None,
    tf_gap_factor: float = 5.0,
    indices: dict[str, int] | None = None,
    bulk: bool = True,
) -> StreamSet:
    """Read the matched topics once and build their streams.

    Args:
        recording: an opened recording.
        matches: from :func:`dsec_replay.io.roles.resolve_roles`.
        time_base: ``header`` | ``log``.
        joint_names: target joint names (e.g. the model's); None = every name seen, in order
            of first appearance.
        tf_gap_factor: gap threshold of the TF buffer (x median period).
        indices: stream name -> element index for human parts on PoseArray / MarkerArray
            topics (``humans.<part>`` / ``humans.<part>.b``).
        bulk: read the physics topics in bulk (:mod:`dsec_replay.io.bulk`); False reads every
            message with rosbags (the reference the bulk path is tested against).
    """
    check_time_base(time_base)
    collectors: dict[str, _Collector] = {}
    tfs: dict[str, _Tf] = {}
    text_topics: dict[str, str] = {}
    notes: list[str] = []
    for name, match in matches.items():
        if match.topic is None or match.how == "missing":
            continue
        if name in TF_ROLES:
            tfs[match.topic] = _Tf(match.topic, static=name == "tf_static")
            continue
        if name in TEXT_ROLES:
            text_topics[match.topic] = name
            continue
        col = _make_collector(name, match, joint_names, (indices or {}).get(name))
        if col is None:
            notes.append(f"role {name}: topic {match.topic} of type {match.msgtype} cannot feed it; skipped")
            continue
        # Two roles may share a topic: it is read once and fanned out below.
        collectors[name] = col
    by_topic: dict[str, list[_Collector]] = {}
    for col in collectors.values():
        by_topic.setdefault(col.topic, []).append(col)
    texts: dict[str, str] = {}

    def take(m: Message) -> None:
        try:
            cols = by_topic.get(m.topic)
            if cols is not None:
                for c in cols:
                    c.add(m)
                return
            tf = tfs.get(m.topic)
            if tf is not None:
                tf.add(m)
                return
        except AttributeError as err:
            # The message's definition lacks a field its type has (a damaged or edited
            # embedded definition): one line, not a traceback (issue 12 corpus).
            what = f"topic {m.topic} ({m.msgtype}) has no field {err.name or err}"
            raise InputError(f"{what}: its message definition does not match its type") from err
        role = text_topics.get(m.topic)
        if role is not None and role not in texts:
            texts[role] = str(getattr(m.msg, "data", ""))

    def sink(topic: str, piece: Piece) -> bool:
        if piece.messages is not None:
            for m in piece.messages:
                take(m)
            return True
        assert piece.group is not None
        targets: list[Any] = list(by_topic.get(topic, ())) + ([tfs[topic]] if topic in tfs else [])
        return all(c.add_group(piece.log_ns, piece.group, piece.first) for c in targets)

    # Physics topics in bulk (docs/reading.md); the rest, and any topic the bulk path gives
    # back, message by message.
    in_bulk = {t for t, cs in by_topic.items() if all(c.bulk for c in cs)} | set(tfs) if bulk else set()
    given_back = read_bulk(recording, in_bulk, sink) if in_bulk else set()
    slow = given_back | ((set(by_topic) | set(tfs)) - in_bulk)
    for topic in given_back:  # partly fed: start again
        if topic in tfs:
            tfs[topic] = _Tf(topic, static=tfs[topic].static)
        for col in by_topic.get(topic, []):
            fresh = _make_collector(col.name, matches[col.name], joint_names, (indices or {}).get(col.name))
            assert fresh is not None
            collectors[col.name] = fresh
        by_topic[topic] = [collectors[c.name] for c in by_topic.get(topic, [])]
        if not by_topic[topic]:
            del by_topic[topic]
    wanted = sorted(slow | set(text_topics))
    if wanted:
        for m in recording.messages(topics=wanted):
            take(m)
    streams: dict[str, Stream] = {}
    choices: dict[str, TimeChoice] = {}
    missing: tuple[str, ...] = ()
    extra: tuple[str, ...] = ()
    lost = _short_topics(recording, by_topic, notes)
    for name, col in collectors.items():
        if not col.log:
            notes.append(f"role {name}: topic {col.topic} has no decodable message")
            continue
        s = col.finish(time_base)
        streams[name] = s
        if s.time is not None:
            choices[col.topic] = s.time
        notes.extend(s.notes)
        if isinstance(col, _JointStates):
            missing, extra = col.missing, col.extra
    buffer = TfBuffer(gap_factor=tf_gap_factor)
    for topic, tf in tfs.items():
        if tf.log:
            choices[topic] = tf.finish(time_base, buffer)
    notes.extend(buffer.warnings)
    for topic, role in text_topics.items():
        if role not in texts:
            notes.append(f"role {role}: topic {topic} has no decodable message")
    return StreamSet(streams, buffer, texts, choices, missing, extra, notes, lost)


def _short_topics(
    recording: Recording, by_topic: dict[str, list[_Collector]], notes: list[str]
) -> list[dict[str, Any]]:
    """Role topics that gave fewer messages than the recording declares (a damaged index that
    hides messages: issue 12 corpus); not when skipped chunks or a cut already explain it."""
    health = recording.health
    if health.skipped_chunks or health.truncated:
        return []
    failures: dict[str, int] = getattr(recording, "decode_failures", {}) or {}
    lost = []
    for topic, cols in by_topic.items():
        info = recording.topics.get(topic)
        got = len(cols[0].log) + failures.get(topic, 0)
        if info is not None and got < info.count:
            what = f"topic {topic}: {info.count - got} of {info.count} declared messages could not be read"
            notes.append(what)
            lost.append({"start_ns": None, "end_ns": None, "what": what})  # where is unknown
    return lost


def frame_id_counts(stream: Stream) -> Counter[str]:
    """How many samples of a stream are in each header frame."""
    return Counter(stream.frame_ids or [])

"""Alignment against hand-made streams: linear, zero-order hold, slerp, gaps, TF chains.

Also holds the small in-memory fake recording (hand-made messages with rosbags-like attribute
access) used by test_profile.py and test_timebase.py.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from dsec_replay.errors import InputError, ModelError, UsageError
from dsec_replay.io.align import (
    align_columns,
    find_gaps,
    hold,
    interp_linear,
    interp_slerp,
    quat_to_yaw,
    slerp,
    uniform_grid,
    yaw_to_quat,
)
from dsec_replay.io.profile import HumanPart, load_profile
from dsec_replay.io.recording import Health, Message, TopicInfo
from dsec_replay.io.runtable_build import build_run_table
from dsec_replay.io.tf import TfBuffer

MS = 1_000_000
T0 = 1_700_000_000_000_000_000


# ------------------------------------------------------------------------ fake recording


def stamp(ns: int) -> SimpleNamespace:
    """A builtin_interfaces/Time as rosbags decodes it (sec / nanosec)."""
    return SimpleNamespace(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def header(ns: int, frame: str = "") -> SimpleNamespace:
    return SimpleNamespace(seq=0, stamp=stamp(ns), frame_id=frame)


def vec(x: float, y: float, z: float) -> SimpleNamespace:
    return SimpleNamespace(x=x, y=y, z=z)


def quat(q: np.ndarray) -> SimpleNamespace:
    return SimpleNamespace(x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3]))


def joint_state(ns: int, names: list[str], pos: list[float], vel: list[float] | None = None) -> SimpleNamespace:
    return SimpleNamespace(
        header=header(ns, "base_link"),
        name=names,
        position=np.array(pos),
        velocity=np.array(vel if vel is not None else []),
        effort=np.array([]),
    )


def odometry(ns: int, x: float, y: float, yaw: float, vx: float = 0.0, wz: float = 0.0) -> SimpleNamespace:
    return SimpleNamespace(
        header=header(ns, "odom"),
        child_frame_id="base_link",
        pose=SimpleNamespace(pose=SimpleNamespace(position=vec(x, y, 0.0), orientation=quat(yaw_to_quat(yaw)))),
        twist=SimpleNamespace(twist=SimpleNamespace(linear=vec(vx, 0.0, 0.0), angular=vec(0.0, 0.0, wz))),
    )


def twist(vx: float, vy: float = 0.0, wz: float = 0.0) -> SimpleNamespace:
    return SimpleNamespace(linear=vec(vx, vy, 0.0), angular=vec(0.0, 0.0, wz))


def tf_message(ns: int, parent: str, child: str, t: tuple[float, float, float], q: np.ndarray) -> SimpleNamespace:
    return SimpleNamespace(
        transforms=[
            SimpleNamespace(
                header=header(ns, parent),
                child_frame_id=child,
                transform=SimpleNamespace(translation=vec(*t), rotation=quat(q)),
            )
        ]
    )


def point_stamped(ns: int, frame: str, x: float, y: float, z: float) -> SimpleNamespace:
    return SimpleNamespace(header=header(ns, frame), point=vec(x, y, z))


class FakeRecording:
    """An in-memory Recording: (topic, msgtype, log_time_ns, msg) tuples."""

    def __init__(self, items: list[tuple[str, str, int, Any]], path: Path = Path("fake.bag")) -> None:
        self.path = path
        self.format = "ros1-bag"
        self.size_bytes = 0
        self._items = sorted(items, key=lambda it: it[2])
        self.start_ns = self._items[0][2] if self._items else None
        self.end_ns = self._items[-1][2] if self._items else None
        counts: dict[str, list[Any]] = {}
        for topic, mt, _, _ in self._items:
            counts.setdefault(topic, [mt, 0])[1] += 1
        self.topics = {t: TopicInfo(t, mt, n) for t, (mt, n) in counts.items()}
        self.health = Health()
        self.metadata: dict[str, dict[str, str]] = {}

    def messages(
        self, topics: list[str] | None = None, start_ns: int | None = None, stop_ns: int | None = None
    ) -> Iterator[Message]:
        for topic, mt, t, msg in self._items:
            if topics is not None and topic not in topics:
                continue
            if start_ns is not None and t < start_ns:
                continue
            if stop_ns is not None and t >= stop_ns:
                continue
            yield Message(topic, mt, t, msg)

    def close(self) -> None:
        pass

    def __enter__(self) -> FakeRecording:
        return self

    def __exit__(self, *exc: object) -> None:
        pass


JS = "sensor_msgs/msg/JointState"
ODOM = "nav_msgs/msg/Odometry"
TWIST = "geometry_msgs/msg/Twist"
TFM = "tf2_msgs/msg/TFMessage"
POINT = "geometry_msgs/msg/PointStamped"


# ------------------------------------------------------------------------ interpolation


def test_linear_interpolation_by_hand() -> None:
    t = np.array([0, 10, 20]) * MS
    v = np.array([0.0, 1.0, 4.0])
    grid = np.array([-5, 0, 5, 10, 15, 20, 25]) * MS
    out, bad = interp_linear(t, v, grid, max_gap_ns=50 * MS)
    np.testing.assert_allclose(out[1:6], [0.0, 0.5, 1.0, 2.5, 4.0], rtol=0, atol=1e-15)
    assert math.isnan(out[0]) and math.isnan(out[6])  # no extrapolation
    assert bad.tolist() == [True, False, False, False, False, False, True]


def test_linear_interpolation_at_uneven_fraction() -> None:
    t = np.array([0, 3]) * MS
    v = np.array([[2.0, -1.0], [8.0, 5.0]])
    out, _ = interp_linear(t, v, np.array([1 * MS]), max_gap_ns=10 * MS)
    # one third of the way: 2 + (8-2)/3 = 4, -1 + 6/3 = 1
    np.testing.assert_allclose(out[0], [4.0, 1.0], atol=1e-12)


def test_exact_hit_takes_sample_even_next_to_nan() -> None:
    t = np.array([0, 10]) * MS
    v = np.array([3.0, np.nan])
    out, _ = interp_linear(t, v, np.array([0]), max_gap_ns=50 * MS)
    assert out[0] == 3.0


def test_zero_order_hold_for_commands() -> None:
    t = np.array([0, 50, 100]) * MS
    v = np.array([1.0, 2.0, 3.0])
    grid = np.array([0, 25, 50, 75, 100, 125, 400]) * MS
    out, bad = hold(t, v, grid, max_gap_ns=250 * MS)
    assert out[:6].tolist() == [1.0, 1.0, 2.0, 2.0, 3.0, 3.0]  # held, not interpolated
    assert math.isnan(out[6]) and bad[6]  # 300 ms after the last command: stale
    assert not bad[:6].any()


def test_gap_longer_than_threshold_gives_nan_and_flag() -> None:
    t = np.array([0, 10, 20, 30, 100, 110, 120]) * MS
    v = t.astype(float) / MS  # value = time in ms
    grid = np.arange(0, 121, 5) * MS
    al = align_columns("wrench", t, {"fx": v}, grid, gap_factor=5.0)  # median period 10 ms -> 50 ms
    assert al.max_gap_ns == pytest.approx(50 * MS)
    inside = (grid > 30 * MS) & (grid < 100 * MS)
    assert np.all(np.isnan(al.columns["fx"][inside]))
    assert al.flag[inside].all() and not al.flag[~inside].any()
    np.testing.assert_allclose(al.columns["fx"][~inside], grid[~inside] / MS)
    assert [(g.start_ns, g.end_ns, g.kind) for g in al.gaps] == [(30 * MS, 100 * MS, "gap")]
    # With a larger factor the 70 ms gap is bridged: v(65 ms) = 30 + 35/70 * 70 = 65.
    wide = align_columns("wrench", t, {"fx": v}, np.array([65 * MS]), gap_factor=10.0)
    assert wide.columns["fx"][0] == pytest.approx(65.0) and not wide.flag[0]


def test_find_gaps_and_uniform_grid() -> None:
    assert find_gaps(np.array([0, 1, 2, 10, 11]), 3.0) == [(2, 10)]
    g = uniform_grid(0, 10 * MS, 500.0)
    assert g.tolist() == [0, 2 * MS, 4 * MS, 6 * MS, 8 * MS, 10 * MS]
    with pytest.raises(UsageError):
        uniform_grid(0, 10, 0.0)


# ------------------------------------------------------------------------ slerp


def test_slerp_midpoint_of_two_yaws_is_the_mean_yaw() -> None:
    q = yaw_to_quat(np.array([0.3, 1.1]))
    mid = slerp(q[:1], q[1:], np.array([0.5]))
    assert quat_to_yaw(mid)[0] == pytest.approx(0.7, abs=1e-12)
    quarter = slerp(q[:1], q[1:], np.array([0.25]))
    assert quat_to_yaw(quarter)[0] == pytest.approx(0.5, abs=1e-12)


def test_slerp_across_pi_takes_the_short_way() -> None:
    q = yaw_to_quat(np.array([3.0, -3.0]))  # 0.283 rad apart across +-pi
    mid = quat_to_yaw(slerp(q[:1], q[1:], np.array([0.5])))[0]
    assert abs(math.remainder(mid - math.pi, 2 * math.pi)) < 1e-12  # linear yaw would give 0


def test_slerp_about_an_oblique_axis_scales_the_angle() -> None:
    axis = np.array([1.0, 2.0, 2.0]) / 3.0
    theta = 1.2
    q1 = np.concatenate([axis * math.sin(theta / 2), [math.cos(theta / 2)]])[None]
    q0 = np.array([[0.0, 0.0, 0.0, 1.0]])
    got = slerp(q0, q1, np.array([0.3]))[0]
    want = np.concatenate([axis * math.sin(0.3 * theta / 2), [math.cos(0.3 * theta / 2)]])
    np.testing.assert_allclose(got, want, atol=1e-12)


def test_interp_slerp_on_grid_with_gap() -> None:
    t = np.array([0, 10, 20, 200]) * MS
    q = yaw_to_quat(np.array([0.0, 0.2, 0.4, 1.0]))
    out, bad = interp_slerp(t, q, np.array([5, 15, 100]) * MS, max_gap_ns=50 * MS)
    np.testing.assert_allclose(quat_to_yaw(out[:2]), [0.1, 0.3], atol=1e-12)
    assert bad.tolist() == [False, False, True] and np.all(np.isnan(out[2]))


# ------------------------------------------------------------------------ TF


def _rot_x(angle: float) -> np.ndarray:
    return np.array([math.sin(angle / 2), 0.0, 0.0, math.cos(angle / 2)])


def test_tf_chain_against_hand_composed_transform() -> None:
    buf = TfBuffer()
    buf.add("odom", "base_link", 0, (1.0, 0.0, 0.0), yaw_to_quat(np.array(0.0)))
    buf.add("odom", "base_link", 100 * MS, (3.0, 0.0, 0.0), yaw_to_quat(np.array(math.pi / 2)))
    buf.add("base_link", "arm_base", 0, (0.5, 0.0, 0.3), yaw_to_quat(np.array(0.0)), static=True)
    buf.add("/arm_base", "tool", 0, (0.0, 0.2, 0.0), _rot_x(math.pi / 2), static=True)
    buf.add("odom", "camera", 0, (0.0, 0.0, 2.0), yaw_to_quat(np.array(math.pi)), static=True)
    times = np.array([50 * MS])
    tr = buf.lookup("odom", "tool", times)
    # By hand at t = 50 ms: base at (2, 0, 0) with yaw pi/4; tool origin in base_link is
    # (0.5, 0.2, 0.3); rotated by 45 deg: x = 2 + 0.3 cos45, y = 0.7 sin45, z = 0.3.
    c = math.sqrt(0.5)
    np.testing.assert_allclose(tr.translation_m[0], [2 + 0.3 * c, 0.7 * c, 0.3], atol=1e-12)
    # A point 0.1 m along the tool's y axis: tool y = arm_base z (rotation about x by 90 deg),
    # i.e. +0.1 m up in odom.
    p = tr.apply(np.array([[0.0, 0.1, 0.0]]))
    np.testing.assert_allclose(p[0], [2 + 0.3 * c, 0.7 * c, 0.4], atol=1e-12)
    # Inverse direction and a path through the common ancestor odom: tool seen from camera.
    back = buf.lookup("tool", "odom", times).apply(p)
    np.testing.assert_allclose(back[0], [0.0, 0.1, 0.0], atol=1e-12)
    cam = buf.lookup("camera", "tool", times).apply(np.zeros((1, 3)))
    # camera at (0,0,2) yawed by pi: x_cam = -(x_odom), y_cam = -(y_odom), z_cam = z - 2
    np.testing.assert_allclose(cam[0], [-(2 + 0.3 * c), -0.7 * c, 0.3 - 2.0], atol=1e-12)
    outside = buf.lookup("odom", "tool", np.array([150 * MS]))
    assert not outside.valid[0]
    with pytest.raises(InputError):
        buf.lookup("odom", "nowhere", times)


# ------------------------------------------------------------------------ run table


def _base_items() -> list[tuple[str, str, int, Any]]:
    items: list[tuple[str, str, int, Any]] = []
    names = ["arm_joint_1", "arm_joint_2"]
    for k in range(11):  # 100 Hz joint states, names shuffled on odd messages
        t = T0 + k * 10 * MS
        p1, p2 = 0.1 * k, -0.2 * k
        if k % 2:
            items.append(("/joint_states", JS, t, joint_state(t, names[::-1], [p2, p1], [2.0, 1.0])))
        else:
            items.append(("/joint_states", JS, t, joint_state(t, names, [p1, p2], [1.0, 2.0])))
    return items


def test_run_table_gaps_hold_and_joint_mapping() -> None:
    items = _base_items()
    for k in (0, 2, 4, 10):  # 50 Hz odometry with a hole between 40 and 100 ms
        t = T0 + k * 10 * MS
        items.append(("/odometry/filtered", ODOM, t, odometry(t, 0.01 * k, 0.0, 0.05 * k, vx=0.1)))
    for k, v in ((0, 0.5), (5, 1.5)):
        items.append(("/cmd_vel", TWIST, T0 + k * 10 * MS, twist(v)))
    rt = build_run_table(FakeRecording(items), load_profile(), gap_factor=2.0, source_sha256="0" * 64)
    f = rt.frame
    assert f.index.name == "time_ns" and f.index.dtype == np.int64 and len(f) == 11
    # By name, whatever the message order: q_arm_joint_1 = 0.1 k.
    np.testing.assert_allclose(f["q_arm_joint_1"], 0.1 * np.arange(11), atol=1e-12)
    np.testing.assert_allclose(f["q_arm_joint_2"], -0.2 * np.arange(11), atol=1e-12)
    coords = rt.joint_positions(["base_x", "base_y", "base_yaw", "arm_joint_2", "arm_joint_1"])
    np.testing.assert_allclose(coords[3, 3:], [-0.6, 0.3], atol=1e-12)
    vel = rt.velocities(["arm_joint_1", "arm_joint_2"])
    assert vel[:, 0].tolist() == [1.0] * 11
    with pytest.raises(ModelError, match="wrist_3"):
        rt.joint_positions(["wrist_3"])
    # Odometry: median period 20 ms x 2 = 40 ms; the 40 -> 100 ms interval is a gap.
    gap = f["gap_odometry"].to_numpy()
    assert gap.tolist() == [False] * 5 + [True] * 5 + [False]
    assert np.isnan(f["base_x"].to_numpy()[5:10]).all()
    assert f["base_x"].iloc[1] == pytest.approx(0.01)  # linear between 0 and 0.02
    assert f["base_yaw"].iloc[3] == pytest.approx(0.15, abs=1e-12)  # slerp between 0.1 and 0.2
    assert {"stream": "odometry", "start_ns": T0 + 40 * MS, "end_ns": T0 + 100 * MS} == {
        k: v for k, v in rt.gaps[0].items() if k in ("stream", "start_ns", "end_ns")
    }
    # Commands are held: 0.5 until 50 ms, then 1.5 (2 x 50 ms threshold covers the tail).
    assert f["cmd_vx_mps"].tolist() == [0.5] * 5 + [1.5] * 6
    assert rt.header["time_bases"]["/cmd_vel"]["used"] == "log"
    assert rt.header["model"]["source"] == "default"


def test_run_table_rate_grid_marks_rows_inside_gaps() -> None:
    items = [it for it in _base_items() if not (30 * MS < it[2] - T0 < 90 * MS)]
    rt = build_run_table(FakeRecording(items), load_profile(), rate_hz=200.0, source_sha256="0" * 64)
    f = rt.frame
    assert len(f) == 21 and int(f.index[1] - f.index[0]) == 5 * MS
    inside = (f.index > T0 + 30 * MS) & (f.index < T0 + 90 * MS)
    assert f["gap_joint_states"].to_numpy()[inside].all()
    assert not f["gap_joint_states"].to_numpy()[~inside].any()
    assert np.isnan(f["q_arm_joint_1"].to_numpy()[inside]).all()
    np.testing.assert_allclose(f["q_arm_joint_1"].to_numpy()[~inside], 0.1 * (f.index[~inside] - T0) / (10 * MS))


def test_base_pose_from_tf_and_human_part_from_frame(tmp_path: Path) -> None:
    items = _base_items()
    for k in range(11):
        t = T0 + k * 10 * MS
        items.append(("/tf", TFM, t, tf_message(t, "odom", "base_link", (0.02 * k, 0.0, 0.0), yaw_to_quat(np.array(0.1 * k)))))
        items.append(("/tf", TFM, t, tf_message(t, "base_link", "human_wrist", (1.0, 0.0, 0.5), yaw_to_quat(np.array(0.0)))))
        items.append(("/human/right_hand", POINT, t, point_stamped(t, "base_link", 1.0, 0.0, 0.0)))
    prof = replace(
        load_profile(),
        humans=(
            HumanPart("right_hand", "hand", topic="/human/right_hand", radius_m=0.05),
            HumanPart("right_lower_arm", "lower_arm", frame="human_wrist", frame_b="base_link", radius_m=0.04),
        ),
    )
    urdf = tmp_path / "r.urdf"
    urdf.write_text('<robot name="x"><link name="base_link"/></robot>')
    rt = build_run_table(FakeRecording(items), prof, source_sha256="0" * 64, urdf_override=urdf)
    f = rt.frame
    assert rt.header["base_source"] == "tf" and rt.header["model"]["source"] == "file"
    k = 4
    yaw = 0.1 * k
    np.testing.assert_allclose([f["base_x"].iloc[k], f["base_yaw"].iloc[k]], [0.02 * k, yaw], atol=1e-12)
    # Human hand at (1, 0, 0) in base_link -> odom: (0.02k + cos yaw, sin yaw, 0).
    np.testing.assert_allclose(
        f[["right_hand_x", "right_hand_y", "right_hand_z"]].iloc[k], [0.02 * k + math.cos(yaw), math.sin(yaw), 0.0], atol=1e-12
    )
    parts = rt.human_parts()
    arm = parts["right_lower_arm"]
    np.testing.assert_allclose(arm.point_m[k], [0.02 * k + math.cos(yaw), math.sin(yaw), 0.5], atol=1e-12)
    assert arm.point_b_m is not None
    np.testing.assert_allclose(arm.point_b_m[k], [0.02 * k, 0.0, 0.0], atol=1e-12)
    assert arm.region == "lower_arm" and arm.valid.all()
    # Base-frame velocity by central differences: world v = (2 m/s, 0), rotated by -yaw.
    np.testing.assert_allclose(f["v_base_x"].iloc[k], 2.0 * math.cos(yaw), atol=1e-9)
    np.testing.assert_allclose(f["v_base_y"].iloc[k], -2.0 * math.sin(yaw), atol=1e-9)
    np.testing.assert_allclose(f["v_base_yaw"].iloc[k], 10.0, atol=1e-9)


def test_human_parts_from_pose_array_and_marker_array() -> None:
    items = _base_items()
    for k in range(11):
        t = T0 + k * 10 * MS
        poses = [SimpleNamespace(position=vec(1.0, 0.1 * k, 1.0)), SimpleNamespace(position=vec(1.3, 0.1 * k, 1.0))]
        items.append(("/skeleton", "geometry_msgs/msg/PoseArray", t, SimpleNamespace(header=header(t, "odom"), poses=poses)))
        markers = [
            SimpleNamespace(header=header(t, "odom"), id=7, pose=SimpleNamespace(position=vec(0.0, 0.0, 1.5 + 0.01 * k)))
        ]
        if k == 5:
            markers = []  # the tracker lost the head for one frame
        items.append(("/markers", "visualization_msgs/msg/MarkerArray", t, SimpleNamespace(markers=markers)))
    prof = replace(
        load_profile(),
        humans=(
            HumanPart("arm", "lower_arm", topic="/skeleton", topic_b="/skeleton", index=0, index_b=1, radius_m=0.04),
            HumanPart("head", "skull_forehead", topic="/markers", index=7, radius_m=0.1),
        ),
    )
    rt = build_run_table(FakeRecording(items), prof, source_sha256="0" * 64)
    parts = rt.human_parts()
    arm = parts["arm"]
    assert arm.point_b_m is not None
    np.testing.assert_allclose(arm.point_m[:, 1], 0.1 * np.arange(11), atol=1e-12)
    np.testing.assert_allclose(arm.point_b_m[:, 0], 1.3)
    head = parts["head"]
    # The missing marker at 50 ms is interpolated over (one 10 ms hole < 5 x 10 ms).
    np.testing.assert_allclose(head.point_m[:, 2], 1.5 + 0.01 * np.arange(11), atol=1e-12)
    assert any("1 messages without markers with id 7" in w for w in rt.header["warnings"])


def test_base_pose_from_tf_with_a_gap_flags_rows_and_their_neighbours() -> None:
    items = _base_items()
    for k in (0, 1, 2, 3, 9, 10):  # TF base pose missing between 30 and 90 ms
        t = T0 + k * 10 * MS
        items.append(("/tf", TFM, t, tf_message(t, "odom", "base_link", (0.02 * k, 0.0, 0.0), yaw_to_quat(0.0))))
    rt = build_run_table(FakeRecording(items), load_profile(), source_sha256="0" * 64)
    f = rt.frame
    assert np.isnan(f["base_x"].to_numpy()[4:9]).all() and not np.isnan(f["base_x"].to_numpy()[[0, 3, 9]]).any()
    flag = f["gap_odometry"].to_numpy()
    assert flag.tolist() == [False] * 3 + [True] * 7 + [False]  # 30 and 90 ms: no velocity
    np.testing.assert_allclose(f["v_base_x"].to_numpy()[:3], 2.0, atol=1e-9)
    assert np.isnan(f["v_base_x"].to_numpy()[3:10]).all()


def test_controller_state_is_flattened_by_field() -> None:
    def ctrl(t: int, energy: list[float], k: float) -> SimpleNamespace:
        return SimpleNamespace(
            header=header(t),
            energy=np.array(energy),
            gains=SimpleNamespace(k_nspm=k, active=True),
            pair_names=["tool-hand", "forearm-chest"],
            children=[SimpleNamespace(x=1.0)],
        )

    items = [
        ("/dsec_controller/state", "dsec_msgs/msg/State", T0, ctrl(T0, [1.0, 2.0], 10.0)),
        ("/dsec_controller/state", "dsec_msgs/msg/State", T0 + 10 * MS, ctrl(T0 + 10 * MS, [3.0, 4.0, 5.0], 20.0)),
    ]
    rec = FakeRecording(items)
    from dsec_replay.io.roles import resolve_roles
    from dsec_replay.io.streams import extract_streams

    ss = extract_streams(rec, resolve_roles(load_profile(), rec))
    s = ss.streams["controller_state"]
    f = s.frame
    assert list(f.columns) == ["ctrl_gains_k_nspm", "ctrl_gains_active", "ctrl_energy_0", "ctrl_energy_1", "ctrl_energy_2"]
    assert f["ctrl_energy_1"].tolist() == [2.0, 4.0] and f["ctrl_gains_k_nspm"].tolist() == [10.0, 20.0]
    assert np.isnan(f["ctrl_energy_2"].iloc[0]) and f["ctrl_energy_2"].iloc[1] == 5.0
    assert f["ctrl_gains_active"].tolist() == [1.0, 1.0]
    assert s.labels == {"pair_names": ["tool-hand", "forearm-chest"]}
    assert any("children" in n for n in s.notes)

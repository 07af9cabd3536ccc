"""Profiles: loading, --map overrides, by-name / fallback / by-type matching, joints by name."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from dsec_replay.errors import InputError, UsageError
from dsec_replay.io.joint_columns import map_joint_columns
from dsec_replay.io.profile import (
    ISO_REGIONS,
    apply_overrides,
    load_profile,
    normalize_msgtype,
)
from dsec_replay.io.roles import resolve_roles
from dsec_replay.io.streams import extract_streams
from tests.test_align import JS, ODOM, T0, TWIST, FakeRecording, joint_state, odometry, twist

MS = 1_000_000


def test_default_profile_contents() -> None:
    p = load_profile()
    assert p.name == "ridgeback-6dof" and p.source == "package:ridgeback-6dof"
    assert p.roles["odometry"].topics[:2] == ("/odometry/filtered", "/ridgeback_velocity_controller/odom")
    assert "/odom" in p.roles["odometry"].topics
    assert p.roles["base_cmd"].types == ("geometry_msgs/msg/Twist", "geometry_msgs/msg/TwistStamped")
    assert {"/ft_sensor/wrench", "/wrench"} <= set(p.roles["wrench"].topics)
    assert p.roles["tf"].topics == ("/tf",) and p.roles["tf_static"].topics == ("/tf_static",)
    assert all(h.region in ISO_REGIONS and h.radius_m > 0 for h in p.humans)
    assert any(h.is_capsule for h in p.humans)
    assert p.world_frame == "odom" and "map" in p.world_aliases


def test_profile_errors(tmp_path: Path) -> None:
    with pytest.raises(UsageError, match="unknown profile"):
        load_profile("no-such-profile")
    bad = tmp_path / "bad.toml"
    bad.write_text("name = [")
    with pytest.raises(InputError, match="not valid TOML"):
        load_profile(bad)
    region = tmp_path / "region.toml"
    region.write_text('name = "x"\n[[humans]]\nname = "h"\nregion = "elbow"\ntopic = "/h"\n')
    with pytest.raises(InputError, match="region 'elbow'"):
        load_profile(region)
    clash = tmp_path / "clash.toml"
    clash.write_text('name = "x"\n[[humans]]\nname = "base"\nregion = "hand"\ntopic = "/h"\n')
    with pytest.raises(InputError, match="identifier"):
        load_profile(clash)
    role = tmp_path / "role.toml"
    role.write_text('name = "x"\n[roles.lidar]\ntopics = ["/scan"]\n')
    with pytest.raises(InputError, match="unknown role 'lidar'"):
        load_profile(role)


def test_profile_from_file(tmp_path: Path) -> None:
    f = tmp_path / "mine.toml"
    f.write_text(
        'name = "mine"\nworld_frame = "/map"\n[roles.joint_states]\ntopics = ["/arm/js"]\n'
        'types = ["sensor_msgs/JointState"]\n'
        '[[humans]]\nname = "head"\nregion = "skull_forehead"\nframe = "head_link"\nradius_m = 0.1\n'
    )
    p = load_profile(f)
    assert p.world_frame == "map"
    assert p.roles["joint_states"].types == ("sensor_msgs/msg/JointState",)  # normalized
    assert p.humans[0].frame == "head_link" and p.humans[0].topic is None


def _rec(*topics: tuple[str, str]) -> FakeRecording:
    items = []
    for topic, mt in topics:
        if mt == JS:
            items.append((topic, mt, T0, joint_state(T0, ["a"], [0.0])))
        elif mt == ODOM:
            items.append((topic, mt, T0, odometry(T0, 0.0, 0.0, 0.0)))
        else:
            items.append((topic, mt, T0, twist(0.0)))
    return FakeRecording(items)


def test_name_fallback_type_and_missing() -> None:
    rec = _rec(("/joint_states", JS), ("/ridgeback_velocity_controller/odom", ODOM), ("/teleop/cmd", TWIST))
    m = resolve_roles(load_profile(), rec)
    assert (m["joint_states"].topic, m["joint_states"].how) == ("/joint_states", "name")
    assert (m["odometry"].topic, m["odometry"].how) == ("/ridgeback_velocity_controller/odom", "fallback")
    assert (m["base_cmd"].topic, m["base_cmd"].how) == ("/teleop/cmd", "type")  # the only Twist topic
    assert "only geometry_msgs/msg/Twist" in (m["base_cmd"].note or "")
    assert m["wrench"].how == "missing" and m["wrench"].topic is None
    assert m["humans.right_hand"].how == "missing"


def test_by_type_never_steals_a_named_topic_and_ambiguity_is_reported() -> None:
    rec = _rec(("/odom", ODOM), ("/robot_odom", ODOM), ("/base/js", JS))
    m = resolve_roles(load_profile(), rec)
    assert (m["odometry"].topic, m["odometry"].how) == ("/odom", "fallback")
    assert (m["joint_states"].topic, m["joint_states"].how) == ("/base/js", "type")
    rec2 = _rec(("/a_odom", ODOM), ("/b_odom", ODOM))
    m2 = resolve_roles(load_profile(), rec2)
    assert m2["odometry"].how == "missing" and "ambiguous" in (m2["odometry"].note or "")
    assert "/a_odom" in (m2["odometry"].note or "") and "/b_odom" in (m2["odometry"].note or "")


def test_wrong_type_under_the_name_is_refused() -> None:
    rec = _rec(("/odometry/filtered", TWIST), ("/odom", ODOM))
    m = resolve_roles(load_profile(), rec)
    assert (m["odometry"].topic, m["odometry"].how) == ("/odom", "fallback")
    assert "has type geometry_msgs/msg/Twist" in (m["odometry"].note or "")


def test_map_overrides() -> None:
    rec = _rec(("/joint_states", JS), ("/odom", ODOM), ("/my/odom", ODOM))
    prof = apply_overrides(load_profile(), ["odometry=/my/odom", "humans.right_hand=wrist_frame"])
    m = resolve_roles(prof, rec)
    assert (m["odometry"].topic, m["odometry"].how, m["odometry"].overridden) == ("/my/odom", "name", True)
    assert (m["humans.right_hand"].how, m["humans.right_hand"].frame) == ("frame", "wrist_frame")
    missing = resolve_roles(apply_overrides(load_profile(), ["wrench=/nope"]), rec)
    assert missing["wrench"].how == "missing" and "--map topic /nope" in (missing["wrench"].note or "")
    for bad in ("odometry", "=x", "lidar=/scan", "humans.nobody=/x"):
        with pytest.raises(UsageError):
            apply_overrides(load_profile(), [bad])


def test_normalize_msgtype() -> None:
    assert normalize_msgtype("sensor_msgs/JointState") == "sensor_msgs/msg/JointState"
    assert normalize_msgtype("sensor_msgs/msg/JointState") == "sensor_msgs/msg/JointState"


def test_joint_columns_by_name_with_shuffled_order() -> None:
    model = ["shoulder", "elbow", "wrist"]
    names = [["shoulder", "elbow", "wrist"], ["wrist", "shoulder", "elbow"], ["elbow", "gripper"], ["elbow", "wrist"]]
    values = [[1.0, 2.0, 3.0], [30.0, 10.0, 20.0], [200.0, 9.0], []]
    jc = map_joint_columns(names, values, model)
    want = np.array(
        [[1.0, 2.0, 3.0], [10.0, 20.0, 30.0], [np.nan, 200.0, np.nan], [np.nan, np.nan, np.nan]]
    )
    np.testing.assert_array_equal(jc.values, want)
    assert jc.missing == () and jc.extra == ("gripper",)
    jc2 = map_joint_columns(names[:1], values[:1], ["shoulder", "hip"])
    assert jc2.missing == ("hip",)
    with pytest.raises(InputError, match="2 values for 3 names"):
        map_joint_columns([["a", "b", "c"]], [[1.0, 2.0]], ["a"])
    with pytest.raises(InputError, match="twice"):
        map_joint_columns([["a", "a"]], [[1.0, 2.0]], ["a"])


def test_stream_joint_columns_follow_names_not_positions() -> None:
    items = [
        ("/joint_states", JS, T0, joint_state(T0, ["j2", "j1"], [0.2, 0.1])),
        ("/joint_states", JS, T0 + 2 * MS, joint_state(T0 + 2 * MS, ["j1", "j2"], [1.1, 1.2])),
    ]
    rec = FakeRecording(items)
    ss = extract_streams(rec, resolve_roles(load_profile(), rec), joint_names=["j1", "j2", "j3"])
    f = ss.streams["joint_states"].frame
    assert f["q_j1"].tolist() == [0.1, 1.1] and f["q_j2"].tolist() == [0.2, 1.2]
    assert np.isnan(f["q_j3"]).all() and ss.joint_missing == ("j3",)
    assert any("j3" in n for n in ss.notes)

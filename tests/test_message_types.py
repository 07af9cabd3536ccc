"""More message types for the roles, ``--map`` field mappings, role hints, rates from stamps.

Every recording is written here (rosbags' typestores; custom types registered from .msg text)
and read back through open_recording / build_run_table / inspect; values must equal what was
written.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from dsec_replay.errors import InputError, ModelError, UsageError
from dsec_replay.io.inspect import inspect_paths
from dsec_replay.io.profile import (
    MAP_SYNTAX,
    apply_map,
    load_profile,
    profile_from_dict,
)
from dsec_replay.io.readers import open_recording
from dsec_replay.io.roles import resolve_roles
from dsec_replay.io.runtable_build import build_run_table
from tests.synth_recordings import _build

T0 = 1_700_000_000_000_000_000
MS = 1_000_000
N = 20  # messages per topic, 100 Hz
JOINTS = ("j1", "j2", "j3")

JTCS_ROS1 = """\
std_msgs/Header header
string[] joint_names
trajectory_msgs/JointTrajectoryPoint desired
trajectory_msgs/JointTrajectoryPoint actual
trajectory_msgs/JointTrajectoryPoint error
"""
JTCS_ROS2 = """\
std_msgs/Header header
string[] joint_names
trajectory_msgs/JointTrajectoryPoint reference
trajectory_msgs/JointTrajectoryPoint feedback
trajectory_msgs/JointTrajectoryPoint error
trajectory_msgs/JointTrajectoryPoint output
"""
FRANKA = "std_msgs/Header header\nfloat64[3] q\nfloat64[3] dq\nfloat64[3] tau_J\n"
FT = "std_msgs/Header header\ngeometry_msgs/Vector3 force\ngeometry_msgs/Vector3 torque\n"
JTCS = "control_msgs/msg/JointTrajectoryControllerState"


def _store(ros: int) -> Typestore:
    store = get_typestore(Stores.ROS1_NOETIC if ros == 1 else Stores.ROS2_HUMBLE)
    add = dict(get_types_from_msg(JTCS_ROS1 if ros == 1 else JTCS_ROS2, JTCS))
    if ros == 2:
        add.update(get_types_from_msg(FRANKA, "franka_msgs/msg/FrankaState"))
        add.update(get_types_from_msg(FT, "my_msgs/msg/Ft"))
    store.register(add)
    return store


def _hdr(t: int, frame: str = "odom") -> dict[str, Any]:
    return {"stamp": {"sec": t // 10**9, "nanosec": t % 10**9}, "frame_id": frame}


def _joints(i: int) -> tuple[list[float], list[float], list[float]]:
    return [0.1 * i + k for k in range(3)], [0.01 * i - k for k in range(3)], [2.0 * i + 10 * k for k in range(3)]


def _p(i: int, k: int = 0) -> dict[str, float]:
    return {"x": 0.01 * i + k, "y": -0.02 * i + 2 * k, "z": 1.0 + 0.001 * i}


def _xyz(i: int, k: int = 0) -> list[float]:
    p = _p(i, k)
    return [p["x"], p["y"], p["z"]]


def _write(path: Path, ros: int, items: list[tuple[str, str, int, dict[str, Any]]]) -> Path:
    store = _store(ros)
    topics = dict.fromkeys((t, mt) for t, mt, _, _ in items)
    if ros == 1:
        from rosbags.rosbag1 import Writer

        with Writer(path) as w:
            conns = {}
            for t, mt in topics:
                msgdef, md5 = store.generate_msgdef(mt)
                conns[t] = w.add_connection(t, mt, msgdef=msgdef, md5sum=md5)
            for t, mt, ns, vals in sorted(items, key=lambda x: x[2]):
                w.write(conns[t], ns, bytes(store.serialize_ros1(_build(store, mt, vals), mt)))
        return path
    from mcap.writer import Writer as McapWriter

    with open(path, "wb") as fh:
        mw = McapWriter(fh)
        mw.start(profile="ros2", library="test")
        chans = {}
        for t, mt in topics:
            msgdef, _ = store.generate_msgdef(mt, ros_version=2)
            chans[t] = mw.register_channel(t, "cdr", mw.register_schema(mt, "ros2msg", msgdef.encode()))
        for t, mt, ns, vals in sorted(items, key=lambda x: x[2]):
            data = bytes(store.serialize_cdr(_build(store, mt, vals), mt))
            mw.add_message(chans[t], log_time=ns, data=data, publish_time=ns)
        mw.finish()
    return path


def _point(q: list[float], v: list[float], e: list[float]) -> dict[str, Any]:
    return {"positions": q, "velocities": v, "effort": e}


def _ros2_items() -> list[tuple[str, str, int, dict[str, Any]]]:
    items: list[tuple[str, str, int, dict[str, Any]]] = []
    zero = _point([0.0] * 3, [0.0] * 3, [0.0] * 3)
    for i in range(N):
        t = T0 + i * 10 * MS
        q, v, e = _joints(i)
        items.append(("/arm/state", JTCS, t, {"header": _hdr(t), "joint_names": list(JOINTS), "reference": zero,
                                             "feedback": _point(q, v, e), "error": zero, "output": zero}))
        items.append(("/franka_state", "franka_msgs/msg/FrankaState", t, {"header": _hdr(t), "q": q, "dq": v, "tau_J": e}))
        items.append(("/ft", "geometry_msgs/msg/WrenchStamped", t,
                      {"header": _hdr(t, "ft_frame"), "wrench": {"force": _p(i), "torque": _p(i, 1)}}))
        items.append(("/my_ft", "my_msgs/msg/Ft", t, {"header": _hdr(t, "ft_frame"), "force": _p(i, 2), "torque": _p(i, 3)}))
        items.append(("/h/pose", "geometry_msgs/msg/PoseStamped", t, {"header": _hdr(t), "pose": {"position": _p(i, 0)}}))
        items.append(("/h/point", "geometry_msgs/msg/PointStamped", t, {"header": _hdr(t), "point": _p(i, 1)}))
        items.append(("/h/poses", "geometry_msgs/msg/PoseArray", t,
                      {"header": _hdr(t), "poses": [{"position": _p(i, 9)}, {"position": _p(i, 2)}]}))
        items.append(("/h/transform", "geometry_msgs/msg/TransformStamped", t,
                      {"header": _hdr(t), "child_frame_id": "elbow", "transform": {"translation": _p(i, 3), "rotation": {"w": 1.0}}}))
        markers = [
            {"header": _hdr(t), "ns": "other", "id": 7, "pose": {"position": _p(i, 8)}},
            {"header": _hdr(t), "ns": "body", "id": 7, "pose": {"position": _p(i, 4)}},
        ]
        items.append(("/h/markers", "visualization_msgs/msg/MarkerArray", t, {"markers": markers}))
        tf = {"header": _hdr(t), "child_frame_id": "head", "transform": {"translation": _p(i, 5), "rotation": {"w": 1.0}}}
        items.append(("/tf", "tf2_msgs/msg/TFMessage", t, {"transforms": [tf]}))
    return items


HUMANS: dict[str, tuple[dict[str, Any], int]] = {  # part -> (profile entry, offset k of the values written)
    "p_pose": ({"topic": "/h/pose"}, 0),
    "p_point": ({"topic": "/h/point"}, 1),
    "p_array": ({"topic": "/h/poses", "index": 1}, 2),
    "p_transform": ({"topic": "/h/transform"}, 3),
    "p_marker": ({"topic": "/h/markers", "index": 7, "ns": "body"}, 4),
    "p_frame": ({"frame": "head"}, 5),
}


def _profile() -> Any:
    roles = {"joint_states": {"topics": ["/joint_states"], "types": ["sensor_msgs/msg/JointState"]},
             "wrench": {"topics": ["/wrist_ft"], "types": ["geometry_msgs/msg/WrenchStamped"]},
             "tf": {"topics": ["/tf"], "types": ["tf2_msgs/msg/TFMessage"]}}
    humans = [{"name": n, "region": "hand", "radius_m": 0.05, **entry} for n, (entry, _k) in HUMANS.items()]
    return profile_from_dict({"name": "types", "roles": roles, "humans": humans, "world_frame": "odom"})


@pytest.fixture(scope="module")
def rec2(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _write(tmp_path_factory.mktemp("types") / "types.mcap", 2, _ros2_items())


@pytest.fixture(scope="module")
def rec1(tmp_path_factory: pytest.TempPathFactory) -> Path:
    items = []
    zero = _point([0.0] * 3, [0.0] * 3, [0.0] * 3)
    for i in range(N):
        t = T0 + i * 10 * MS
        q, v, e = _joints(i)
        items.append(("/arm/state", JTCS, t, {"header": _hdr(t), "joint_names": list(JOINTS), "desired": zero,
                                             "actual": _point(q, v, e), "error": zero}))
    return _write(tmp_path_factory.mktemp("types1") / "jtcs.bag", 1, items)


def _table(path: Path, items: list[str]) -> Any:
    with open_recording(path) as rec:
        return build_run_table(rec, apply_map(_profile(), items))


def _want_joints() -> dict[str, np.ndarray]:
    rows = [_joints(i) for i in range(N)]
    out = {}
    for k, pre in enumerate(("q", "v", "tau")):
        for j, name in enumerate(JOINTS):
            out[f"{pre}_{name}"] = np.array([r[k][j] for r in rows])
    return out


@pytest.mark.parametrize("which", ["ros1-actual", "ros2-feedback", "custom-fields"])
def test_joint_states_from_other_types(which: str, rec1: Path, rec2: Path) -> None:
    if which == "ros1-actual":
        rt = _table(rec1, ["joint_states=/arm/state"])
    elif which == "ros2-feedback":
        rt = _table(rec2, ["joint_states=/arm/state"])
    else:
        rt = _table(rec2, ["joint_states=/franka_state:q,dq,tau_J", "joint_states.names=j1,j2,j3"])
        assert rt.header["roles"]["joint_states"]["fields"] == ["q", "dq", "tau_J"]
    assert len(rt.frame) == N and rt.header["joints"]["names"] == list(JOINTS)
    for col, want in _want_joints().items():
        np.testing.assert_array_equal(rt.frame[col].to_numpy(), want, err_msg=col)
    np.testing.assert_array_equal(rt.joint_positions(list(JOINTS))[:, 1], _want_joints()["q_j2"])


def test_custom_joint_fields_need_names_and_may_skip_one(rec2: Path) -> None:
    with pytest.raises(InputError, match=r"needs joint names.*joint_states\.names="):
        _table(rec2, ["joint_states=/franka_state:q,dq"])
    rt = _table(rec2, ["joint_states=/franka_state:q,,tau_J", "joint_states.names=j1,j2,j3"])
    assert np.isnan(rt.frame["v_j1"]).all()
    np.testing.assert_array_equal(rt.frame["tau_j3"].to_numpy(), _want_joints()["tau_j3"])
    with pytest.raises(InputError, match="3 values for 2 joint names"):
        _table(rec2, ["joint_states=/franka_state:q", "joint_states.names=j1,j2"])


def test_human_parts_from_every_type(rec2: Path) -> None:
    rt = _table(rec2, ["joint_states=/arm/state"])
    for name, (_entry, k) in HUMANS.items():
        got = rt.frame[[f"{name}_{a}" for a in "xyz"]].to_numpy()
        want = np.array([_xyz(i, k) for i in range(N)])
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12, err_msg=name)
        assert rt.header["humans"][name]["present"] is True
    # --map with a marker namespace / PoseArray index
    rt2 = _table(rec2, ["joint_states=/arm/state", "humans.p_pose=/h/markers#other/7", "humans.p_point=/h/poses#0"])
    np.testing.assert_allclose(rt2.frame[["p_pose_x", "p_pose_y"]].to_numpy(), [[_xyz(i, 8)[0], _xyz(i, 8)[1]] for i in range(N)])
    np.testing.assert_allclose(rt2.frame["p_point_x"].to_numpy(), [_xyz(i, 9)[0] for i in range(N)])


def test_wrench_at_a_named_link_and_from_custom_fields(rec2: Path) -> None:
    rt = _table(rec2, ["joint_states=/arm/state", "wrench=/ft", "wrench.link=tool0"])
    np.testing.assert_array_equal(rt.frame["wrench_fx_n"].to_numpy(), [_p(i)["x"] for i in range(N)])
    np.testing.assert_array_equal(rt.frame["wrench_tz_nm"].to_numpy(), [_p(i, 1)["z"] for i in range(N)])
    assert rt.header["wrench"] == {"topic": "/ft", "msgtype": "geometry_msgs/msg/WrenchStamped", "link": "tool0",
                                   "link_source": "profile", "frame_id": "ft_frame"}
    rt2 = _table(rec2, ["joint_states=/arm/state", "wrench=/my_ft:force,torque"])
    np.testing.assert_array_equal(rt2.frame["wrench_fy_n"].to_numpy(), [_p(i, 2)["y"] for i in range(N)])
    np.testing.assert_array_equal(rt2.frame["wrench_tx_nm"].to_numpy(), [_p(i, 3)["x"] for i in range(N)])
    assert rt2.header["wrench"]["link"] == "ft_frame" and rt2.header["wrench"]["link_source"] == "frame_id"


def test_apply_map_syntax_errors_name_item_and_syntax() -> None:
    prof = load_profile()
    for bad in ("joint_states", "=x", "lidar=/scan", "odometry=/o:x", "joint_states=/t:,,", "wrench=/t:a,b,c",
                "humans.right_hand=/h#x", "joint_states.bogus=1", "humans.nobody=/x", "joint_states=/t:a-b"):
        with pytest.raises(UsageError) as err:
            apply_map(prof, [bad])
        assert repr(bad) in str(err.value) and MAP_SYNTAX in str(err.value), bad
    p = apply_map(prof, ["joint_states=/fs:q,dq,tau_J", "joint_states.names=a,b", "wrench.link=/tool0",
                         "humans.right_hand=/markers#body/3"])
    js = p.roles["joint_states"]
    assert js.topics == ("/fs",) and js.fields == ("q", "dq", "tau_J") and js.names == ("a", "b") and js.overridden
    assert p.roles["wrench"].link == "tool0"
    hand = next(h for h in p.humans if h.name == "right_hand")
    assert (hand.topic, hand.index, hand.ns) == ("/markers", 3, "body")
    assert prof.roles["joint_states"].fields == ()  # pure: the input profile is unchanged


def test_unfilled_role_names_fitting_topics_and_the_map_option(rec1: Path) -> None:
    with open_recording(rec1) as rec:
        m = resolve_roles(load_profile(), rec)
        assert m["joint_states"].how == "missing"
        assert "/arm/state" in (m["joint_states"].note or "") and "--map joint_states=/arm/state" in (m["joint_states"].note or "")
        with pytest.raises(Exception) as err:
            build_run_table(rec, load_profile())
    text = str(err.value)
    assert "\n" not in text and "/arm/state (control_msgs/msg/JointTrajectoryControllerState)" in text
    assert "--map joint_states=/arm/state" in text


def test_missing_joint_columns_error_points_to_the_map_option(rec2: Path) -> None:
    rt = _table(rec2, [])  # no JointState topic: the grid comes from another stream
    assert any("--map joint_states=/arm/state" in w for w in rt.header["warnings"])
    with pytest.raises(ModelError, match="--map joint_states=/arm/state"):
        rt.joint_positions(list(JOINTS))


def test_inspect_rates_from_stamps_with_bursty_receive_times(tmp_path: Path) -> None:
    items: list[tuple[str, str, int, dict[str, Any]]] = []
    for i in range(40):  # stamps every 10 ms; received in bursts of 5 (same log time, or 1 us apart)
        stamp = T0 + i * 10 * MS
        log = T0 + (i // 5) * 50 * MS + 60 * MS + (i % 5) * 1000 * (i // 20)
        items.append(("/h/point", "geometry_msgs/msg/PointStamped", log, {"header": _hdr(stamp), "point": _p(i)}))
        items.append(("/bursty", "std_msgs/msg/Float64", T0 + (i // 5) * 50 * MS, {"data": float(i)}))
    path = _write(tmp_path / "bursty.mcap", 2, items)
    res = inspect_paths([path])
    topics = {t["topic"]: t for t in res.document["files"][0]["topics"]}
    pt = topics["/h/point"]
    assert pt["rate_source"] == "header" and pt["rate_hz"] == pytest.approx(100.0)
    assert pt["jitter_ms"] == pytest.approx(0.0, abs=1e-9) and pt["max_gap_s"] == pytest.approx(0.01)
    b = topics["/bursty"]  # no header: receive times, zero gaps of a burst ignored
    assert b["rate_source"] == "log" and b["rate_hz"] == pytest.approx(20.0)

"""Reader front: round trips through every format, filtering, custom types, bad input.

Expected values come from tests/synth_recordings.py (closed-form functions of time, written
with rosbags' / mcap's writers), never from the reader under test.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest
import yaml

from dsec_replay.errors import RecordingError
from dsec_replay.io.readers import open_recording
from dsec_replay.io.recording import FORMATS as RECORDING_FORMATS
from tests.synth_recordings import (
    CONTROLLER_STATE_MSG,
    FORMATS,
    SynthSpec,
    assert_close,
    expected_counts,
    expected_messages,
    write_recording,
)

SPEC = SynthSpec(duration_s=0.4)
FORMAT_NAME = {
    "ros1-bag": "ros1-bag",
    "ros2-sqlite3": "ros2-bag",
    "ros2-mcap": "ros2-bag",
    "mcap-ros2": "mcap-ros2",
    "mcap-ros1": "mcap-ros1",
}


@pytest.fixture(scope="module")
def recordings(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("synth")
    return {fmt: write_recording(root / fmt, fmt, SPEC) for fmt in FORMATS}


@pytest.mark.parametrize("fmt", FORMATS)
def test_round_trip_counts_and_values(recordings: dict[str, Path], fmt: str) -> None:
    want = expected_messages(SPEC)
    with open_recording(recordings[fmt]) as rec:
        assert rec.format == FORMAT_NAME[fmt] and rec.format in RECORDING_FORMATS
        assert {t: i.count for t, i in rec.topics.items()} == expected_counts(SPEC)
        assert all(i.decodable for i in rec.topics.values())
        assert rec.topics["/controller_state"].msgtype == "dsec_msgs/msg/ControllerState"
        assert rec.health.indexed and not rec.health.recovered and not rec.health.truncated
        assert rec.start_ns == SPEC.start_ns
        got: dict[str, list] = {}
        last = -1
        for m in rec.messages():
            assert m.log_time_ns >= last  # log-time order across topics
            last = m.log_time_ns
            got.setdefault(m.topic, []).append(m)
    from tests.synth_recordings import plain

    for topic, exp in want.items():
        assert len(got[topic]) == len(exp), topic
        for g, e in zip(got[topic], exp, strict=False):
            assert g.log_time_ns == e.log_time_ns
            assert_close(plain(g.msg), e.values, path=f"{fmt}{topic}")
    # attribute access on the custom message
    cs = got["/controller_state"][3].msg
    assert cs.danger_index == pytest.approx(0.25 * (3 * 0.01))
    assert list(cs.pair_names) == ["tool-right_hand", "forearm-torso"]


@pytest.mark.parametrize("fmt", FORMATS)
def test_topic_and_time_window(recordings: dict[str, Path], fmt: str) -> None:
    t0 = SPEC.start_ns + 100_000_000
    t1 = SPEC.start_ns + 250_000_000
    want = [e.log_time_ns for e in expected_messages(SPEC)["/joint_states"] if t0 <= e.log_time_ns < t1]
    with open_recording(recordings[fmt]) as rec:
        got = [m for m in rec.messages(["/joint_states", "/cmd_vel"], t0, t1)]
    js = [m.log_time_ns for m in got if m.topic == "/joint_states"]
    assert js == want and len(js) == 75  # 500 Hz x 0.15 s
    cmd = [m for m in got if m.topic == "/cmd_vel"]
    assert len(cmd) == 3  # 20 Hz: 0.10, 0.15, 0.20 s
    assert {m.topic for m in got} == {"/joint_states", "/cmd_vel"}


def test_topic_over_two_connections(tmp_path: Path) -> None:
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC)
    Twist = store.types["geometry_msgs/msg/Twist"]
    V = store.types["geometry_msgs/msg/Vector3"]
    dst = tmp_path / "two.bag"
    with Writer(dst) as w:
        a = w.add_connection("/cmd_vel", "geometry_msgs/msg/Twist", typestore=store, callerid="/a")
        b = w.add_connection("/cmd_vel", "geometry_msgs/msg/Twist", typestore=store, callerid="/b")
        for i in range(10):
            msg = Twist(linear=V(x=float(i), y=0.0, z=0.0), angular=V(x=0.0, y=0.0, z=0.0))
            w.write(a if i % 2 else b, 1000 + i, store.serialize_ros1(msg, "geometry_msgs/msg/Twist"))
    with open_recording(dst) as rec:
        info = rec.topics["/cmd_vel"]
        assert (info.count, info.connections) == (10, 2)
        assert [m.msg.linear.x for m in rec.messages()] == [float(i) for i in range(10)]


@pytest.mark.parametrize("fmt", ["ros1-bag", "mcap-ros2", "mcap-ros1", "ros2-sqlite3"])
def test_missing_definition_and_msg_path(tmp_path: Path, fmt: str) -> None:
    spec = SynthSpec(duration_s=0.1, no_definition=frozenset({"/controller_state"}))
    path = write_recording(tmp_path / "rec", fmt, spec)
    with open_recording(path) as rec:
        info = rec.topics["/controller_state"]
        assert not info.decodable and "dsec_msgs/msg/ControllerState" in (info.error or "")
        assert "/controller_state" in rec.health.undecodable
        topics = {m.topic for m in rec.messages()}
        assert "/controller_state" not in topics and "/joint_states" in topics  # never fatal
    msgdir = tmp_path / "defs" / "dsec_msgs" / "msg"
    msgdir.mkdir(parents=True)
    (msgdir / "ControllerState.msg").write_text(CONTROLLER_STATE_MSG)
    with open_recording(path, msg_paths=[tmp_path / "defs"]) as rec:
        assert rec.topics["/controller_state"].decodable
        states = [m.msg for m in rec.messages(["/controller_state"])]
    want = expected_messages(spec)["/controller_state"]
    assert len(states) == len(want) == 10
    assert [s.danger_index for s in states] == pytest.approx([e.values["danger_index"] for e in want])


def test_bad_inputs(tmp_path: Path) -> None:
    empty = tmp_path / "empty.bag"
    empty.write_bytes(b"")
    noise = tmp_path / "noise.mcap"
    noise.write_bytes(os.urandom(4096))
    nodir = tmp_path / "nothing"
    nodir.mkdir()
    (nodir / "notes.txt").write_text("no recording here")
    for p in (empty, noise, nodir, tmp_path / "missing.bag"):
        with pytest.raises(RecordingError) as err:
            open_recording(p)
        assert "\n" not in str(err.value) and err.value.exit_code == 3


def test_wrong_extension_opens_by_content(recordings: dict[str, Path], tmp_path: Path) -> None:
    fake = tmp_path / "actually_a_bag.mcap"
    shutil.copyfile(recordings["ros1-bag"], fake)
    with open_recording(fake) as rec:
        assert rec.format == "ros1-bag"
        assert rec.topics["/joint_states"].count == expected_counts(SPEC)["/joint_states"]
        assert any("extension" in w for w in rec.health.warnings)
    db = next(recordings["ros2-sqlite3"].glob("*.db3"))
    bare = tmp_path / "bare.db3"
    shutil.copyfile(db, bare)
    with open_recording(bare) as rec:
        assert rec.format == "ros2-db3"
        assert {t: i.count for t, i in rec.topics.items()} == expected_counts(SPEC)


def test_metadata_mismatch_and_folder_without_metadata(recordings: dict[str, Path], tmp_path: Path) -> None:
    folder = tmp_path / "bag"
    shutil.copytree(recordings["ros2-mcap"], folder)
    meta = yaml.safe_load((folder / "metadata.yaml").read_text())
    info = meta["rosbag2_bagfile_information"]
    info["topics_with_message_count"][0]["message_count"] += 7  # /joint_states
    info["message_count"] += 7
    (folder / "metadata.yaml").write_text(yaml.safe_dump(meta))
    with open_recording(folder) as rec:
        mm = rec.health.metadata_mismatch
        assert any("/joint_states" in m and "declares" in m for m in mm)
        assert any(m.startswith("message_count") for m in mm)
        assert rec.topics["/joint_states"].count == expected_counts(SPEC)["/joint_states"]
    (folder / "metadata.yaml").unlink()
    with open_recording(folder) as rec:
        assert rec.format == "ros2-bag" and rec.health.recovered and not rec.health.indexed
        assert {t: i.count for t, i in rec.topics.items()} == expected_counts(SPEC)
        assert rec.health.recovered_messages == sum(expected_counts(SPEC).values())


def test_split_folder_without_metadata(recordings: dict[str, Path], tmp_path: Path) -> None:
    """Two bag files of one run in one folder (split bag without metadata.yaml): merged."""
    folder = tmp_path / "split"
    folder.mkdir()
    a = write_recording(tmp_path / "a", "mcap-ros2", SPEC.only("/joint_states"))
    b = write_recording(tmp_path / "b", "mcap-ros2", SPEC.only("/wrist_ft"))
    shutil.copyfile(a, folder / "run_0.mcap")
    shutil.copyfile(b, folder / "run_1.mcap")
    with open_recording(folder) as rec:
        assert {t: i.count for t, i in rec.topics.items()} == {"/joint_states": 200, "/wrist_ft": 400}
        times = [m.log_time_ns for m in rec.messages()]
    assert times == sorted(times) and len(times) == 600


def test_bag_active_is_recovered(recordings: dict[str, Path], tmp_path: Path) -> None:
    """A .bag.active (recorder killed): no index; every message is read by the scan."""
    data = bytearray(recordings["ros1-bag"].read_bytes())
    from rosbags.rosbag1 import Reader

    with Reader(recordings["ros1-bag"]) as r:  # rosbags' own index of the intact file
        end_of_chunks = max(r.chunks[c.pos].datapos + r.chunks[c.pos].datasize for c in r.chunk_infos)
    active = tmp_path / "run.bag.active"
    # keep chunks and their index-data records, drop connection/chunk-info index; zero index_pos
    head_end = data.index(b"index_pos=") + len(b"index_pos=")
    data[head_end : head_end + 8] = b"\0" * 8
    active.write_bytes(bytes(data[: end_of_chunks]))
    with open_recording(active) as rec:
        assert rec.format == "ros1-bag"
        assert rec.health.recovered and not rec.health.indexed
        assert {t: i.count for t, i in rec.topics.items()} == expected_counts(SPEC)
        assert sum(1 for _ in rec.messages()) == sum(expected_counts(SPEC).values())


def test_bench_smoke() -> None:
    """bench/bench_ingest.py at a tiny size: both readers agree on messages and values."""
    import subprocess
    import sys

    root = Path(__file__).resolve().parents[1]
    proc = subprocess.run(
        [sys.executable, str(root / "bench" / "bench_ingest.py"), "--size-mb", "1", "--repeat", "1"],
        capture_output=True, text=True, timeout=120, cwd=root,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "same messages and values" in proc.stdout


def test_msg_path_idl(tmp_path: Path) -> None:
    """An .idl definition from --msg-path decodes a CDR topic recorded without definition."""
    spec = SynthSpec(duration_s=0.1, no_definition=frozenset({"/controller_state"}))
    path = write_recording(tmp_path / "rec", "mcap-ros2", spec)
    idl = tmp_path / "defs" / "ControllerState.idl"
    idl.parent.mkdir()
    idl.write_text(
        "module dsec_msgs { module msg { struct ControllerState {\n"
        "  std_msgs::msg::Header header;\n  sequence<double> energy;\n  sequence<double> energy_bound;\n"
        "  sequence<double> damping;\n  double danger_index;\n  sequence<string> pair_names;\n}; }; };\n"
    )
    with open_recording(path, msg_paths=[tmp_path / "defs"]) as rec:
        assert rec.topics["/controller_state"].decodable
        got = [m.msg for m in rec.messages(["/controller_state"])]
    want = expected_messages(spec)["/controller_state"]
    assert len(got) == len(want) == 10
    for g, e in zip(got, want, strict=False):
        assert list(g.damping) == pytest.approx(e.values["damping"])
        assert list(g.pair_names) == e.values["pair_names"]

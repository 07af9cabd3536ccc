"""Structural memory checks of the reading path: a camera topic next to the physics topics is
never decoded nor copied out of its chunk, and the physics topics go the bulk path."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rosbags.rosbag1 import Writer
from rosbags.typesys import Stores, get_typestore

import dsec_replay.io.bulk as bulk
import dsec_replay.io.fastdecode as fastdecode
from dsec_replay.io.profile import load_profile
from dsec_replay.io.readers import FileRecording, open_recording
from dsec_replay.io.roles import resolve_roles
from dsec_replay.io.streams import extract_streams


def _bag(path: Path) -> Path:
    store = get_typestore(Stores.ROS1_NOETIC)
    T = store.types
    Header, Time = T["std_msgs/msg/Header"], T["builtin_interfaces/msg/Time"]
    Vec = T["geometry_msgs/msg/Vector3"]
    t0 = 1_700_000_000 * 10**9
    with Writer(path) as w:
        types = ("sensor_msgs/msg/JointState", "geometry_msgs/msg/WrenchStamped", "sensor_msgs/msg/CompressedImage")
        conns = {}
        for topic, mt in zip(("/joint_states", "/wrist_ft", "/camera/image/compressed"), types, strict=True):
            msgdef, md5 = store.generate_msgdef(mt)
            conns[topic] = (w.add_connection(topic, mt, msgdef=msgdef, md5sum=md5), mt)
        img = np.random.default_rng(0).integers(0, 256, 200_000, dtype=np.uint8)
        for i in range(400):
            ns = t0 + i * 2_000_000
            h = Header(seq=i, stamp=Time(sec=ns // 10**9, nanosec=ns % 10**9), frame_id="base_link")
            js = T["sensor_msgs/msg/JointState"](header=h, name=["a", "b"], position=np.array([i, 2.0 * i]),
                                                 velocity=np.zeros(2), effort=np.ones(2))  # fmt: skip
            ft = T["geometry_msgs/msg/WrenchStamped"](header=h, wrench=T["geometry_msgs/msg/Wrench"](
                force=Vec(x=1.0 * i, y=0.0, z=0.0), torque=Vec(x=0.0, y=0.0, z=0.0)))  # fmt: skip
            for topic, msg in (("/joint_states", js), ("/wrist_ft", ft)):
                c, mt = conns[topic]
                w.write(c, ns, store.serialize_ros1(msg, mt))
            if i % 20 == 0:
                c, mt = conns["/camera/image/compressed"]
                im = T[mt](header=h, format="jpeg", data=img)
                w.write(c, ns, store.serialize_ros1(im, mt))
    return path


def test_camera_topic_is_never_decoded_or_copied(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = _bag(tmp_path / "cam.bag")
    decoded: list[str] = []
    batches: list[str] = []
    gathered: list[int] = []
    real_decode, real_batch, real_gather = FileRecording.decode, fastdecode.decode_batch, bulk._gather

    def spy_decode(self: FileRecording, si: int, cid: int, t: int, data: Any) -> Any:
        decoded.append(self._sources[si].channels[cid].topic)
        return real_decode(self, si, cid, t, data)

    def spy_batch(store: Any, msgtype: str, *a: Any, **k: Any) -> Any:
        batches.append(msgtype)
        return real_batch(store, msgtype, *a, **k)

    def spy_gather(batch: Any, rows: Any) -> Any:
        gathered.append(int(batch.lengths[rows].max()))
        return real_gather(batch, rows)

    monkeypatch.setattr(FileRecording, "decode", spy_decode)
    monkeypatch.setattr(bulk, "decode_batch", spy_batch)
    monkeypatch.setattr(bulk, "_gather", spy_gather)
    with open_recording(path) as rec:
        assert rec.topics["/camera/image/compressed"].count == 20
        ss = extract_streams(rec, resolve_roles(load_profile(), rec))
    assert "/camera/image/compressed" not in decoded
    assert "sensor_msgs/msg/CompressedImage" not in batches
    assert gathered and max(gathered) < 1000  # only physics payloads were copied out of chunks
    assert set(batches) == {"sensor_msgs/msg/JointState", "geometry_msgs/msg/WrenchStamped"}
    assert not decoded  # every physics message took the bulk path
    # independent values: what was written
    assert np.array_equal(ss.streams["wrench"].columns["wrench_fx_n"], np.arange(400, dtype=float))

"""Bulk reading equals rosbags' decoding on every fixture and third-party recording.

For each recording: every decodable topic is read by :func:`dsec_replay.io.bulk.read_bulk`
and, message by message, by :meth:`Recording.messages` (rosbags); every fast-decoded value,
string and sequence length must equal rosbags' object. The fixtures' streams
(:func:`extract_streams`) must be identical with and without the bulk path. The third-party
folder ``../shared/data`` is skipped (with the reason) when absent.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from dsec_replay.errors import DsecReplayError
from dsec_replay.io.bulk import Piece, read_bulk
from dsec_replay.io.profile import load_profile
from dsec_replay.io.readers import FileRecording, open_recording
from dsec_replay.io.roles import resolve_roles
from dsec_replay.io.streams import extract_streams
from tests.test_fastdecode import _get

ROOT = Path(__file__).resolve().parents[1]
FIXTURES = sorted(p for p in (ROOT / "fixtures").iterdir() if p.suffix in (".bag", ".mcap") or p.is_dir())
SHARED = ROOT.parent / "shared" / "data"
MAX_BYTES = 30_000_000


def _shared() -> list[Path]:
    if not SHARED.is_dir():
        return []
    exts = (".bag", ".mcap", ".db3")
    return sorted(p for p in SHARED.rglob("*") if p.is_file() and p.suffix in exts and 0 < p.stat().st_size < MAX_BYTES)


def _compare(path: Path) -> int:
    """Fast-decoded messages compared; raises AssertionError on the first difference."""
    try:
        rec = open_recording(path)
    except DsecReplayError:
        return 0
    with rec:
        topics = {t for t, info in rec.topics.items() if info.decodable}
        pieces: dict[str, list[Piece]] = {t: [] for t in topics}

        def sink(topic: str, piece: Piece) -> bool:
            pieces[topic].append(piece)
            return True

        slow = read_bulk(rec, topics, sink)
        checked = 0
        for topic in sorted(topics - slow):
            ref = [m for m in rec.messages([topic])]
            got: list[tuple[int, Any, int]] = []
            for p in pieces[topic]:
                if p.group is not None:
                    got.extend((int(t), p.group, k) for k, t in enumerate(p.log_ns.tolist()))
                else:
                    got.extend((m.log_time_ns, m.msg, -1) for m in p.messages or [])
            assert len(got) == len(ref), topic
            for (t, obj, k), m in zip(got, ref, strict=True):
                assert t == m.log_time_ns, topic
                if k < 0:
                    continue
                checked += 1
                for leaf, arr in obj.num.items():
                    want = np.asarray(_get(m.msg, leaf), dtype=np.float64)
                    assert np.array_equal(want, np.asarray(arr[k], dtype=np.float64), equal_nan=True), (topic, leaf)
                for leaf, vals in obj.text.items():
                    assert vals[k] == _get(m.msg, leaf), (topic, leaf)
                for leaf, vals in obj.texts.items():
                    assert vals[k] == tuple(_get(m.msg, leaf)), (topic, leaf)
        return checked


@pytest.mark.parametrize("path", FIXTURES, ids=lambda p: p.name)
def test_fixture_values_equal_rosbags(path: Path) -> None:
    assert _compare(path) > 0


@pytest.mark.parametrize("path", FIXTURES, ids=lambda p: p.name)
def test_fixture_streams_identical_with_and_without_bulk(path: Path) -> None:
    runs = []
    for bulk in (True, False):
        with open_recording(path) as rec:
            ss = extract_streams(rec, resolve_roles(load_profile(), rec), bulk=bulk)
            runs.append((ss, list(rec.health.warnings)))
    (a, wa), (b, wb) = runs
    assert wa == wb and a.notes == b.notes and a.texts == b.texts and a.lost == b.lost
    assert list(a.streams) == list(b.streams)
    for name, s in a.streams.items():
        o = b.streams[name]
        assert np.array_equal(s.times_ns, o.times_ns) and s.frame_ids == o.frame_ids and s.notes == o.notes
        assert list(s.columns) == list(o.columns) and s.labels == o.labels and s.bad_values == o.bad_values
        for c, v in s.columns.items():
            assert np.array_equal(v, o.columns[c], equal_nan=True), (name, c)
    assert vars(a.tf).keys() == vars(b.tf).keys()
    assert repr(vars(a.tf)) == repr(vars(b.tf))


def test_third_party_values_equal_rosbags() -> None:
    files = _shared()
    if not files:
        pytest.skip(f"{SHARED} is absent (third-party recordings)")
    checked = sum(_compare(p) for p in files)
    assert checked > 0


def test_topic_over_two_connections_reads_in_bulk(tmp_path: Path) -> None:
    """/tf from two publishers (two ROS 1 connections): one stream in record order, bulk-read,
    identical to the message-by-message read."""
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC)
    store.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms\n", "tf2_msgs/msg/TFMessage"))
    T = store.types
    mt = "tf2_msgs/msg/TFMessage"
    path = tmp_path / "tf2.bag"
    t0 = 1_700_000_000 * 10**9
    with Writer(path) as w:
        msgdef, md5 = store.generate_msgdef(mt)
        conns = [w.add_connection("/tf", mt, msgdef=msgdef, md5sum=md5, callerid=f"/pub{k}") for k in range(2)]
        for i in range(300):
            ns = t0 + i * 10_000_000
            k = i % 2
            h = T["std_msgs/msg/Header"](seq=i, stamp=T["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9),
                                         frame_id="odom" if k == 0 else "base_link")  # fmt: skip
            tr = T["geometry_msgs/msg/Transform"](translation=T["geometry_msgs/msg/Vector3"](x=0.01 * i, y=k, z=0.0),
                                                  rotation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0))  # fmt: skip
            ts = T["geometry_msgs/msg/TransformStamped"](header=h, child_frame_id="base_link" if k == 0 else "arm", transform=tr)
            w.write(conns[k], ns, store.serialize_ros1(T[mt](transforms=[ts]), mt))
    with open_recording(path) as rec:
        assert isinstance(rec, FileRecording) and rec.topics["/tf"].connections == 2
        decoded: list[int] = []
        real = rec.decode

        def spy(si: int, cid: int, t: int, data: Any) -> Any:
            decoded.append(cid)
            return real(si, cid, t, data)

        rec.decode = spy  # type: ignore[method-assign]
        a = extract_streams(rec, resolve_roles(load_profile(), rec))
        assert not decoded  # both connections took the bulk path
    with open_recording(path) as rec:
        b = extract_streams(rec, resolve_roles(load_profile(), rec), bulk=False)
    assert repr(vars(a.tf)) == repr(vars(b.tf)) and a.notes == b.notes
    assert len(a.tf._raw[("odom", "base_link")]) == 150  # every message of each publisher

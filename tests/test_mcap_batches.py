"""The MCAP bulk path (``io/batches.py``): a chunk and its message index records read together,
the wanted channels located grouped by channel, chunks without a wanted channel never read.

Values must equal rosbags' message-by-message decoding (``_compare`` of
tests/test_fastdecode_files.py) whatever the index looks like: entries out of record order, a
topic over two channels, a damaged index record (the chunk is then parsed record by record).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer
from rosbags.typesys import Stores, get_typestore

import dsec_replay.io.batches as batches
from dsec_replay.io.bulk import Piece, read_bulk
from dsec_replay.io.profile import load_profile
from dsec_replay.io.readers import open_recording
from dsec_replay.io.roles import resolve_roles
from dsec_replay.io.streams import extract_streams
from tests.test_fastdecode_files import _compare

TYPES = {
    "/joint_states": "sensor_msgs/msg/JointState",
    "/wrist_ft": "geometry_msgs/msg/WrenchStamped",
    "/tf": "tf2_msgs/msg/TFMessage",
    "/camera/image/compressed": "sensor_msgs/msg/CompressedImage",
}


def _write(path: Path, chunk_size: int = 4096) -> Path:
    """JointState (name lists of two lengths, empty velocity / effort now and then, frame_id of
    three lengths), WrenchStamped (frame_id of four lengths), /tf on two channels (two
    publishers), and a camera topic written in a burst: several chunks hold only images."""
    store = get_typestore(Stores.ROS2_HUMBLE)
    T = store.types
    Time, Header, Vec = T["builtin_interfaces/msg/Time"], T["std_msgs/msg/Header"], T["geometry_msgs/msg/Vector3"]
    t0 = 1_700_000_000 * 10**9
    with open(path, "wb") as fh:
        w = Writer(fh, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        w.start(profile="ros2", library="dsec-replay test")
        sids = {mt: w.register_schema(name=mt, encoding="ros2msg", data=store.generate_msgdef(mt, ros_version=2)[0].encode())
                for mt in set(TYPES.values())}  # fmt: skip
        chans = {t: [w.register_channel(topic=t, message_encoding="cdr", schema_id=sids[mt])] for t, mt in TYPES.items()}
        chans["/tf"].append(w.register_channel(topic="/tf", message_encoding="cdr", schema_id=sids[TYPES["/tf"]]))
        img = np.random.default_rng(3).integers(0, 256, 3000, dtype=np.uint8)

        def put(topic: str, k: int, ns: int, msg: Any) -> None:
            w.add_message(chans[topic][k], log_time=ns, data=store.serialize_cdr(msg, TYPES[topic]), publish_time=ns)

        for i in range(600):
            ns = t0 + i * 2_000_000

            def head(frame: str, ns: int = ns) -> Any:
                return Header(stamp=Time(sec=ns // 10**9, nanosec=ns % 10**9), frame_id=frame)

            names = ["a", "b", "c"] if i % 7 == 0 else ["a", "b"]
            vel = np.zeros(0) if i % 5 == 0 else np.full(len(names), 0.5 * i)
            put("/joint_states", 0, ns, T[TYPES["/joint_states"]](
                header=head(["base_link", "b", ""][i % 3]), name=names, position=np.arange(len(names)) + 0.001 * i,
                velocity=vel, effort=np.zeros(0) if i % 5 == 0 else -vel))  # fmt: skip
            put("/wrist_ft", 0, ns, T[TYPES["/wrist_ft"]](header=head("ft" + "x" * (i % 4)), wrench=T["geometry_msgs/msg/Wrench"](
                force=Vec(x=1.0 * i, y=np.nan if i == 9 else 0.0, z=-2.0), torque=Vec(x=0.0, y=np.inf, z=1e-300))))  # fmt: skip
            k = i % 2
            tr = T["geometry_msgs/msg/TransformStamped"](
                header=head("odom" if k == 0 else "base_link"), child_frame_id="base_link" if k == 0 else "tool0",
                transform=T["geometry_msgs/msg/Transform"](translation=Vec(x=0.01 * i, y=float(k), z=0.0),
                                                           rotation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)))  # fmt: skip
            put("/tf", k, ns, T[TYPES["/tf"]](transforms=[tr]))
            if 200 <= i < 203:  # a burst of images: chunks that hold nothing else
                for j in range(4):
                    put("/camera/image/compressed", 0, ns + j, T[TYPES["/camera/image/compressed"]](
                        header=head("camera"), format="jpeg", data=img))  # fmt: skip
        w.finish()
    return path


def _index_records(path: Path) -> list[tuple[int, int, int]]:
    """(file offset, channel id, entry count) of every message index record."""
    with open(path, "rb") as fh:
        summary = make_reader(fh).get_summary()
        assert summary is not None
        out = []
        for ci in summary.chunk_indexes:
            for cid, off in ci.message_index_offsets.items():
                fh.seek(off + 11)
                out.append((off, cid, int.from_bytes(fh.read(4), "little") // 16))
    return out


def _spy(monkeypatch: pytest.MonkeyPatch) -> dict[str, int]:
    calls = {"grouped": 0, "records": 0, "chunks": 0}
    real_grouped, real_records, real_content = batches._mcap_locate_grouped, batches.mcap_records, batches.mcap_chunk_content

    def grouped(*a: Any) -> Any:
        calls["grouped"] += 1
        return real_grouped(*a)

    def records(*a: Any, **k: Any) -> Any:
        calls["records"] += 1
        return real_records(*a, **k)

    def content(*a: Any, **k: Any) -> Any:
        calls["chunks"] += 1
        return real_content(*a, **k)

    monkeypatch.setattr(batches, "_mcap_locate_grouped", grouped)
    monkeypatch.setattr(batches, "mcap_records", records)
    monkeypatch.setattr(batches, "mcap_chunk_content", content)
    return calls


def _streams_equal(path: Path) -> None:
    runs = []
    for bulk in (True, False):
        with open_recording(path) as rec:
            runs.append(extract_streams(rec, resolve_roles(load_profile(), rec), bulk=bulk))
    a, b = runs
    assert list(a.streams) == list(b.streams) and a.notes == b.notes
    for name, s in a.streams.items():
        o = b.streams[name]
        assert np.array_equal(s.times_ns, o.times_ns) and s.frame_ids == o.frame_ids
        for c, v in s.columns.items():
            assert np.array_equal(v, o.columns[c], equal_nan=True), (name, c)
    assert repr(vars(a.tf)) == repr(vars(b.tf))


def test_grouped_path_equals_rosbags_and_skips_camera_chunks(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = _write(tmp_path / "run.mcap")
    with open(path, "rb") as fh:
        summary = make_reader(fh).get_summary()
        assert summary is not None
        camera = next(c for c, ch in summary.channels.items() if ch.topic == "/camera/image/compressed")
        only_camera = sum(set(ci.message_index_offsets) == {camera} for ci in summary.chunk_indexes)
        n_chunks = len(summary.chunk_indexes)
    assert only_camera >= 2
    calls = _spy(monkeypatch)
    got: dict[str, int] = {}

    def sink(topic: str, piece: Piece) -> bool:
        assert piece.group is not None  # every message fast-decoded
        got[topic] = got.get(topic, 0) + piece.log_ns.size
        return True

    physics = {"/joint_states", "/wrist_ft", "/tf"}
    with open_recording(path) as rec:
        assert read_bulk(rec, physics, sink) == set()
    assert got == dict.fromkeys(physics, 600)
    # every chunk with a physics message located by its index; the image-only chunks never read
    assert calls["records"] == 0 and calls["grouped"] == n_chunks - only_camera
    assert calls["chunks"] == calls["grouped"]
    assert _compare(path) == 3 * 600 + 12  # and the images, when asked for
    _streams_equal(path)


def test_index_entries_out_of_record_order(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Message index entries are (log_time, offset) pairs in no required order: reversed, the
    messages still come out in record order."""
    path = _write(tmp_path / "run.mcap")
    raw = bytearray(path.read_bytes())
    flipped = 0
    for off, _cid, n in _index_records(path):
        if n > 1:
            ents = np.frombuffer(bytes(raw[off + 15 : off + 15 + 16 * n]), dtype="<u8").reshape(n, 2)
            raw[off + 15 : off + 15 + 16 * n] = ents[::-1].tobytes()
            flipped += 1
    assert flipped > 5
    path.write_bytes(bytes(raw))
    calls = _spy(monkeypatch)
    assert _compare(path) == 3 * 600 + 12
    assert calls["records"] == 0 and calls["grouped"] > 0
    _streams_equal(path)


def test_damaged_index_record_falls_back_to_the_records(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """An index record that names another channel (or a wrong offset) is not trusted: that
    chunk is parsed record by record, with the same values."""
    path = _write(tmp_path / "run.mcap")
    raw = bytearray(path.read_bytes())
    recs = _index_records(path)
    off, cid, _n = recs[len(recs) // 2]
    raw[off + 9 : off + 11] = (cid + 1).to_bytes(2, "little")  # another channel's id
    off2, _cid2, n2 = recs[len(recs) // 3]
    assert n2 > 0
    raw[off2 + 15 + 8 : off2 + 15 + 16] = (3).to_bytes(8, "little")  # first entry: a wrong offset
    path.write_bytes(bytes(raw))
    calls = _spy(monkeypatch)
    assert _compare(path) == 3 * 600 + 12
    assert calls["records"] == 2 and calls["grouped"] > 0
    _streams_equal(path)


def test_index_elsewhere_reads_the_index_records_apart(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A chunk whose index records are not known to follow it (no length, or a length past the
    end of the file) has its index records read one by one (the path before the joint read),
    with the same values."""
    from dsec_replay.io.mcap_reader import McapSource

    path = _write(tmp_path / "run.mcap")
    real_init = McapSource.__init__
    lengths = iter([0, 1 << 40] * 1000)

    def init(self: McapSource, *a: Any, **k: Any) -> None:
        real_init(self, *a, **k)
        for seg in self._segments:
            seg.index_length = next(lengths)

    monkeypatch.setattr(McapSource, "__init__", init)
    calls = _spy(monkeypatch)
    located: list[int] = []
    real_locate = batches._mcap_locate

    def locate(*a: Any) -> Any:
        located.append(1)
        return real_locate(*a)

    monkeypatch.setattr(batches, "_mcap_locate", locate)
    assert _compare(path) == 3 * 600 + 12
    assert calls["grouped"] == 0 and calls["records"] == 0 and located
    _streams_equal(path)


def test_batch_index_arrays_do_not_pin_the_read_bytes(tmp_path: Path) -> None:
    """Times, channels, offsets and lengths are small arrays of their own: the pending pieces of
    a topic keep them until a flush, and they must not keep each chunk's read bytes alive."""
    path = _write(tmp_path / "run.mcap")
    with open_recording(path) as rec:
        cids = {c for _s, c in rec.channels_of("/wrist_ft")}  # one channel: no concatenation
        n = 0
        for batch in batches.source_batches(rec._sources[0], cids):
            assert batch.by_cid is not None
            for arr in (batch.times, batch.cids, batch.starts, batch.lengths):
                root: Any = arr
                while isinstance(root, np.ndarray) and root.base is not None:
                    root = root.base
                assert isinstance(root, np.ndarray) and root.nbytes <= 64 * arr.size + 64
            n += batch.times.size
        assert n == 600

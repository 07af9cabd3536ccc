"""Recordings cut short, corrupt chunks, compressed chunks and the decompression-bomb guard.

Truncation expectations are computed independently of the reader under test, from the INTACT
file and the libraries' own indexes:

* ROS 1: rosbags' ``Reader`` of the intact bag gives every message's chunk and offset inside the
  chunk (``reader.indexes``) and each chunk's data position/size (``reader.chunks``). A message
  is fully written before a cut at byte ``c`` when, for an uncompressed chunk, the end of its
  record (data position + offset + record length) is <= ``c``; for a compressed chunk, when the
  whole chunk is <= ``c`` (a partial compressed chunk cannot be decompressed).
* MCAP: mcap's ``make_reader(...).get_summary()`` of the intact file gives the chunk indexes;
  the message-index records they point to (parsed with mcap's ``StreamReader``) give each
  message's offset inside its chunk. Same rule as for ROS 1.

Every cut must open (or raise RecordingError only where nothing is left) and yield exactly that
many messages.
"""

from __future__ import annotations

import io
import struct
from pathlib import Path

import pytest

from dsec_replay.errors import RecordingError
from dsec_replay.io.readers import open_recording
from tests.synth_recordings import SynthSpec, expected_counts, write_recording

SPEC = SynthSpec(duration_s=0.5)
TOTAL = sum(expected_counts(SPEC).values())


def ros1_message_ends(path: Path) -> tuple[list[int], int]:
    """(end offsets of every message as counted above, file size) from rosbags' index."""
    from rosbags.rosbag1 import Reader

    data = path.read_bytes()
    ends: list[int] = []
    with Reader(path) as r:
        for entries in r.indexes.values():
            for e in entries:
                ch = r.chunks[e.chunk_pos]
                comp = data[e.chunk_pos : ch.datapos]
                if b"compression=none" in comp:
                    pos = ch.datapos + e.offset
                    (hlen,) = struct.unpack_from("<I", data, pos)
                    (dlen,) = struct.unpack_from("<I", data, pos + 4 + hlen)
                    ends.append(pos + 8 + hlen + dlen)
                else:
                    ends.append(ch.datapos + ch.datasize)
    return ends, len(data)


def mcap_message_ends(path: Path) -> tuple[list[int], int]:
    """(end offsets of every message as counted above, file size) from mcap's summary."""
    from mcap.reader import make_reader
    from mcap.records import MessageIndex
    from mcap.stream_reader import StreamReader

    data = path.read_bytes()
    with open(path, "rb") as fh:
        summary = make_reader(fh).get_summary()
    assert summary is not None
    ends: list[int] = []
    for ci in summary.chunk_indexes:
        comp = ci.compression
        records_start = ci.chunk_start_offset + 9 + 8 * 3 + 4 + 4 + len(comp) + 8
        chunk_end = ci.chunk_start_offset + ci.chunk_length
        for off in ci.message_index_offsets.values():
            rec = next(iter(StreamReader(io.BytesIO(data[off:]), skip_magic=True).records))
            assert isinstance(rec, MessageIndex)
            for _t, moff in rec.records:
                if comp:
                    ends.append(chunk_end)
                else:
                    start = records_start + moff
                    (length,) = struct.unpack_from("<Q", data, start + 1)
                    ends.append(start + 9 + length)
    return ends, len(data)


def cut_offsets(size: int, ends: list[int]) -> list[int]:
    """15 cuts: inside the magic/header, between/inside chunks, inside the last chunk, end-1."""
    last = sorted(ends)
    picks = [5, 40, 300, last[0] - 1, last[0], last[len(last) // 3] + 3, last[len(last) // 2],
             last[(2 * len(last)) // 3] - 2, last[-1] - 50, last[-1] - 1, last[-1],
             (last[-1] + size) // 2, size - 30, size - 1, size // 7]
    return sorted({min(max(1, p), size - 1) for p in picks})


def check_cuts(path: Path, ends: list[int], size: int, tmp_path: Path) -> list[int]:
    data = path.read_bytes()
    counts = []
    for cut in cut_offsets(size, ends):
        want = sum(1 for e in ends if e <= cut)
        cpy = tmp_path / f"cut_{cut}{path.suffix}"
        cpy.write_bytes(data[:cut])
        try:
            with open_recording(cpy) as rec:
                got = sum(1 for _ in rec.messages())
                assert sum(i.count for i in rec.topics.values()) == got
                assert rec.health.truncated and rec.health.recovered and not rec.health.indexed
                assert rec.health.recovered_messages == got
                assert rec.health.damage_offset is not None and rec.health.damage_offset <= cut
        except RecordingError:
            got = 0  # nothing recognisable left (cut inside the magic)
        assert got == want, f"cut at {cut}: recovered {got}, fully written {want}"
        counts.append(got)
        cpy.unlink()
    assert data == path.read_bytes()  # the source was never written
    return counts


@pytest.mark.parametrize(
    ("fmt", "compression"),
    [("ros1-bag", "none"), ("ros1-bag", "bz2"), ("mcap-ros2", "none"), ("mcap-ros1", "zstd"), ("mcap-ros2", "lz4")],
)
def test_truncated_copies(tmp_path: Path, fmt: str, compression: str) -> None:
    path = write_recording(tmp_path / "rec", fmt, SPEC, chunk_size=16 * 1024, compression=compression)
    ends, size = (ros1_message_ends if fmt == "ros1-bag" else mcap_message_ends)(path)
    assert len(ends) == TOTAL
    counts = check_cuts(path, ends, size, tmp_path)
    assert counts[0] == 0 and max(counts) == TOTAL and len(set(counts)) >= 5


def test_ros2_folder_with_torn_mcap(tmp_path: Path) -> None:
    folder = write_recording(tmp_path / "rec", "ros2-mcap", SPEC)
    f = next(folder.glob("*.mcap"))
    ends, _size = mcap_message_ends(f)
    cut = sorted(ends)[len(ends) // 2] + 1
    f.write_bytes(f.read_bytes()[:cut])  # our own temporary copy
    with open_recording(folder) as rec:
        got = sum(1 for _ in rec.messages())
        assert got == sum(1 for e in ends if e <= cut)
        assert rec.health.truncated and rec.health.recovered
        assert any("declares" in m for m in rec.health.metadata_mismatch)


@pytest.mark.parametrize(("fmt", "compression"), [("ros1-bag", "bz2"), ("ros1-bag", "lz4"), ("ros1-bag", "none"),
                                                  ("mcap-ros2", "zstd"), ("mcap-ros2", "none")])
def test_corrupt_middle_chunk_is_skipped(tmp_path: Path, fmt: str, compression: str) -> None:
    """Flip 64 bytes inside the middle chunk (for uncompressed ROS 1, which has no checksum,
    over a message record header, located with rosbags' index): that chunk is skipped, the
    others are read."""
    path = write_recording(tmp_path / "rec", fmt, SPEC, chunk_size=16 * 1024, compression=compression)
    data = bytearray(path.read_bytes())
    if fmt == "ros1-bag":
        from rosbags.rosbag1 import Reader

        with Reader(path) as r:
            infos = sorted(r.chunk_infos, key=lambda c: c.pos)
            mid = infos[len(infos) // 2]
            lost = sum(mid.connection_counts.values())
            ch = r.chunks[mid.pos]
            start, length = ch.datapos, ch.datasize
            if compression == "none":
                offsets = sorted(e.offset for lst in r.indexes.values() for e in lst if e.chunk_pos == mid.pos)
                start, length = ch.datapos + offsets[len(offsets) // 2], 0
    else:
        from mcap.reader import make_reader

        with open(path, "rb") as fh:
            summary = make_reader(fh).get_summary()
        assert summary is not None
        cis = sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
        mid_ci = cis[len(cis) // 2]
        start, length = mid_ci.chunk_start_offset + 60, mid_ci.chunk_length - 60
        lost = None
    for i in range(start + length // 3, start + length // 3 + 64):
        data[i] ^= 0xFF
    bad = tmp_path / f"bad{path.suffix}"
    bad.write_bytes(bytes(data))
    with open_recording(bad) as rec:
        got = sum(1 for _ in rec.messages())
        assert rec.health.skipped_chunks == 1
        assert any("skipped" in w for w in rec.health.warnings)
    per_chunk = TOTAL - got
    assert 0 < per_chunk < TOTAL / 3
    if lost is not None:
        assert per_chunk == lost


@pytest.mark.parametrize(
    ("fmt", "compression"), [("ros1-bag", "bz2"), ("ros1-bag", "lz4"), ("mcap-ros2", "zstd"), ("mcap-ros1", "lz4")]
)
def test_compressed_round_trip_and_bomb_limit(tmp_path: Path, fmt: str, compression: str) -> None:
    path = write_recording(tmp_path / "rec", fmt, SPEC, chunk_size=32 * 1024, compression=compression)
    with open_recording(path) as rec:
        assert {t: i.count for t, i in rec.topics.items()} == expected_counts(SPEC)
        assert sum(1 for _ in rec.messages()) == TOTAL
    # A limit below the chunks' decompressed size: every chunk is refused, nothing explodes.
    with open_recording(path, max_chunk_bytes=4096) as rec:
        assert sum(1 for _ in rec.messages()) == 0
        assert rec.health.skipped_chunks >= 5
        assert any("limit" in w for w in rec.health.warnings)


def test_bomb_chunk_is_refused(tmp_path: Path) -> None:
    """A chunk that declares a small size but inflates to 64 MiB (zstd of zeros) is refused."""
    import zlib

    import zstandard
    from mcap.writer import CompressionType, Writer

    path = tmp_path / "bomb.mcap"
    with open(path, "wb") as fh:
        w = Writer(fh, compression=CompressionType.NONE)
        w.start(profile="ros2", library="test")
        w.finish()
    bomb = zstandard.ZstdCompressor().compress(b"\0" * (64 << 20))
    body = struct.pack("<QQQI", 0, 0, 100, zlib.crc32(b"")) + struct.pack("<I", 4) + b"zstd"
    body += struct.pack("<Q", len(bomb)) + bomb
    raw = path.read_bytes()
    data = raw[:8 + 9 + struct.unpack_from("<Q", raw, 9)[0]] + bytes([6]) + struct.pack("<Q", len(body)) + body
    cut = tmp_path / "bomb_nosummary.mcap"
    cut.write_bytes(data)
    with open_recording(cut, max_chunk_bytes=1 << 20) as rec:
        assert sum(1 for _ in rec.messages()) == 0
        assert rec.health.skipped_chunks == 1 and rec.health.recovered


def test_unindexed_ros1_bag(tmp_path: Path) -> None:
    path = write_recording(tmp_path / "rec", "ros1-bag", SPEC, chunk_size=16 * 1024)
    data = bytearray(path.read_bytes())
    i = data.index(b"index_pos=") + len(b"index_pos=")
    data[i : i + 8] = b"\0" * 8  # as rosbag leaves a bag that was never closed
    bag = tmp_path / "noindex.bag"
    bag.write_bytes(bytes(data))
    with open_recording(bag) as rec:
        assert not rec.health.indexed and rec.health.recovered
        assert {t: i.count for t, i in rec.topics.items()} == expected_counts(SPEC)
        assert sum(1 for _ in rec.messages(["/wrist_ft"])) == expected_counts(SPEC)["/wrist_ft"]


def test_never_closed_chunk_like_rosbag_record(tmp_path: Path) -> None:
    """rosbag (C++) writes a chunk header with size 0 / data length 0 and fills it in when the
    chunk closes; a killed recorder leaves that open chunk at the end of a .bag.active. Its
    complete message records must be read."""
    from rosbags.rosbag1 import Reader

    path = write_recording(tmp_path / "rec", "ros1-bag", SPEC, chunk_size=16 * 1024)
    ends, _size = ros1_message_ends(path)
    data = bytearray(path.read_bytes())
    with Reader(path) as r:
        last = max(r.chunk_infos, key=lambda c: c.pos)
        datapos = r.chunks[last.pos].datapos
        datasize = r.chunks[last.pos].datasize
    i = data.index(b"index_pos=") + len(b"index_pos=")
    data[i : i + 8] = b"\0" * 8
    data[datapos - 4 : datapos] = b"\0" * 4  # data length placeholder
    j = data.index(b"size=", last.pos) + len(b"size=")
    data[j : j + 4] = b"\0" * 4  # uncompressed size placeholder
    cut = datapos + (2 * datasize) // 3
    active = tmp_path / "run.bag.active"
    active.write_bytes(bytes(data[:cut]))
    with open_recording(active) as rec:
        got = sum(1 for _ in rec.messages())
        assert rec.health.recovered and rec.health.truncated
        assert any("still active" in w for w in rec.health.warnings)
    assert got == sum(1 for e in ends if e <= cut)
    assert got > sum(1 for e in ends if e <= last.pos)  # the open chunk contributed


@pytest.mark.parametrize(("fmt", "compression"), [("ros1-bag", "bz2"), ("mcap-ros2", "zstd"), ("mcap-ros1", "none")])
def test_random_damage_never_escapes(tmp_path: Path, fmt: str, compression: str) -> None:
    """Random overwrites (and cuts) anywhere: the reader returns what it can or raises
    RecordingError, nothing else; never more messages than were written."""
    import random

    spec = SynthSpec(duration_s=0.2)
    path = write_recording(tmp_path / "rec", fmt, spec, chunk_size=8000, compression=compression)
    data = path.read_bytes()
    total = sum(expected_counts(spec).values())
    rng = random.Random(20261213)
    for k in range(30):
        d = bytearray(data)
        for _ in range(rng.randint(1, 6)):
            i = rng.randrange(len(d))
            d[i : i + rng.randint(1, 16)] = bytes(rng.randrange(256) for _ in range(16))[: len(d[i : i + 16])]
        if k % 3 == 0:
            d = d[: rng.randrange(len(d))]
        bad = tmp_path / f"bad{k}{path.suffix}"
        bad.write_bytes(bytes(d))
        try:
            with open_recording(bad) as rec:
                assert sum(1 for _ in rec.messages()) <= total
        except RecordingError as err:
            assert "\n" not in str(err)

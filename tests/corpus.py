"""A damaged-input corpus, deterministic by seed (issue 12).

``cases(seed)`` returns :class:`Case` items; ``case.make(fixture, tmp)`` writes a damaged copy of
one bundled recording under ``tmp`` and returns its path. Three fixtures, one per container:
a bare MCAP (``platform_foot_bec_t000.mcap``, zstd chunks), a ROS 1 bag
(``ee_hand_dsec_t000.bag``) and a ROS 2 bag folder (``elbow_body_dsec_t000_ros2``, MCAP storage).

Byte-level damage (on a copy, positions located from the file's own structure plus seeded
random offsets): truncations, bit flips in the file header / record headers / compressed chunk
data / timestamps, zeroed chunks and blocks, absurd declared record lengths. Structured damage
(the recording re-written with the ``mcap`` / ``rosbags`` writers): duplicated and reordered
messages, NaN/inf fields, empty arrays, joint names that do not match the model, a topic whose
declared type does not match its bytes, absurd declared lengths inside a message.

Same seed -> same names and same bytes; seed 0 is the CI corpus (see docs/ingestion.md).
"""

from __future__ import annotations

import math
import random
import shutil
import struct
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
FIXTURES = {
    "mcap": ROOT / "fixtures" / "platform_foot_bec_t000.mcap",
    "bag": ROOT / "fixtures" / "ee_hand_dsec_t000.bag",
    "ros2": ROOT / "fixtures" / "elbow_body_dsec_t000_ros2",
}

Make = Callable[[Path, Path], Path]

#: (byte offset, bit) flips that found bugs under seeds 1 and 2 (issue 12 corpus).
REGRESSION_FLIPS = {
    "bag": ((908142, 6),),
    "mcap": ((720196, 7), (723843, 6)),
    "ros2": ((956445, 1),),
}


@dataclass(frozen=True)
class Case:
    """One damaged input.

    Attributes:
        name: unique, stable id (``source-kind-detail``).
        source: key of :data:`FIXTURES`.
        kind: the mutation family (truncate, flip, zero, length, dup, reorder, nan, empty, names,
            wrongtype, msglen, stamp).
        make: ``(fixture, tmp_dir) -> damaged path`` (a file, or a bag folder for ``ros2``).
        cli: also run through the real CLI in a subprocess.
    """

    name: str
    source: str
    kind: str
    make: Make
    cli: bool = False


# --------------------------------------------------------------------------- layout


@dataclass(frozen=True)
class Chunk:
    start: int  # record start (opcode / header length)
    data_start: int  # first byte of the (compressed) chunk data
    data_len: int
    time_pos: int | None  # byte offset of one 8-byte (MCAP) / 4+4-byte (ROS 1) timestamp


@dataclass(frozen=True)
class Layout:
    size: int
    header_end: int  # end of the magic + file header record
    chunks: tuple[Chunk, ...]
    summary_start: int  # first byte after the data section (index / summary)


def _mcap_file(path: Path) -> Path:
    return next(iter(sorted(path.glob("*.mcap")))) if path.is_dir() else path


def layout(path: Path) -> Layout:
    """Where the structures of an intact fixture are."""
    data = path.read_bytes()
    if data.startswith(b"#ROSBAG"):
        return _bag_layout(path, data)
    return _mcap_layout(path, data)


def _mcap_layout(path: Path, data: bytes) -> Layout:
    from mcap.reader import make_reader

    with path.open("rb") as fh:
        summary = make_reader(fh).get_summary()
    assert summary is not None
    chunks = []
    for ci in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
        body = ci.chunk_start_offset + 9
        (clen,) = struct.unpack_from("<I", data, body + 28)
        dstart = body + 32 + clen + 8
        (dlen,) = struct.unpack_from("<Q", data, dstart - 8)
        chunks.append(Chunk(ci.chunk_start_offset, dstart, dlen, body))
    (hlen,) = struct.unpack_from("<Q", data, 9)
    (summary_start,) = struct.unpack_from("<Q", data, len(data) - 8 - 20)
    return Layout(len(data), 8 + 9 + hlen, tuple(chunks), summary_start or len(data) - 37)


def _bag_layout(path: Path, data: bytes) -> Layout:
    from dsec_replay.io.recovery_ros1 import ros1_header

    pos = 13
    (hlen,) = struct.unpack_from("<I", data, pos)
    fields = ros1_header(data, pos + 4, hlen)
    (index_pos,) = struct.unpack_from("<Q", fields["index_pos"])
    (dlen,) = struct.unpack_from("<I", data, pos + 4 + hlen)
    header_end = pos + 8 + hlen + dlen
    chunks = []
    pos = header_end
    while pos < index_pos:
        (hlen,) = struct.unpack_from("<I", data, pos)
        fields = ros1_header(data, pos + 4, hlen)
        (dlen,) = struct.unpack_from("<I", data, pos + 4 + hlen)
        dstart = pos + 8 + hlen
        if fields.get("op") == b"\x05":
            tpos = data.find(b"time=", dstart, dstart + dlen)
            chunks.append(Chunk(pos, dstart, dlen, tpos + 5 if tpos >= 0 else None))
        pos = dstart + dlen
    return Layout(len(data), header_end, tuple(chunks), index_pos)


# --------------------------------------------------------------------------- byte mutations


def _copy(src: Path, tmp: Path) -> tuple[Path, Path]:
    """Copy the fixture under tmp: (recording path, the file to damage)."""
    dst = tmp / src.name
    if src.is_dir():
        shutil.copytree(src, dst)
    else:
        shutil.copyfile(src, dst)
    return dst, _mcap_file(dst)


def _bytes_case(edit: Callable[[bytearray, Layout], bytearray]) -> Make:
    def make(src: Path, tmp: Path) -> Path:
        lay = layout(_mcap_file(src))
        dst, target = _copy(src, tmp)
        target.write_bytes(bytes(edit(bytearray(target.read_bytes()), lay)))
        return dst

    return make


def truncate_at(where: Callable[[Layout], int]) -> Make:
    return _bytes_case(lambda b, lay: b[: max(0, min(len(b), where(lay)))])


def flip_bit(where: Callable[[Layout], int], bit: int) -> Make:
    def edit(b: bytearray, lay: Layout) -> bytearray:
        pos = where(lay) % len(b)
        b[pos] ^= 1 << bit
        return b

    return _bytes_case(edit)


def overwrite(where: Callable[[Layout], int], data: bytes) -> Make:
    def edit(b: bytearray, lay: Layout) -> bytearray:
        pos = where(lay)
        b[pos : pos + len(data)] = data
        return b

    return _bytes_case(edit)


def zero(span: Callable[[Layout], tuple[int, int]]) -> Make:
    def edit(b: bytearray, lay: Layout) -> bytearray:
        lo, hi = span(lay)
        b[lo:hi] = bytes(hi - lo)
        return b

    return _bytes_case(edit)


def _byte_cases(source: str, rng: random.Random) -> Iterator[Case]:
    lay = layout(_mcap_file(FIXTURES[source]))
    is_bag = source == "bag"
    c0, c1 = lay.chunks[0], lay.chunks[-1]

    # truncations: at the structure boundaries and at seeded random offsets
    spots = {
        "magic": 3, "header": lay.header_end - 1, "after-header": lay.header_end,
        "chunk0-head": c0.start + 5, "chunk0-mid": c0.data_start + c0.data_len // 2,
        "chunk0-end": c0.data_start + c0.data_len, "chunk1-start": c1.start + 1,
        "chunk1-mid": c1.data_start + c1.data_len // 2, "summary": lay.summary_start,
        "summary+": (lay.summary_start + lay.size) // 2, "last-byte": lay.size - 1, "empty": 0,
    }
    for name, off in spots.items():
        yield Case(f"{source}-truncate-{name}", source, "truncate", truncate_at(lambda _l, o=off: o),
                   cli=name == "chunk1-mid")
    for off in sorted(rng.sample(range(1, lay.size), 8)):
        yield Case(f"{source}-truncate-{off}", source, "truncate", truncate_at(lambda _l, o=off: o))

    # bit flips: file header, record headers, compressed chunk data, timestamps, anywhere
    regions: dict[str, tuple[int, int]] = {
        "header": (0, lay.header_end),
        "rechead": (c0.start, c0.data_start),
        "chunkdata": (c0.data_start, c0.data_start + c0.data_len),
        "chunkdata1": (c1.data_start, c1.data_start + c1.data_len),
        "index": (lay.summary_start, lay.size),
    }
    counts = {"header": 4, "rechead": 4, "chunkdata": 5, "chunkdata1": 5, "index": 4}
    for region, (lo, hi) in regions.items():
        for k in range(counts[region]):
            pos, bit = rng.randrange(lo, hi), rng.randrange(8)
            yield Case(f"{source}-flip-{region}-{pos}.{bit}", source, "flip", flip_bit(lambda _l, p=pos: p, bit),
                       cli=region == "chunkdata1" and k == 0)
    for ci, ch in enumerate(lay.chunks):
        if ch.time_pos is None:
            continue
        for byte in (0, 3, 4, 7) if not is_bag else (0, 2, 3):
            bit = rng.randrange(8)
            yield Case(f"{source}-flip-stamp{ci}-{byte}.{bit}", source, "stamp",
                       flip_bit(lambda _l, p=ch.time_pos + byte: p, bit), cli=ci == 1 and byte == 3)

    # flips inside named structures (regression cases of bugs the random flips found)
    if is_bag:
        data = FIXTURES[source].read_bytes()
        # the TF definition's field name in the index's connection record: child_frime_id
        at = data.rfind(b"string child_frame_id")
        yield Case(f"{source}-flip-msgdef-field", source, "flip", flip_bit(lambda _l, p=at + 15: p, 3))
        # one joint name inside a joint states message: arm_elbow_joInt
        at = data.find(b"arm_elbow_joint", len(data) // 3)
        yield Case(f"{source}-flip-jointname", source, "flip", flip_bit(lambda _l, p=at + 12: p, 5))

    # flips other seeds found bugs with, kept in every seed: a record header in a ROS 1 chunk
    # (a message hidden from the index counts), the MCAP summary (a channel's messages hidden,
    # a field renamed: now caught by the summary CRC)
    for pos, bit in REGRESSION_FLIPS.get(source, ()):
        yield Case(f"{source}-regress-flip-{pos}.{bit}", source, "flip", flip_bit(lambda _l, p=pos: p, bit))

    # zeroed chunks and blocks
    for ci, ch in enumerate(lay.chunks):
        yield Case(f"{source}-zero-chunk{ci}", source, "zero",
                   zero(lambda _l, c=ch: (c.start, c.data_start + c.data_len)), cli=ci == 1)
        yield Case(f"{source}-zero-chunkdata{ci}-half", source, "zero",
                   zero(lambda _l, c=ch: (c.data_start + c.data_len // 2, c.data_start + c.data_len)))
    for _ in range(3):
        lo = rng.randrange(0, lay.size - 4096)
        yield Case(f"{source}-zero-block-{lo}", source, "zero", zero(lambda _l, a=lo: (a, a + 4096)))
    yield Case(f"{source}-zero-index", source, "zero", zero(lambda lay_: (lay_.summary_start, lay_.size)))

    # absurd declared lengths in record headers
    for ci, ch in enumerate(lay.chunks):
        if is_bag:
            dlen_pos = ch.data_start - 4
            yield Case(f"{source}-length-chunk{ci}-data", source, "length",
                       overwrite(lambda _l, p=dlen_pos: p, b"\xff\xff\xff\x7f"), cli=ci == 0)
            yield Case(f"{source}-length-chunk{ci}-header", source, "length",
                       overwrite(lambda _l, p=ch.start: p, b"\xff\xff\xff\xff"))
            size_pos = _bag_field_pos(FIXTURES[source], ch, b"size=")
            if size_pos is not None:
                yield Case(f"{source}-length-chunk{ci}-size", source, "length",
                           overwrite(lambda _l, p=size_pos: p, b"\x00\x00\x00\xf0"), cli=ci == 1)
        else:
            yield Case(f"{source}-length-chunk{ci}-record", source, "length",
                       overwrite(lambda _l, p=ch.start + 1: p, struct.pack("<Q", 1 << 62)),
                       cli=ci == 0 and source == "ros2")
            yield Case(f"{source}-length-chunk{ci}-uncompressed", source, "length",
                       overwrite(lambda _l, p=ch.start + 9 + 16: p, struct.pack("<Q", 1 << 40)), cli=ci == 1)
            yield Case(f"{source}-length-chunk{ci}-records", source, "length",
                       overwrite(lambda _l, p=ch.data_start - 8: p, struct.pack("<Q", 1 << 50)))


def metadata_edit(edit: Callable[[str], str]) -> Make:
    """A ROS 2 bag folder whose metadata.yaml is edited (the storage file intact)."""

    def make(src: Path, tmp: Path) -> Path:
        dst, _ = _copy(src, tmp)
        meta = dst / "metadata.yaml"
        meta.write_text(edit(meta.read_text()))
        return dst

    return make


def _metadata_cases() -> Iterator[Case]:
    edits: dict[str, Callable[[str], str]] = {
        "half": lambda t: t[: len(t) // 2],
        "empty": lambda _t: "",
        "not-yaml": lambda t: "{[" + t,
        "counts-doubled": lambda t: t.replace("message_count: ", "message_count: 1"),
        "count-absurd": lambda t: t.replace("message_count: ", "message_count: 99999999999999999999", 1),
        "no-files": lambda t: t.replace("relative_file_paths", "relative_file_pathz"),
    }
    for name, fn in edits.items():
        yield Case(f"ros2-metadata-{name}", "ros2", "metadata", metadata_edit(fn))


def _bag_field_pos(path: Path, ch: Chunk, name: bytes) -> int | None:
    data = path.read_bytes()
    pos = data.find(name, ch.start, ch.data_start)
    return pos + len(name) if pos >= 0 else None


# --------------------------------------------------------------------------- structured rewrites

#: (topic, msgtype, log_time_ns, publish_time_ns, data) -> the records to write instead.
Rec = tuple[str, str, int, int, bytes]
Rewrite = Callable[[int, Rec], list[Rec]]


@cache
def _store(ros: int) -> Any:
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS1_NOETIC if ros == 1 else Stores.ROS2_HUMBLE)


def _decode(ros: int, data: bytes, msgtype: str) -> Any:
    store = _store(ros)
    return store.deserialize_ros1(data, msgtype) if ros == 1 else store.deserialize_cdr(data, msgtype)


def _encode(ros: int, msg: Any, msgtype: str) -> bytes:
    store = _store(ros)
    return bytes(store.serialize_ros1(msg, msgtype) if ros == 1 else store.serialize_cdr(msg, msgtype))


def _read_all(path: Path) -> tuple[int, list[Rec], dict[str, Any]]:
    """(ros version, records in file order, topic -> writer info)."""
    if path.suffix == ".bag":
        from rosbags.rosbag1 import Reader

        info: dict[str, Any] = {}
        recs: list[Rec] = []
        with Reader(path) as reader:
            for c in reader.connections:
                info[c.topic] = (c.msgtype, c.msgdef.data, c.digest, c.ext.callerid, c.ext.latching)
            for c, t, raw in reader.messages():
                recs.append((c.topic, c.msgtype, t, t, bytes(raw)))
        return 1, recs, info
    from mcap.reader import make_reader

    info = {}
    recs = []
    with path.open("rb") as fh:
        for schema, channel, msg in make_reader(fh).iter_messages(log_time_order=False):
            assert schema is not None
            info.setdefault(channel.topic, (schema.name, schema.data, schema.encoding, channel.message_encoding))
            recs.append((channel.topic, schema.name, msg.log_time, msg.publish_time, bytes(msg.data)))
    return 2, recs, info


def _write_all(dst: Path, ros: int, recs: list[Rec], info: dict[str, Any]) -> None:
    if ros == 1:
        from rosbags.rosbag1 import Writer

        store = _store(1)
        with Writer(dst) as writer:
            conns: dict[tuple[str, str], Any] = {}
            for topic, msgtype, t, _p, data in recs:
                key = (topic, msgtype)
                if key not in conns:
                    mt, msgdef, md5, callerid, latching = info[topic]
                    if msgtype != mt:
                        msgdef, md5 = store.generate_msgdef(msgtype)
                    conns[key] = writer.add_connection(topic, msgtype, msgdef=msgdef, md5sum=md5,
                                                       callerid=callerid, latching=latching)
                writer.write(conns[key], t, data)
        return
    from mcap.writer import Writer

    store = _store(2)
    with dst.open("wb") as fh:
        w = Writer(fh)
        w.start(profile="ros2", library="dsec-replay corpus")
        schemas: dict[str, int] = {}
        chans: dict[tuple[str, str], int] = {}
        for topic, msgtype, t, p, data in recs:
            if (topic, msgtype) not in chans:
                if msgtype not in schemas:
                    mt, sdata, senc, _menc = info[topic]
                    if msgtype != mt:
                        sdata, senc = store.generate_msgdef(msgtype, ros_version=2)[0].encode(), "ros2msg"
                    schemas[msgtype] = w.register_schema(name=msgtype, encoding=senc, data=sdata)
                chans[(topic, msgtype)] = w.register_channel(topic=topic, message_encoding="cdr",
                                                             schema_id=schemas[msgtype])
            w.add_message(chans[(topic, msgtype)], log_time=t, publish_time=p, data=data)
        w.finish()


def rewrite(fn: Callable[[list[Rec], int, random.Random], list[Rec]], seed: int) -> Make:
    """A case re-writing the fixture's messages through ``fn(records, ros, rng)``."""

    def make(src: Path, tmp: Path) -> Path:
        ros, recs, info = _read_all(src)
        dst = tmp / src.name
        _write_all(dst, ros, fn(recs, ros, random.Random(seed)), info)
        return dst

    return make


def _on(topic: str, edit: Callable[[Any], None], every: int = 1) -> Callable[[list[Rec], int, random.Random], list[Rec]]:
    """Decode, edit and re-encode every ``every``-th message of ``topic``."""

    def fn(recs: list[Rec], ros: int, _rng: random.Random) -> list[Rec]:
        out, k = [], 0
        for r in recs:
            if r[0] == topic:
                if k % every == 0:
                    msg = _decode(ros, r[4], r[1])
                    edit(msg)
                    r = (r[0], r[1], r[2], r[3], _encode(ros, msg, r[1]))
                k += 1
            out.append(r)
        return out

    return fn


def _set(attr: str, value: float, index: int = 0) -> Callable[[Any], None]:
    def edit(msg: Any) -> None:
        obj = msg
        parts = attr.split(".")
        for p in parts[:-1]:
            obj = getattr(obj, p)
        cur = getattr(obj, parts[-1])
        if isinstance(cur, np.ndarray):
            cur = cur.copy()
            if cur.size:
                cur[index % cur.size] = value
            setattr(obj, parts[-1], cur)
        else:
            setattr(obj, parts[-1], value)

    return edit


def _empty_joints(keep_names: bool) -> Callable[[Any], None]:
    def edit(msg: Any) -> None:
        if not keep_names:
            msg.name = []
        msg.position = np.zeros(0)
        msg.velocity = np.zeros(0)
        msg.effort = np.zeros(0)

    return edit


def _rename(how: str) -> Callable[[Any], None]:
    def edit(msg: Any) -> None:
        names = list(msg.name)
        if how == "all":
            msg.name = [f"unknown_joint_{i}" for i in range(len(names))]
        elif how == "one":
            msg.name = ["not_in_model", *names[1:]]
        elif how == "dup":
            msg.name = [names[0], *names[:-1]]
        else:  # reversed order: still valid (joints map by name)
            msg.name, msg.position = names[::-1], msg.position[::-1].copy()
            msg.velocity, msg.effort = msg.velocity[::-1].copy(), msg.effort[::-1].copy()

    return edit


def _duplicate(topic: str | None, n: int) -> Callable[[list[Rec], int, random.Random], list[Rec]]:
    def fn(recs: list[Rec], _ros: int, rng: random.Random) -> list[Rec]:
        idx = [i for i, r in enumerate(recs) if topic is None or r[0] == topic]
        dup = set(idx if n <= 0 else rng.sample(idx, min(n, len(idx))))
        out = []
        for i, r in enumerate(recs):
            out.append(r)
            if i in dup:
                out.append(r)
        return out

    return fn


def _reorder(how: str) -> Callable[[list[Rec], int, random.Random], list[Rec]]:
    def fn(recs: list[Rec], _ros: int, rng: random.Random) -> list[Rec]:
        out = list(recs)
        if how == "shuffle-window":  # file order shuffled, stamps unchanged
            lo = rng.randrange(0, len(out) - 200)
            win = out[lo : lo + 200]
            rng.shuffle(win)
            out[lo : lo + 200] = win
        elif how == "reverse":
            out.reverse()
        else:  # swap the log times of two joint states messages 0.5 s apart
            js = [i for i, r in enumerate(out) if r[0] == "/joint_states"]
            a = rng.randrange(0, len(js) // 2)
            i, j = js[a], js[a + len(js) // 4]
            ri, rj = out[i], out[j]
            out[i] = (ri[0], ri[1], rj[2], rj[3], ri[4])
            out[j] = (rj[0], rj[1], ri[2], ri[3], rj[4])
        return out

    return fn


def _retype(topic: str, msgtype: str) -> Callable[[list[Rec], int, random.Random], list[Rec]]:
    def fn(recs: list[Rec], _ros: int, _rng: random.Random) -> list[Rec]:
        return [(r[0], msgtype, *r[2:]) if r[0] == topic else r for r in recs]  # type: ignore[misc]

    return fn


def _log_stamp(bit: int) -> Callable[[list[Rec], int, random.Random], list[Rec]]:
    """One message's log time with one bit flipped (inside compressed chunks in the fixture)."""

    def fn(recs: list[Rec], _ros: int, rng: random.Random) -> list[Rec]:
        out = list(recs)
        i = rng.randrange(len(out) // 4, 3 * len(out) // 4)
        r = out[i]
        out[i] = (r[0], r[1], r[2] ^ (1 << bit), r[3], r[4])
        return out

    return fn


def _msglen(topic: str, which: str) -> Callable[[list[Rec], int, random.Random], list[Rec]]:
    """An absurd length prefix inside some messages of a JointState topic."""

    def fn(recs: list[Rec], ros: int, rng: random.Random) -> list[Rec]:
        out = []
        for r in recs:
            if r[0] == topic and rng.random() < 0.05:
                data = bytearray(r[4])
                if ros == 1:
                    (flen,) = struct.unpack_from("<I", data, 12)
                    pos = 12 if which == "frame" else 16 + flen
                else:
                    (flen,) = struct.unpack_from("<I", data, 12)
                    end = 16 + flen
                    pos = 12 if which == "frame" else 4 + ((end - 4 + 3) // 4) * 4
                data[pos : pos + 4] = struct.pack("<I", 0x7FFFFFF0)
                r = (r[0], r[1], r[2], r[3], bytes(data))
            out.append(r)
        return out

    return fn


def _structured_cases(source: str, seed: int) -> Iterator[Case]:
    js, ft = "/joint_states", "/wrist_ft"
    human = "/human/right_foot" if source == "mcap" else "/human/right_hand"
    rw: dict[str, tuple[str, Callable[[list[Rec], int, random.Random], list[Rec]]]] = {
        "dup-all-js": ("dup", _duplicate(js, 0)),
        "dup-some": ("dup", _duplicate(None, 40)),
        "reorder-window": ("reorder", _reorder("shuffle-window")),
        "reorder-reverse": ("reorder", _reorder("reverse")),
        "reorder-swapstamps": ("reorder", _reorder("swap")),
        "nan-position": ("nan", _on(js, _set("position", math.nan, 2), every=7)),
        "inf-position-all": ("nan", _on(js, _set("position", math.inf, 1))),
        "nan-velocity": ("nan", _on(js, _set("velocity", math.nan, 0), every=3)),
        "nan-force": ("nan", _on(ft, _set("wrench.force.x", math.nan), every=5)),
        "inf-force-all": ("nan", _on(ft, _set("wrench.force.z", -math.inf))),
        "nan-human": ("nan", _on(human, _set("pose.position.x", math.nan), every=2)),
        "inf-human-all": ("nan", _on(human, _set("pose.position.y", math.inf))),
        "nan-quat": ("nan", _on(human, _set("pose.orientation.w", math.nan))),
        "empty-js-some": ("empty", _on(js, _empty_joints(False), every=5)),
        "empty-js-all": ("empty", _on(js, _empty_joints(False))),
        "empty-values-names-kept": ("empty", _on(js, _empty_joints(True), every=4)),
        "names-all-unknown": ("names", _on(js, _rename("all"))),
        "names-one-unknown": ("names", _on(js, _rename("one"))),
        "names-duplicated": ("names", _on(js, _rename("dup"))),
        "names-reversed": ("names", _on(js, _rename("reversed"))),
        "wrongtype-js-as-wrench": ("wrongtype", _retype(js, "geometry_msgs/msg/WrenchStamped")),
        "wrongtype-ft-as-jointstate": ("wrongtype", _retype(ft, "sensor_msgs/msg/JointState")),
        "wrongtype-human-as-string": ("wrongtype", _retype(human, "std_msgs/msg/String")),
        "msglen-frame": ("msglen", _msglen(js, "frame")),
        "msglen-names": ("msglen", _msglen(js, "names")),
        "logstamp-bit40": ("stamp", _log_stamp(40)),
        # ROS 1 times are 32-bit seconds: the high bit that fits there, the top one in MCAP
        "logstamp-high": ("stamp", _log_stamp(51 if source == "bag" else 62)),
    }
    cli = {"nan-position", "wrongtype-js-as-wrench", "msglen-names", "inf-human-all"}
    for i, (name, (kind, fn)) in enumerate(rw.items()):
        yield Case(f"{source}-{name}", source, kind, rewrite(fn, seed * 1000 + i),
                   cli=name in cli and source == "mcap")


def cases(seed: int = 0) -> list[Case]:
    """Every case of one seed (names unique; same seed, same cases and bytes)."""
    out: list[Case] = []
    for i, source in enumerate(FIXTURES):
        rng = random.Random(seed * 101 + i)
        out.extend(_byte_cases(source, rng))
        if source == "ros2":
            out.extend(_metadata_cases())
        if source != "ros2":
            out.extend(_structured_cases(source, seed))
    names = [c.name for c in out]
    dupes = {n for n in names if names.count(n) > 1}
    if dupes:  # a seeded offset may repeat a fixed one: keep the first
        seen: set[str] = set()
        out = [c for c in out if not (c.name in seen or seen.add(c.name))]  # type: ignore[func-returns-value]
    return out

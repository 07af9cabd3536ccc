"""The public third-party recordings of ../shared/data (catalogue: SOURCES.md).

Every recording (ROS 1 bags, ROS 2 bag folders and bare .db3 files, MCAP files) must open and
report, per topic, the counts that rosbags' AnyReader reports on the same path; where AnyReader
refuses the file (non-ROS or service-event MCAP, wrong_rmw_test folders), mcap's own summary
statistics or the folder's metadata.yaml are the reference. The damaged segbot bags, which
rosbags and the reference rosbag refuse, go through the linear-scan recovery.
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import pytest

from dsec_replay.io.readers import open_recording

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"

pytestmark = pytest.mark.shared_data


def _need_data() -> None:
    if not (DATA / "SOURCES.md").is_file():
        pytest.skip("../shared/data not present (public test data lives beside the checkout)")


def _recordings() -> list[Path]:
    if not DATA.is_dir():
        return []
    files = [p for ext in ("*.bag", "*.mcap", "*.db3") for p in DATA.rglob(ext)]
    folders = [p.parent for p in DATA.rglob("metadata.yaml")]
    return sorted(set(files + folders))


def _reference_counts(path: Path) -> dict[str, int] | None:
    """Per-topic counts from rosbags AnyReader, else mcap's summary, else metadata.yaml."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    try:
        with AnyReader([path], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as reader:
            return {t: int(i.msgcount) for t, i in reader.topics.items()}
    except Exception:
        pass
    if path.suffix == ".mcap":
        from mcap.reader import make_reader

        with open(path, "rb") as fh:
            summary = make_reader(fh).get_summary()
        assert summary is not None and summary.statistics is not None
        counts: Counter[str] = Counter({c.topic: 0 for c in summary.channels.values()})
        for cid, n in summary.statistics.channel_message_counts.items():
            counts[summary.channels[cid].topic] += n
        return dict(counts)
    if path.is_dir():
        import yaml

        info = yaml.safe_load((path / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
        return {
            e["topic_metadata"]["name"]: int(e["message_count"]) for e in info["topics_with_message_count"]
        }
    return None


def _same(a: dict[str, int], b: dict[str, int]) -> bool:
    keys = set(a) | set(b)
    return all(a.get(k, 0) == b.get(k, 0) for k in keys)


SEGBOT = "segbot_arm_kinova_mico"


@pytest.mark.parametrize("path", _recordings(), ids=lambda p: str(p.relative_to(DATA)))
def test_counts_match_reference(path: Path) -> None:
    _need_data()
    with open_recording(path) as rec:
        ours = {t: i.count for t, i in rec.topics.items()}
        if SEGBOT in str(path):
            # Refused by rosbags ("Bag index looks damaged") and rosbag: a linear scan instead.
            assert rec.health.recovered and not rec.health.indexed
            assert rec.health.damage_offset is not None and rec.health.warnings
            return
        ref = _reference_counts(path)
        assert ref is not None
        assert _same(ours, ref), f"ours {ours} != reference {ref}"
        if path.is_file() and path.stat().st_size < 700_000:
            got = Counter(m.topic for m in rec.messages())
            decodable = {t: n for t, n in ours.items() if rec.topics[t].decodable}
            assert _same(dict(got), decodable), f"iterated {dict(got)} != declared {decodable}"


def test_segbot_bags_recovery_outcome() -> None:
    """What the scan gets from the damaged 2015 bags (their chunks are internally inconsistent:
    a record overruns its chunk, or the string lengths inside are garbage)."""
    _need_data()
    base = DATA / SEGBOT / "moveit_utils"
    outcome = {}
    for p in sorted(base.rglob("*.bag")):
        with open_recording(p) as rec:
            outcome[p.name] = (sum(i.count for i in rec.topics.values()), sum(1 for _ in rec.messages()))
    assert outcome == {
        "grab.bag": (0, 0),
        "lift_base.bag": (0, 0),
        "home_to_grasp_real.bag": (1, 0),
        "object1_grasp.bag": (1, 0),
    }


def test_non_ros_mcap_is_listed_not_decoded() -> None:
    _need_data()
    path = DATA / "lichtblick/e2e/fixtures/assets/example_logs.mcap"
    with open_recording(path) as rec:
        assert rec.format == "mcap-other"
        assert {t: i.count for t, i in rec.topics.items()} == {"/rosout": 1000, "mouse": 111}
        assert rec.topics["/rosout"].msgtype == "foxglove.Log"
        assert set(rec.health.undecodable) == {"/rosout", "mouse"}
        assert all("json" in r for r in rec.health.undecodable.values())
        assert list(rec.messages()) == []


def test_prismax_lead_arm_decoded_with_mcap_ros2() -> None:
    """rosbags rejects the lead-arm JointState (8 trailing bytes); mcap_ros2 decodes it. The
    values must equal mcap_ros2's own decoding of the same message."""
    _need_data()
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    path = DATA / "prismax_bimanual/output-20260129_100.mcap"
    topic = "/robot/arm_left_lead/joint_states"
    with open(path, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        ref = [m for _s, _c, _m, m in reader.iter_decoded_messages(topics=[topic])][:5]
    with open_recording(path) as rec:
        assert rec.topics[topic].decodable and not rec.health.undecodable
        ours = [m.msg for _, m in zip(range(5), rec.messages([topic]), strict=False)]
        assert any("mcap_ros2" in w for w in rec.health.warnings)
        follow = next(iter(rec.messages(["/robot/arm_left_follow/joint_states"]))).msg
    for a, b in zip(ours, ref, strict=False):
        assert list(a.name) == list(b.name) and len(a.name) == 7
        assert list(a.position) == pytest.approx(list(b.position))
    assert len(follow.position) == 7 and len(follow.effort) == 7  # rosbags path, numpy arrays


def test_topic_over_several_connections() -> None:
    _need_data()
    with open_recording(DATA / "plotjuggler/datasamples/example.bag") as rec:
        assert (rec.topics["/tf"].count, rec.topics["/tf"].connections) == (2688, 2)
        assert rec.topics["/rosout"].connections == 3
        assert rec.topics["/tf"].msgtype == "tf/msg/tfMessage"


def test_rosbag2_talker_folder_reads_its_messages() -> None:
    """rosbags' folder reader yields 0 here (QoS mismatch, SOURCES.md §3.1); we read 20."""
    _need_data()
    for storage in ("sqlite3", "mcap"):
        with open_recording(DATA / f"rosbag2/rosbag2_py/test/resources/{storage}/talker") as rec:
            assert rec.format == "ros2-bag"
            strings = [m.msg.data for m in rec.messages(["/topic"])]
            assert len(strings) == 10 and all(isinstance(s, str) and s for s in strings)


def test_wbag_metadata_disagreement_reported() -> None:
    _need_data()
    with open_recording(DATA / "rosbag2/rosbag2_py/test/resources/mcap/wbag") as rec:
        assert sum(i.count for i in rec.topics.values()) == 6074
        assert any(m.startswith("duration") for m in rec.health.metadata_mismatch)

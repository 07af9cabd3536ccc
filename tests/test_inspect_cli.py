"""``dsec-replay inspect`` through Typer's CliRunner: text, --json, exit codes."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
from typer.testing import CliRunner

pytest.importorskip("dsec_replay.io.readers", reason="reader front not written yet")
synth = pytest.importorskip("tests.synth_recordings")
from dsec_replay_cli.app import app  # noqa: E402

SPEC = synth.SynthSpec(
    duration_s=1.0,
    header_offset_ns=-3_000_000,
    gaps={"/wrist_ft": ((0.4, 0.6),)},
)


@pytest.fixture(scope="module")
def recordings(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("inspect")
    return {fmt: synth.write_recording(root / fmt, fmt, SPEC) for fmt in ("ros1-bag", "mcap-ros2", "ros2-sqlite3")}


def _run(*args: str) -> Any:
    return CliRunner().invoke(app, ["inspect", *args])


def _topics(doc: dict[str, Any], i: int = 0) -> dict[str, dict[str, Any]]:
    return {t["topic"]: t for t in doc["files"][i]["topics"]}


def test_json_counts_rates_gaps_skew(recordings: dict[str, Path]) -> None:
    res = _run("--json", "--stamps", *(str(p) for p in recordings.values()))
    assert res.exit_code == 0, res.stderr
    doc = json.loads(res.stdout)
    assert doc["schema_version"] == 1 and len(doc["files"]) == 3
    want = synth.expected_counts(SPEC)
    for i, fmt in enumerate(recordings):
        rep = doc["files"][i]
        assert rep["error"] is None
        topics = _topics(doc, i)
        assert {k: v["count"] for k, v in topics.items()} == want, fmt
        assert {k: v["decoded"] for k, v in topics.items()} == want, fmt
        assert topics["/joint_states"]["type"] == "sensor_msgs/msg/JointState"
        assert topics["/joint_states"]["rate_hz"] == pytest.approx(500.0)
        assert topics["/joint_states"]["jitter_ms"] == pytest.approx(0.0, abs=1e-9)
        assert topics["/wrist_ft"]["max_gap_s"] == pytest.approx(0.201, abs=1e-9)  # 0.399 -> 0.600 s
        assert topics["/tf_static"]["rate_hz"] is None
        assert rep["start_ns"] == SPEC.start_ns and rep["start_iso"] == "2023-11-14T22:13:20.000000000Z"
        assert rep["duration_s"] == pytest.approx(0.999)
        assert rep["roles"]["joint_states"]["how"] == "name"
        assert rep["roles"]["odometry"]["topic"] == "/odometry/filtered"
        assert rep["skew"]["/joint_states"]["skew_median_ns"] == -3_000_000
        assert rep["skew"]["/cmd_vel"]["used"] == "log"
        assert rep["health"]["indexed"] is True and rep["health"]["truncated"] is False
        assert rep["stamps"] is True and topics["/joint_states"]["rate_source"] == "header"


def test_json_without_stamps_reads_the_index_only(recordings: dict[str, Path]) -> None:
    """The default: the same counts (all three formats), rates from the log times (here the
    stamps are the log times shifted by a constant, so the rates are the same), no skew."""
    res = _run("--json", *(str(p) for p in recordings.values()))
    assert res.exit_code == 0, res.stderr
    doc = json.loads(res.stdout)
    want = synth.expected_counts(SPEC)
    for i, fmt in enumerate(recordings):
        rep = doc["files"][i]
        topics = _topics(doc, i)
        assert rep["stamps"] is False and rep["skew"] == {}, fmt
        assert {k: v["count"] for k, v in topics.items()} == want, fmt
        assert {k: v["decoded"] for k, v in topics.items()} == want, fmt
        assert {v["rate_source"] for v in topics.values() if v["decodable"]} == {"log"}, fmt
        assert topics["/joint_states"]["rate_hz"] == pytest.approx(500.0)
        assert topics["/wrist_ft"]["max_gap_s"] == pytest.approx(0.201, abs=1e-9)
        assert topics["/tf_static"]["rate_hz"] is None


def test_text_report(recordings: dict[str, Path]) -> None:
    res = _run("--stamps", str(recordings["ros1-bag"]))
    assert res.exit_code == 0, res.stderr
    out = res.stdout
    assert "ros1-bag" in out and "/joint_states" in out and "500.00" in out
    assert "dsec_msgs/msg/ControllerState" in out and "fallback" in out
    assert "no header: log time used" in out
    assert str(synth.expected_counts(SPEC)["/wrist_ft"]) in out
    assert "header stamps not read" not in out
    fast = _run(str(recordings["ros1-bag"]))
    assert fast.exit_code == 0 and "500.00" in fast.stdout and "header stamps not read" in fast.stdout


def test_map_and_time_base_options(recordings: dict[str, Path]) -> None:
    p = str(recordings["mcap-ros2"])
    res = _run("--json", "--stamps", "--time-base", "log", "--map", "odometry=/nowhere", p)
    assert res.exit_code == 0, res.stderr
    rep = json.loads(res.stdout)["files"][0]
    assert rep["roles"]["odometry"]["how"] == "missing" and rep["roles"]["odometry"]["overridden"] is True
    assert rep["skew"]["/joint_states"]["used"] == "log"
    assert rep["skew"]["/joint_states"]["skew_median_ns"] == -3_000_000  # measured anyway
    assert _run("--time-base", "stamp", p).exit_code == 2
    assert _run("--map", "lidar=/scan", p).exit_code == 2
    assert _run("--profile", "no-such-profile", p).exit_code == 2


def test_bad_inputs_exit_3_with_one_line_and_others_reported(recordings: dict[str, Path], tmp_path: Path) -> None:
    missing = tmp_path / "nope.bag"
    res = _run(str(missing))
    assert res.exit_code == 3
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and str(missing) in lines[0] and "Traceback" not in res.output
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    noise = tmp_path / "noise.bag"
    noise.write_bytes(bytes(range(256)) * 8)
    res = _run("--json", str(empty), str(recordings["ros1-bag"]), str(noise))
    assert res.exit_code == 3
    doc = json.loads(res.stdout)
    assert [f["error"] is None for f in doc["files"]] == [False, True, False]
    assert _topics(doc, 1)["/joint_states"]["count"] == synth.expected_counts(SPEC)["/joint_states"]
    err = res.stderr.strip().splitlines()
    assert len(err) == 2 and str(empty) in err[0] and str(noise) in err[1]


def test_msg_path_makes_a_custom_type_decodable(tmp_path: Path) -> None:
    spec = synth.SynthSpec(duration_s=0.2, no_definition=frozenset({"/controller_state"}))
    bag = synth.write_recording(tmp_path / "rec", "ros1-bag", spec)
    res = _run("--json", str(bag))
    assert res.exit_code == 0, res.stderr
    t = _topics(json.loads(res.stdout))["/controller_state"]
    assert t["decodable"] is False and t["error"] and t["rate_hz"] is None
    assert _topics(json.loads(res.stdout))["/joint_states"]["decodable"] is True  # others unaffected
    defs = tmp_path / "defs" / "dsec_msgs" / "msg"
    defs.mkdir(parents=True)
    (defs / "ControllerState.msg").write_text(synth.CONTROLLER_STATE_MSG)
    res = _run("--json", "--msg-path", str(tmp_path / "defs"), str(bag))
    assert res.exit_code == 0, res.stderr
    t = _topics(json.loads(res.stdout))["/controller_state"]
    assert t["decodable"] is True and t["decoded"] == synth.expected_counts(spec)["/controller_state"]
    assert t["rate_hz"] == pytest.approx(100.0)

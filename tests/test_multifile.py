"""Multi-file runs: several recordings (mixed formats, or a folder of them) read as ONE run.

A short simulated run is written by the project's recorder once as one file and once split by
topic into three files of three formats (joint states: ROS 1 bag; wrench: plain MCAP; odometry
and the rest: ROS 2 bag folder). The three-file run must give the same run table as the
one-file run.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
import pandas.testing as pdt
import pytest

from dsec_replay.errors import InputError
from dsec_replay.io.inspect import inspect_paths
from dsec_replay.io.profile import load_profile
from dsec_replay.io.readers import MultiRecording, open_recording, open_recordings
from dsec_replay.io.runtable import RunTable
from dsec_replay.io.runtable_build import build_run_table, sha256_of_path
from dsec_replay.sim.engine import SimResult
from dsec_replay.sim.recorder import write_plan
from dsec_replay.sim.run_plan import RunPlan, plan_run

ROWS = 400  # 0.4 s of the 1 kHz simulated frame
SPLIT = {"a_joints.bag": ("bag", {"/joint_states"}), "b_wrench.mcap": ("mcap", {"/wrist_ft"})}
REST = ("c_rest_ros2", "ros2")


@pytest.fixture(scope="module")
def plan() -> RunPlan:
    from dsec_replay.model.collision import default_primitives
    from dsec_replay.model.robot import RobotModel
    from dsec_replay.physics.body_model import load_body_model
    from dsec_replay.sim.runner import run_trial

    model = RobotModel.default()
    for attempt in range(2):
        try:
            run = run_trial("ee_hand", "dsec", model, default_primitives(), load_body_model(), trial=0, seed=0)
            break
        except Exception:  # the engine is being edited concurrently: retry once
            if attempt:
                raise
            time.sleep(30)
    r = run.result
    result = SimResult(r.frame.iloc[:ROWS], r.contacts, list(r.pairs), None)
    bodies = [(b.name, b.region, b.radius_m) for b in run.trial.inputs.bodies]
    info = {"scenario": "ee_hand", "controller": "dsec", "trial": 0, "seed": 0}
    return plan_run(result, run_info=info, urdf_text=model.urdf_text, bodies=bodies, seed=3)


@pytest.fixture(scope="module")
def written(plan: RunPlan, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    root = tmp_path_factory.mktemp("multi")
    one = write_plan(plan, root / "one.mcap", "mcap")
    folder = root / "split"
    folder.mkdir()
    parts: list[Path] = []
    taken: set[str] = set()
    for name, (fmt, topics) in SPLIT.items():
        sub = RunPlan([t for t in plan.topics if t.topic in topics], plan.run_info)
        parts.append(write_plan(sub, folder / name, fmt))
        taken |= topics
    rest = RunPlan([t for t in plan.topics if t.topic not in taken], plan.run_info)
    parts.append(write_plan(rest, folder / REST[0], REST[1]))
    return {"one": one, "folder": folder, "parts": parts, "root": root}


@pytest.fixture(scope="module")
def tables(written: dict[str, Any]) -> dict[str, RunTable]:
    profile = load_profile()
    out = {}
    with open_recording(written["one"]) as rec:
        out["one"] = build_run_table(rec, profile)
    with open_recordings(written["parts"]) as rec:
        out["three"] = build_run_table(rec, profile)
    with open_recording(written["folder"]) as rec:  # a folder of recordings is one run too
        out["folder"] = build_run_table(rec, profile)
    return out


def test_three_files_give_the_one_file_table(tables: dict[str, RunTable]) -> None:
    one, three = tables["one"], tables["three"]
    assert len(one.frame) == 200  # 0.4 s of 500 Hz joint states: the grid
    assert list(three.frame.columns) == list(one.frame.columns)
    np.testing.assert_array_equal(three.times_ns, one.times_ns)
    pdt.assert_frame_equal(three.frame, one.frame, check_exact=False, rtol=0.0, atol=1e-12)
    for key in ("grid", "roles", "gaps", "joints", "humans", "controller_labels", "run_info", "base_source"):
        assert three.header[key] == one.header[key], key
    assert three.urdf_text == one.urdf_text
    pdt.assert_frame_equal(tables["folder"].frame, one.frame, check_exact=False, rtol=0.0, atol=1e-12)


def test_multi_source_header_keeps_every_digest(tables: dict[str, RunTable], written: dict[str, Any]) -> None:
    src = tables["three"].header["source"]
    assert src["format"] == "multi"
    assert Path(src["path"]) == written["folder"].resolve()
    assert [Path(p["path"]) for p in src["parts"]] == written["parts"]
    assert [p["format"] for p in src["parts"]] == ["ros1-bag", "mcap-ros2", "ros2-bag"]
    assert [p["sha256"] for p in src["parts"]] == [sha256_of_path(p) for p in written["parts"]]
    assert src["size_bytes"] == sum(p["size_bytes"] for p in src["parts"])
    assert len(src["sha256"]) == 64 and src["sha256"] not in {p["sha256"] for p in src["parts"]}
    assert tables["folder"].header["source"]["sha256"] == src["sha256"]
    files = tables["three"].header["health"]["files"]
    assert [f["format"] for f in files] == ["ros1-bag", "mcap-ros2", "ros2-bag"]
    assert all(f["indexed"] and not f["truncated"] for f in files)


def test_messages_merged_in_time_order_and_health_merged(written: dict[str, Any]) -> None:
    with open_recordings([written["folder"]]) as rec:
        assert isinstance(rec, MultiRecording) and len(rec.parts) == 3
        with open_recording(written["one"]) as single:
            assert {t: i.count for t, i in rec.topics.items()} == {t: i.count for t, i in single.topics.items()}
            assert (rec.start_ns, rec.end_ns) == (single.start_ns, single.end_ns)
        times = [m.log_time_ns for m in rec.messages()]
        assert times == sorted(times) and len(times) == sum(i.count for i in rec.topics.values())
        assert rec.health.indexed and not rec.health.truncated and not rec.health.undecodable
        assert rec.health.warnings == []


def test_a_topic_in_two_files_is_one_line_error(written: dict[str, Any]) -> None:
    with pytest.raises(InputError) as err:
        open_recordings([written["one"], *written["parts"][:2]])
    text = str(err.value)
    assert err.value.exit_code == 3 and "\n" not in text
    assert "/joint_states in one.mcap, a_joints.bag" in text and "/wrist_ft in one.mcap, b_wrench.mcap" in text


def test_single_path_stays_a_plain_recording_and_inspect_reads_one_run(written: dict[str, Any]) -> None:
    with open_recordings([written["one"]]) as rec:
        assert rec.format == "mcap-ros2"
    res = inspect_paths(written["parts"], one_run=True)
    assert not res.failed and len(res.document["files"]) == 1
    rep = res.document["files"][0]
    assert rep["format"] == "multi" and [Path(p["path"]) for p in rep["parts"]] == written["parts"]
    assert rep["roles"]["joint_states"]["topic"] == "/joint_states"

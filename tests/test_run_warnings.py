"""The run table's warnings as metrics.json reports them (``loading.run_warnings``): what the run's
options make moot is dropped, the rest is kept as read."""

from __future__ import annotations

import pandas as pd

from dsec_replay.io.runtable import RunTable, absent_parts_warning
from dsec_replay.loading import run_warnings
from dsec_replay.model.robot import RobotModel
from dsec_replay.options import AnalyzeOptions


def _table(warnings: list[str], humans: dict[str, bool]) -> RunTable:
    header = {"warnings": warnings, "humans": {name: {"present": present} for name, present in humans.items()}}
    return RunTable(pd.DataFrame(index=pd.Index([0, 1], name="time_ns")), header, None)


NO_POSE = "no odometry topic and no TF odom -> base_link: no base pose"


def test_parts_given_with_human_are_not_without_data() -> None:
    rt = _table(["recording: a gap", absent_parts_warning(["chest", "left_hand"]), NO_POSE],
                {"chest": False, "left_hand": False, "head": True})  # fmt: skip
    planar = RobotModel.default()
    got = run_warnings(rt, AnalyzeOptions(humans={"chest": (0.5, 0.0, 0.5)}), planar)
    assert got == ["recording: a gap", "human parts without data (topic/frame not in the recording): left_hand", NO_POSE]
    # every absent part placed: no such warning at all; nothing placed: the table's own list
    both = AnalyzeOptions(humans={"chest": (0.5, 0.0, 0.5), "left_hand": (0.4, 0.1, 0.9)})
    assert run_warnings(rt, both, planar) == ["recording: a gap", NO_POSE]
    assert run_warnings(rt, AnalyzeOptions(), planar) == rt.header["warnings"]


def test_a_fixed_base_needs_no_base_pose() -> None:
    rt = _table([NO_POSE, "base pose from TF odom -> base_link; base velocities by finite differences"], {})
    fixed = RobotModel.default(base="fixed")
    assert run_warnings(rt, AnalyzeOptions(), fixed) == [rt.header["warnings"][1]]
    assert run_warnings(rt, AnalyzeOptions(), RobotModel.default()) == rt.header["warnings"]

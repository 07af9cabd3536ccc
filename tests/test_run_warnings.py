"""The run table's warnings as metrics.json reports them (``loading.run_warnings``): what the run's
options make moot is dropped, the rest is kept as read."""

from __future__ import annotations

import pandas as pd

from dsec_replay.io.runtable import RunTable, absent_parts_warning, part_warning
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
    from_tf = "base pose from TF odom -> base_link; base velocities by finite differences"
    rt = _table([NO_POSE, from_tf, "recording: a gap"], {})
    fixed = RobotModel.default(base="fixed")
    assert run_warnings(rt, AnalyzeOptions(), fixed) == ["recording: a gap"]
    assert run_warnings(rt, AnalyzeOptions(), RobotModel.default()) == rt.header["warnings"]


def test_a_placed_part_has_no_warnings_about_its_recorded_track() -> None:
    """``--human chest=...`` replaces the chest's recorded track: what was wrong with that track is
    moot; another part's warnings (``chest_b`` starts like ``chest``) stay."""
    chest_tf = part_warning("chest", "frame cam has no TF to odom; its samples are NaN")
    other = part_warning("chest_b", "empty frame_id taken as the world frame odom")
    rt = _table([chest_tf, other], {"chest": True, "chest_b": True})
    planar = RobotModel.default()
    assert run_warnings(rt, AnalyzeOptions(humans={"chest": (0.5, 0.0, 0.5)}), planar) == [other]
    assert run_warnings(rt, AnalyzeOptions(), planar) == [chest_tf, other]


def test_an_absent_parts_warning_without_part_entries_is_kept() -> None:
    """A table whose header has no per-part entries: the warning cannot be refined, so it stays."""
    rt = _table([absent_parts_warning(["chest"])], {})
    assert run_warnings(rt, AnalyzeOptions(humans={"head": (0.5, 0.0, 0.5)}), RobotModel.default()) == rt.header["warnings"]

"""Time bases: header vs log selection, skew values by hand, fallbacks reported."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from dsec_replay.errors import UsageError
from dsec_replay.io.profile import load_profile
from dsec_replay.io.roles import resolve_roles
from dsec_replay.io.runtable_build import build_run_table
from dsec_replay.io.streams import extract_streams
from dsec_replay.io.timebase import choose_times, header_stamp_ns, measure_skew, time_to_ns
from tests.test_align import JS, T0, TWIST, FakeRecording, joint_state, twist

MS = 1_000_000


def test_time_objects_of_every_decoder() -> None:
    assert time_to_ns(SimpleNamespace(sec=3, nanosec=25)) == 3_000_000_025  # rosbags / ROS 2
    assert time_to_ns(SimpleNamespace(secs=3, nsecs=25)) == 3_000_000_025  # genpy
    assert time_to_ns(SimpleNamespace(to_nsec=lambda: 42)) == 42
    assert time_to_ns(3.0) is None
    assert header_stamp_ns(twist(1.0)) is None


def test_skew_by_hand() -> None:
    log = np.array([100, 200, 300, 400]) * MS
    hdr = log + np.array([-5, -7, -9, 100]) * MS
    sk = measure_skew(log, hdr)
    assert sk is not None
    # header - log = -5, -7, -9, +100 ms: median (-7 + -5)/2 = -6 ms, max |.| = 100 ms
    assert sk.median_ns == -6 * MS and sk.max_abs_ns == 100 * MS
    assert (sk.min_ns, sk.max_ns, sk.n) == (-9 * MS, 100 * MS, 4)
    assert measure_skew(np.array([], dtype=np.int64), np.array([], dtype=np.int64)) is None


def test_choose_times_header_log_and_fallbacks() -> None:
    log = np.array([10, 20, 30]) * MS
    hdr = log - 2 * MS
    t, ch = choose_times("/js", log, hdr, "header")
    assert t.tolist() == hdr.tolist() and ch.used == "header" and ch.reason is None
    assert ch.skew is not None and ch.skew.median_ns == -2 * MS
    t, ch = choose_times("/js", log, hdr, "log")
    assert t.tolist() == log.tolist() and ch.used == "log" and ch.skew is not None
    t, ch = choose_times("/cmd", log, None, "header")
    assert t.tolist() == log.tolist() and ch.used == "log" and "no header" in (ch.reason or "")
    t, ch = choose_times("/js", log, np.zeros(3, dtype=np.int64), "header")
    assert ch.used == "log" and "all zero" in (ch.reason or "")
    t, ch = choose_times("/js", log, np.array([8 * MS, 0, 28 * MS]), "header")
    assert ch.used == "log" and "1 of 3" in (ch.reason or "")
    with pytest.raises(UsageError):
        choose_times("/js", log, hdr, "publish")


def _recording() -> FakeRecording:
    items = []
    offsets = [3, 4, 5, 6, 50]  # header - log (ms): the last message stamped 50 ms late
    for k, off in enumerate(offsets):
        log = T0 + k * 10 * MS
        items.append(("/joint_states", JS, log, joint_state(log + off * MS, ["a"], [float(k)])))
    items.append(("/cmd_vel", TWIST, T0 + 15 * MS, twist(0.3)))
    return FakeRecording(items)


def test_streams_use_header_stamps_and_log_time_without_header() -> None:
    rec = _recording()
    m = resolve_roles(load_profile(), rec)
    ss = extract_streams(rec, m, time_base="header")
    js = ss.streams["joint_states"]
    assert js.times_ns.tolist() == [T0 + 3 * MS, T0 + 14 * MS, T0 + 25 * MS, T0 + 36 * MS, T0 + 90 * MS]
    ch = ss.time_choices["/joint_states"]
    assert ch.used == "header" and ch.skew is not None
    assert (ch.skew.median_ns, ch.skew.max_abs_ns) == (5 * MS, 50 * MS)
    cmd = ss.time_choices["/cmd_vel"]
    assert cmd.used == "log" and cmd.skew is None and "no header" in (cmd.reason or "")
    assert ss.streams["base_cmd"].times_ns.tolist() == [T0 + 15 * MS]
    by_log = extract_streams(rec, m, time_base="log")
    assert by_log.streams["joint_states"].times_ns.tolist() == [T0 + k * 10 * MS for k in range(5)]
    assert by_log.time_choices["/joint_states"].skew is not None  # measured either way


def test_run_table_records_time_bases() -> None:
    rec = _recording()
    hdr = build_run_table(rec, load_profile(), time_base="header", source_sha256="0" * 64)
    log = build_run_table(rec, load_profile(), time_base="log", source_sha256="0" * 64)
    assert hdr.header["time_base"] == "header" and log.header["time_base"] == "log"
    assert hdr.frame.index[0] == T0 + 3 * MS and log.frame.index[0] == T0
    tb = hdr.header["time_bases"]["/joint_states"]
    assert (tb["used"], tb["skew_median_ns"], tb["skew_max_abs_ns"]) == ("header", 5 * MS, 50 * MS)
    assert hdr.header["time_bases"]["/cmd_vel"]["reason"] == "no header: log time used"
    # The command (log time 15 ms) is held from 15 ms on: header grid rows 25, 36 ms have it.
    assert np.isnan(hdr.frame["cmd_vx_mps"].iloc[1]) and hdr.frame["cmd_vx_mps"].iloc[2] == 0.3


def test_log_time_topics_follow_a_header_clock_far_away() -> None:
    sim = -100 * 1_000_000_000  # header stamps on a clock 100 s behind the log clock
    items = []
    for k in range(5):
        log = T0 + k * 10 * MS
        items.append(("/joint_states", JS, log, joint_state(log + sim, ["a"], [float(k)])))
    items.append(("/cmd_vel", TWIST, T0 + 15 * MS, twist(0.3)))
    rt = build_run_table(FakeRecording(items), load_profile(), source_sha256="0" * 64)
    assert rt.header["clock_offset_ns"] == sim
    assert rt.frame.index[0] == T0 + sim
    # The command, logged at 15 ms, is held from 15 ms on the header clock: rows 20, 30, 40 ms.
    assert np.isnan(rt.frame["cmd_vx_mps"].iloc[1]) and rt.frame["cmd_vx_mps"].iloc[2:].tolist() == [0.3] * 3
    assert any("shifted by that median skew" in w for w in rt.header["warnings"])
    near = build_run_table(_recording(), load_profile(), source_sha256="0" * 64)
    assert near.header["clock_offset_ns"] is None  # 5 ms apart: same clock, nothing shifted

"""Round trip: the same synthetic run written in every format gives the same aligned run table.

The synthetic values are closed-form functions of time (tests/synth_recordings.py), so the
table is also checked against them: samples taken as-is where the grid hits them, linear
interpolation error bounded by h^2/8 max|f''|, slerped yaw exact for rotations about z.
"""

from __future__ import annotations

import hashlib
import math
from pathlib import Path

import numpy as np
import pandas.testing as pdt
import pytest

from dsec_replay.io.profile import load_profile
from dsec_replay.io.runtable import RunTable
from dsec_replay.io.runtable_build import build_run_table, sha256_of_path

readers = pytest.importorskip("dsec_replay.io.readers", reason="reader front not written yet")
synth = pytest.importorskip("tests.synth_recordings")

SPEC = synth.SynthSpec(
    duration_s=2.0,
    header_offset_ns=-2_000_000,
    gaps={"/human/right_hand": ((0.5, 0.9),)},
)


@pytest.fixture(scope="module")
def tables(tmp_path_factory: pytest.TempPathFactory) -> dict[str, RunTable]:
    root = tmp_path_factory.mktemp("synth")
    out: dict[str, RunTable] = {}
    for fmt in synth.FORMATS:
        path = synth.write_recording(root / fmt, fmt, SPEC)
        with readers.open_recording(path) as rec:
            out[fmt] = build_run_table(rec, load_profile())
    return out


def test_every_format_gives_the_same_table(tables: dict[str, RunTable]) -> None:
    ref = tables["ros1-bag"]
    assert len(ref.frame) == synth.expected_counts(SPEC)["/joint_states"]
    for fmt, rt in tables.items():
        pdt.assert_frame_equal(rt.frame, ref.frame, check_exact=True, obj=fmt)
        for key in ("time_bases", "gaps", "roles", "model", "grid", "streams", "joints", "controller_labels"):
            assert rt.header[key] == ref.header[key], (fmt, key)


def test_table_matches_closed_form(tables: dict[str, RunTable]) -> None:
    rt = tables["mcap-ros1"]
    f = rt.frame
    t = (f.index.to_numpy() - SPEC.start_ns - SPEC.header_offset_ns) / 1e9  # header time base
    names = list(SPEC.joint_names)
    pos = np.array([synth.joint_values(float(x), len(names))[0] for x in t])
    np.testing.assert_allclose(rt.joint_positions(names), pos, atol=1e-12)
    # wrench at 1 kHz: every joint time is a wrench sample
    np.testing.assert_allclose(f["wrench_fx_n"], 2.0 * np.sin(t), atol=1e-12)
    np.testing.assert_allclose(f["wrench_fz_n"], -9.81 + 0.5 * t, atol=1e-12)
    odo = ~f["gap_odometry"].to_numpy()
    np.testing.assert_allclose(f["base_x"][odo], 0.2 * t[odo], atol=1e-12)
    np.testing.assert_allclose(f["base_yaw"][odo], 0.1 * t[odo], atol=1e-12)  # slerp about z: exact
    np.testing.assert_allclose(f["base_y"][odo], 0.05 * t[odo] ** 2, atol=0.02**2 / 8 * 0.1 + 1e-12)
    np.testing.assert_allclose(f["v_base_y"][odo], 0.1 * t[odo], atol=1e-12)
    hand = ~f["gap_right_hand"].to_numpy()
    h = 1.0 / 30.0
    np.testing.assert_allclose(f["right_hand_x"][hand], 1.0 + 0.1 * np.sin(t[hand]), atol=h**2 / 8 * 0.1 + 1e-12)
    np.testing.assert_allclose(f["right_hand_z"][hand], 1.2 - 0.05 * t[hand], atol=1e-12)
    ctrl = ~f["gap_controller_state"].to_numpy()
    np.testing.assert_allclose(f["ctrl_danger_index"][ctrl], 0.25 * t[ctrl], atol=1e-12)
    np.testing.assert_allclose(f["ctrl_energy_0"][ctrl], 1.0 + t[ctrl], atol=1e-12)
    assert rt.header["controller_labels"]["pair_names"] == list(synth.PAIR_NAMES)


def test_gaps_header_and_model(tables: dict[str, RunTable]) -> None:
    rt = tables["ros2-mcap"]
    f = rt.frame
    t_rel = (f.index.to_numpy() - SPEC.start_ns - SPEC.header_offset_ns) / 1e9
    flagged = f["gap_right_hand"].to_numpy()
    # 30 Hz samples stop before 0.5 s and resume at 0.9 s: rows strictly between are flagged.
    period = round(1e9 / 30) / 1e9
    last_before = math.floor(0.5 / period - 1e-9) * period
    first_after = math.ceil(0.9 / period - 1e-9) * period
    inside = (t_rel > last_before + 1e-12) & (t_rel < first_after - 1e-12)
    assert np.array_equal(flagged[t_rel < 1.9], inside[t_rel < 1.9])
    assert np.isnan(f["right_hand_x"].to_numpy()[inside]).all()
    gap = [g for g in rt.gaps if g["stream"] == "humans.right_hand" and g["kind"] == "gap"]
    assert len(gap) == 1 and gap[0]["duration_s"] == pytest.approx(first_after - last_before, abs=1e-8)
    tb = rt.header["time_bases"]["/joint_states"]
    assert (tb["used"], tb["skew_median_ns"], tb["skew_max_abs_ns"]) == ("header", -2_000_000, 2_000_000)
    assert rt.header["time_bases"]["/cmd_vel"]["used"] == "log"
    assert rt.header["model"]["source"] == "recording"
    assert rt.header["model"]["urdf_sha256"] == hashlib.sha256(SPEC.robot_description.encode()).hexdigest()
    assert rt.urdf_text == SPEC.robot_description
    assert rt.header["source"]["sha256"] == sha256_of_path(Path(rt.header["source"]["path"]))
    assert any("frame map taken as the world frame odom" in w for w in rt.header["warnings"])


def test_parquet_save_load(tables: dict[str, RunTable], tmp_path: Path) -> None:
    rt = tables["ros2-sqlite3"]
    back = RunTable.load(rt.save(tmp_path / "run.parquet"))
    pdt.assert_frame_equal(back.frame, rt.frame, check_exact=True)
    assert back.header == rt.header and back.urdf_text == rt.urdf_text

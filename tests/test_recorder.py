"""The simulator's recorder: a simulated run written as ROS 1 bag, ROS 2 bag (mcap) and plain MCAP.

One short simulated run (ee_hand under DSEC-Aware, sliced to 1.3 s) is written once per format;
every file is read back by our ingestion (open_recording, build_run_table) and by the writers'
own libraries (rosbags AnyReader, mcap's reader), and compared with the simulated frame.
Expected message counts are computed here from the rates and the duration, not taken from the
recorder.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np
import pandas.testing as pdt
import pytest

from dsec_replay.errors import OutputExistsError, UsageError
from dsec_replay.io.profile import load_profile
from dsec_replay.io.readers import open_recording
from dsec_replay.io.runtable import RunTable
from dsec_replay.io.runtable_build import build_run_table
from dsec_replay.sim.engine import SimResult
from dsec_replay.sim.recorder import write_run
from dsec_replay.sim.recorder_messages import CONTROLLER_STATE_TYPE
from dsec_replay.sim.run_plan import DEFAULT_START_NS, NOISE, human_dropouts

START_NS = DEFAULT_START_NS
DURATION_NS = 1_299_000_000  # last control step kept: 1.299 s
#: Noise seed: with 20, right_hand loses samples 26-31 (a 0.2 s gap) and 21, 36; chest 18, 21.
SEED = 20
NAMES = {"bag": "run.bag", "ros2": "run_ros2", "mcap": "run.mcap"}

# Rates (Hz) of the brief, written out here independently of the recorder's table.
RATES = {
    "/joint_states": 500,
    "/wrist_ft": 1000,
    "/odometry/filtered": 50,
    "/ridgeback_velocity_controller/odom": 50,
    "/imu/data": 100,
    "/cmd_vel": 50,
    "/impedance_controller/equilibrium_pose": 100,
    "/tf": 50,
    "/dsec_controller/state": 100,
}
HUMAN_RATE = 30


def _n(rate_hz: int) -> int:
    """Messages of a topic at rate_hz over [0, 1.299 s] with the first one at 0."""
    return DURATION_NS * rate_hz // 1_000_000_000 + 1


@pytest.fixture(scope="module")
def sim() -> dict[str, Any]:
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
    frame = run.result.frame
    frame = frame[frame.index <= DURATION_NS]
    assert int(frame.index[-1]) == DURATION_NS, "the run must last at least 1.3 s"
    result = SimResult(frame=frame, contacts=run.result.contacts, pairs=list(run.result.pairs), completed_s=None)
    bodies = [(b.name, b.region, b.radius_m) for b in run.trial.inputs.bodies]
    urdf = (Path(__file__).resolve().parents[1] / "dsec_replay" / "model" / "data" / "ridgeback_6dof.urdf").read_text()
    info = {"scenario": "ee_hand", "controller": "dsec", "trial": 0, "seed": 0, "drawn": run.trial.drawn, "model": "ridgeback_6dof"}
    return {"result": result, "bodies": bodies, "urdf": urdf, "info": info}


@pytest.fixture(scope="module")
def written(sim: dict[str, Any], tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    out = tmp_path_factory.mktemp("rec")
    return {
        fmt: write_run(
            sim["result"], out / name, fmt, run_info=sim["info"], urdf_text=sim["urdf"], bodies=sim["bodies"], seed=SEED
        )
        for fmt, name in NAMES.items()
    }


@pytest.fixture(scope="module")
def tables(written: dict[str, Path]) -> dict[str, RunTable]:
    profile = load_profile("ridgeback-6dof")
    out = {}
    for fmt, path in written.items():
        with open_recording(path) as rec:
            out[fmt] = build_run_table(rec, profile)
    return out


def _expected_counts(sim: dict[str, Any]) -> dict[str, int]:
    want = {topic: _n(rate) for topic, rate in RATES.items()}
    want.update({"/tf_static": 1, "/robot_description": 1, "/run_info": 1})
    for name, region, _r in sim["bodies"]:
        n = _n(HUMAN_RATE)
        if region:
            want[f"/human/{name}"] = n - int(human_dropouts(n, HUMAN_RATE, SEED, name).sum())
        else:
            want[f"/objects/{name}"] = n
    return want


def _library_counts(path: Path, fmt: str) -> dict[str, int]:
    """Per-topic counts from the writers' own libraries."""
    if fmt in ("bag", "ros2"):
        from rosbags.highlevel import AnyReader

        counts: dict[str, int] = {}
        with AnyReader([path]) as reader:
            declared = {c.topic: c.msgcount for c in reader.connections}
            for c, _t, _raw in reader.messages():
                counts[c.topic] = counts.get(c.topic, 0) + 1
        assert declared == counts  # the index / metadata.yaml agrees with the messages read
        if fmt == "bag":
            return counts
        mcap_file = path / f"{path.name}.mcap"
        assert _mcap_counts(mcap_file) == counts
        return counts
    return _mcap_counts(path)


def _mcap_counts(path: Path) -> dict[str, int]:
    from mcap.reader import make_reader

    counts: dict[str, int] = {}
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        for _schema, channel, _msg in reader.iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
    return counts


@pytest.mark.parametrize("fmt", list(NAMES))
def test_counts_match_rates_and_libraries(fmt: str, sim: dict[str, Any], written: dict[str, Path]) -> None:
    want = _expected_counts(sim)
    assert want["/joint_states"] == 650 and want["/wrist_ft"] == 1300 and want["/tf"] == 65
    with open_recording(written[fmt]) as rec:
        got = {t: info.count for t, info in rec.topics.items()}
        assert not rec.health.undecodable
        assert not rec.health.metadata_mismatch and not rec.health.warnings
    assert got == want
    assert _library_counts(written[fmt], fmt) == want


@pytest.mark.parametrize("fmt", list(NAMES))
def test_message_times_exact_and_dropouts_where_drawn(fmt: str, sim: dict[str, Any], written: dict[str, Path]) -> None:
    name = next(n for n, region, _r in sim["bodies"] if region)
    with open_recording(written[fmt]) as rec:
        times = {
            t: np.array([m.log_time_ns for m in rec.messages([t])], dtype=np.int64) - START_NS
            for t in ("/joint_states", "/wrist_ft", f"/human/{name}")
        }
    np.testing.assert_array_equal(times["/joint_states"], np.arange(650, dtype=np.int64) * 2_000_000)
    np.testing.assert_array_equal(times["/wrist_ft"], np.arange(1300, dtype=np.int64) * 1_000_000)
    n = _n(HUMAN_RATE)
    k = np.flatnonzero(~human_dropouts(n, HUMAN_RATE, SEED, name))
    want = np.array([round(i * 1e9 / HUMAN_RATE) for i in k], dtype=np.int64)
    np.testing.assert_array_equal(times[f"/human/{name}"], want)


def test_dropout_pattern_statistics() -> None:
    """Over 20 min at 30 Hz: ~1 % single drops plus gaps of 0.2-0.4 s at ~0.3 per second."""
    rate, n = 30.0, 36_000
    d = human_dropouts(n, rate, 3, "right_hand")
    np.testing.assert_array_equal(d, human_dropouts(n, rate, 3, "right_hand"))  # deterministic
    assert not np.array_equal(d, human_dropouts(n, rate, 4, "right_hand"))
    edges = np.diff(np.concatenate([[0], d.astype(np.int8), [0]]))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    runs = (ends - starts) / rate  # s
    long = runs[runs > 2.5 / rate]
    # Runs are sample-quantized (1/30 s) and a gap may merge with a neighbouring drop or gap.
    assert float(np.min(long)) >= 0.2 - 1.01 / rate
    assert float(np.quantile(long, 0.9)) <= 0.4 + 1.01 / rate
    assert 0.2 <= float(np.median(long)) <= 0.4
    # Renewal process: dropped time fraction = E[L] / (E[L] + 1/rate_gap) = 0.3 / 3.63 = 8.3 %, plus ~1 %.
    assert 0.075 < float(d.mean()) < 0.11
    gap_rate = len(long) / (n / rate)
    assert 0.2 < gap_rate < 0.4
    singles = int(np.sum(runs <= 1.5 / rate))
    assert 0.006 < singles / n < 0.013


def _truth(sim: dict[str, Any], table: RunTable, cols: list[str]) -> np.ndarray:
    frame = sim["result"].frame
    rel = table.times_ns - START_NS
    return frame.loc[rel, cols].to_numpy(dtype=np.float64)


def _check_noise(got: np.ndarray, want: np.ndarray, sigma: float) -> None:
    """Residuals are the recorder's white noise: max within 5 sigma, RMS within 15 % of sigma."""
    r = got - want
    assert np.all(np.isfinite(r))
    assert float(np.max(np.abs(r))) <= 5 * sigma
    rms = float(np.sqrt(np.mean(r**2)))
    assert 0.85 * sigma <= rms <= 1.15 * sigma, rms / sigma


@pytest.mark.parametrize("fmt", list(NAMES))
def test_run_table_matches_simulation(fmt: str, sim: dict[str, Any], tables: dict[str, RunTable]) -> None:
    tab = tables[fmt]
    frame = tab.frame
    assert len(frame) == 650
    joints = [c for c in frame.columns if c.startswith("q_")]
    assert len(joints) == 6 and all("base" not in c for c in joints)
    _check_noise(frame[joints].to_numpy(), _truth(sim, tab, joints), NOISE.joint_position_rad)
    vels = ["v_" + c[2:] for c in joints]
    _check_noise(frame[vels].to_numpy(), _truth(sim, tab, vels), NOISE.joint_velocity_radps)
    forces = ["wrench_fx_n", "wrench_fy_n", "wrench_fz_n"]
    torques = ["wrench_tx_nm", "wrench_ty_nm", "wrench_tz_nm"]
    _check_noise(frame[forces].to_numpy(), _truth(sim, tab, forces), NOISE.force_n)
    _check_noise(frame[torques].to_numpy(), _truth(sim, tab, torques), NOISE.torque_nm)

    # Base pose at the odometry instants (every 20 ms): 1 mm / 1 mrad noise.
    on = ((tab.times_ns - START_NS) % 20_000_000) == 0
    base = frame.loc[on, ["base_x", "base_y"]].to_numpy()
    truth = _truth(sim, tab, ["q_base_x", "q_base_y"])[on]
    _check_noise(base, truth, NOISE.odom_position_m)
    yaw = frame.loc[on, "base_yaw"].to_numpy() - _truth(sim, tab, ["q_base_yaw"])[on, 0]
    assert np.max(np.abs(yaw)) <= 5 * NOISE.odom_yaw_rad
    # Between odometry samples the pose is interpolated; it ends at the last sample (1.28 s).
    valid = np.isfinite(frame["base_x"].to_numpy())
    assert valid.sum() >= 640
    err = np.hypot(*(frame.loc[valid, ["base_x", "base_y"]].to_numpy() - _truth(sim, tab, ["q_base_x", "q_base_y"])[valid]).T)
    assert float(np.max(err)) <= 5e-3

    # Human parts: 5 mm tracking noise, interpolated at 30 Hz: within 2 cm where valid.
    for name, region, _r in sim["bodies"]:
        if not region:
            continue
        cols = [f"{name}_{a}" for a in "xyz"]
        got = frame[cols].to_numpy()
        ok = np.all(np.isfinite(got), axis=1)
        assert ok.sum() > 400
        assert float(np.max(np.abs(got[ok] - _truth(sim, tab, cols)[ok]))) <= 0.02
    # The 0.2 s occlusion of right_hand (samples 26-31 missing: 25 -> 32 is 7 periods, more than
    # the 5 periods ingestion interpolates across) is a flagged gap; single drops are bridged.
    assert list(np.flatnonzero(human_dropouts(_n(HUMAN_RATE), HUMAN_RATE, SEED, "right_hand"))) == [21, 26, 27, 28, 29, 30, 31, 36]
    rel = tab.times_ns - START_NS
    flag = frame["gap_right_hand"].to_numpy()
    inside = (rel > round(25e9 / 30)) & (rel < round(32e9 / 30))
    assert flag[inside].all() and not flag[rel < round(25e9 / 30)].any()

    # IMU: gravity on z, yaw rate = base yaw rate within noise.
    az = frame["imu_az_mps2"].dropna().to_numpy()
    assert abs(float(np.mean(az)) - 9.80665) < 0.01
    wz = frame["imu_wz_radps"].to_numpy()
    ok = np.isfinite(wz) & (((tab.times_ns - START_NS) % 10_000_000) == 0)
    assert np.max(np.abs(wz[ok] - _truth(sim, tab, ["v_base_yaw"])[ok, 0])) <= 5 * NOISE.imu_gyro_radps


@pytest.mark.parametrize("fmt", list(NAMES))
def test_controller_state_run_info_and_urdf(fmt: str, sim: dict[str, Any], written: dict[str, Path], tables: dict[str, RunTable]) -> None:
    tab = tables[fmt]
    pairs = sim["result"].pairs
    assert tab.header["controller_labels"]["pairs"] == pairs
    assert tab.header["controller_labels"]["controller"] == ["dsec"]
    on = ((tab.times_ns - START_NS) % 10_000_000) == 0
    frame = tab.frame
    for k in (0, len(pairs) // 2, len(pairs) - 1):
        got = frame.loc[on, f"ctrl_energy_j_{k}"].to_numpy()
        want = _truth(sim, tab, [f"E~{pairs[k]}"])[on, 0]
        np.testing.assert_array_equal(got, want)
        np.testing.assert_array_equal(frame.loc[on, f"ctrl_energy_bound_j_{k}"].to_numpy(), _truth(sim, tab, [f"Ebar~{pairs[k]}"])[on, 0])
    np.testing.assert_array_equal(frame.loc[on, "ctrl_bec_damping"].to_numpy(), _truth(sim, tab, ["d_bec"])[on, 0])

    # The custom message decodes from the definition embedded in the file.
    frame_sim = sim["result"].frame
    with open_recording(written[fmt]) as rec:
        assert rec.topics["/dsec_controller/state"].msgtype == CONTROLLER_STATE_TYPE
        msgs = list(rec.messages(["/dsec_controller/state"]))
        assert len(msgs) == 130
        m = msgs[37]
        t_rel = m.log_time_ns - START_NS
        assert t_rel == 370_000_000
        assert m.msg.header.stamp.sec * 10**9 + m.msg.header.stamp.nanosec == m.log_time_ns
        assert list(m.msg.pairs) == pairs and m.msg.controller == "dsec"
        np.testing.assert_array_equal(np.asarray(m.msg.energy_j), frame_sim.loc[t_rel, [f"E~{p}" for p in pairs]].to_numpy(dtype=float))
        np.testing.assert_array_equal(np.asarray(m.msg.danger_index), frame_sim.loc[t_rel, [f"di~{p}" for p in pairs]].to_numpy(dtype=float))
        assert m.msg.kinetic_energy_j == frame_sim.loc[t_rel, "kinetic_energy_j"]
        meta = rec.metadata

    info = tab.header["run_info"]
    assert info["scenario"] == "ee_hand" and info["controller"] == "dsec" and info["trial"] == 0
    assert info["drawn"]["base_speed_mps"] == pytest.approx(sim["info"]["drawn"]["base_speed_mps"])
    assert "tool_version" in info
    # the body model travels with the recording (recorder default from `bodies`) and wins
    assert info["humans"] == {n: {"region": r, "radius_m": rad, "capsule": False} for n, r, rad in sim["bodies"] if r}
    assert {n: h["radius_source"] for n, h in tab.header["humans"].items() if n in info["humans"]} == dict.fromkeys(info["humans"], "run_info")
    assert not [w for w in tab.header["warnings"] if "run info" in w]
    # the power-balance arrays of the controller state, per pair, at the 100 Hz instants
    for fld, pre in (("p_damp_w", "pdamp"), ("binding", "bind")):
        if f"{pre}~{pairs[0]}" in frame_sim.columns:
            got = tab.controller_state(fld)[pairs[-1]][on]
            np.testing.assert_array_equal(got, _truth(sim, tab, [f"{pre}~{pairs[-1]}"])[on, 0])
    if fmt in ("ros2", "mcap"):
        assert meta["run_info"]["scenario"] == "ee_hand" and meta["run_info"]["controller"] == "dsec"
        assert json.loads(meta["run_info"]["drawn"]) == json.loads(json.dumps(sim["info"]["drawn"]))
    assert tab.urdf_text == sim["urdf"]
    assert tab.header["model"]["source"] == "recording"


def test_latching(written: dict[str, Path]) -> None:
    from mcap.reader import make_reader
    from rosbags.highlevel import AnyReader
    from rosbags.interfaces import QosDurability

    latched = {"/tf_static", "/robot_description", "/run_info"}
    with AnyReader([written["bag"]]) as r:
        flags = {c.topic: c.ext.latching for c in r.connections}
    assert {t for t, v in flags.items() if v == 1} == latched
    with AnyReader([written["ros2"]]) as r:
        dur = {c.topic: c.ext.offered_qos_profiles[0].durability for c in r.connections}
    assert {t for t, v in dur.items() if v == QosDurability.TRANSIENT_LOCAL} == latched
    with open(written["mcap"], "rb") as fh:
        chans = make_reader(fh).get_summary().channels.values()
        tl = {c.topic for c in chans if "durability: transient_local" in c.metadata.get("offered_qos_profiles", "")}
    assert tl == latched


def test_three_formats_same_run_table(tables: dict[str, RunTable]) -> None:
    pdt.assert_frame_equal(tables["bag"].frame, tables["ros2"].frame)
    pdt.assert_frame_equal(tables["bag"].frame, tables["mcap"].frame)


def test_camera_adds_topic_without_changing_noise(sim: dict[str, Any], tables: dict[str, RunTable], tmp_path: Path) -> None:
    p = write_run(sim["result"], tmp_path / "cam.mcap", "mcap", run_info=sim["info"], urdf_text=sim["urdf"],
                  bodies=sim["bodies"], seed=SEED, camera=True)  # fmt: skip
    with open_recording(p) as rec:
        assert rec.topics["/camera/image/compressed"].count == _n(15)
        m = next(iter(rec.messages(["/camera/image/compressed"])))
        assert m.msg.format == "jpeg" and 55_000 <= len(m.msg.data) <= 65_000
        tab = build_run_table(rec, load_profile("ridgeback-6dof"))
    pdt.assert_frame_equal(tab.frame, tables["mcap"].frame)


@pytest.mark.parametrize("fmt", list(NAMES))
def test_existing_target_and_force(fmt: str, sim: dict[str, Any], tmp_path: Path) -> None:
    short = SimResult(sim["result"].frame.iloc[:200], sim["result"].contacts, sim["result"].pairs, None)
    kw: dict[str, Any] = {"run_info": sim["info"], "urdf_text": sim["urdf"], "bodies": sim["bodies"]}
    target = tmp_path / NAMES[fmt]
    write_run(short, target, fmt, seed=1, **kw)
    with pytest.raises(OutputExistsError):
        write_run(short, target, fmt, seed=2, **kw)
    assert OutputExistsError("x").exit_code == 2
    with open_recording(target) as rec:
        before = rec.topics["/joint_states"].count
    longer = SimResult(sim["result"].frame.iloc[:400], sim["result"].contacts, sim["result"].pairs, None)
    write_run(longer, target, fmt, seed=2, force=True, **kw)
    with open_recording(target) as rec:
        assert (before, rec.topics["/joint_states"].count) == (100, 200)
    assert sorted(p.name for p in tmp_path.iterdir()) == [NAMES[fmt]]  # no temporary left behind


def test_bad_format_and_missing_column(sim: dict[str, Any], tmp_path: Path) -> None:
    kw: dict[str, Any] = {"run_info": sim["info"], "urdf_text": sim["urdf"], "bodies": sim["bodies"]}
    with pytest.raises(UsageError):
        write_run(sim["result"], tmp_path / "x.db3", "sqlite3", **kw)
    broken = SimResult(sim["result"].frame.drop(columns=["wrench_fx_n"]), sim["result"].contacts, sim["result"].pairs, None)
    with pytest.raises(UsageError, match="wrench_fx_n"):
        write_run(broken, tmp_path / "x.bag", "bag", **kw)
    assert list(tmp_path.iterdir()) == []


def test_sample_count_formula_matches_math() -> None:
    from dsec_replay.sim.run_plan import sample_times_ns

    t = sample_times_ns(DURATION_NS, 30.0)
    assert len(t) == math.floor(1.299 * 30) + 1 == 39
    assert t[-1] == round(38 * 1e9 / 30)
    assert len(sample_times_ns(DURATION_NS, 1000.0)) == 1300


@pytest.mark.parametrize("fmt", list(NAMES))
def test_custom_message_decodes_with_other_libraries(fmt: str, sim: dict[str, Any], written: dict[str, Path]) -> None:
    """rosbags (bags) and mcap_ros2 (MCAP) decode the controller state from the embedded definition alone."""
    pairs = sim["result"].pairs
    frame = sim["result"].frame
    if fmt in ("bag", "ros2"):
        from rosbags.highlevel import AnyReader

        with AnyReader([written[fmt]]) as reader:
            conns = [c for c in reader.connections if c.topic == "/dsec_controller/state"]
            first = next(iter(reader.messages(connections=conns)))
            msg = reader.deserialize(first[2], conns[0].msgtype)
            t_rel = first[1] - START_NS
    else:
        from mcap.reader import make_reader
        from mcap_ros2.decoder import DecoderFactory

        with open(written[fmt], "rb") as fh:
            reader = make_reader(fh, decoder_factories=[DecoderFactory()])
            _s, _c, raw, msg = next(iter(reader.iter_decoded_messages(topics=["/dsec_controller/state"])))
            t_rel = raw.log_time - START_NS
    assert t_rel == 0
    assert list(msg.pairs) == pairs and msg.controller == "dsec"
    np.testing.assert_array_equal(np.asarray(msg.energy_bound_j), frame.loc[0, [f"Ebar~{p}" for p in pairs]].to_numpy(dtype=float))
    assert msg.bec_bound_j == frame.loc[0, "bec_bound_j"]

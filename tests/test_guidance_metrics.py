"""Task kind, completion time, controllable force, peak operator force and peak Danger Index.

Hand computations on synthetic trajectories and tables; on the bundled fixtures (slow): the
guidance recording and its BEC / DSEC-Aware replays carry a completion time, a controllable
force and the operator's force, a collision recording says why it has neither, and the peak
Danger Index is the maximum of the written pairs table.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest

from dsec_replay.errors import InputError, UsageError
from dsec_replay.metrics.completion import (
    DONE_SPEED_MPS,
    completion_time_s,
    derived_target,
    recorded_completion_s,
    task_kind,
)
from dsec_replay.metrics.summary import peak_danger_index
from dsec_replay.options import AnalyzeOptions, load_config

ROOT = Path(__file__).resolve().parents[1]
GUIDANCE = ROOT / "fixtures" / "guidance_dsec_t000.mcap"
COLLISION = ROOT / "fixtures" / "ee_hand_bec_t000.bag"


# ---- completion time on synthetic trajectories (hand computations) ----------------------------


def _line(speed_mps: float, t_stop_s: float, t_end_s: float, dt_s: float = 1e-3) -> tuple[np.ndarray, np.ndarray]:
    """x = v t up to t_stop, then held (y = z = 0)."""
    t = np.arange(0.0, t_end_s + dt_s / 2, dt_s)
    x = speed_mps * np.minimum(t, t_stop_s)
    return t, np.stack([x, np.zeros_like(x), np.zeros_like(x)], axis=1)


def test_completion_is_the_entry_into_the_ball_it_stays_in() -> None:
    # 0.4 m/s along x, stops at x = 0.8 m (t = 2 s); ball centre 0.78 m, radius 0.05 m:
    # entry at x = 0.73 m -> t = 0.73 / 0.4 = 1.825 s
    t, p = _line(0.4, 2.0, 3.0)
    value, reason = completion_time_s(t, p, (0.78, 0.0, 0.0), 0.05)
    assert reason is None
    assert value == pytest.approx(0.73 / 0.4, abs=1.5e-3)


def test_completion_with_the_speed_criterion_is_the_stop() -> None:
    # decelerating: v = 0.5 - 0.5 t, stops at t = 1 s at x = 0.25 m; the ball (r = 0.05 m) around
    # the stop point is entered when 0.25 (1 - t)^2 < 0.05 (t > 0.553 s) and the speed drops
    # below DONE_SPEED_MPS when 0.5 (1 - t) < 0.05 -> t > 0.9 s
    t = np.arange(0.0, 1.5, 1e-3)
    tt = np.minimum(t, 1.0)
    x = 0.5 * tt - 0.25 * tt**2
    p = np.stack([x, np.zeros_like(x), np.zeros_like(x)], axis=1)
    speed = np.maximum(0.5 - 0.5 * t, 0.0)
    assert DONE_SPEED_MPS == 0.05
    value, _ = completion_time_s(t, p, (0.25, 0.0, 0.0), 0.05, speed)
    assert value == pytest.approx(1.0 - 0.05 / 0.5, abs=1.5e-3)
    entry, _ = completion_time_s(t, p, (0.25, 0.0, 0.0), 0.05)
    assert entry == pytest.approx(1.0 - math.sqrt(0.05 / 0.25), abs=1.5e-3)


def test_passing_through_the_ball_is_not_completion() -> None:
    t, p = _line(0.4, 10.0, 3.0)  # never stops: crosses x = 0.78 at 1.95 s and leaves
    value, reason = completion_time_s(t, p, (0.78, 0.0, 0.0), 0.05)
    assert value is None and reason is not None and "not reached" in reason
    # in the ball but never slow
    t2, p2 = _line(0.4, 10.0, 2.0)
    value, reason = completion_time_s(t2, p2, (0.8, 0.0, 0.0), 0.05, np.full(t2.size, 0.4))
    assert value is None and reason is not None and "slower" in reason


def test_completion_bad_input() -> None:
    t, p = _line(0.4, 2.0, 3.0)
    with pytest.raises(InputError):
        completion_time_s(t, p[:, :2], (0.0, 0.0, 0.0), 0.05)
    with pytest.raises(InputError):
        completion_time_s(t, p, (0.0, 0.0, 0.0), 0.0)


def test_derived_target_is_the_link_at_the_recorded_completion() -> None:
    t, p = _line(0.4, 2.0, 3.0)
    tgt = derived_target(t, p, 1.5, "ee_link")
    assert tgt.xyz_m == pytest.approx((0.6, 0.0, 0.0))
    assert tgt.radius_m == 0.05 and tgt.link == "ee_link"
    # the link passes x = 0.6 m and stops at 0.8 m, outside the ball: not completed
    assert completion_time_s(t, p, tgt.xyz_m, tgt.radius_m)[0] is None


# ---- task kind and the [task] config table -----------------------------------------------------


@pytest.mark.parametrize(
    ("run_info", "config_kind", "kind"),
    [
        ({"scenario": "guidance"}, None, "guidance"),
        ({"scenario": "wall_slide"}, "collision", "guidance"),
        ({"scenario": "ee_hand"}, None, "collision"),
        ({"scenario": "platform_foot"}, "guidance", "collision"),
        ({"task": "guidance", "scenario": "ee_hand"}, None, "guidance"),
        ({"task": {"kind": "collision"}}, None, "collision"),
        ({"scenario": "my_lab_run"}, "guidance", "guidance"),
        (None, None, "unknown"),
    ],
)
def test_task_kind(run_info: Any, config_kind: str | None, kind: str) -> None:
    assert task_kind(run_info, config_kind)[0] == kind


def test_recorded_completion() -> None:
    assert recorded_completion_s({"summary": {"completed_s": 10.393}}) == 10.393
    assert recorded_completion_s({"summary": {"completed_s": None}}) is None
    assert recorded_completion_s({"summary": {"completed_s": float("nan")}}) is None
    assert recorded_completion_s({"summary": {"completed_s": True}}) is None
    assert recorded_completion_s("not a dict") is None


def test_task_config_table(tmp_path: Path) -> None:
    cfg = tmp_path / "c.toml"
    cfg.write_text('[task]\nkind = "guidance"\ntarget_xyz_m = [3, 0.1, 0.6]\ntarget_radius_m = 0.1\n')
    opts = load_config(cfg, AnalyzeOptions())
    assert opts.task == {"kind": "guidance", "target_xyz_m": [3.0, 0.1, 0.6], "target_radius_m": 0.1}
    assert opts.run_dict()["task"]["target_radius_m"] == 0.1
    for bad in ('kind = "walk"', "target_xyz_m = [1, 2]", "target_xyz_m = [1, 2, 3]\ntarget_radius_m = -1",
                "target_radius_m = 0.1", "speed = 1"):  # fmt: skip
        cfg.write_text(f"[task]\n{bad}\n")
        with pytest.raises(UsageError, match=r"\[task\]"):
            load_config(cfg, AnalyzeOptions())


# ---- peak Danger Index (hand-made table) -------------------------------------------------------


def test_peak_danger_index_skips_non_finite_and_names_pair_and_time() -> None:
    t0 = 1_000_000_000
    pairs = pd.DataFrame({
        "time_ns": [t0, t0, t0 + 2_000_000, t0 + 2_000_000, t0 + 4_000_000],
        "pair": ["a~hand", "b~chest", "a~hand", "b~chest", "a~hand"],
        "danger_index_j": [0.5, np.inf, 2.5, np.nan, 1.0],
    })  # fmt: skip
    out = peak_danger_index(pairs, t0)
    assert out == {"peak_danger_index": 2.5, "peak_danger_index_pair": "a~hand", "peak_danger_index_s": pytest.approx(0.002)}
    none = peak_danger_index(pairs.assign(danger_index_j=np.nan), t0)
    assert none["peak_danger_index"] is None and none["peak_danger_index_pair"] is None


# ---- the fixtures end to end (slow) --------------------------------------------------------------


def _analyze(path: Path, controllers: tuple[str, ...]) -> Any:
    from dsec_replay.analysis import analyze_recording

    if not path.exists():
        pytest.skip("fixtures missing: run `make fixtures`")
    return analyze_recording(path, AnalyzeOptions(controllers=controllers, sensitivity=False, rerun=False))


@pytest.fixture(scope="module")
def guidance() -> Any:
    return _analyze(GUIDANCE, ("bec", "dsec"))


@pytest.fixture(scope="module")
def collision() -> Any:
    return _analyze(COLLISION, ("dsec",))


@pytest.mark.slow
def test_guidance_sources_have_completion_and_controllable_force(guidance: Any) -> None:
    m = guidance.metrics
    assert m["task"]["kind"] == "guidance" and m["task"]["guiding_parts"] == ["right_hand"]
    assert m["task"]["target_link"] == "ee_link" and m["task"]["target_radius_m"] == 0.05
    rec = m["sources"]["recorded"]
    assert rec["completion_time_s"] == pytest.approx(m["run_info"]["summary"]["completed_s"])
    assert rec["completion_time_source"] == "run_info.summary.completed_s"
    for src in ("recorded", "bec", "dsec"):
        s = m["sources"][src]
        assert s["completion_time_s"] is not None and s["completion_time_source"], src
        assert s["controllable_force_n"] is not None and s["controllable_force_n"] > 0.0, src
        assert s["peak_operator_force_n"] is not None, src
    # the target is where the recorded end effector was at the recorded completion; on the
    # replays' criterion (tool in the ball, slow) the recorded tool arrived about 1 s before the
    # dummy did, and the self-replay (DSEC-Aware on a DSEC-Aware recording) arrives within 0.3 s
    link_done = m["task"]["recorded_link_completion_s"]
    assert 0.0 < rec["completion_time_s"] - link_done < 1.5
    assert m["sources"]["dsec"]["completion_time_s"] == pytest.approx(link_done, abs=0.3)
    # the handle hold is the operator's input, not a contact, in the recording as in the replays
    assert rec["peak_impact_force_n"] == 0.0 and m["sources"]["dsec"]["peak_impact_force_n"] == 0.0


@pytest.mark.slow
def test_guidance_replays_carry_the_operators_force(guidance: Any) -> None:
    # the replay pushes the arm with the recorded wrist force (world frame) as the operator's
    # input; the replayed wrist sensor measures it back through the replayed kinematics
    rec = guidance.metrics["sources"]["recorded"]["peak_operator_force_n"]
    assert rec > 20.0
    assert guidance.metrics["sources"]["dsec"]["peak_operator_force_n"] == pytest.approx(rec, rel=0.02)
    # another controller gets the operator's reaction on top, never more than the recorded peak
    assert 0.8 * rec <= guidance.metrics["sources"]["bec"]["peak_operator_force_n"] <= rec * 1.01
    # and over the run, not only at the peak: the self-replay's wrist force against the recorded
    # one on the recorded clock, up to the recorded tool's arrival (the replay stops there)
    t0 = guidance.metrics["input"]["start_ns"]
    end_s = guidance.metrics["task"]["recorded_link_completion_s"] - 0.3
    cols = ["wrench_fx_n", "wrench_fy_n", "wrench_fz_n"]
    g = {s: x for s, x in guidance.robot.groupby("source")}
    t_rec = (g["recorded"]["time_ns"].to_numpy() - t0) * 1e-9
    keep = t_rec < end_s
    f_rec = g["recorded"][cols].to_numpy()[keep]
    t_cf = (g["dsec"]["time_ns"].to_numpy() - t0) * 1e-9
    f_cf = np.stack([np.interp(t_rec[keep], t_cf, g["dsec"][c].to_numpy()) for c in cols], axis=1)
    rms_n = float(np.sqrt(np.mean(np.sum((f_cf - f_rec) ** 2, axis=1))))
    assert rms_n < 3.0, rms_n  # 7 % of the 45 N peak
    mean_rec, mean_cf = (float(np.mean(np.linalg.norm(f, axis=1))) for f in (f_rec, f_cf))
    assert mean_cf == pytest.approx(mean_rec, rel=0.1)


@pytest.mark.slow
def test_collision_run_says_why_there_is_no_completion_or_controllable_force(collision: Any) -> None:
    m = collision.metrics
    assert m["task"]["kind"] == "collision" and "target_xyz_m" not in m["task"]
    for src in ("recorded", "dsec"):
        s = m["sources"][src]
        assert s["completion_time_s"] is None and "collision task" in s["completion_time_note"]
        assert s["controllable_force_n"] is None and s["controllable_force_note"].startswith("not a guidance task")
        assert s["peak_operator_force_n"] is None


@pytest.mark.slow
@pytest.mark.parametrize("which", ["guidance", "collision"])
def test_peak_danger_index_is_the_max_of_the_pairs_table(which: str, request: pytest.FixtureRequest, tmp_path: Path) -> None:
    analysis = request.getfixturevalue(which)
    path = tmp_path / "pairs.parquet"
    analysis.pairs.to_parquet(path, index=False)
    pairs = pd.read_parquet(path)
    t0 = analysis.metrics["input"]["start_ns"]
    for src, block in analysis.metrics["sources"].items():
        rows = pairs[pairs["source"] == src]
        di = rows["danger_index_j"].to_numpy(dtype=float)
        k = int(np.nanargmax(np.where(np.isfinite(di), di, np.nan)))
        assert block["peak_danger_index"] == pytest.approx(float(di[k])), src
        assert block["peak_danger_index_pair"] == rows["pair"].iloc[k], src
        assert block["peak_danger_index_s"] == pytest.approx((int(rows["time_ns"].iloc[k]) - t0) * 1e-9), src
        assert math.isfinite(block["peak_danger_index"])

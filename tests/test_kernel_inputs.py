"""The compiled inputs of a replay (dsec_replay/sim/kernel_inputs.py) against their reference, the
Python callbacks of ``sim_inputs`` (the operator's clock and reaction, the recorded lookups, the
completion): the same numbers bit for bit, per call on random states and over whole replays."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from dsec_replay.io.profile import load_profile
from dsec_replay.io.readers import open_recording
from dsec_replay.io.runtable_build import build_run_table
from dsec_replay.metrics.completion import DONE_SPEED_MPS, Target
from dsec_replay.model.collision import default_primitives
from dsec_replay.model.robot import RobotModel
from dsec_replay.physics.body_model import load_body_model
from dsec_replay.sim import counterfactual as cf
from dsec_replay.sim import kernel_inputs as ki
from dsec_replay.sim.replay_time import ProgressClock
from dsec_replay.sim.spec import SimState

FIXTURES = Path(__file__).resolve().parents[1] / "fixtures"
NO_BODIES = np.zeros((0, 3))


def _recorded(synchronize: bool, yaw: bool, seed: int = 0) -> cf.RecordedInputs:
    """Recorded inputs of a made-up run: a tool moving along a noisy line, a push, a base command."""
    rng = np.random.default_rng(seed)
    n = 400
    t = np.cumsum(rng.uniform(0.5e-3, 3e-3, n))
    t -= t[0]
    ee = np.stack([0.3 * t + 0.01 * rng.standard_normal(n), 0.1 * t, 0.8 + 0.002 * rng.standard_normal(n)], axis=1)
    v_rec = np.gradient(ee, t, axis=0)
    intent = rng.normal(0.0, 8.0, (n, 3))
    cmd = rng.normal(0.0, 0.2, (n, 3))
    goal = ee + rng.normal(0.0, 0.01, (n, 3))
    return cf.RecordedInputs(
        t=t, t_list=t.tolist(), goal=goal, cmd=cmd, intent=intent,
        f_max=float(np.max(np.linalg.norm(intent, axis=1))) * 0.7,  # some pushes are clipped
        v_rec=v_rec, ee=ee, clock=ProgressClock(t, ee) if synchronize else None, yaw_idx=2 if yaw else None,
        bodies=[], duration_s=float(t[-1]) + 1.0, stop_after_contact_s=None,
        coords0=np.zeros(9), velocities0=np.zeros(9),
    )  # fmt: skip


@pytest.mark.parametrize(("synchronize", "yaw"), [(True, True), (True, False), (False, True), (False, False)])
def test_compiled_inputs_are_the_callbacks_bit_for_bit(synchronize: bool, yaw: bool) -> None:
    """Step by step over a replay's times (with repeated instants and steps past the recording's
    end), on states that wander off the recorded path: force, base command and goal equal."""
    rec = _recorded(synchronize, yaw)
    inp = cf.sim_inputs(rec)
    assert inp.tables is not None
    state = np.zeros(ki.C_N)
    out = np.zeros(ki.O_N)
    rng = np.random.default_rng(1)
    # the control grid, the recorded instants themselves (ties of the lookups) and past the end
    times = np.sort(np.concatenate([np.arange(0.0, rec.duration_s, 1e-3), rec.t, [rec.duration_s] * 2]))
    clipped = 0
    for step, tt in enumerate(times.tolist()):
        if step % 97 == 0:
            tt = times[max(step - 1, 0)]  # the same instant again: the clock does not advance
        q = rng.normal(0.0, 1.0, 9)
        ee_p = rec.ee[min(step // 2, len(rec.ee) - 1)] + rng.normal(0.0, 0.02, 3)
        ee_v = rng.normal(0.0, 0.3, 3)
        sim_state = SimState(tt, q.copy(), np.zeros(9), ee_p.copy(), ee_v.copy(), {}, {})
        f_ref = inp.intent_force(tt, sim_state)
        goal_ref = inp.ee_goal_base(tt)
        cmd_ref = inp.base_cmd(tt, sim_state)
        t_ = inp.tables
        assert not ki.evaluate(t_.t_s, t_.series, t_.progress_m, t_.params, t_.flags, state, tt, q, ee_p, ee_v,
                               NO_BODIES, NO_BODIES, out)  # fmt: skip
        np.testing.assert_array_equal(out[ki.O_FORCE : ki.O_FORCE + 3], f_ref)
        np.testing.assert_array_equal(out[ki.O_CMD : ki.O_CMD + 3], cmd_ref)
        np.testing.assert_array_equal(out[ki.O_GOAL : ki.O_GOAL + 3], goal_ref)
        clipped += bool(np.isclose(np.linalg.norm(f_ref), rec.f_max))
    if synchronize:
        assert clipped > 0  # the force limit was exercised
        assert state[ki.C_TAU] > 0.0


def test_compiled_completion_is_the_callback() -> None:
    """The completion test (speed below the completion speed, inside the ball) on states around
    the ball's edge and the speed threshold."""
    rec = _recorded(True, False)
    model = RobotModel.default()
    center = rec.ee[-1]
    target = Target((float(center[0]), float(center[1]), float(center[2])), 0.05, None, "test")
    inp = cf._inputs(rec, model, target, "ee_link")
    assert inp.tables is not None and inp.tables.flags[ki.G_DONE] == ki.DONE_EE_BALL and inp.done is not None
    rng = np.random.default_rng(2)
    state, out = np.zeros(ki.C_N), np.zeros(ki.O_N)
    seen = set()
    for k in range(3000):
        direction = rng.normal(size=3)
        ee_p = center + direction / np.linalg.norm(direction) * rng.uniform(0.04, 0.06)
        ee_v = rng.normal(size=3)
        ee_v *= rng.uniform(0.5, 1.5) * DONE_SPEED_MPS / np.linalg.norm(ee_v)
        q = np.zeros(9)
        t_ = inp.tables
        got = ki.evaluate(t_.t_s, t_.series, t_.progress_m, t_.params, t_.flags, state, k * 1e-3, q, ee_p, ee_v, NO_BODIES,
                          NO_BODIES, out)  # fmt: skip
        ref = inp.done(k * 1e-3, SimState(k * 1e-3, q, q, ee_p.copy(), ee_v.copy(), {}, {}))
        assert got == ref
        seen.add(ref)
    assert seen == {True, False}


def test_a_target_on_another_link_keeps_the_callback() -> None:
    """A completion on a link other than the tool is not in the tables (the callback computes it)."""
    rec = _recorded(True, False)
    target = Target((0.0, 0.0, 0.0), 0.05, "arm_link_3", "test")
    inp = cf._inputs(rec, RobotModel.default(), target, "ee_link")
    assert inp.tables is not None and inp.tables.flags[ki.G_DONE] == ki.DONE_NONE and inp.done is not None


@pytest.mark.parametrize("name", ["guidance_dsec_t000.mcap", "ee_hand_dsec_t000.bag"])
def test_replays_on_tables_are_the_replays_on_callbacks(name: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """Whole replays (each controller, synchronized guidance with its completion, and a collision)
    give the same frames and contacts whether the inputs are evaluated compiled or by the callbacks."""
    path = FIXTURES / name
    if not path.exists():
        pytest.skip(f"{path.name} missing: regenerate the fixtures with `make fixtures`")
    rt = build_run_table(open_recording(path), load_profile("ridgeback-6dof"))
    model, body, prims = RobotModel.default(), load_body_model(), default_primitives()
    guidance = name.startswith("guidance")
    target = None
    if guidance:
        end = cf.recorded_inputs(rt, model, body, prims).ee[-1]  # type: ignore[arg-type]  # the recorded tool's end
        target = Target((float(end[0]), float(end[1]), float(end[2])), 0.05, None, "test")
    kwargs = {"target": target, "synchronize": guidance, "sustained": guidance}
    compiled = cf.replay(rt, model, prims, body, ["fi", "bec", "dsec"], **kwargs)  # type: ignore[arg-type]
    original = cf._inputs
    monkeypatch.setattr(cf, "_inputs", lambda *a: dataclasses.replace(original(*a), tables=None))
    reference = cf.replay(rt, model, prims, body, ["fi", "bec", "dsec"], **kwargs)  # type: ignore[arg-type]
    for a, b in zip(compiled, reference, strict=True):
        pd.testing.assert_frame_equal(a.frame, b.frame, check_exact=True)
        pd.testing.assert_frame_equal(a.result.contacts, b.result.contacts, check_exact=True)
        assert a.result.completed_s == b.result.completed_s
    if guidance:
        assert any(c.result.completed_s is not None for c in compiled)

"""The scripted scenarios' inputs in the compiled simulator's form (dsec_replay/sim/scenarios.py,
dsec_replay/sim/kernel_inputs.py) against their reference, the Python callbacks: the guidance
operator's tables per call on random states, the samplers of time alone per time, and whole runs of
every scenario family through the compiled loop against the Python loop calling the callbacks, bit
for bit."""

from __future__ import annotations

import dataclasses

import numpy as np
import pandas as pd
import pytest

from dsec_replay.errors import PhysicsError, UsageError
from dsec_replay.model.collision import default_primitives
from dsec_replay.model.robot import RobotModel
from dsec_replay.physics.body_model import load_body_model
from dsec_replay.physics.params import LawParams
from dsec_replay.sim import compiled
from dsec_replay.sim import kernel_inputs as ki
from dsec_replay.sim.engine import SimConfig, SimInputs, Simulator
from dsec_replay.sim.runner import region_table
from dsec_replay.sim.scenarios import (
    AppearingPath,
    StaticPath,
    _body,
    _Draw,
    build_inputs,
    load_scenarios,
)
from dsec_replay.sim.spec import SimState, TimeFunction
from tests.test_kernel_loop import _counted


def _guidance(trial: int = 0) -> SimInputs:
    return build_inputs("guidance", RobotModel.default(), load_body_model(), trial=trial).inputs


def test_guidance_operator_tables_are_the_callbacks_bit_for_bit() -> None:
    """On states around the operator's regimes (far from the target, slowing down, past it; the
    force clipped or not; the base turned) and around the completion's edges: force, base
    command, goal and completion equal the callbacks'."""
    inp = _guidance()
    names = [b.name for b in inp.bodies]
    tables = compiled.run_tables(inp, names, 10, 1e-3)  # the pushed body resolved by its name
    assert tables is not None and inp.done is not None and tables.pushed_body == "dummy"
    assert tables.flags[ki.G_MODE] == ki.MODE_SPEED_TRACKING and tables.flags[ki.G_DONE] == ki.DONE_BODY_AT_TARGET
    assert tables.flags[ki.G_BODY] == names.index("dummy")
    dummy = names.index("dummy")
    target_x = float(tables.params[ki.P_TARGET_X])
    tol = float(tables.params[ki.P_DONE_RADIUS])
    rng = np.random.default_rng(3)
    out, clock = np.zeros(ki.O_N), np.zeros(ki.C_N)
    seen_done, seen_clip, seen_slow = set(), 0, 0
    for k in range(4000):
        q = rng.normal(0.0, 1.0, 9)
        ee_p, ee_v = rng.normal(0.0, 1.0, 3), rng.normal(0.0, 0.4, 3)
        body_pos = rng.normal(0.0, 1.0, (len(names), 3))
        body_vel = rng.normal(0.0, 0.03, (len(names), 3))
        body_pos[dummy, 0] = target_x + rng.uniform(-1.0, 0.2) if k % 2 else target_x + rng.uniform(-2 * tol, 2 * tol)
        state = SimState(k * 1e-3, q.copy(), np.zeros(9), ee_p.copy(), ee_v.copy(),
                         {n: body_pos[i].copy() for i, n in enumerate(names)},
                         {n: body_vel[i].copy() for i, n in enumerate(names)})  # fmt: skip
        done = ki.evaluate(tables.t_s, tables.series, tables.progress_m, tables.params, tables.flags, clock, k * 1e-3,
                           q, ee_p, ee_v, body_pos, body_vel, out)  # fmt: skip
        f_ref = inp.intent_force(k * 1e-3, state)
        np.testing.assert_array_equal(out[ki.O_FORCE : ki.O_FORCE + 3], f_ref)
        np.testing.assert_array_equal(out[ki.O_CMD : ki.O_CMD + 3], inp.base_cmd(k * 1e-3, state))
        np.testing.assert_array_equal(out[ki.O_GOAL : ki.O_GOAL + 3], inp.ee_goal_base(k * 1e-3))
        ref_done = inp.done(k * 1e-3, state)
        assert done == ref_done
        seen_done.add(ref_done)
        seen_clip += bool(abs(f_ref[0]) == tables.params[ki.P_F_MAX])
        seen_slow += bool(0.0 < target_x - body_pos[dummy, 0] < tables.params[ki.P_SLOW_M])
    assert seen_done == {True, False} and seen_clip > 0 and seen_slow > 0  # every branch exercised


def test_paths_and_inputs_of_time_sample_as_they_are_called() -> None:
    """The vectorized samplers (the control grid, and times before, inside and after an
    appearance) give the per-time calls' numbers exactly."""
    times = np.arange(3001) * 1e-3
    times_odd = np.concatenate([times, [0.4, 0.4 + 1e-12, 0.65, 0.65 - 1e-12, 5.0]])
    paths = [StaticPath(np.array([0.7, -0.2, 0.9])),
             AppearingPath(np.array([0.7, -0.2, 0.9]), 0.4, np.array([0.0, 0.5, -0.1]), 0.25)]  # fmt: skip
    for path in paths:
        for ts in (times, times_odd):
            pos, vel = path.sample(ts)
            for k, t in enumerate(ts.tolist()):
                p_ref, v_ref = path(t)
                np.testing.assert_array_equal(pos[k], p_ref)
                np.testing.assert_array_equal(vel[k], v_ref)
    model, body = RobotModel.default(), load_body_model()
    for scenario in ("ee_hand", "platform_foot", "wall_slide"):
        inp = build_inputs(scenario, model, body).inputs
        for fn in (inp.ee_goal_base, inp.base_cmd, inp.intent_force):
            assert isinstance(fn, TimeFunction)
            sampled = fn.sample(times_odd)
            plain = TimeFunction(fn.fn).sample(times_odd)  # the per-time fallback
            np.testing.assert_array_equal(sampled, plain)
            for k, t in enumerate(times_odd.tolist()):
                np.testing.assert_array_equal(sampled[k], fn(t))


def test_plain_paths_and_replaced_callbacks_keep_the_python_loop(monkeypatch: pytest.MonkeyPatch) -> None:
    """A run whose paths cannot be sampled, or whose callbacks were replaced after its tables were
    made, runs its callbacks in the Python loop (the tables would not be its inputs any more)."""
    calls = _counted(monkeypatch)
    inp = dataclasses.replace(_guidance(trial=1), duration_s=0.3)
    sim = _simulator("dsec")
    plain = [dataclasses.replace(b, path=lambda t, p=b.path: p(t)) for b in inp.bodies]
    assert compiled.path_grid([b.path for b in plain], 10, 1e-3) is None
    sim.run(dataclasses.replace(inp, bodies=plain))
    assert calls == []

    def stronger(t: float, state: SimState) -> np.ndarray:
        return 2.0 * inp.intent_force(t, state)

    replaced = dataclasses.replace(inp, intent_force=stronger)
    got = sim.run(replaced)
    assert calls == []  # the tables mirror the old callbacks: not used
    reference = sim.run(dataclasses.replace(replaced.as_callbacks(), intent_force=stronger))
    pd.testing.assert_frame_equal(got.frame, reference.frame, check_exact=True)
    assert not got.frame["intent_fx_n"].equals(sim.run(inp).frame["intent_fx_n"])


def test_the_pushed_body_is_found_by_name() -> None:
    """The operator's tables name the dummy: the bodies in another order give the same run; a run
    without it is refused in one line."""
    inp = dataclasses.replace(_guidance(trial=1), duration_s=0.5)
    sim = _simulator("dsec")
    reordered = sim.run(dataclasses.replace(inp, bodies=list(reversed(inp.bodies))))
    reference = sim.run(dataclasses.replace(inp, bodies=list(reversed(inp.bodies))).as_callbacks())
    pd.testing.assert_frame_equal(reordered.frame, reference.frame, check_exact=True)
    others = [b for b in inp.bodies if b.name != "dummy"]
    with pytest.raises(PhysicsError, match="pushes body 'dummy'"):
        sim.run(dataclasses.replace(inp, bodies=others))


def test_a_base_without_yaw_takes_the_force_as_it_is() -> None:
    """yaw index -1 (a model without base_yaw): the base command is the force over the admittance."""
    tables = ki.speed_tracking_tables(np.zeros(3), body="d", target_x_m=2.0, v_pref_mps=0.5, slow_m=0.6, f_max_n=40.0,
                                      gain_nspm=120.0, admittance_nspm=60.0, yaw_idx=-1, tolerance_m=0.05,
                                      done_speed_mps=0.05)  # fmt: skip
    flags = tables.flags.copy()
    flags[ki.G_BODY] = 0
    out = np.zeros(ki.O_N)
    q = np.full(9, 0.7)  # q[-1] = 0.7 must not be read as a yaw
    ki.evaluate(tables.t_s, tables.series, tables.progress_m, tables.params, flags, np.zeros(ki.C_N), 0.0, q,
                np.zeros(3), np.array([0.1, 0.0, 0.0]), np.zeros((1, 3)), np.zeros((1, 3)), out)  # fmt: skip
    f = min(max(120.0 * (0.5 - 0.1), -40.0), 40.0)
    np.testing.assert_array_equal(out[ki.O_CMD : ki.O_CMD + 3], [f / 60.0, 0.0, 0.0])


def test_inputs_of_time_of_the_wrong_shape_are_refused() -> None:
    """A vectorized input that returns (3, n) instead of (n, 3) is an error, not scrambled rows."""
    fn = TimeFunction(lambda t: np.array([t, 0.0, 0.0]), lambda ts: np.stack([ts, 0 * ts, 0 * ts]))
    with pytest.raises(PhysicsError, match="shape"):
        fn.sample(np.arange(10) * 1e-3)


def test_an_appearance_takes_time() -> None:
    spec = {"name": "hand", "radius_m": 0.04, "appear_s": 0.5, "appear_from_m": [0.0, 0.0, 0.3], "appear_duration_s": 0.0}
    with pytest.raises(UsageError, match="appear_duration_s"):
        _body(spec, _Draw(0, 0), load_body_model())


def _simulator(controller: str) -> Simulator:
    model, body = RobotModel.default(), load_body_model()
    table = region_table(body, LawParams(), model.total_mass_kg)
    return Simulator(model, default_primitives(), SimConfig(controller=controller), table)  # type: ignore[arg-type]


@pytest.mark.parametrize("scenario", list(load_scenarios()))
def test_scenarios_run_the_compiled_loop_as_the_callbacks(scenario: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """Each scenario family and controller (runs capped at 1.2 s) takes the compiled loop and
    gives the frames and contacts of the Python loop calling the callbacks, exactly."""
    calls = _counted(monkeypatch)
    inp = build_inputs(scenario, RobotModel.default(), load_body_model(), trial=1).inputs
    inp = dataclasses.replace(inp, duration_s=min(inp.duration_s, 1.2))
    for controller in ("fi", "bec", "dsec"):
        sim = _simulator(controller)
        n = len(calls)
        fused = sim.run(inp)
        assert len(calls) == n + 1
        reference = sim.run(inp.as_callbacks())
        assert len(calls) == n + 1  # the callbacks took the Python loop
        pd.testing.assert_frame_equal(fused.frame, reference.frame, check_exact=True)
        pd.testing.assert_frame_equal(fused.contacts, reference.contacts, check_exact=True)


def test_guidance_completes_in_the_compiled_loop_as_with_the_callbacks() -> None:
    """A whole guidance run (the dummy pushed to its target, the completion from the tables, the
    settling after it) ends at the callbacks' completion, with the same frame."""
    inp = _guidance(trial=2)
    sim = _simulator("dsec")
    fused = sim.run(inp)
    reference = sim.run(inp.as_callbacks())
    assert fused.completed_s is not None and fused.completed_s == reference.completed_s
    pd.testing.assert_frame_equal(fused.frame, reference.frame, check_exact=True)
    assert fused.frame.index[-1] * 1e-9 == pytest.approx(fused.completed_s + inp.settle_s, abs=1.5e-3)

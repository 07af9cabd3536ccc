"""A replay's recorded inputs evaluated in compiled code, once per control step.

A counterfactual replay reads its inputs from the recording: the impedance goal, the base
command and the operator's intent force, on the recording's time grid, and (synchronized
guidance replays) through the operator's clock (:class:`~dsec_replay.sim.replay_time.ProgressClock`)
and reaction (:func:`dsec_replay.sim.counterfactual.sim_inputs`). Those are Python callbacks of
:class:`~dsec_replay.sim.spec.SimInputs`, the reference the plain-Python engine calls; called
from the compiled simulator's loop they and the state they read were ~45 % of a guidance
replay's time (docs/performance.md, "Stop 13"). :class:`InputTables` is the same inputs as
tables and :func:`evaluate` computes them from the tables: the same IEEE operations in the same
order as the callbacks (the lookups are ``bisect``'s), so a replay's numbers are the callbacks'
bit for bit (tests/test_kernel_inputs.py). The task's completion (the end-effector inside the
target ball and slower than the completion speed) is evaluated here too.

The simulator's scripted scenarios (:mod:`dsec_replay.sim.scenarios`) use the same tables: inputs
of time alone (a collision's base command) sampled on the control grid (:func:`open_loop_tables`),
and the guidance scenario's scripted operator, who reacts to the pushed body and the tool
(:func:`speed_tracking_tables`, ``MODE_SPEED_TRACKING``), with its completion (the body at its
target). Their callbacks stay the reference, bit for bit (tests/test_scenario_tables.py).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from numba import njit
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

# columns of InputTables.series
S_GOAL, S_CMD, S_INTENT, S_V_REC, S_EE, S_N = 0, 3, 6, 9, 12, 15
# InputTables.params
P_ORIGIN, P_AXIS, P_F_MAX, P_GAIN, P_PATH_S, P_ADMITTANCE, P_CLOCK_GAIN, P_MAX_RATE, P_LEAD = 0, 3, 6, 7, 8, 9, 10, 11, 12
# (P_DONE_RADIUS: the ball's radius (m) for DONE_EE_BALL, the tolerance on x (m) for DONE_BODY_AT_TARGET)
P_DONE_CENTER, P_DONE_RADIUS, P_DONE_SPEED, P_TARGET_X, P_V_PREF, P_SLOW_M, P_N = 13, 16, 17, 18, 19, 20, 21
# InputTables.flags: the operator (G_MODE), the base's yaw coordinate (-1: none), the completion
# test (G_DONE) and the body the speed-tracking operator pushes (G_BODY)
G_MODE, G_YAW_IDX, G_DONE, G_BODY, G_N = 0, 1, 2, 3, 4
# G_MODE: recorded inputs replayed open loop, a synchronized recorded operator, a scripted operator
# pushing a body to a target at a preferred speed (the ``guidance`` scenario)
MODE_OPEN, MODE_SYNCHRONIZED, MODE_SPEED_TRACKING = 0, 1, 2
# G_DONE: none, the end-effector in a ball and slow, the pushed body at its target (on x) and slow
DONE_NONE, DONE_EE_BALL, DONE_BODY_AT_TARGET = 0, 1, 2
# the state array evaluate() advances (one per run): the clock's tau (s) and last update time (s)
C_TAU, C_LAST_T, C_N = 0, 1, 2
# the output array: intent force (N, world), base command (base frame), goal (m, base frame)
O_FORCE, O_CMD, O_GOAL, O_N = 0, 3, 6, 9


@dataclass(frozen=True)
class InputTables:
    """The inputs of one run as tables (read-only; each run keeps its own clock state).

    ``t_s`` (N,): the input's times (s: a recording's from its first row, or the control grid);
    ``series`` (N, 15): goal (m, base frame), base command, intent force (N, world), and for a
    synchronized operator the recorded tool's velocity (m/s) and position (m); ``progress_m``
    (N,): the recorded tool's progress (synchronized; else empty); ``params``/``flags``: the
    constants (see the ``P_*`` / ``G_*`` indices), the completion test's among them.

    ``mirrors``: the callbacks these tables stand for (goal, base command, intent force,
    completion; empty: not recorded). A run whose callbacks are not these very objects (replaced
    with ``dataclasses.replace``) does not use the tables: its callbacks run
    (:func:`dsec_replay.sim.compiled.run_tables`). ``pushed_body``: the name of the body the
    speed-tracking operator pushes (its index in ``flags`` is resolved against the run's bodies)."""

    t_s: FloatArray
    series: FloatArray
    progress_m: FloatArray
    params: FloatArray
    flags: NDArray[np.int64]
    mirrors: tuple[object, ...] = ()
    pushed_body: str | None = None

    def with_done(self, center_m: FloatArray, radius_m: float, speed_mps: float, done: object) -> InputTables:
        """These tables with the completion test of the end-effector (ball and speed), which the
        callback ``done`` computes too."""
        params = self.params.copy()
        params[P_DONE_CENTER : P_DONE_CENTER + 3] = center_m
        params[P_DONE_RADIUS], params[P_DONE_SPEED] = radius_m, speed_mps
        flags = self.flags.copy()
        flags[G_DONE] = DONE_EE_BALL
        mirrors = (*self.mirrors[:3], done) if self.mirrors else ()
        return replace(self, params=params, flags=flags, mirrors=mirrors)

    def mirrored_by(self, goal: object, cmd: object, intent: object, done: object) -> bool:
        """Whether these tables stand for these callbacks (always, when the tables do not say)."""
        if not self.mirrors:
            return True
        ref_goal, ref_cmd, ref_intent, ref_done = self.mirrors
        has_done = self.flags[G_DONE] != DONE_NONE
        return (goal is ref_goal and cmd is ref_cmd and intent is ref_intent
                and (done is ref_done or (not has_done and ref_done is None)))  # fmt: skip


def input_tables(
    t_s: FloatArray, goal: FloatArray, cmd: FloatArray, intent: FloatArray, *, yaw_idx: int | None,
    clock: tuple[FloatArray, FloatArray, FloatArray, float, float, float] | None = None,
    operator: tuple[FloatArray, FloatArray, float, float, float, float] | None = None,
) -> InputTables:  # fmt: skip
    """Tables of a replay's inputs: ``clock`` = (progress, origin, axis, gain per s, max rate,
    lead m) and ``operator`` = (recorded tool velocity, position, f_max N, gain N s/m, path s,
    admittance N s/m) for a synchronized replay, both None for an open-loop one."""
    n = len(t_s)
    series = np.zeros((n, S_N))
    series[:, S_GOAL : S_GOAL + 3] = goal
    series[:, S_CMD : S_CMD + 3] = cmd
    series[:, S_INTENT : S_INTENT + 3] = intent
    params = np.zeros(P_N)
    flags = np.zeros(G_N, dtype=np.int64)
    flags[G_YAW_IDX] = -1 if yaw_idx is None else yaw_idx
    progress = np.zeros(0)
    if clock is not None and operator is not None:
        progress, origin, axis, gain_per_s, max_rate, lead = clock
        v_rec, ee, f_max, gain, path_s, admittance = operator
        series[:, S_V_REC : S_V_REC + 3] = v_rec
        series[:, S_EE : S_EE + 3] = ee
        params[P_ORIGIN : P_ORIGIN + 3], params[P_AXIS : P_AXIS + 3] = origin, axis
        params[[P_F_MAX, P_GAIN, P_PATH_S, P_ADMITTANCE]] = f_max, gain, path_s, admittance
        params[[P_CLOCK_GAIN, P_MAX_RATE, P_LEAD]] = gain_per_s, max_rate, lead
        flags[G_MODE] = MODE_SYNCHRONIZED
    return InputTables(np.ascontiguousarray(t_s, dtype=float), series, np.ascontiguousarray(progress, dtype=float),
                       params, flags)  # fmt: skip


def speed_tracking_tables(
    goal: FloatArray, *, body: str, target_x_m: float, v_pref_mps: float, slow_m: float, f_max_n: float,
    gain_nspm: float, admittance_nspm: float, yaw_idx: int, tolerance_m: float, done_speed_mps: float,
    mirrors: tuple[object, ...] = (),
) -> InputTables:  # fmt: skip
    """Tables of a scripted operator who pushes the body named ``body`` (by the tool, on world x)
    towards ``target_x_m``: the speed wanted is ``v_pref_mps``, slowing down linearly over the
    last ``slow_m``; the force tracks it with ``gain_nspm`` within ``f_max_n``; the base follows
    the force through ``admittance_nspm`` (its yaw the coordinate ``yaw_idx``, -1: a base without
    yaw, the force taken as it is); the task is complete when the body is within ``tolerance_m``
    of the target (on x) and slower than ``done_speed_mps``. The impedance goal ``goal`` (m, base
    frame) is constant; ``mirrors``: the callbacks computing the same (:class:`InputTables`)."""
    series = np.zeros((1, S_N))
    series[0, S_GOAL : S_GOAL + 3] = goal
    params = np.zeros(P_N)
    params[[P_TARGET_X, P_V_PREF, P_SLOW_M, P_F_MAX, P_GAIN, P_ADMITTANCE]] = (
        target_x_m, v_pref_mps, slow_m, f_max_n, gain_nspm, admittance_nspm)  # fmt: skip
    params[P_DONE_RADIUS], params[P_DONE_SPEED] = tolerance_m, done_speed_mps
    flags = np.zeros(G_N, dtype=np.int64)
    flags[[G_MODE, G_YAW_IDX, G_DONE, G_BODY]] = MODE_SPEED_TRACKING, yaw_idx, DONE_BODY_AT_TARGET, -1
    return InputTables(np.zeros(1), series, np.zeros(0), params, flags, mirrors, body)


def open_loop_tables(t_s: FloatArray, goal: FloatArray, cmd: FloatArray, intent: FloatArray) -> InputTables:
    """Tables of inputs that depend on time alone, sampled at ``t_s`` (the control steps' times:
    each step reads its own row)."""
    return input_tables(t_s, goal, cmd, intent, yaw_idx=None)


@njit(cache=True)
def _bisect_right(a: np.ndarray, x: float) -> int:
    """``bisect.bisect_right(a, x)``: the number of elements <= x (a sorted)."""
    lo, hi = 0, a.shape[0]
    while lo < hi:
        mid = (lo + hi) // 2
        if x < a[mid]:
            hi = mid
        else:
            lo = mid + 1
    return lo


@njit(cache=True)
def _bisect_left(a: np.ndarray, x: float) -> int:
    """``bisect.bisect_left(a, x)``: the number of elements < x (a sorted)."""
    lo, hi = 0, a.shape[0]
    while lo < hi:
        mid = (lo + hi) // 2
        if a[mid] < x:
            lo = mid + 1
        else:
            hi = mid
    return lo


@njit(cache=True)
def _row(t_s: np.ndarray, tt: float) -> int:
    """The recorded row at time ``tt``: the last sample at or before it (clipped to the table)."""
    return min(max(_bisect_right(t_s, tt) - 1, 0), t_s.shape[0] - 1)


@njit(cache=True)
def evaluate(
    t_s: np.ndarray, series: np.ndarray, progress: np.ndarray, params: np.ndarray, flags: np.ndarray,
    state: np.ndarray, t: float, q: np.ndarray, ee_p: np.ndarray, ee_v: np.ndarray, body_pos: np.ndarray,
    body_vel: np.ndarray, out: np.ndarray,
) -> bool:  # fmt: skip
    """The inputs at replay time ``t`` (s) for the replayed tool at ``ee_p`` (m) moving at
    ``ee_v`` (m/s) with coordinates ``q`` and the bodies at ``body_pos`` (m) moving at
    ``body_vel`` (m/s, (n_bodies, 3)), into ``out``; advances the clock in ``state``; returns
    whether the task is complete (always False without a completion test)."""
    mode = flags[G_MODE]
    if mode == MODE_OPEN:
        i = _row(t_s, t)
        for k in range(3):
            out[O_FORCE + k] = series[i, S_INTENT + k]
            out[O_CMD + k] = series[i, S_CMD + k]
            out[O_GOAL + k] = series[i, S_GOAL + k]
    elif mode == MODE_SPEED_TRACKING:
        # the scripted operator (sim.scenarios' guidance callbacks, the same operations): the
        # speed wanted from the pushed body's distance to the target, a force on x tracking it
        # with the tool's speed, the base's admittance to that force in the base frame
        remaining = params[P_TARGET_X] - body_pos[flags[G_BODY], 0]
        v_pref = params[P_V_PREF]
        wanted = max(0.0, min(v_pref, v_pref * remaining / params[P_SLOW_M]))
        f_max = params[P_F_MAX]
        f = min(max(params[P_GAIN] * (wanted - ee_v[0]), -f_max), f_max)
        out[O_FORCE], out[O_FORCE + 1], out[O_FORCE + 2] = f, 0.0, 0.0
        yaw = q[flags[G_YAW_IDX]] if flags[G_YAW_IDX] >= 0 else 0.0
        adm = params[P_ADMITTANCE]
        out[O_CMD] = (math.cos(yaw) * f + math.sin(yaw) * 0.0) / adm
        out[O_CMD + 1] = (-math.sin(yaw) * f + math.cos(yaw) * 0.0) / adm
        out[O_CMD + 2] = 0.0
        for k in range(3):
            out[O_GOAL + k] = series[0, S_GOAL + k]
    else:
        # the operator's clock (ProgressClock.update / target_s)
        dt = t - state[C_LAST_T]
        if dt > 0.0:
            s = ((ee_p[0] - params[P_ORIGIN]) * params[P_AXIS] + (ee_p[1] - params[P_ORIGIN + 1]) * params[P_AXIS + 1]
                 + (ee_p[2] - params[P_ORIGIN + 2]) * params[P_AXIS + 2] + params[P_LEAD])  # fmt: skip
            j = _bisect_left(progress, s)
            target = t_s[min(j, t_s.shape[0] - 1)]
            rate = min(max(1.0 + params[P_CLOCK_GAIN] * (target - state[C_TAU]), 0.0), params[P_MAX_RATE])
            state[C_TAU] = min(state[C_TAU] + rate * dt, t_s[t_s.shape[0] - 1])
            state[C_LAST_T] = t
        tau = state[C_TAU]
        i = _row(t_s, tau)
        # the operator's reaction (sim_inputs' _operator): f = f_rec + G (dv + dx / T) on x and y
        gain, path_s = params[P_GAIN], params[P_PATH_S]
        f0, f1, f2 = series[i, S_INTENT], series[i, S_INTENT + 1], series[i, S_INTENT + 2]
        fx = f0 + gain * ((series[i, S_V_REC] - ee_v[0]) + (series[i, S_EE] - ee_p[0]) / path_s)
        fy = f1 + gain * ((series[i, S_V_REC + 1] - ee_v[1]) + (series[i, S_EE + 1] - ee_p[1]) / path_s)
        fz = f2
        norm = math.sqrt(fx * fx + fy * fy + fz * fz)
        f_max = params[P_F_MAX]
        if norm > f_max and f_max > 0.0:
            scale = f_max / norm
            fx, fy, fz = fx * scale, fy * scale, fz * scale
        out[O_FORCE], out[O_FORCE + 1], out[O_FORCE + 2] = fx, fy, fz
        c0, c1, c2 = series[i, S_CMD], series[i, S_CMD + 1], series[i, S_CMD + 2]
        yaw_idx = flags[G_YAW_IDX]
        if yaw_idx < 0:
            out[O_CMD], out[O_CMD + 1], out[O_CMD + 2] = c0, c1, c2
        else:
            dfx, dfy = fx - f0, fy - f1
            yaw = q[yaw_idx]
            c, s_ = math.cos(yaw), math.sin(yaw)
            adm = params[P_ADMITTANCE]
            out[O_CMD] = c0 + (c * dfx + s_ * dfy) / adm
            out[O_CMD + 1] = c1 + (-s_ * dfx + c * dfy) / adm
            out[O_CMD + 2] = c2
        g = _row(t_s, tau)
        for k in range(3):
            out[O_GOAL + k] = series[g, S_GOAL + k]
    done = flags[G_DONE]
    if done == DONE_NONE:
        return False
    if done == DONE_BODY_AT_TARGET:
        b = flags[G_BODY]
        vx, vy, vz = body_vel[b, 0], body_vel[b, 1], body_vel[b, 2]
        speed = math.sqrt(vx * vx + vy * vy + vz * vz)
        return abs(params[P_TARGET_X] - body_pos[b, 0]) < params[P_DONE_RADIUS] and speed < params[P_DONE_SPEED]
    speed = math.sqrt(ee_v[0] * ee_v[0] + ee_v[1] * ee_v[1] + ee_v[2] * ee_v[2])
    if speed >= params[P_DONE_SPEED]:
        return False
    dx = ee_p[0] - params[P_DONE_CENTER]
    dy = ee_p[1] - params[P_DONE_CENTER + 1]
    dz = ee_p[2] - params[P_DONE_CENTER + 2]
    return math.sqrt(dx * dx + dy * dy + dz * dz) <= params[P_DONE_RADIUS]

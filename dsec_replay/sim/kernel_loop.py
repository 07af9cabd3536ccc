"""A whole run's control loop in one compiled call, for a run that needs no Python per step.

A replay's inputs come as tables (``SimInputs.tables``, :mod:`dsec_replay.sim.kernel_inputs`;
a scripted scenario's too: inputs of time alone tabulated on the control grid, the guidance
scenario's scripted operator), its bodies' paths on a grid (:func:`dsec_replay.sim.compiled.path_grid`)
and its completion from the tables: then nothing of a control step is Python and :func:`run_steps` loops over them,
calling per step what :func:`dsec_replay.sim.compiled.run_one`'s Python loop calls (the bodies'
path targets, :func:`~dsec_replay.sim.kernel_kinematics.prepare`,
:func:`~dsec_replay.sim.kernel_inputs.evaluate`, :func:`~dsec_replay.sim.kernel.step`) in the
same order on the same buffers, then the contact events, the completion and the stop as that
loop does. The Python loop is the reference: the two give the same frames, contacts and
completion bit for bit (tests/test_kernel_loop.py). Own code because a measurement asked for it:
the loop's Python (the calls, the events, the stop) was ~11 us of a guidance replay's ~41 us per
1 ms step (docs/performance.md, stop 14).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from dsec_replay.sim import kernel_inputs
from dsec_replay.sim.kernel import step as step_kernel
from dsec_replay.sim.kernel_inputs import evaluate
from dsec_replay.sim.kernel_kinematics import prepare
from dsec_replay.sim.kernel_layout import (
    F_BIAS,
    F_BODY_POS,
    F_BODY_VEL,
    F_EE_P,
    F_EE_V,
    F_GRAV,
    F_MASS,
    F_MEMORY,
    F_PATH_POS,
    F_PATH_VEL,
    F_PEAK,
    F_Q,
    F_V_REL,
    I_HITS,
    I_PAIR_BODY,
    v1,
    v2,
)

#: :func:`run_steps`' status: the run ended (its steps done, or it stopped), or diverged (|v| > 1000).
DONE, DIVERGED = 0, 1
#: Columns of the event rows: pair index, start (s), end (s), peak force (N), impact speed (m/s).
E_PAIR, E_START, E_END, E_PEAK, E_SPEED, E_N = 0, 1, 2, 3, 4, 5


@njit(cache=True)
def run_steps(
    ci: np.ndarray, cf: np.ndarray, fb: np.ndarray, fo: np.ndarray, fd: np.ndarray, ib: np.ndarray, io: np.ndarray,
    idim: np.ndarray, t_s: np.ndarray, series: np.ndarray, progress: np.ndarray, params: np.ndarray, flags: np.ndarray,
    clock: np.ndarray, inputs_out: np.ndarray, grid_pos: np.ndarray, grid_vel: np.ndarray, n_steps: int, dt: float,
    decimate: int, has_base: bool, log: np.ndarray, body_region: np.ndarray, settle_s: float, stop_after_s: float,
    events: np.ndarray,
) -> tuple[int, int, float, float, int, np.ndarray]:  # fmt: skip
    """Steps 0..``n_steps`` of a run (see the module docstring) on the packed buffers.

    Args:
        ci ... idim: the packed buffers (:class:`dsec_replay.sim.compiled.Packed`).
        t_s ... clock: the inputs' tables and clock state (``kernel_inputs.evaluate``);
            inputs_out: (``kernel_inputs.O_N``,) the evaluated inputs.
        grid_pos, grid_vel: (n_steps + 1, n_bodies, 3) the bodies' paths at the steps' times.
        log: (rows, columns) the logged rows (every ``decimate``-th step).
        body_region: (n_bodies,) whether a body has a body region (its first contact counts).
        settle_s: time run on after the completion; stop_after_s: after the first contact (NaN: none).
        events: (capacity, E_N) event rows, grown (a new array) when full.

    Returns:
        (status, rows logged, time of the last step (s), completion time (s, NaN: none), number of
        events, the event rows' array).
    """
    path_pos = v2(fb, fo, fd, F_PATH_POS)
    path_vel = v2(fb, fo, fd, F_PATH_VEL)
    q = v1(fb, fo, F_Q)
    ee_p = v1(fb, fo, F_EE_P)
    ee_v = v1(fb, fo, F_EE_V)
    body_pos = v2(fb, fo, fd, F_BODY_POS)
    body_vel = v2(fb, fo, fd, F_BODY_VEL)
    mass = v2(fb, fo, fd, F_MASS)
    bias = v1(fb, fo, F_BIAS)
    grav = v1(fb, fo, F_GRAV)
    memory = v1(fb, fo, F_MEMORY)
    peak = v1(fb, fo, F_PEAK)
    v_rel = v1(fb, fo, F_V_REL)
    hits = v1(ib, io, I_HITS)
    pair_body = v1(ib, io, I_PAIR_BODY)
    f_h = inputs_out[kernel_inputs.O_FORCE : kernel_inputs.O_FORCE + 3]
    goal = inputs_out[kernel_inputs.O_GOAL : kernel_inputs.O_GOAL + 3]
    cmd = inputs_out[kernel_inputs.O_CMD : kernel_inputs.O_CMD + 3] if has_base else np.zeros(3)
    n_pairs = peak.shape[0]
    open_event = np.full(n_pairs, -1, dtype=np.int64)
    n_events = 0
    n_logged = 0
    first_contact = math.nan
    done_at = math.nan
    t = 0.0
    for step in range(n_steps + 1):
        t = step * dt
        for i in range(path_pos.shape[0]):
            for k in range(3):
                path_pos[i, k] = grid_pos[step, i, k]
                path_vel[i, k] = grid_vel[step, i, k]
        prepare(ci, fb, fo, fd, ib, io, idim)
        complete = evaluate(t_s, series, progress, params, flags, clock, t, q, ee_p, ee_v, body_pos, body_vel, inputs_out)
        logging = step % decimate == 0
        row = log[n_logged] if logging else log[0]
        vmax = step_kernel(ci, cf, fb, fo, fd, ib, io, idim, mass, bias, grav, t, f_h, goal, cmd, 0.0, row, logging)
        if logging:
            n_logged += 1
        # ---- contact events (as run_one's loop: one per pair and contiguous steps with a force)
        n_hits = int(memory[3])
        for h in range(n_hits):
            pi = hits[h]
            e = open_event[pi]
            if e < 0:
                if n_events == events.shape[0]:
                    grown = np.empty((2 * events.shape[0] + 8, E_N))
                    for r in range(n_events):
                        for c in range(E_N):
                            grown[r, c] = events[r, c]
                    events = grown
                e = n_events
                n_events += 1
                events[e, E_PAIR] = pi
                events[e, E_START] = t
                events[e, E_PEAK] = 0.0
                events[e, E_SPEED] = v_rel[pi]
                open_event[pi] = e
                if body_region[pair_body[pi]] and math.isnan(first_contact):
                    first_contact = t
            events[e, E_END] = t + dt
            events[e, E_PEAK] = max(events[e, E_PEAK], peak[pi])
        for pi in range(n_pairs):
            if open_event[pi] >= 0 and peak[pi] <= 0.0:
                open_event[pi] = -1
        if math.isnan(done_at) and complete:
            done_at = t
        stop = (not math.isnan(done_at) and t >= done_at + settle_s) or (
            not math.isnan(stop_after_s) and not math.isnan(first_contact) and t >= first_contact + stop_after_s
        )
        if not vmax <= 1e3:
            return DIVERGED, n_logged, t, done_at, n_events, events
        if stop:
            break
    return DONE, n_logged, t, done_at, n_events, events

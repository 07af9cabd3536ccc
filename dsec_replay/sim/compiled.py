"""The simulator's compiled path: one run, its control loop driving :mod:`dsec_replay.sim.kernel`.

A run's bodies' paths are sampled on its control grid before the loop where they can be
(:func:`path_grid`). Its inputs come as tables (``SimInputs.tables``: a replay's recorded inputs, the guidance scenario's
operator) or as functions of time alone tabulated on the grid (:func:`time_tables`); then the
inputs and the completion are compiled (:mod:`dsec_replay.sim.kernel_inputs`) and the whole loop
is one compiled call (:mod:`dsec_replay.sim.kernel_loop`). Otherwise, per control step, Python
calls the input callbacks (the operator's intent force and base command, the goal, the completion
predicate: user-supplied Python callables) and handles contact events and stopping, around two
compiled calls: the start of the step (kinematics, the robot's dynamics M, b, g:
:mod:`dsec_replay.model.dynamics_kernel`, Pinocchio's numbers to 1e-12) and the step itself. The
numbers are those of the plain-Python reference (:mod:`dsec_replay.sim.reference`), to rounding
(tests/test_sim_kernel.py); runs are independent, so a run's result never depends on the batch it
is in.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pandas as pd

from dsec_replay.compile_once import ensure_compiled
from dsec_replay.errors import PhysicsError
from dsec_replay.model import dynamics_kernel
from dsec_replay.model.kinematic_tree import KinematicTree
from dsec_replay.sim import kernel, kernel_inputs, kernel_loop
from dsec_replay.sim import kernel_kinematics as kinematics
from dsec_replay.sim import kernel_layout as K
from dsec_replay.sim.constants import Layout, RunConstants
from dsec_replay.sim.contact import HuntCrossley
from dsec_replay.sim.spec import (
    CONTACT_COLUMNS,
    Body,
    Path,
    SimInputs,
    SimResult,
    SimState,
    TimeFunction,
)

#: Whether a run that needs no Python per step (its inputs as tables, its paths on a grid, its
#: completion from the tables, no smallest eigenvalue of M) runs its whole loop in one compiled
#: call (:mod:`dsec_replay.sim.kernel_loop`); False: the Python loop below, the reference it is
#: tested against (tests/test_kernel_loop.py).
FUSED = True
#: Event rows allocated per pair for the compiled loop (more are made as needed).
EVENTS_PER_PAIR = 4


class Packed:
    """Arrays packed into one flat buffer, each a slot with its offset and shape: the kernels get
    three arrays instead of dozens (numba's dispatch costs ~0.1 us per argument and call), and
    ``self[k]`` is slot k's view (the same memory the kernels read and write)."""

    def __init__(self, n_slots: int, dtype: type, slots: dict[int, np.ndarray]) -> None:
        if sorted(slots) != list(range(n_slots)):
            msg = f"packed buffer: slots {sorted(set(range(n_slots)) - set(slots))} missing"
            raise PhysicsError(msg)
        arrays: list[np.ndarray] = [np.ascontiguousarray(np.asarray(slots[k]), dtype=dtype) for k in range(n_slots)]
        self.offsets = np.concatenate([[0], np.cumsum([a.size for a in arrays])]).astype(np.int64)
        self.flat = np.concatenate([a.ravel() for a in arrays]) if arrays else np.zeros(0, dtype=dtype)
        self.dims = np.zeros((n_slots, 3), dtype=np.int64)
        for k, a in enumerate(arrays):
            self.dims[k, : a.ndim] = a.shape
        self._views = [self.flat[self.offsets[k] : self.offsets[k + 1]].reshape(a.shape) for k, a in enumerate(arrays)]

    def __getitem__(self, k: int) -> np.ndarray:
        return self._views[k]


def run_one(c: RunConstants, tree: KinematicTree, inp: SimInputs) -> SimResult:
    """Simulate one run with the compiled kernel (see the module docstring)."""
    sim = c.sim
    cfg = sim.config
    model = sim.model
    law = cfg.law
    imp = cfg.impedance
    lay = c.lay
    bodies = list(inp.bodies)
    nb = len(bodies)
    nv = model.nv
    dt = cfg.dt_s
    n_pairs = len(lay.names)
    n_steps = round(inp.duration_s / dt)
    names = model.coordinate_names
    base = [names.index(n) for n in ("base_x", "base_y", "base_yaw")] if "base_yaw" in names else [-1, -1, -1]

    ci = np.zeros(K.CI_N, dtype=np.int64)
    ci[K.CI_NV] = nv
    ci[K.CI_CONTROLLER] = {"fi": K.C_FI, "bec": K.C_BEC, "dsec": K.C_DSEC}[cfg.controller]
    ci[K.CI_TRIGGER] = 1 if law.trigger == "paper" else 0
    ci[K.CI_BEC_BOUND_DISTANCE] = 1 if law.bec_bound == "distance" else 0
    ci[K.CI_BEC_MASS] = 1 if law.bec_weighting == "mass" else 0
    ci[K.CI_MIN_SUB] = cfg.min_substeps
    ci[K.CI_MAX_SUB] = cfg.substeps
    ci[K.CI_IX], ci[K.CI_IY], ci[K.CI_IW] = base
    ci[K.CI_HAS_DSEC_DMAX] = law.dsec_d_max_nspm is not None
    ci[K.CI_HAS_BEC_DMAX] = law.bec_d_max is not None
    ci[K.CI_FT_JID] = sim.ft_frame[0]
    cf = np.zeros(K.CF_N)
    cf[K.CF_DT] = dt
    cf[K.CF_K_TRANS], cf[K.CF_D_TRANS] = imp.k_trans_npm, imp.d_trans_nspm
    cf[K.CF_K_ROT], cf[K.CF_D_ROT] = imp.k_rot_nmprad, imp.d_rot_nmsprad
    cf[K.CF_JOINT_D], cf[K.CF_POSTURE] = imp.joint_damping_nmsprad, imp.posture_nmprad
    cf[K.CF_TOTAL_MASS] = model.total_mass_kg
    cf[K.CF_DSEC_DMAX] = law.dsec_d_max_nspm or 0.0
    cf[K.CF_BEC_DMAX] = law.bec_d_max or 0.0
    cf[K.CF_V_EPS] = law.v_eps_mps
    cf[K.CF_BEC_BOUND] = law.bec_bound_value_j
    cf[K.CF_SUB_RES] = cfg.substep_resolution
    cf[K.CF_MARGIN] = cfg.contact_margin_m
    body_law = np.zeros(nb, dtype=np.int64)
    body_law_params = np.zeros((nb, 3))
    for i, b in enumerate(bodies):
        if isinstance(b.contact, HuntCrossley):
            body_law[i] = K.LAW_HUNT_CROSSLEY
            body_law_params[i] = (b.contact.k, b.contact.exponent, b.contact.alpha_spm)
        elif b.contact is not None:
            body_law[i] = K.LAW_LINEAR
    needs_lam_min = cfg.controller == "bec" and law.bec_weighting == "identity" and law.bec_d_max is None

    # ---- the initial state (as the reference), computed with plain arrays, then packed
    nj = len(tree.parent)
    ee_jid, ee_rf, ee_tf = int(sim.ee_frame[0]), np.ascontiguousarray(sim.ee_frame[1]), np.ascontiguousarray(sim.ee_frame[2])
    ci[K.CI_EE_JID] = ee_jid
    ci[K.CI_N_GROUPS] = lay.n_groups
    q0 = np.asarray(inp.coords0, dtype=float).copy()
    v0 = np.zeros(nv) if inp.velocities0 is None else np.asarray(inp.velocities0, dtype=float).copy()
    if q0.shape != (nv,) or v0.shape != (nv,):  # (the kernels copy them by index, unchecked)
        msg = (f"the initial state has {q0.size} coordinates and {v0.size} velocities; the model has {nv} "
               f"degrees of freedom ({', '.join(names)}): give one value per degree of freedom")  # fmt: skip
        raise PhysicsError(msg)
    rot, pos, jac = np.empty((nj, 3, 3)), np.empty((nj, 3)), np.empty((6, nv))
    ee_r, ee_p0, j_ee, j_ang, ee_v0 = np.empty((3, 3)), np.empty(3), np.empty((3, nv)), np.empty((3, nv)), np.empty(3)
    kinematics.kinematics(
        q0, tree.parent, tree.jtype, tree.axis, tree.place_r, tree.place_t, tree.idx_v, tree.q_plain, tree.v_plain,
        tree.q_cos, tree.q_sin, tree.v_trig, ee_jid, ee_rf, ee_tf, sim.ee_mask, v0, rot, pos, jac, np.empty(model.nq),
        ee_r, ee_p0, j_ee, j_ang, ee_v0,
    )  # fmt: skip
    prim_z = sim.primitive_heights_at(lay, rot, pos)
    base_r0 = np.eye(3)
    if base[2] >= 0:
        cy, sy = np.cos(q0[base[2]]), np.sin(q0[base[2]])
        base_r0[:2, :2] = [[cy, -sy], [sy, cy]]
    attached = np.array([b.attach_to_ee_m is not None for b in bodies], dtype=bool)
    attach_axes = np.array([b.follow_axes for b in bodies], dtype=bool).reshape(nb, 3)
    attach_off = np.array([b.attach_to_ee_m or (0.0, 0.0, 0.0) for b in bodies], dtype=float).reshape(nb, 3)
    body_pos0 = np.array([b.path(0.0)[0] for b in bodies], dtype=float).reshape(nb, 3)
    for ia in np.flatnonzero(attached):
        body_pos0[ia] = np.where(attach_axes[ia], ee_p0 + attach_off[ia], body_pos0[ia])
    nv_joint, link_mass, link_lever, link_inertia, armature = model.body_inertias()
    n_float, n_int = K.workspace_sizes(nv, n_pairs, len(lay.prims), nb, len(c.mon), lay.n_groups)
    fbuf = Packed(K.F_N, np.float64, {
        K.F_BASE_GAIN: c.base_gain, K.F_BASE_LIM: c.base_lim, K.F_LIMITS: sim.limits, K.F_FT_RF: sim.ft_frame[1],
        K.F_FT_TF: sim.ft_frame[2], K.F_PRIM_ROT: lay.prim_rot, K.F_PRIM_OFF: lay.prim_off, K.F_PRIM_HALF_LEN: lay.half_len,
        K.F_PRIM_RADIUS: lay.radius, K.F_PRIM_HALF_EXT: lay.half_extents, K.F_PRIM_MASKS: lay.masks, K.F_PRIM_Z: prim_z,
        K.F_E_MAX: c.e_max, K.F_E_MIN: c.e_min, K.F_LAM: c.lam, K.F_K_C: c.k_c, K.F_M_H: c.m_h, K.F_K_CONTACT: c.k_contact,
        K.F_K_LIN: c.k_lin, K.F_SENSED: c.sensed_pair, K.F_BODY_RADIUS: lay.body_radius, K.F_BODY_MASS: c.body_mass,
        K.F_LAW_PARAMS: body_law_params, K.F_COUPLING_K: c.coupling_k, K.F_COUPLING_D: c.coupling_d,
        K.F_RESISTANCE: c.resistance, K.F_AXES_FREE: c.axes_free, K.F_Q_POSTURE: q0[c.arm_idx],
        K.F_R_DES_BASE: base_r0.T @ ee_r, K.F_ROT: rot, K.F_POS: pos, K.F_JAC: jac, K.F_EE_R: ee_r, K.F_EE_P: ee_p0,
        K.F_J_EE: j_ee, K.F_J_ANG: j_ang, K.F_EE_V: ee_v0, K.F_PATH_POS: np.zeros((nb, 3)), K.F_PATH_VEL: np.zeros((nb, 3)),
        K.F_Q: q0, K.F_V: v0, K.F_BODY_POS: body_pos0, K.F_BODY_VEL: np.zeros((nb, 3)), K.F_HOLD_POS: np.zeros((nb, 3)),
        K.F_MEMORY: np.zeros(4), K.F_FALLBACK: np.tile(np.array([1.0, 0.0, 0.0]), (n_pairs, 1)),
        K.F_PREV_ENERGY: np.zeros(n_pairs), K.F_PREV_RATE: np.zeros(n_pairs), K.F_LAST_FORCE: np.zeros(n_pairs),
        K.F_LAST_DIR: np.zeros((n_pairs, 3)), K.F_LAST_POINT: np.zeros((n_pairs, 3)), K.F_PEAK: np.zeros(n_pairs),
        K.F_V_REL: np.zeros(n_pairs), K.F_WORK: np.zeros(n_float), K.F_TREE_AXIS: tree.axis,
        K.F_TREE_PLACE_R: tree.place_r, K.F_TREE_PLACE_T: tree.place_t, K.F_EE_RF: ee_rf, K.F_EE_TF: ee_tf,
        K.F_EE_MASK: sim.ee_mask, K.F_Q_PIN: np.zeros(model.nq), K.F_ATTACH_OFF: attach_off,
        K.F_LINK_MASS: link_mass, K.F_LINK_LEVER: link_lever, K.F_LINK_INERTIA: link_inertia, K.F_ARMATURE: armature,
        K.F_GRAVITY: model.gravity_mps2, K.F_DYN_WORK: np.zeros((nj, dynamics_kernel.WORK_COLUMNS)),
        K.F_MASS: np.zeros((nv, nv)), K.F_BIAS: np.zeros(nv), K.F_GRAV: np.zeros(nv),
    })  # fmt: skip
    ibuf = Packed(K.I_N, np.int64, {
        K.I_ARM_IDX: c.arm_idx, K.I_BASE_IDX: c.base_idx, K.I_PRIM_JOINT: lay.prim_joint, K.I_PRIM_BOX: lay.is_box,
        K.I_PRIM_PLANAR_ONLY: lay.planar_only, K.I_PAIR_PRIM: lay.pair_prim, K.I_PAIR_BODY: lay.pair_body,
        K.I_PAIR_GROUP: lay.group, K.I_MON: c.mon, K.I_DAMPED: c.damped, K.I_PAIR_CONTACT: lay.contact,
        K.I_BODY_LAW: body_law, K.I_UNTIL_CONTACT: c.until_contact, K.I_KIN_RB: c.kinematic | c.until_contact,
        K.I_RELEASED: np.zeros(nb), K.I_HITS: np.zeros(n_pairs), K.I_IWORK: np.zeros(n_int), K.I_TREE_PARENT: tree.parent,
        K.I_TREE_JTYPE: tree.jtype, K.I_TREE_IDX_V: tree.idx_v, K.I_Q_PLAIN: tree.q_plain, K.I_V_PLAIN: tree.v_plain,
        K.I_Q_COS: tree.q_cos, K.I_Q_SIN: tree.q_sin, K.I_V_TRIG: tree.v_trig, K.I_ATTACHED: attached,
        K.I_ATTACH_AXES: attach_axes, K.I_NV_JOINT: nv_joint,
    })  # fmt: skip
    # the views Python reads and writes between the compiled calls (the same memory)
    q, v = fbuf[K.F_Q], fbuf[K.F_V]
    m_full, bias, grav = fbuf[K.F_MASS], fbuf[K.F_BIAS], fbuf[K.F_GRAV]  # the step's dynamics, written by prepare
    ee_p, ee_v = fbuf[K.F_EE_P], fbuf[K.F_EE_V]
    body_pos, body_vel = fbuf[K.F_BODY_POS], fbuf[K.F_BODY_VEL]
    path_pos, path_vel = fbuf[K.F_PATH_POS], fbuf[K.F_PATH_VEL]
    memory, peak, v_rel, hits = fbuf[K.F_MEMORY], fbuf[K.F_PEAK], fbuf[K.F_V_REL], ibuf[K.I_HITS]
    columns = sim.log_columns(bodies, lay, c.mon)
    log = np.empty((n_steps // cfg.decimate + 1, len(columns)))
    n_logged = 0
    events: list[dict[str, object]] = []
    open_events: dict[int, dict[str, object]] = {}
    first_contact: float | None = None
    done_at: float | None = None
    zeros3 = np.zeros(3)
    has_base = bool(c.base_idx.size)
    names_b = [b.name for b in bodies]
    paths = [b.path for b in bodies]
    intent_force, ee_goal_base, base_cmd, done = inp.intent_force, inp.ee_goal_base, inp.base_cmd, inp.done
    decimate = cfg.decimate
    packed = (ci, cf, fbuf.flat, fbuf.offsets, fbuf.dims, ibuf.flat, ibuf.offsets, ibuf.dims)
    prepared = (ci, fbuf.flat, fbuf.offsets, fbuf.dims, ibuf.flat, ibuf.offsets, ibuf.dims)
    step_kernel = kernel.step
    prepare = kinematics.prepare

    tables = run_tables(inp, names_b, n_steps, dt)
    complete, tables_done = False, False
    if tables is not None:
        table_args = (tables.t_s, tables.series, tables.progress_m, tables.params, tables.flags, np.zeros(kernel_inputs.C_N))
        inputs_out = np.zeros(kernel_inputs.O_N)
        # views of the evaluated inputs, passed to the step as the callbacks' arrays were
        f_h = inputs_out[kernel_inputs.O_FORCE : kernel_inputs.O_FORCE + 3]
        goal = inputs_out[kernel_inputs.O_GOAL : kernel_inputs.O_GOAL + 3]
        cmd = inputs_out[kernel_inputs.O_CMD : kernel_inputs.O_CMD + 3] if has_base else zeros3
        tables_done = bool(tables.flags[kernel_inputs.G_DONE] != kernel_inputs.DONE_NONE)
        evaluate_inputs = kernel_inputs.evaluate
    grid = path_grid(paths, n_steps, dt)
    if FUSED and tables is not None and grid is not None and (done is None or tables_done) and not needs_lam_min:
        # nothing of a step is Python: the whole loop in one compiled call (the same numbers)
        loop_args = (
            *packed, *table_args, inputs_out, grid[0], grid[1], n_steps, dt, decimate, has_base, log,
            np.array([b.region is not None for b in bodies], dtype=np.bool_), float(inp.settle_s),
            math.nan if inp.stop_after_contact_s is None else float(inp.stop_after_contact_s),
            np.empty((EVENTS_PER_PAIR * n_pairs, kernel_loop.E_N)),
        )  # fmt: skip
        ensure_compiled(kernel_loop.run_steps, loop_args)  # one process at a time after an install
        status, n_logged, t_end, done_s, n_events, rows = kernel_loop.run_steps(*loop_args)
        if status == kernel_loop.DIVERGED:
            raise PhysicsError(_diverged(t_end))
        events = [_event(lay, bodies, int(r[kernel_loop.E_PAIR]), float(r[kernel_loop.E_START]), float(r[kernel_loop.E_END]),
                         float(r[kernel_loop.E_PEAK]), float(r[kernel_loop.E_SPEED])) for r in rows[:n_events]]  # fmt: skip
        done_at = None if math.isnan(done_s) else float(done_s)
        return _result(log, n_logged, columns, events, lay, c, done_at)
    for step in range(n_steps + 1):
        t = step * dt
        if grid is not None:
            path_pos[:] = grid[0][step]
            path_vel[:] = grid[1][step]
        else:
            for i, path in enumerate(paths):
                pp, pv = path(t)
                path_pos[i] = pp
                path_vel[i] = pv
        prepare(*prepared)
        state: SimState | None = None
        if tables is not None:  # the inputs (and the completion) in compiled code
            complete = evaluate_inputs(*table_args, t, q, ee_p, ee_v, body_pos, body_vel, inputs_out)
            if done is not None and not tables_done and done_at is None:  # a completion the tables lack
                state = _state(t, q, v, ee_p, ee_v, names_b, body_pos, body_vel)
        else:
            state = _state(t, q, v, ee_p, ee_v, names_b, body_pos, body_vel)
            f_h = np.asarray(intent_force(t, state), dtype=float)
            goal = np.asarray(ee_goal_base(t), dtype=float)
            cmd = np.asarray(base_cmd(t, state), dtype=float) if has_base else zeros3
        lam_min = float(np.linalg.eigvalsh(m_full)[0]) if needs_lam_min else 0.0
        logging = step % decimate == 0
        vmax = step_kernel(*packed, m_full, bias, grav, t, f_h, goal, cmd, lam_min, log[n_logged] if logging else log[0], logging)
        if logging:
            n_logged += 1
        # ---- contact events and stopping
        n_hits = int(memory[3])
        for pi in hits[:n_hits].tolist() if n_hits else ():
            ev = open_events.get(pi)
            if ev is None:
                ev = _event(lay, bodies, pi, t, t + dt, 0.0, float(v_rel[pi]))
                events.append(ev)
                open_events[pi] = ev
                if ev["region"] is not None and first_contact is None:
                    first_contact = t
            ev["end_s"] = t + dt
            ev["peak_force_n"] = max(float(ev["peak_force_n"]), float(peak[pi]))  # type: ignore[arg-type]
        if open_events:
            for pi in list(open_events):
                if peak[pi] <= 0.0:
                    del open_events[pi]
        if done_at is None:
            if tables_done:
                done_at = t if complete else None
            elif done is not None and state is not None and done(t, state):
                done_at = t
        stop = (done_at is not None and t >= done_at + inp.settle_s) or (
            inp.stop_after_contact_s is not None and first_contact is not None and t >= first_contact + inp.stop_after_contact_s
        )
        if not vmax <= 1e3:
            raise PhysicsError(_diverged(t))
        if stop:
            break
    return _result(log, n_logged, columns, events, lay, c, done_at)


def _result(log: np.ndarray, n_logged: int, columns: list[str], events: list[dict[str, object]], lay: Layout,
            c: RunConstants, done_at: float | None) -> SimResult:  # fmt: skip
    contacts = pd.DataFrame(events, columns=list(CONTACT_COLUMNS))
    return SimResult(log_frame(log[:n_logged], columns), contacts, [lay.names[i] for i in c.mon], done_at)


def _diverged(t: float) -> str:
    return f"simulation diverged at t = {t:.3f} s (|v| > 1000): step too large for the contact stiffness"


def _event(lay: Layout, bodies: list[Body], pi: int, start_s: float, end_s: float, peak_n: float,
           speed_mps: float) -> dict[str, object]:  # fmt: skip
    """A contact event of pair ``pi`` (a row of ``SimResult.contacts``)."""
    ib = int(lay.pair_body[pi])
    return {
        "pair": lay.names[pi], "primitive": lay.prims[lay.pair_prim[pi]].name, "body": bodies[ib].name,
        "region": bodies[ib].region, "start_s": start_s, "end_s": end_s, "peak_force_n": peak_n,
        "impact_speed_mps": speed_mps,
    }  # fmt: skip


def _state(t: float, q: np.ndarray, v: np.ndarray, ee_p: np.ndarray, ee_v: np.ndarray, names: list[str],
           body_pos: np.ndarray, body_vel: np.ndarray) -> SimState:  # fmt: skip
    """The state the input callbacks see (copies of the step's buffers)."""
    bp, bv = body_pos.copy(), body_vel.copy()
    return SimState(t, q.copy(), v.copy(), ee_p.copy(), ee_v.copy(), dict(zip(names, bp, strict=True)),
                    dict(zip(names, bv, strict=True)))  # fmt: skip


def path_grid(paths: list[Path], n_steps: int, dt: float) -> tuple[np.ndarray, np.ndarray] | None:
    """Every body's path position and velocity (n_steps + 1, nb, 3) at the control steps' times
    ``step * dt``, when every path can be sampled on a grid at once (a ``sample(times)`` method,
    as :class:`dsec_replay.sim.replay_time.TrackPath` and the scenarios' paths: the same numbers
    as its per-step calls; a run without bodies has an empty grid); else None (the paths are
    called per step, up to the run's end). The grid holds 48 bytes per step and body (a 600 s
    run with 10 bodies: 288 MB)."""
    samplers = [getattr(p, "sample", None) for p in paths]
    if any(f is None for f in samplers):
        return None
    times = np.arange(n_steps + 1) * dt  # step * dt, as the loop's t
    pos, vel = np.empty((n_steps + 1, len(paths), 3)), np.empty((n_steps + 1, len(paths), 3))
    for i, sample in enumerate(samplers):
        pos[:, i], vel[:, i] = sample(times)  # type: ignore[misc]
    return pos, vel


def run_tables(inp: SimInputs, names: list[str], n_steps: int, dt: float) -> kernel_inputs.InputTables | None:
    """The tables a run's inputs are evaluated from in compiled code, or None (its callbacks run).

    The run's own tables, unless its callbacks are not the ones the tables stand for (replaced
    since: ``InputTables.mirrors``); the pushed body of a scripted operator found by its name
    among the run's bodies; else its inputs of time alone on its control grid (:func:`time_tables`).

    Raises:
        PhysicsError: the tables' operator pushes a body the run does not have.
    """
    tables = inp.tables
    if tables is not None and not tables.mirrored_by(inp.ee_goal_base, inp.base_cmd, inp.intent_force, inp.done):
        tables = None
    if tables is None:
        return time_tables(inp, n_steps, dt)
    if tables.pushed_body is not None:
        if tables.pushed_body not in names:
            msg = (f"the scripted operator pushes body {tables.pushed_body!r}, which the run does not have "
                   f"(its bodies: {', '.join(names) or 'none'})")  # fmt: skip
            raise PhysicsError(msg)
        flags = tables.flags.copy()
        flags[kernel_inputs.G_BODY] = names.index(tables.pushed_body)
        tables = replace(tables, flags=flags)
    return tables


def time_tables(inp: SimInputs, n_steps: int, dt: float) -> kernel_inputs.InputTables | None:
    """The run's inputs as tables on its control grid when they depend on time alone (each a
    :class:`~dsec_replay.sim.spec.TimeFunction`); else None (the callbacks are called per step).
    A completion predicate stays a callback (the Python loop calls it)."""
    fns = (inp.ee_goal_base, inp.base_cmd, inp.intent_force)
    if not all(isinstance(f, TimeFunction) for f in fns):
        return None
    times = np.arange(n_steps + 1, dtype=np.float64) * dt  # step * dt, as the loop's t: each step its own row
    goal, cmd, intent = (f.sample(times) for f in fns)  # type: ignore[union-attr]
    return kernel_inputs.open_loop_tables(times, goal, cmd, intent)


def log_frame(rows: np.ndarray, columns: list[str]) -> pd.DataFrame:
    """The result frame of logged rows (time in s first, as ``columns``): the rows' memory as the
    frame's one float block, without a copy (a copy of the ~40 MB log of a 10 s run cost 0.03 to
    0.4 s, most of it the kernel's page handling), indexed by ``time_ns`` (int64 ns)."""
    index = pd.Index(np.round(rows[:, 0] * 1e9).astype(np.int64), name=columns[0])
    return pd.DataFrame(rows[:, 1:], index=index, columns=columns[1:], copy=False)

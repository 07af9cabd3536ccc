"""The simulator's compiled path: one run, its control loop driving :mod:`dsec_replay.sim.kernel`.

Per control step, Python does only what must stay Python: Pinocchio's mass matrix and bias
torques (one call), the run's input callbacks (scripted paths, the operator's intent force and
base command, the goal, the completion predicate: user-supplied Python callables), contact
events and stopping. Everything else is two compiled calls. The numbers are those of the
plain-Python reference (:mod:`dsec_replay.sim.reference`), to rounding (tests/test_sim_kernel.py);
runs are independent, so a run's result never depends on the batch it is in.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from dsec_replay.errors import PhysicsError
from dsec_replay.model.robot import KinematicTree
from dsec_replay.sim import kernel as K
from dsec_replay.sim.constants import RunConstants
from dsec_replay.sim.contact import HuntCrossley
from dsec_replay.sim.spec import CONTACT_COLUMNS, SimInputs, SimResult, SimState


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

    # ---- buffers
    nj = len(tree.parent)
    rot = np.empty((nj, 3, 3))
    pos = np.empty((nj, 3))
    jac = np.empty((6, nv))
    q_pin = np.empty(model.nq)
    ee_r = np.empty((3, 3))
    ee_p = np.empty(3)
    j_ee = np.empty((3, nv))
    j_ang = np.empty((3, nv))
    ee_v = np.empty(3)
    ee_jid, ee_rf, ee_tf = int(sim.ee_frame[0]), np.ascontiguousarray(sim.ee_frame[1]), np.ascontiguousarray(sim.ee_frame[2])
    ft_rf, ft_tf = np.ascontiguousarray(sim.ft_frame[1]), np.ascontiguousarray(sim.ft_frame[2])

    def kin(q: np.ndarray, v: np.ndarray) -> None:
        K.kinematics(
            q, tree.parent, tree.jtype, tree.axis, tree.place_r, tree.place_t, tree.idx_v, tree.q_plain, tree.v_plain,
            tree.q_cos, tree.q_sin, tree.v_trig, ee_jid, ee_rf, ee_tf, sim.ee_mask, v, rot, pos, jac, q_pin, ee_r, ee_p, j_ee, j_ang, ee_v,
        )  # fmt: skip

    # ---- initial state (as the reference)
    q = np.asarray(inp.coords0, dtype=float).copy()
    v = np.zeros(nv) if inp.velocities0 is None else np.asarray(inp.velocities0, dtype=float).copy()
    q_posture = q[c.arm_idx].copy()
    body_pos = np.array([b.path(0.0)[0] for b in bodies], dtype=float).reshape(nb, 3)
    body_vel = np.zeros((nb, 3))
    kin(q, v)
    prim_z = sim.primitive_heights_at(lay, rot, pos)
    base_r0 = np.eye(3)
    if base[2] >= 0:
        cy, sy = np.cos(q[base[2]]), np.sin(q[base[2]])
        base_r0[:2, :2] = [[cy, -sy], [sy, cy]]
    r_des_base = np.ascontiguousarray(base_r0.T @ ee_r)
    attached = np.array([b.attach_to_ee_m is not None for b in bodies], dtype=bool)
    attach_axes = np.array([b.follow_axes for b in bodies], dtype=bool).reshape(nb, 3)
    attach_off = np.array([b.attach_to_ee_m or (0.0, 0.0, 0.0) for b in bodies], dtype=float).reshape(nb, 3)
    for ia in np.flatnonzero(attached):
        body_pos[ia] = np.where(attach_axes[ia], ee_p + attach_off[ia], body_pos[ia])
    kin_rb = c.kinematic | c.until_contact
    released = np.zeros(nb, dtype=bool)
    hold_pos = np.zeros((nb, 3))
    fallback = np.tile(np.array([1.0, 0.0, 0.0]), (n_pairs, 1))
    memory = np.zeros(4)
    prev_energy = np.zeros(n_pairs)
    prev_rate = np.zeros(n_pairs)
    last_force = np.zeros(n_pairs)
    last_dir = np.zeros((n_pairs, 3))
    last_point = np.zeros((n_pairs, 3))
    peak = np.zeros(n_pairs)
    v_rel = np.zeros(n_pairs)
    hits = np.zeros(n_pairs, dtype=np.int64)
    columns = sim.log_columns(bodies, lay, c.mon)
    log = np.empty((n_steps // cfg.decimate + 1, len(columns)))
    n_logged = 0
    events: list[dict[str, object]] = []
    open_events: dict[int, dict[str, object]] = {}
    first_contact: float | None = None
    done_at: float | None = None
    path_pos = np.empty((nb, 3))
    path_vel = np.empty((nb, 3))
    zeros3 = np.zeros(3)
    has_base = bool(c.base_idx.size)
    names_b = [b.name for b in bodies]
    paths = [b.path for b in bodies]
    intent_force, ee_goal_base, base_cmd, done = inp.intent_force, inp.ee_goal_base, inp.base_cmd, inp.done
    decimate = cfg.decimate
    mass_bias_gravity = model.mass_bias_gravity
    # the arguments that are the same objects at every step, bound once
    fixed = (
        ci, cf, c.arm_idx, c.base_idx, c.base_gain, c.base_lim, sim.limits, ft_rf, ft_tf,
        lay.prim_joint, lay.prim_rot, lay.prim_off, lay.is_box, lay.half_len, lay.radius, lay.half_extents,
        lay.masks, lay.planar_only, prim_z, lay.pair_prim, lay.pair_body, lay.group, lay.n_groups, c.mon,
        c.damped, lay.contact, c.e_max, c.e_min, c.lam, c.k_c, c.m_h, c.k_contact, c.k_lin, c.sensed_pair,
        lay.body_radius, c.body_mass, body_law, body_law_params, c.coupling_k, c.coupling_d, c.resistance,
        c.axes_free, q_posture, r_des_base, c.until_contact,
        rot, pos, jac, ee_r, ee_p, j_ee, j_ang, ee_v, path_pos, path_vel,
        q, v, body_pos, body_vel, kin_rb, released, hold_pos, memory, fallback, prev_energy, prev_rate,
        last_force, last_dir, last_point, peak, v_rel, hits,
    )  # fmt: skip
    starting = (
        q, tree.parent, tree.jtype, tree.axis, tree.place_r, tree.place_t, tree.idx_v, tree.q_plain, tree.v_plain,
        tree.q_cos, tree.q_sin, tree.v_trig, ee_jid, ee_rf, ee_tf, sim.ee_mask, v, rot, pos, jac, q_pin, ee_r, ee_p, j_ee,
        j_ang, ee_v, path_pos, path_vel, kin_rb, released, hold_pos, attached, attach_axes, attach_off, body_pos, body_vel,
    )  # fmt: skip
    step_kernel = K.step
    prepare = K.prepare

    for step in range(n_steps + 1):
        t = step * dt
        for i, path in enumerate(paths):
            pp, pv = path(t)
            path_pos[i] = pp
            path_vel[i] = pv
        prepare(*starting)
        m_upper, bias, grav = mass_bias_gravity(q_pin, v)
        bp = body_pos.copy()
        bv = body_vel.copy()
        state = SimState(t, q.copy(), v.copy(), ee_p.copy(), ee_v.copy(), dict(zip(names_b, bp, strict=True)), dict(zip(names_b, bv, strict=True)))
        f_h = np.asarray(intent_force(t, state), dtype=float)
        goal = np.asarray(ee_goal_base(t), dtype=float)
        cmd = np.asarray(base_cmd(t, state), dtype=float) if has_base else zeros3
        lam_min = float(np.linalg.eigvalsh(np.triu(m_upper) + np.triu(m_upper, 1).T)[0]) if needs_lam_min else 0.0
        logging = step % decimate == 0
        vmax = step_kernel(*fixed, m_upper, bias, grav, t, f_h, goal, cmd, lam_min, log[n_logged] if logging else log[0], logging)
        if logging:
            n_logged += 1
        # ---- contact events and stopping
        n_hits = int(memory[3])
        for pi in hits[:n_hits].tolist() if n_hits else ():
            ev = open_events.get(pi)
            if ev is None:
                ib = int(lay.pair_body[pi])
                ev = {
                    "pair": lay.names[pi], "primitive": lay.prims[lay.pair_prim[pi]].name,
                    "body": bodies[ib].name, "region": bodies[ib].region, "start_s": t, "end_s": t + dt,
                    "peak_force_n": 0.0, "impact_speed_mps": float(v_rel[pi]),
                }  # fmt: skip
                events.append(ev)
                open_events[pi] = ev
                if bodies[ib].region is not None and first_contact is None:
                    first_contact = t
            ev["end_s"] = t + dt
            ev["peak_force_n"] = max(float(ev["peak_force_n"]), float(peak[pi]))  # type: ignore[arg-type]
        if open_events:
            for pi in list(open_events):
                if peak[pi] <= 0.0:
                    del open_events[pi]
        if done is not None and done_at is None and done(t, state):
            done_at = t
        stop = (done_at is not None and t >= done_at + inp.settle_s) or (
            inp.stop_after_contact_s is not None and first_contact is not None and t >= first_contact + inp.stop_after_contact_s
        )
        if not vmax <= 1e3:
            msg = f"simulation diverged at t = {t:.3f} s (|v| > 1000): step too large for the contact stiffness"
            raise PhysicsError(msg)
        if stop:
            break
    frame = pd.DataFrame(log[:n_logged], columns=columns)
    frame["time_ns"] = np.round(frame["time_ns"].to_numpy() * 1e9).astype(np.int64)
    contacts = pd.DataFrame(events, columns=list(CONTACT_COLUMNS))
    return SimResult(frame.set_index("time_ns"), contacts, [lay.names[i] for i in c.mon], done_at)

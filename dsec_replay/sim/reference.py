"""The simulator's plain-Python reference: the control step in numpy, lockstep over a batch.

This is the implementation the compiled kernel (:mod:`dsec_replay.sim.kernel`) is tested
against (tests/test_sim_kernel.py); select it with ``SimConfig(kernel="reference")``. The runs of
a batch share one loop so that numpy works on arrays of all runs at once; every quantity keeps
a leading run axis and no run influences another (each has its own substep count and stops on
its own), so a run's result does not depend on the batch it is simulated in. The physics is
described in :mod:`dsec_replay.sim.engine`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from dsec_replay.errors import PhysicsError
from dsec_replay.model.distance import closest_points_box_point, closest_points_rounded
from dsec_replay.model.robot import Kinematics
from dsec_replay.physics import damping, energy, impact
from dsec_replay.sim.constants import Layout, primitive_heights, run_constants
from dsec_replay.sim.spec import CONTACT_COLUMNS, SimInputs, SimResult, SimState

if TYPE_CHECKING:
    from dsec_replay.sim.engine import Simulator

FloatArray = NDArray[np.float64]


def _cross(a: FloatArray, b: FloatArray) -> FloatArray:
    """a x b along the last axis (numpy's cross is slow on tiny arrays)."""
    return np.stack(
        [
            a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
            a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
            a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0],
        ],
        axis=-1,
    )


def _rotation_error_batch(r_des: FloatArray, r: FloatArray) -> FloatArray:
    """Axis-angle vectors (rad, world) rotating each ``r`` onto ``r_des``, (T, 3)."""
    e = r_des @ np.swapaxes(r, 1, 2)
    return 0.5 * np.stack([e[:, 2, 1] - e[:, 1, 2], e[:, 0, 2] - e[:, 2, 0], e[:, 1, 0] - e[:, 0, 1]], axis=1)




@dataclass
class _Geometry:
    robot_point: FloatArray  # (P, 3)
    human_point: FloatArray
    distance: FloatArray  # (P,)
    direction: FloatArray  # (P, 3)
    jac: FloatArray  # (P, 3, nv)


def run_batch_reference(sim: Simulator, batch: Sequence[SimInputs]) -> list[SimResult]:
    """Simulate several runs of the same body layout in lockstep; each result is its own run."""
    cfg = sim.config
    model = sim.model
    imp = cfg.impedance
    law = cfg.law
    nv = model.nv
    dt = cfg.dt_s
    n_runs = len(batch)
    if n_runs == 0:
        return []
    bodies = list(batch[0].bodies)  # the same in every run (Simulator.run_batch checks)
    n_steps = round(max(inp.duration_s for inp in batch) / dt)
    last_step = np.array([round(inp.duration_s / dt) for inp in batch])
    nb = len(bodies)
    c = run_constants(sim, bodies)
    lay, mon, damped = c.lay, c.mon, c.damped
    n_pairs = len(lay.names)
    e_max, e_min, lam, k_c, m_h, k_contact, k_lin = c.e_max, c.e_min, c.lam, c.k_c, c.m_h, c.k_contact, c.k_lin
    body_mass, kinematic, until_contact = c.body_mass, c.kinematic, c.until_contact
    coupling_k, coupling_d, resistance, axes_free = c.coupling_k, c.coupling_d, c.resistance, c.axes_free
    nonlinear_bodies, sensed_pair = c.nonlinear_bodies, c.sensed_pair
    base_idx, arm_idx, gain, lim = c.base_idx, c.arm_idx, c.base_gain, c.base_lim

    q = np.stack([np.asarray(inp.coords0, dtype=float) for inp in batch])
    v = np.stack([np.zeros(nv) if inp.velocities0 is None else np.asarray(inp.velocities0, dtype=float) for inp in batch])
    q_posture = q[:, arm_idx].copy()
    body_pos = np.array([[b.path(0.0)[0] for b in inp.bodies] for inp in batch], dtype=float).reshape(n_runs, nb, 3)
    body_vel = np.zeros((n_runs, nb, 3))
    kin0, _, _ = model.dynamics_batch(q, v)
    r_ee0, p_ee0, _, _ = _ee(sim, kin0)
    # heights (m) of the primitives only the planar base moves: constant over the run
    prim_z = primitive_heights(lay, kin0.joint_rotation, kin0.joint_translation_m)  # (T, Pp, 2) low/high
    base_r0 = _base_rotation_batch(sim, q)
    r_des_base = np.einsum("tji,tjk->tik", base_r0, r_ee0)
    attach = [(i, np.asarray(b.follow_axes), np.asarray(b.attach_to_ee_m)) for i, b in enumerate(bodies)
              if b.attach_to_ee_m is not None]  # fmt: skip
    for i, axes, off in attach:
        body_pos[:, i] = np.where(axes, p_ee0 + off, body_pos[:, i])
    # per run and body: follows its path exactly (kinematic), or moves under the coupling
    kin_rb = np.tile(kinematic | until_contact, (n_runs, 1))
    released = np.zeros((n_runs, nb), dtype=bool)
    hold_pos = np.zeros((n_runs, nb, 3))
    fallback = np.tile(np.array([1.0, 0.0, 0.0]), (n_runs * n_pairs, 1))
    prev_bec_bound: FloatArray | None = None
    prev_energy: FloatArray | None = None
    prev_rate = np.zeros((n_runs, n_pairs))
    columns = sim.log_columns(bodies, lay, mon)
    logs: list[list[FloatArray]] = [[] for _ in range(n_runs)]
    events: list[list[dict[str, object]]] = [[] for _ in range(n_runs)]
    open_events: list[dict[int, dict[str, object]]] = [{} for _ in range(n_runs)]
    last_force = np.zeros((n_runs, n_pairs))
    last_dir = np.zeros((n_runs, n_pairs, 3))
    last_point = np.zeros((n_runs, n_pairs, 3))
    first_contact: list[float | None] = [None] * n_runs
    done_at: list[float | None] = [None] * n_runs
    running = np.ones(n_runs, dtype=bool)
    np.arange(n_runs)

    for step in range(n_steps + 1):
        t = step * dt
        running &= step <= last_step
        if not running.any():
            break
        kin, bias, grav = model.dynamics_batch(q, v)
        m = kin.mass_matrix
        ee_r, ee_p, j_ee, j_ang = _ee(sim, kin)
        ee_v = np.einsum("tkv,tv->tk", j_ee, v)
        paths = [[b.path(t) for b in inp.bodies] for inp in batch]
        path_pos = np.array([[pp[0] for pp in run_paths] for run_paths in paths]).reshape(n_runs, nb, 3)
        path_vel = np.array([[pp[1] for pp in run_paths] for run_paths in paths]).reshape(n_runs, nb, 3)
        body_pos[kin_rb] = path_pos[kin_rb]
        body_vel[kin_rb] = path_vel[kin_rb]
        path_pos = np.where(released[..., None], hold_pos, path_pos)
        path_vel = np.where(released[..., None], 0.0, path_vel)
        for i, axes, off in attach:
            body_pos[:, i] = np.where(axes, ee_p + off, path_pos[:, i])
            body_vel[:, i] = np.where(axes, ee_v, path_vel[:, i])
        states = [
            SimState(
                t, q[r].copy(), v[r].copy(), ee_p[r].copy(), ee_v[r].copy(),
                {b.name: body_pos[r, i].copy() for i, b in enumerate(bodies)},
                {b.name: body_vel[r, i].copy() for i, b in enumerate(bodies)},
            )
            for r in range(n_runs)
        ]  # fmt: skip
        snap_pos = body_pos.copy()
        q_log = q.copy()
        v_log = v.copy()
        f_h = np.array([np.asarray(inp.intent_force(t, st), dtype=float) for inp, st in zip(batch, states, strict=True)])
        # ---- nominal control torque
        tau = np.zeros((n_runs, nv))
        base_r = _base_rotation_batch(sim, q)
        goal_base = np.array([np.asarray(inp.ee_goal_base(t), dtype=float) for inp in batch])
        x_d = _base_translation_batch(sim, q) + np.einsum("tij,tj->ti", base_r, goal_base)
        r_des = base_r @ r_des_base
        f_task = imp.k_trans_npm * (x_d - ee_p) - imp.d_trans_nspm * (ee_v - _base_point_velocity_batch(sim, q, v, x_d))
        omega_ee = np.einsum("tkv,tv->tk", j_ang, v)
        m_task = imp.k_rot_nmprad * _rotation_error_batch(r_des, ee_r) - imp.d_rot_nmsprad * (omega_ee - _base_omega_batch(sim, v))
        tau_arm = np.einsum("tkv,tk->tv", j_ee, f_task) + np.einsum("tkv,tk->tv", j_ang, m_task)
        tau[:, arm_idx] = tau_arm[:, arm_idx] + grav[:, arm_idx]
        tau[:, arm_idx] += -imp.joint_damping_nmsprad * v[:, arm_idx] + imp.posture_nmprad * (q_posture - q[:, arm_idx])
        cmd = np.zeros((n_runs, 3))
        if base_idx.size:
            cmd = np.array([np.asarray(inp.base_cmd(t, st), dtype=float) for inp, st in zip(batch, states, strict=True)])
            tau[:, base_idx] = np.clip(gain * (cmd - v[:, base_idx]), -lim, lim)
        # ---- the wrist sensor's force (last step's contacts beyond it + intent force)
        f_ft = f_h - np.einsum("tp,tpk->tk", last_force * sensed_pair, last_dir)
        tau_known = tau + np.einsum("tkv,tk->tv", j_ee, f_ft)
        a_free = np.linalg.solve(m, (tau_known - bias)[..., None])[..., 0]
        geo = _geometry_batch(lay, kin, body_pos, fallback)
        fallback = geo.direction.reshape(-1, 3)
        # ---- per-pair physics, arrays (T, P)
        ju = np.einsum("tpkv,tpk->tpv", geo.jac, geo.direction)
        minv_ju = np.linalg.solve(m, np.swapaxes(ju, 1, 2))  # (T, nv, P)
        inv = np.maximum(np.einsum("tpv,tvp->tp", ju, minv_ju), 0.0)
        v_pt = np.einsum("tpkv,tv->tpk", geo.jac, v)
        v_proj = np.einsum("tpv,tv->tp", ju, v)
        v_body = body_vel[:, lay.pair_body]
        v_rel = np.einsum("tpk,tpk->tp", v_pt - v_body, geo.direction)
        # the robot mass used for E_j, P_ext and the clip is capped at the robot's total mass:
        # E_j -> 0 as v_proj -> 0 in every direction (physics/energy.py)
        inv_c = impact.capped_inverse_mass_per_kg(inv, model.total_mass_kg)
        m_eff = 1.0 / inv_c
        e_j = energy.directional_energy_j(v_proj, inv_c)
        e_bar = energy.bound_from_arrays_j(geo.distance, e_max, e_min, lam)
        d_rate = -v_rel
        e_bar_rate = energy.bound_rate_from_arrays_jps(geo.distance, d_rate, e_max, lam)
        # a pair the robot cannot close (a primitive only the planar base moves, at a height
        # that does not overlap the body part's) is never damped
        closable = _closable(lay, prim_z, body_pos)
        d_dsec = np.zeros((n_runs, n_pairs))
        feasible = np.ones((n_runs, mon.size))
        tau_law = np.zeros((n_runs, nv))
        ke = 0.5 * np.einsum("ti,tij,tj->t", v, m, v)
        d_bec = np.zeros(n_runs)
        # P_ext of every pair: the power into E_j of everything but the added damping, from
        # the controller's own prediction of the acceleration (known torques, wrist wrench)
        p_ext_model = m_eff * np.maximum(v_proj, 0.0) * np.einsum("tpv,tv->tp", ju, a_free)
        p_ext = p_ext_model.copy()
        if cfg.controller == "dsec" and mon.size:
            # one-step observer of what the rigid prediction leaves out (m_eff and r_hj change
            # with the configuration, Jdot qdot): last step's actual energy change minus the
            # change predicted from all the torques applied then, added to P_ext
            if prev_energy is not None:
                p_ext = p_ext + np.where((e_j > 0.0) & (prev_energy > 0.0), (e_j - prev_energy) / dt - prev_rate, 0.0)
            d_max = damping.stable_dsec_d_max_nspm(inv_c, dt) if law.dsec_d_max_nspm is None else law.dsec_d_max_nspm
            res = damping.dsec_damping(
                p_ext[:, mon], e_j[:, mon], e_bar[:, mon], e_bar_rate[:, mon], v_proj[:, mon], dt,
                trigger=law.trigger, d_max_nspm=np.broadcast_to(d_max, inv.shape)[:, mon], v_eps_mps=law.v_eps_mps,
            )  # fmt: skip
            # the paper's critical point is the closest boundary point of each LINK to a body
            # part: of a link's primitives only the closest one per body part applies damping
            applies = lay.closest_of_link(geo.distance)[:, mon] * damped[mon] * closable[:, mon]
            d_dsec[:, mon] = res.damping * applies
            feasible = res.feasible.astype(float)
            tau_law = -np.einsum("tpv,tp->tv", ju, d_dsec * v_proj)
        bound = np.full(n_runs, law.bec_bound_value_j)
        if law.bec_bound == "distance" and mon.size:
            bound = np.min(e_bar[:, mon], axis=1)
        if cfg.controller == "bec":
            rate = np.zeros(n_runs) if prev_bec_bound is None else (bound - prev_bec_bound) / dt
            p_total = np.einsum("tv,tv->t", v, tau_known - grav)
            d_max_b = damping.stable_bec_d_max(m, dt, law.bec_weighting) if law.bec_d_max is None else law.bec_d_max
            res = damping.bec_damping(
                p_total, ke, bound, rate, v, dt, mass_matrix=m, weighting=law.bec_weighting,
                trigger=law.trigger, d_max=d_max_b, v_eps=law.v_eps_mps,
            )  # fmt: skip
            d_bec = res.damping
            tau_law = damping.bec_joint_torque(d_bec, v, m if law.bec_weighting == "mass" else None)
        prev_bec_bound = bound
        # rate of each pair's energy under ALL the added damping applied this step (W)
        p_law = m_eff * np.maximum(v_proj, 0.0) * np.einsum("tvp,tv->tp", minv_ju, tau_law)
        if cfg.controller == "dsec":
            prev_energy = e_j.copy()
            prev_rate = p_ext_model + p_law
            p_damp = d_dsec * v_proj**2  # eq. 16, the pair's own dissipated power
        else:
            p_damp = -p_law  # BEC: what the global damping removes from E_j; FI: 0
        controlled = (damped[None, :] & closable).astype(float)
        # actuator limits: arm efforts from the URDF, base drive limits; a law whose torque
        # is clipped could not be applied, and the step is reported as infeasible
        tau_cmd = np.clip(tau + tau_law, -sim.limits, sim.limits)
        saturated = np.any((tau_cmd != tau + tau_law) & (tau_law != 0.0), axis=1)
        feasible = feasible * ~saturated[:, None]
        inv_capped = impact.capped_inverse_mass_per_kg(inv[:, mon], model.total_mass_kg)
        f_imp = impact.impact_force_from_inverse_mass_n(v_rel[:, mon], k_c[mon], m_h[mon], inv_capped)
        di = impact.danger_index_j(f_imp, k_c[mon], m_h[mon], inv_capped)
        # ---- contacts and integration over the step (per-run substep counts)
        closing = np.maximum(v_rel, 0.0)
        soon = (geo.distance < 1.5 * closing * dt + cfg.contact_margin_m) & lay.contact[None, :]
        mu = 1.0 / (1.0 / body_mass[lay.pair_body][None, :] + inv)
        omega = np.where(soon, np.sqrt(k_contact[None, :] / mu), 0.0)
        n_sub = np.clip(
            np.ceil(np.max(omega, axis=1, initial=0.0) * dt / cfg.substep_resolution), cfg.min_substeps, max(cfg.substeps, cfg.min_substeps)
        ).astype(int)
        n_sub[~running] = 1
        h = dt / n_sub  # (T,)
        minv = np.linalg.inv(m)
        acc_const = np.einsum("tij,tj->ti", minv, tau_cmd - bias + np.einsum("tkv,tk->tv", j_ee, f_h))
        dist_now = geo.distance.copy()
        normals = geo.direction
        peak = np.zeros((n_runs, n_pairs))
        mean_f = np.zeros((n_runs, n_pairs))
        v_sum = np.zeros((n_runs, nv))
        for k in range(int(n_sub.max())):
            act = (k < n_sub)[:, None]  # runs still substepping
            hh = np.where(act[:, 0], h, 0.0)
            f = k_lin * np.maximum(-dist_now, 0.0)
            for b in nonlinear_bodies:
                cols = lay.pair_body == b
                rate_pen = v_proj[:, cols] * 0.0 + np.einsum("tpv,tv->tp", ju[:, cols], v) - np.einsum(
                    "tk,tpk->tp", body_vel[:, b], normals[:, cols]
                )
                law_b = bodies[b].contact
                f[:, cols] = np.vectorize(law_b.force_n)(-dist_now[:, cols], rate_pen)  # type: ignore[union-attr]
            f = f * act
            peak = np.maximum(peak, f)
            mean_f += f / n_sub[:, None] * act
            v = v + hh[:, None] * (acc_const - np.einsum("tvp,tp->tv", minv_ju, f))
            f_body = np.zeros((n_runs, nb, 3))
            np.add.at(f_body, (slice(None), lay.pair_body), normals * f[..., None])  # type: ignore[arg-type]  # numpy stubs: tuple index
            dyn_rb = ~kin_rb
            if dyn_rb.any():
                f_tot = f_body + coupling_k[None, :, None] * (path_pos - body_pos) + coupling_d[None, :, None] * (path_vel - body_vel)
                if resistance.any():
                    vh = body_vel.copy()
                    vh[..., 2] = 0.0
                    speed = np.maximum(np.linalg.norm(vh, axis=-1), 0.01)
                    f_tot -= resistance[None, :, None] * vh / speed[..., None]
                acc_b = f_tot / body_mass[None, :, None] * axes_free[None]
                upd = dyn_rb[:, :, None] & act[:, :, None]
                body_vel = np.where(upd, body_vel + hh[:, None, None] * acc_b, body_vel)
                body_pos = np.where(upd, body_pos + hh[:, None, None] * body_vel, body_pos)
            rel = np.einsum("tpk,tpk->tp", body_vel[:, lay.pair_body], normals) - np.einsum("tpv,tv->tp", ju, v)
            dist_now = dist_now + hh[:, None] * rel
            v_sum += np.where(act, v, 0.0)
        q_new = model.integrate_batch(q, v_sum / n_sub[:, None], dt)
        q = np.where(running[:, None], q_new, q)
        # replayed people move on their own once the robot touches them
        if until_contact.any():
            touched = np.zeros((n_runs, nb), dtype=bool)
            np.logical_or.at(touched, (slice(None), lay.pair_body), peak > 0.0)  # type: ignore[arg-type]  # numpy stubs: tuple index
            release = touched & until_contact[None, :] & ~released
            if release.any():
                hold_pos[release] = body_pos[release]
                released |= release
                kin_rb &= ~release
        last_force = mean_f
        last_dir = geo.direction
        last_point = geo.robot_point
        # ---- logs (all runs at once), contact events and stopping, per run
        if step % cfg.decimate == 0:
            wrench = _ft_wrench_batch(sim, kin, f_h, ee_p, last_force * sensed_pair, last_dir, last_point)
            log_rows = np.concatenate(
                [
                    np.full((n_runs, 1), t), q_log, v_log, tau_cmd, cmd, ee_p, ee_v, x_d, wrench, f_h,
                    snap_pos.reshape(n_runs, -1), peak, peak.sum(axis=1, keepdims=True),
                    e_j[:, mon], e_bar[:, mon], d_dsec[:, mon], geo.distance[:, mon], v_proj[:, mon], f_imp, di,
                    feasible, p_ext[:, mon], p_damp[:, mon], (d_dsec[:, mon] > 0.0).astype(float),
                    e_bar_rate[:, mon], controlled[:, mon], ke[:, None], d_bec[:, None], bound[:, None],
                ],
                axis=1,
            )  # fmt: skip
        for r in np.where(running)[0]:
            hits = np.where(peak[r] > 0.0)[0]
            for pi in hits:
                ev = open_events[r].get(int(pi))
                if ev is None:
                    b = int(lay.pair_body[pi])
                    ev = {
                        "pair": lay.names[pi], "primitive": lay.prims[lay.pair_prim[pi]].name,
                        "body": bodies[b].name, "region": bodies[b].region, "start_s": t, "end_s": t + dt,
                        "peak_force_n": 0.0, "impact_speed_mps": float(v_rel[r, pi]),
                    }  # fmt: skip
                    events[r].append(ev)
                    open_events[r][int(pi)] = ev
                    if bodies[b].region is not None and first_contact[r] is None:
                        first_contact[r] = t
                ev["end_s"] = t + dt
                ev["peak_force_n"] = max(float(ev["peak_force_n"]), float(peak[r, pi]))  # type: ignore[arg-type]
            for pi in list(open_events[r]):
                if peak[r, pi] <= 0.0:
                    del open_events[r][pi]
            if step % cfg.decimate == 0:
                logs[r].append(log_rows[r])
            inp = batch[r]
            if inp.done is not None and done_at[r] is None and inp.done(t, states[r]):
                done_at[r] = t
            fc = first_contact[r]
            if (done_at[r] is not None and t >= done_at[r] + inp.settle_s) or (
                inp.stop_after_contact_s is not None and fc is not None and t >= fc + inp.stop_after_contact_s
            ):
                running[r] = False
        if not np.all(np.isfinite(v)) or float(np.max(np.abs(v))) > 1e3:
            msg = f"simulation diverged at t = {t:.3f} s (|v| > 1000): step too large for the contact stiffness"
            raise PhysicsError(msg)
    out: list[SimResult] = []
    for r in range(n_runs):
        frame = pd.DataFrame(np.vstack(logs[r]), columns=columns)
        frame["time_ns"] = np.round(frame["time_ns"].to_numpy() * 1e9).astype(np.int64)
        contacts = pd.DataFrame(events[r], columns=list(CONTACT_COLUMNS))
        out.append(SimResult(frame.set_index("time_ns"), contacts, [lay.names[i] for i in mon], done_at[r]))
    return out



# ------------------------------------------------------------------ geometry
def _ee(sim: Simulator, kin: Kinematics) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """EE rotation (T,3,3), position (T,3), translational (T,3,nv) and angular (T,3,nv) Jacobians."""
    rot, pos = sim.model.link_placement(kin, sim.config.ee_link)
    jp = sim.model.point_jacobians(kin, sim.config.ee_link, pos)
    jw = kin.jacobian_world[:, 3:, :] * sim.ee_mask
    return rot, pos, jp, jw


def _geometry_batch(lay: Layout, kin: Kinematics, body_pos: FloatArray, fallback: FloatArray) -> _Geometry:
    """Closest points and point Jacobians of every pair in every run: arrays (T, P, ...)."""
    n_runs = body_pos.shape[0]
    n_pairs = len(lay.names)
    link_r = kin.joint_rotation[:, lay.prim_joint]  # (T, Pp, 3, 3)
    link_t = kin.joint_translation_m[:, lay.prim_joint]
    rot = link_r @ lay.prim_rot[None]
    trans = link_t + np.einsum("tpij,pj->tpi", link_r, lay.prim_off)
    rp = np.empty((n_runs, n_pairs, 3))
    hp = np.empty((n_runs, n_pairs, 3))
    dist = np.empty((n_runs, n_pairs))
    dirs = np.empty((n_runs, n_pairs, 3))
    fb = fallback.reshape(n_runs, n_pairs, 3)
    idx = lay.round_pairs
    if idx.size:
        pp = lay.pair_prim[idx]
        axis = rot[:, pp][..., 2]
        centre = trans[:, pp]
        half = lay.half_len[pp][None, :, None]
        hb = body_pos[:, lay.pair_body[idx]]
        k = idx.size
        cp = closest_points_rounded(
            (centre - half * axis).reshape(-1, 3),
            (centre + half * axis).reshape(-1, 3),
            np.tile(lay.radius[pp], n_runs),
            hb.reshape(-1, 3),
            hb.reshape(-1, 3),
            np.tile(lay.body_radius[lay.pair_body[idx]], n_runs),
            fallback_direction=fb[:, idx].reshape(-1, 3),
        )
        rp[:, idx] = cp.robot_point_m.reshape(n_runs, k, 3)
        hp[:, idx] = cp.human_point_m.reshape(n_runs, k, 3)
        dist[:, idx] = cp.distance_m.reshape(n_runs, k)
        dirs[:, idx] = cp.direction.reshape(n_runs, k, 3)
    bidx = lay.box_pairs
    if bidx.size:
        pp = lay.pair_prim[bidx]
        k = bidx.size
        cp = closest_points_box_point(
            rot[:, pp].reshape(-1, 3, 3),
            trans[:, pp].reshape(-1, 3),
            np.tile(lay.half_extents[pp], (n_runs, 1)),
            body_pos[:, lay.pair_body[bidx]].reshape(-1, 3),
            np.tile(lay.body_radius[lay.pair_body[bidx]], n_runs),
        )
        rp[:, bidx] = cp.robot_point_m.reshape(n_runs, k, 3)
        hp[:, bidx] = cp.human_point_m.reshape(n_runs, k, 3)
        dist[:, bidx] = cp.distance_m.reshape(n_runs, k)
        dirs[:, bidx] = cp.direction.reshape(n_runs, k, 3)
    jw = kin.jacobian_world  # (T, 6, nv)
    masks = lay.masks[lay.pair_prim][None, :, None, :]
    j_lin = jw[:, None, :3, :] * masks
    j_ang = jw[:, None, 3:, :] * masks
    p = rp
    cross = np.stack(
        [
            j_ang[:, :, 1, :] * p[..., 2, None] - j_ang[:, :, 2, :] * p[..., 1, None],
            j_ang[:, :, 2, :] * p[..., 0, None] - j_ang[:, :, 0, :] * p[..., 2, None],
            j_ang[:, :, 0, :] * p[..., 1, None] - j_ang[:, :, 1, :] * p[..., 0, None],
        ],
        axis=2,
    )
    return _Geometry(rp, hp, dist, dirs, j_lin + cross)


def _closable(lay: Layout, prim_z: FloatArray, body_pos: FloatArray) -> NDArray[np.bool_]:
    """(T, P) whether the robot can close the pair: always for primitives the arm moves; for
    one only the planar base moves (constant height), when its height range overlaps the
    body part's (z +- radius)."""
    bz = body_pos[:, lay.pair_body, 2]
    br = lay.body_radius[lay.pair_body][None, :]
    pz = prim_z[:, lay.pair_prim]
    gap = np.maximum(bz - br - pz[..., 1], pz[..., 0] - (bz + br))
    return ~lay.planar_only[lay.pair_prim][None, :] | (gap <= 0.0)


# ------------------------------------------------------------------ base helpers
def _base_rotation_batch(sim: Simulator, q: FloatArray) -> FloatArray:
    n = q.shape[0]
    if not sim.base_mask.any():
        return np.tile(np.eye(3), (n, 1, 1))
    yaw = q[:, sim.names.index("base_yaw")]
    c, s = np.cos(yaw), np.sin(yaw)
    out = np.zeros((n, 3, 3))
    out[:, 0, 0], out[:, 0, 1], out[:, 1, 0], out[:, 1, 1], out[:, 2, 2] = c, -s, s, c, 1.0
    return out

def _base_translation_batch(sim: Simulator, q: FloatArray) -> FloatArray:
    out = np.zeros((q.shape[0], 3))
    if sim.base_mask.any():
        out[:, 0] = q[:, sim.names.index("base_x")]
        out[:, 1] = q[:, sim.names.index("base_y")]
    return out

def _base_omega_batch(sim: Simulator, v: FloatArray) -> FloatArray:
    out = np.zeros((v.shape[0], 3))
    if sim.base_mask.any():
        out[:, 2] = v[:, sim.names.index("base_yaw")]
    return out

def _base_point_velocity_batch(sim: Simulator, q: FloatArray, v: FloatArray, point: FloatArray) -> FloatArray:
    """World velocity (m/s) of points rigidly attached to the base frame, (T, 3)."""
    out = np.zeros_like(point)
    if not sim.base_mask.any():
        return out
    r = _base_rotation_batch(sim, q)
    local = np.zeros((q.shape[0], 3))
    local[:, 0] = v[:, sim.names.index("base_x")]
    local[:, 1] = v[:, sim.names.index("base_y")]
    lin = np.einsum("tij,tj->ti", r, local)
    rel = point - _base_translation_batch(sim, q)
    wz = v[:, sim.names.index("base_yaw")]
    out[:, 0] = lin[:, 0] - wz * rel[:, 1]
    out[:, 1] = lin[:, 1] + wz * rel[:, 0]
    return out

def _ft_wrench_batch(
    sim: Simulator, kin: Kinematics, f_h: FloatArray, ee_p: FloatArray, forces: FloatArray, dirs: FloatArray, points: FloatArray
) -> FloatArray:
    """Wrist wrench (N, N m) in the sensor frame for all runs, (T, 6): intent force + contacts beyond it."""
    jid, f_rot, f_off = sim.ft_frame
    r_j = kin.joint_rotation[:, jid]
    r_s = r_j @ f_rot
    p_s = kin.joint_translation_m[:, jid] + r_j @ f_off
    f_c = -forces[..., None] * dirs  # (T, P, 3) forces on the robot
    force = f_h + f_c.sum(axis=1)
    torque = _cross(ee_p - p_s, f_h) + _cross(points - p_s[:, None, :], f_c).sum(axis=1)
    return np.concatenate([np.einsum("tji,tj->ti", r_s, force), np.einsum("tji,tj->ti", r_s, torque)], axis=1)


"""The compiled control step of the simulator (numba), one run at a time.

:mod:`dsec_replay.sim.reference` is the plain-Python (numpy) implementation of the same step,
vectorized over a lockstep batch; this module computes the same quantities with scalar loops
compiled by numba, for one run, so that a control step costs microseconds instead of the
~1,400 numpy calls of the reference (the profile in docs/performance.md). The two are tested
against each other (tests/test_sim_kernel.py): same formulas, equal to rounding.

Per control step, :mod:`dsec_replay.sim.compiled` (or, for a run without Python callbacks,
:mod:`dsec_replay.sim.kernel_loop`) calls :func:`dsec_replay.sim.kernel_kinematics.prepare`
(forward kinematics, the robot's dynamics M, b, g, the bodies' placement), the run's Python
callbacks or compiled inputs, then :func:`step`: everything
else of a control step (closest points, the control torque, the law (BEC or DSEC-Aware),
actuator limits, impact force and Danger Index, the contact substeps with the bodies, the
configuration update and the logged row). Scratch arrays come from one workspace per run
(:func:`dsec_replay.sim.kernel_layout.workspace_sizes`): a step allocates nothing.

Conventions are those of :mod:`dsec_replay.sim.engine` (world frame, SI units).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from dsec_replay.model.kinematics_kernel import point_jacobian
from dsec_replay.sim.kernel_geometry import closest_points
from dsec_replay.sim.kernel_layout import (
    C_BEC,
    C_DSEC,
    CF_BEC_BOUND,
    CF_BEC_DMAX,
    CF_D_ROT,
    CF_D_TRANS,
    CF_DSEC_DMAX,
    CF_DT,
    CF_JOINT_D,
    CF_K_ROT,
    CF_K_TRANS,
    CF_MARGIN,
    CF_POSTURE,
    CF_SUB_RES,
    CF_TOTAL_MASS,
    CF_V_EPS,
    CI_BEC_BOUND_DISTANCE,
    CI_BEC_MASS,
    CI_CONTROLLER,
    CI_FT_JID,
    CI_HAS_BEC_DMAX,
    CI_HAS_DSEC_DMAX,
    CI_IW,
    CI_IX,
    CI_IY,
    CI_MAX_SUB,
    CI_MIN_SUB,
    CI_N_GROUPS,
    CI_NV,
    CI_TRIGGER,
    F_AXES_FREE,
    F_BASE_GAIN,
    F_BASE_LIM,
    F_BODY_MASS,
    F_BODY_POS,
    F_BODY_RADIUS,
    F_BODY_VEL,
    F_COUPLING_D,
    F_COUPLING_K,
    F_E_MAX,
    F_E_MIN,
    F_EE_P,
    F_EE_R,
    F_EE_V,
    F_FALLBACK,
    F_FT_RF,
    F_FT_TF,
    F_HOLD_POS,
    F_J_ANG,
    F_J_EE,
    F_JAC,
    F_K_C,
    F_K_CONTACT,
    F_K_LIN,
    F_LAM,
    F_LAST_DIR,
    F_LAST_FORCE,
    F_LAST_POINT,
    F_LAW_PARAMS,
    F_LIMITS,
    F_M_H,
    F_MEMORY,
    F_PATH_POS,
    F_PATH_VEL,
    F_PEAK,
    F_POS,
    F_PREV_ENERGY,
    F_PREV_RATE,
    F_PRIM_HALF_EXT,
    F_PRIM_HALF_LEN,
    F_PRIM_MASKS,
    F_PRIM_OFF,
    F_PRIM_RADIUS,
    F_PRIM_ROT,
    F_PRIM_Z,
    F_Q,
    F_Q_POSTURE,
    F_R_DES_BASE,
    F_RESISTANCE,
    F_ROT,
    F_SENSED,
    F_V,
    F_V_REL,
    F_WORK,
    I_ARM_IDX,
    I_BASE_IDX,
    I_BODY_LAW,
    I_DAMPED,
    I_HITS,
    I_IWORK,
    I_KIN_RB,
    I_MON,
    I_PAIR_BODY,
    I_PAIR_CONTACT,
    I_PAIR_GROUP,
    I_PAIR_PRIM,
    I_PRIM_BOX,
    I_PRIM_JOINT,
    I_PRIM_PLANAR_ONLY,
    I_RELEASED,
    I_UNTIL_CONTACT,
    INVERSE_MASS_EPS_PER_KG,
    LAW_HUNT_CROSSLEY,
    STABILITY_FRACTION,
    SUBSTEP_REACH_M,
    v1,
    v2,
    v3,
)


@njit(cache=True)
def _cholesky(m: np.ndarray, low: np.ndarray) -> None:
    """Lower Cholesky factor of the symmetric positive definite ``m`` into ``low``; the
    reciprocals of its diagonal go on the diagonal (the solves multiply instead of divide)."""
    n = m.shape[0]
    low[:, :] = 0.0
    for j in range(n):
        s = m[j, j]
        for k in range(j):
            s -= low[j, k] * low[j, k]
        d = math.sqrt(s) if s > 0.0 else 1e-300
        r = 1.0 / d
        low[j, j] = r
        for i in range(j + 1, n):
            s = m[i, j]
            for k in range(j):
                s -= low[i, k] * low[j, k]
            low[i, j] = s * r


@njit(cache=True)
def _solve(low: np.ndarray, b: np.ndarray, out: np.ndarray) -> None:
    """x = M^-1 b from :func:`_cholesky`'s factor of M."""
    n = low.shape[0]
    for i in range(n):
        s = b[i]
        for k in range(i):
            s -= low[i, k] * out[k]
        out[i] = s * low[i, i]
    for i in range(n - 1, -1, -1):
        s = out[i]
        for k in range(i + 1, n):
            s -= low[k, i] * out[k]
        out[i] = s * low[i, i]


@njit(cache=True)
def _dot(a: np.ndarray, b: np.ndarray) -> float:
    acc = 0.0
    for i in range(a.shape[0]):
        acc += a[i] * b[i]
    return acc


@njit(cache=True)
def _energy_rate_damping(
    p: float, e: float, eb: float, ebr: float, s: float, dt: float, paper: bool, d_max: float, v_eps: float
) -> tuple[float, bool]:
    """physics/damping.py's energy_rate_damping for one sample: (damping, feasible)."""
    numerator = p + (e - eb) / dt - ebr
    moving = s >= v_eps * v_eps
    want = numerator > 0.0
    if paper:
        want = want and e > eb
    required = 0.0
    if want and moving:
        required = numerator / s
    elif want:
        required = math.inf
    damping = 0.0
    if moving:
        damping = min(max(required, 0.0), d_max)
    feasible = (not want) or (moving and required <= d_max)
    return damping, feasible




@njit(cache=True)
def _step_impl(
    ci: np.ndarray,
    cf: np.ndarray,
    # model and layout constants
    arm_idx: np.ndarray,
    base_idx: np.ndarray,
    base_gain: np.ndarray,
    base_lim: np.ndarray,
    limits: np.ndarray,
    ft_rf: np.ndarray,
    ft_tf: np.ndarray,
    prim_joint: np.ndarray,
    prim_rot: np.ndarray,
    prim_off: np.ndarray,
    prim_box: np.ndarray,
    prim_half_len: np.ndarray,
    prim_radius: np.ndarray,
    prim_half_ext: np.ndarray,
    prim_masks: np.ndarray,
    prim_planar_only: np.ndarray,
    prim_z: np.ndarray,
    pair_prim: np.ndarray,
    pair_body: np.ndarray,
    pair_group: np.ndarray,
    n_groups: int,
    mon: np.ndarray,
    damped: np.ndarray,
    pair_contact: np.ndarray,
    e_max: np.ndarray,
    e_min: np.ndarray,
    lam: np.ndarray,
    k_c: np.ndarray,
    m_h: np.ndarray,
    k_contact: np.ndarray,
    k_lin: np.ndarray,
    sensed: np.ndarray,
    body_radius: np.ndarray,
    body_mass: np.ndarray,
    body_law: np.ndarray,
    body_law_params: np.ndarray,
    coupling_k: np.ndarray,
    coupling_d: np.ndarray,
    resistance: np.ndarray,
    axes_free: np.ndarray,
    q_posture: np.ndarray,
    r_des_base: np.ndarray,
    until_contact: np.ndarray,
    # buffers: this step's kinematics, its paths, the state (updated in place) and outputs
    rot: np.ndarray,
    pos: np.ndarray,
    jac: np.ndarray,
    ee_r: np.ndarray,
    ee_p: np.ndarray,
    j_ee: np.ndarray,
    j_ang: np.ndarray,
    ee_v: np.ndarray,
    path_pos: np.ndarray,
    path_vel: np.ndarray,
    q: np.ndarray,
    v: np.ndarray,
    body_pos: np.ndarray,
    body_vel: np.ndarray,
    kin_rb: np.ndarray,
    released: np.ndarray,
    hold_pos: np.ndarray,
    memory: np.ndarray,
    fallback: np.ndarray,
    prev_energy: np.ndarray,
    prev_rate: np.ndarray,
    last_force: np.ndarray,
    last_dir: np.ndarray,
    last_point: np.ndarray,
    peak: np.ndarray,
    v_rel: np.ndarray,
    hits: np.ndarray,
    work: np.ndarray,
    iwork: np.ndarray,
    # this step's dynamics and inputs
    m_upper: np.ndarray,
    bias: np.ndarray,
    grav: np.ndarray,
    t: float,
    f_h: np.ndarray,
    goal_base: np.ndarray,
    cmd: np.ndarray,
    lam_min: float,
    row: np.ndarray,
    log: bool,
) -> float:
    """One control step (see the module docstring); returns max |v| after the step.

    ``memory`` holds scalars carried between steps: [has previous BEC bound, previous BEC bound
    (J), has previous pair energies, number of pairs in contact this step]; ``hits`` (P,) the
    indices of those pairs.
    """
    nv = ci[CI_NV]
    controller = ci[CI_CONTROLLER]
    paper = ci[CI_TRIGGER] == 1
    dt = cf[CF_DT]
    total_mass = cf[CF_TOTAL_MASS]
    v_eps = cf[CF_V_EPS]
    n_pairs = pair_prim.shape[0]
    nb = body_pos.shape[0]
    n_prims = prim_joint.shape[0]
    n_mon = mon.shape[0]
    ix, iy, iw = ci[CI_IX], ci[CI_IY], ci[CI_IW]
    has_base = ix >= 0

    # ---- scratch arrays, carved from the run's workspace (no allocation per step)
    o = 0
    m = work[o : o + nv * nv].reshape((nv, nv))
    o += nv * nv
    low = work[o : o + nv * nv].reshape((nv, nv))
    o += nv * nv
    pj = work[o : o + 3 * nv].reshape((3, nv))
    o += 3 * nv
    snap_pos = work[o : o + 3 * nb].reshape((nb, 3))
    o += 3 * nb
    f_body = work[o : o + 3 * nb].reshape((nb, 3))
    o += 3 * nb
    prim_r = work[o : o + 9 * n_prims].reshape((n_prims, 3, 3))
    o += 9 * n_prims
    prim_t = work[o : o + 3 * n_prims].reshape((n_prims, 3))
    o += 3 * n_prims
    rp = work[o : o + 3 * n_pairs].reshape((n_pairs, 3))
    o += 3 * n_pairs
    dirs = work[o : o + 3 * n_pairs].reshape((n_pairs, 3))
    o += 3 * n_pairs
    ju = work[o : o + n_pairs * nv].reshape((n_pairs, nv))
    o += n_pairs * nv
    minv_ju = work[o : o + n_pairs * nv].reshape((n_pairs, nv))
    o += n_pairs * nv
    vec_nv = work[o : o + 12 * nv].reshape((12, nv))
    o += 12 * nv
    q_log, v_log, tau, tau_known, a_free, tau_law, mv, tau_cmd, acc_const, v_sum, dv, tmp_nv = (
        vec_nv[0], vec_nv[1], vec_nv[2], vec_nv[3], vec_nv[4], vec_nv[5], vec_nv[6], vec_nv[7], vec_nv[8], vec_nv[9],
        vec_nv[10], vec_nv[11],
    )  # fmt: skip
    vec_p = work[o : o + 16 * n_pairs].reshape((16, n_pairs))
    o += 16 * n_pairs
    dist, inv, v_proj, inv_c, m_eff, e_j, e_bar, e_bar_rate, d_dsec, p_ext_model, p_ext, p_law, p_damp, dist_now, mean_f, f = (
        vec_p[0], vec_p[1], vec_p[2], vec_p[3], vec_p[4], vec_p[5], vec_p[6], vec_p[7], vec_p[8], vec_p[9], vec_p[10],
        vec_p[11], vec_p[12], vec_p[13], vec_p[14], vec_p[15],
    )  # fmt: skip
    vec_m = work[o : o + 3 * max(n_mon, 1)].reshape((3, max(n_mon, 1)))
    o += 3 * max(n_mon, 1)
    feasible, f_imp, di = vec_m[0], vec_m[1], vec_m[2]
    best = work[o : o + max(n_groups, 1)]
    o += max(n_groups, 1)
    v3 = work[o : o + 3 * 16].reshape((16, 3))
    o += 3 * 16
    m33 = work[o : o + 9 * 4].reshape((4, 3, 3))
    o += 9 * 4
    x_d, v_xd, f_task, omega_ee, m_task, f_ft, lever, force, torque, p_s, wrench_f, wrench_t = (
        v3[0], v3[1], v3[2], v3[3], v3[4], v3[5], v3[6], v3[7], v3[8], v3[9], v3[10], v3[11],
    )  # fmt: skip
    r_des, r_s, err_m = m33[0], m33[1], m33[2]
    closable = iwork[0:n_pairs]
    winner = iwork[n_pairs : 2 * n_pairs]
    active = iwork[2 * n_pairs : 3 * n_pairs]
    seen = iwork[3 * n_pairs : 3 * n_pairs + max(n_groups, 1)]

    # ---- mass matrix (its upper triangle read: the compiled dynamics fill both, Pinocchio's crba
    # the upper one) and its factor
    for i in range(nv):
        for j in range(nv):
            m[i, j] = m_upper[i, j] if j >= i else m_upper[j, i]
    _cholesky(m, low)

    for i in range(snap_pos.shape[0]):
        for k in range(3):
            snap_pos[i, k] = body_pos[i, k]
    for i in range(nv):
        q_log[i] = q[i]
        v_log[i] = v[i]

    # ---- nominal control torque
    yaw = q[iw] if has_base else 0.0
    cy, sy = math.cos(yaw), math.sin(yaw)
    bx = q[ix] if has_base else 0.0
    by = q[iy] if has_base else 0.0
    # x_d = base_t + R_base goal; r_des = R_base r_des_base (R_base the yaw rotation)
    x_d[0] = bx + (cy * goal_base[0] - sy * goal_base[1])
    x_d[1] = by + (sy * goal_base[0] + cy * goal_base[1])
    x_d[2] = goal_base[2]
    for j in range(3):
        r_des[0, j] = cy * r_des_base[0, j] - sy * r_des_base[1, j]
        r_des[1, j] = sy * r_des_base[0, j] + cy * r_des_base[1, j]
        r_des[2, j] = r_des_base[2, j]
    wz = v[iw] if has_base else 0.0
    v_xd[:] = 0.0  # velocity of the base-fixed point x_d
    if has_base:
        lx = cy * v[ix] - sy * v[iy]
        ly = sy * v[ix] + cy * v[iy]
        v_xd[0] = lx - wz * (x_d[1] - by)
        v_xd[1] = ly + wz * (x_d[0] - bx)
    for k in range(3):
        f_task[k] = cf[CF_K_TRANS] * (x_d[k] - ee_p[k]) - cf[CF_D_TRANS] * (ee_v[k] - v_xd[k])
        acc = 0.0
        for i in range(nv):
            acc += j_ang[k, i] * v[i]
        omega_ee[k] = acc
    for i in range(3):
        for j in range(3):
            err_m[i, j] = r_des[i, 0] * ee_r[j, 0] + r_des[i, 1] * ee_r[j, 1] + r_des[i, 2] * ee_r[j, 2]
    m_task[0] = cf[CF_K_ROT] * (0.5 * (err_m[2, 1] - err_m[1, 2])) - cf[CF_D_ROT] * omega_ee[0]
    m_task[1] = cf[CF_K_ROT] * (0.5 * (err_m[0, 2] - err_m[2, 0])) - cf[CF_D_ROT] * omega_ee[1]
    m_task[2] = cf[CF_K_ROT] * (0.5 * (err_m[1, 0] - err_m[0, 1])) - cf[CF_D_ROT] * (omega_ee[2] - wz)
    tau[:] = 0.0
    for k in range(arm_idx.shape[0]):
        i = arm_idx[k]
        tau_arm = (j_ee[0, i] * f_task[0] + j_ee[1, i] * f_task[1] + j_ee[2, i] * f_task[2]) + (
            j_ang[0, i] * m_task[0] + j_ang[1, i] * m_task[1] + j_ang[2, i] * m_task[2]
        )
        tau[i] = tau_arm + grav[i]
        tau[i] += -cf[CF_JOINT_D] * v[i] + cf[CF_POSTURE] * (q_posture[k] - q[i])
    for k in range(base_idx.shape[0]):
        i = base_idx[k]
        tau[i] = min(max(base_gain[k] * (cmd[k] - v[i]), -base_lim[k]), base_lim[k])

    # ---- the wrist sensor's force (last step's contacts beyond it + intent force)
    for k in range(3):
        f_ft[k] = f_h[k]
    for i in range(n_pairs):
        w_i = last_force[i] * sensed[i]
        if w_i != 0.0:
            for k in range(3):
                f_ft[k] -= w_i * last_dir[i, k]
    for i in range(nv):
        tau_known[i] = tau[i] + (j_ee[0, i] * f_ft[0] + j_ee[1, i] * f_ft[1] + j_ee[2, i] * f_ft[2])
        tmp_nv[i] = tau_known[i] - bias[i]
    _solve(low, tmp_nv, a_free)

    # ---- closest points of every pair
    closest_points(
        rot, pos, prim_joint, prim_rot, prim_off, prim_box, prim_half_len, prim_radius, prim_half_ext, pair_prim,
        pair_body, body_pos, body_radius, fallback, prim_r, prim_t, rp, dirs, dist,
    )  # fmt: skip

    # ---- per-pair physics
    inv_total = 1.0 / total_mass
    for i in range(n_pairs):
        p = pair_prim[i]
        b = pair_body[i]
        point_jacobian(jac, prim_masks[p], rp[i], pj)
        d0, d1_, d2 = dirs[i, 0], dirs[i, 1], dirs[i, 2]
        vp = 0.0
        vr = 0.0
        for k in range(nv):
            ju[i, k] = pj[0, k] * d0 + pj[1, k] * d1_ + pj[2, k] * d2
            vp += ju[i, k] * v[k]
        _solve(low, ju[i], minv_ju[i])
        inv[i] = max(_dot(ju[i], minv_ju[i]), 0.0)
        for a3 in range(3):
            vpt = 0.0
            for k in range(nv):
                vpt += pj[a3, k] * v[k]
            vr += (vpt - body_vel[b, a3]) * dirs[i, a3]
        v_proj[i] = vp
        v_rel[i] = vr
        inv_c[i] = max(inv[i], inv_total)
        m_eff[i] = 1.0 / inv_c[i]
        sp = max(v_proj[i], 0.0)
        e_j[i] = 0.0
        if not inv_c[i] < INVERSE_MASS_EPS_PER_KG:
            e_j[i] = 0.5 * sp * sp / inv_c[i]
        dd = max(dist[i], 0.0)
        e_bar[i] = e_max[i] * -math.expm1(-lam[i] * dd) + e_min[i]
        e_bar_rate[i] = 0.0
        if dist[i] > 0.0:
            e_bar_rate[i] = e_max[i] * lam[i] * math.exp(-lam[i] * dd) * -v_rel[i]
        if prim_planar_only[p]:
            bz = body_pos[b, 2]
            br = body_radius[b]
            gap = max(bz - br - prim_z[p, 1], prim_z[p, 0] - (bz + br))
            closable[i] = 1 if gap <= 0.0 else 0
        else:
            closable[i] = 1
    d_dsec[:] = 0.0
    feasible[:] = 1.0
    tau_law[:] = 0.0
    for i in range(nv):
        acc = 0.0
        for j in range(nv):
            acc += m[i, j] * v[j]
        mv[i] = acc
    ke = 0.5 * _dot(v, mv)
    d_bec = 0.0
    for i in range(n_pairs):
        p_ext_model[i] = m_eff[i] * max(v_proj[i], 0.0) * _dot(ju[i], a_free)
        p_ext[i] = p_ext_model[i]
    if controller == C_DSEC and n_mon > 0:
        if memory[2] > 0.0:
            for i in range(n_pairs):
                if e_j[i] > 0.0 and prev_energy[i] > 0.0:
                    p_ext[i] += (e_j[i] - prev_energy[i]) / dt - prev_rate[i]
        # the law acts at the closest pair of each (link, body) group; ties: the first
        best[:] = np.inf
        seen[:] = 0
        for i in range(n_pairs):
            best[pair_group[i]] = min(best[pair_group[i]], dist[i])
        for i in range(n_pairs):
            g = pair_group[i]
            winner[i] = 0
            if dist[i] <= best[g] and seen[g] == 0:
                winner[i] = 1
                seen[g] = 1
        for k in range(n_mon):
            i = mon[k]
            if ci[CI_HAS_DSEC_DMAX]:
                d_max = cf[CF_DSEC_DMAX]
            else:
                d_max = STABILITY_FRACTION / (inv_c[i] * dt) if inv_c[i] > 0.0 else math.inf
            damp, ok = _energy_rate_damping(
                p_ext[i], e_j[i], e_bar[i], e_bar_rate[i], v_proj[i] * v_proj[i], dt, paper, d_max, v_eps
            )
            if not v_proj[i] > 0.0:  # moving away: never damped
                damp = 0.0
                ok = True
            applies = winner[i] == 1 and damped[i] != 0 and closable[i] == 1
            d_dsec[i] = damp if applies else 0.0
            feasible[k] = 1.0 if ok else 0.0
        for i in range(n_pairs):
            if d_dsec[i] != 0.0:
                w_i = d_dsec[i] * v_proj[i]
                for k in range(nv):
                    tau_law[k] -= ju[i, k] * w_i
    bound = cf[CF_BEC_BOUND]
    if ci[CI_BEC_BOUND_DISTANCE] and n_mon > 0:
        bound = math.inf
        for k in range(n_mon):
            bound = min(bound, e_bar[mon[k]])
    if controller == C_BEC:
        rate = 0.0 if memory[0] == 0.0 else (bound - memory[1]) / dt
        p_total = 0.0
        for i in range(nv):
            p_total += v[i] * (tau_known[i] - grav[i])
        mass_weighted = ci[CI_BEC_MASS] == 1
        if ci[CI_HAS_BEC_DMAX]:
            d_max_b = cf[CF_BEC_DMAX]
        elif mass_weighted:
            d_max_b = STABILITY_FRACTION / dt
        else:
            d_max_b = STABILITY_FRACTION * lam_min / dt
        s_b = _dot(v, mv) if mass_weighted else _dot(v, v)
        d_bec, _ = _energy_rate_damping(p_total, ke, bound, rate, s_b, dt, paper, d_max_b, v_eps)
        for i in range(nv):
            tau_law[i] = -d_bec * mv[i] if mass_weighted else -d_bec * v[i]
    memory[0] = 1.0
    memory[1] = bound
    for i in range(n_pairs):
        p_law[i] = m_eff[i] * max(v_proj[i], 0.0) * _dot(minv_ju[i], tau_law)
    if controller == C_DSEC:
        memory[2] = 1.0
        for i in range(n_pairs):
            prev_energy[i] = e_j[i]
            prev_rate[i] = p_ext_model[i] + p_law[i]
            p_damp[i] = d_dsec[i] * v_proj[i] * v_proj[i]
    else:
        for i in range(n_pairs):
            p_damp[i] = -p_law[i]
    # actuator limits; a law whose torque is clipped could not be applied (infeasible step)
    saturated = False
    for i in range(nv):
        want = tau[i] + tau_law[i]
        tau_cmd[i] = min(max(want, -limits[i]), limits[i])
        if tau_cmd[i] != want and tau_law[i] != 0.0:
            saturated = True
    if saturated:
        feasible[:] = 0.0
    for k in range(n_mon):
        i = mon[k]
        mu = m_h[i] / (1.0 + m_h[i] * inv_c[i])
        f_imp[k] = max(v_rel[i], 0.0) * math.sqrt(k_c[i] * mu)
        m_r = 1.0 / inv_c[i]
        m_max = max(m_h[i], m_r)
        di[k] = (m_max / m_h[i]) * (m_max / m_r) * (f_imp[k] * f_imp[k] / k_c[i])

    # ---- contacts and integration over the step
    omega_max = 0.0
    for i in range(n_pairs):
        closing = max(v_rel[i], 0.0)
        if pair_contact[i] and dist[i] < 1.5 * closing * dt + cf[CF_MARGIN]:
            mu = 1.0 / (1.0 / body_mass[pair_body[i]] + inv[i])
            omega_max = max(omega_max, math.sqrt(k_contact[i] / mu))
    n_sub_f = math.ceil(omega_max * dt / cf[CF_SUB_RES])
    n_sub = int(min(max(n_sub_f, ci[CI_MIN_SUB]), max(ci[CI_MAX_SUB], ci[CI_MIN_SUB])))
    h = dt / n_sub
    for i in range(nv):
        tmp_nv[i] = tau_cmd[i] - bias[i] + (j_ee[0, i] * f_h[0] + j_ee[1, i] * f_h[1] + j_ee[2, i] * f_h[2])
    _solve(low, tmp_nv, acc_const)
    # pairs that can touch within this step: contact-enabled and within reach (a pair without a
    # contact law never carries force; one farther than SUBSTEP_REACH_M plus twice its closing in
    # a step cannot close the gap in the step: both keep f = 0, as in the reference)
    n_active = 0
    for i in range(n_pairs):
        dist_now[i] = dist[i]
        peak[i] = 0.0
        mean_f[i] = 0.0
        f[i] = 0.0
        if pair_contact[i] and dist[i] <= SUBSTEP_REACH_M + 2.0 * abs(v_rel[i]) * dt:
            active[n_active] = i
            n_active += 1
    v_sum[:] = 0.0
    any_dynamic = False
    for b in range(nb):
        if kin_rb[b] == 0:
            any_dynamic = True
    inv_n_sub = 1.0 / n_sub
    for _k in range(n_sub):
        for ia in range(n_active):
            i = active[ia]
            f[i] = k_lin[i] * max(-dist_now[i], 0.0)
            b = pair_body[i]
            if body_law[b] == LAW_HUNT_CROSSLEY:
                pen = -dist_now[i]
                if pen <= 0.0:
                    f[i] = 0.0
                else:
                    rate_pen = _dot(ju[i], v) - (
                        body_vel[b, 0] * dirs[i, 0] + body_vel[b, 1] * dirs[i, 1] + body_vel[b, 2] * dirs[i, 2]
                    )
                    kh, nh, alpha = body_law_params[b, 0], body_law_params[b, 1], body_law_params[b, 2]
                    f[i] = max(kh * pen**nh * (1.0 + 1.5 * alpha * rate_pen), 0.0)
            peak[i] = max(peak[i], f[i])
            mean_f[i] += f[i] * inv_n_sub
        for k in range(nv):
            dv[k] = acc_const[k]
        for ia in range(n_active):
            i = active[ia]
            if f[i] != 0.0:
                for k in range(nv):
                    dv[k] -= minv_ju[i, k] * f[i]
        for k in range(nv):
            v[k] += h * dv[k]
        if any_dynamic:
            f_body[:, :] = 0.0
            for ia in range(n_active):
                i = active[ia]
                if f[i] != 0.0:
                    for k in range(3):
                        f_body[pair_body[i], k] += dirs[i, k] * f[i]
            for b in range(nb):
                if kin_rb[b] != 0:
                    continue
                speed = 0.01
                if resistance[b] != 0.0:
                    speed = max(math.sqrt(body_vel[b, 0] ** 2 + body_vel[b, 1] ** 2), 0.01)
                for k in range(3):
                    f_tot = (
                        f_body[b, k]
                        + coupling_k[b] * (path_pos[b, k] - body_pos[b, k])
                        + coupling_d[b] * (path_vel[b, k] - body_vel[b, k])
                    )
                    if resistance[b] != 0.0 and k < 2:
                        f_tot -= resistance[b] * body_vel[b, k] / speed
                    acc_b = f_tot / body_mass[b] * axes_free[b, k]
                    body_vel[b, k] += h * acc_b
                    body_pos[b, k] += h * body_vel[b, k]
        for ia in range(n_active):
            i = active[ia]
            b = pair_body[i]
            rel = body_vel[b, 0] * dirs[i, 0] + body_vel[b, 1] * dirs[i, 1] + body_vel[b, 2] * dirs[i, 2] - _dot(ju[i], v)
            dist_now[i] += h * rel
        for k in range(nv):
            v_sum[k] += v[k]
    # configuration update along the mean velocity, the planar base by its SE(2) exponential
    q0x = q[ix] if has_base else 0.0
    q0y = q[iy] if has_base else 0.0
    for k in range(nv):
        q[k] = q[k] + (v_sum[k] * inv_n_sub) * dt
    if has_base:
        vx, vy, w = v_sum[ix] * inv_n_sub, v_sum[iy] * inv_n_sub, v_sum[iw] * inv_n_sub
        theta = w * dt
        if abs(theta) < 1e-9:
            dx_local, dy_local = vx * dt, vy * dt
        else:
            s_t, c_t = math.sin(theta), math.cos(theta)
            dx_local = (s_t * vx - (1.0 - c_t) * vy) / w
            dy_local = ((1.0 - c_t) * vx + s_t * vy) / w
        q[ix] = q0x + cy * dx_local - sy * dy_local
        q[iy] = q0y + sy * dx_local + cy * dy_local
    for i in range(n_pairs):
        last_force[i] = mean_f[i]
        for k in range(3):
            last_dir[i, k] = dirs[i, k]
            last_point[i, k] = rp[i, k]

    # ---- the logged row (engine.Simulator.log_columns order)
    if log:
        jid = ci[CI_FT_JID]
        r_j = rot[jid]
        for i in range(3):
            acc = pos[jid, i]
            for j in range(3):
                r_s[i, j] = r_j[i, 0] * ft_rf[0, j] + r_j[i, 1] * ft_rf[1, j] + r_j[i, 2] * ft_rf[2, j]
                acc += r_j[i, j] * ft_tf[j]
            p_s[i] = acc
        for k in range(3):
            force[k] = f_h[k]
            lever[k] = ee_p[k] - p_s[k]
        torque[0] = lever[1] * f_h[2] - lever[2] * f_h[1]
        torque[1] = lever[2] * f_h[0] - lever[0] * f_h[2]
        torque[2] = lever[0] * f_h[1] - lever[1] * f_h[0]
        for i in range(n_pairs):
            w_i = mean_f[i] * sensed[i]
            if w_i == 0.0:
                continue
            fc0, fc1, fc2 = -w_i * dirs[i, 0], -w_i * dirs[i, 1], -w_i * dirs[i, 2]
            force[0] += fc0
            force[1] += fc1
            force[2] += fc2
            a0, a1, a2 = rp[i, 0] - p_s[0], rp[i, 1] - p_s[1], rp[i, 2] - p_s[2]
            torque[0] += a1 * fc2 - a2 * fc1
            torque[1] += a2 * fc0 - a0 * fc2
            torque[2] += a0 * fc1 - a1 * fc0
        for j in range(3):
            wrench_f[j] = r_s[0, j] * force[0] + r_s[1, j] * force[1] + r_s[2, j] * force[2]
            wrench_t[j] = r_s[0, j] * torque[0] + r_s[1, j] * torque[1] + r_s[2, j] * torque[2]
        k = 0
        row[k] = t
        k += 1
        for xv in (q_log, v_log, tau_cmd):
            for i in range(nv):
                row[k + i] = xv[i]
            k += nv
        for x3 in (cmd, ee_p, ee_v, x_d, wrench_f, wrench_t, f_h):
            row[k] = x3[0]
            row[k + 1] = x3[1]
            row[k + 2] = x3[2]
            k += 3
        for b in range(nb):
            row[k] = snap_pos[b, 0]
            row[k + 1] = snap_pos[b, 1]
            row[k + 2] = snap_pos[b, 2]
            k += 3
        total = 0.0
        for i in range(n_pairs):
            row[k + i] = peak[i]
            total += peak[i]
        k += n_pairs
        row[k] = total
        k += 1
        for kk in range(n_mon):
            i = mon[kk]
            row[k + kk] = e_j[i]
            row[k + n_mon + kk] = e_bar[i]
            row[k + 2 * n_mon + kk] = d_dsec[i]
            row[k + 3 * n_mon + kk] = dist[i]
            row[k + 4 * n_mon + kk] = v_proj[i]
            row[k + 5 * n_mon + kk] = f_imp[kk]
            row[k + 6 * n_mon + kk] = di[kk]
            row[k + 7 * n_mon + kk] = feasible[kk]
            row[k + 8 * n_mon + kk] = p_ext[i]
            row[k + 9 * n_mon + kk] = p_damp[i]
            row[k + 10 * n_mon + kk] = 1.0 if d_dsec[i] > 0.0 else 0.0
            row[k + 11 * n_mon + kk] = e_bar_rate[i]
            row[k + 12 * n_mon + kk] = 1.0 if (damped[i] != 0 and closable[i] == 1) else 0.0
        k += 13 * n_mon
        row[k] = ke
        row[k + 1] = d_bec
        row[k + 2] = bound
    n_hits = 0
    for i in range(n_pairs):
        if peak[i] > 0.0:
            hits[n_hits] = i
            n_hits += 1
    memory[3] = n_hits
    # replayed people move on their own once the robot touches them
    for ih in range(n_hits):
        b = pair_body[hits[ih]]
        if until_contact[b] != 0 and released[b] == 0:
            for k in range(3):
                hold_pos[b, k] = body_pos[b, k]
            released[b] = 1
            kin_rb[b] = 0
    vmax = 0.0
    for i in range(nv):
        a = abs(v[i])
        if not math.isfinite(a):
            return math.inf
        vmax = max(vmax, a)
    return vmax


@njit(cache=True)
def step(
    ci: np.ndarray, cf: np.ndarray, fb: np.ndarray, fo: np.ndarray, fd: np.ndarray, ib: np.ndarray, io: np.ndarray,
    idim: np.ndarray, m_upper: np.ndarray, bias: np.ndarray, grav: np.ndarray, t: float, f_h: np.ndarray,
    goal_base: np.ndarray, cmd: np.ndarray, lam_min: float, row: np.ndarray, log: bool,
) -> float:  # fmt: skip
    """One control step (:func:`_step_impl`) on the packed buffers; returns max |v| after it."""
    return _step_impl(
        ci, cf, v1(ib, io, I_ARM_IDX), v1(ib, io, I_BASE_IDX), v1(fb, fo, F_BASE_GAIN), v1(fb, fo, F_BASE_LIM),
        v1(fb, fo, F_LIMITS), v2(fb, fo, fd, F_FT_RF), v1(fb, fo, F_FT_TF), v1(ib, io, I_PRIM_JOINT),
        v3(fb, fo, fd, F_PRIM_ROT), v2(fb, fo, fd, F_PRIM_OFF), v1(ib, io, I_PRIM_BOX), v1(fb, fo, F_PRIM_HALF_LEN),
        v1(fb, fo, F_PRIM_RADIUS), v2(fb, fo, fd, F_PRIM_HALF_EXT), v2(fb, fo, fd, F_PRIM_MASKS),
        v1(ib, io, I_PRIM_PLANAR_ONLY), v2(fb, fo, fd, F_PRIM_Z), v1(ib, io, I_PAIR_PRIM), v1(ib, io, I_PAIR_BODY),
        v1(ib, io, I_PAIR_GROUP), ci[CI_N_GROUPS], v1(ib, io, I_MON), v1(ib, io, I_DAMPED), v1(ib, io, I_PAIR_CONTACT),
        v1(fb, fo, F_E_MAX), v1(fb, fo, F_E_MIN), v1(fb, fo, F_LAM), v1(fb, fo, F_K_C), v1(fb, fo, F_M_H),
        v1(fb, fo, F_K_CONTACT), v1(fb, fo, F_K_LIN), v1(fb, fo, F_SENSED), v1(fb, fo, F_BODY_RADIUS),
        v1(fb, fo, F_BODY_MASS), v1(ib, io, I_BODY_LAW), v2(fb, fo, fd, F_LAW_PARAMS), v1(fb, fo, F_COUPLING_K),
        v1(fb, fo, F_COUPLING_D), v1(fb, fo, F_RESISTANCE), v2(fb, fo, fd, F_AXES_FREE), v1(fb, fo, F_Q_POSTURE),
        v2(fb, fo, fd, F_R_DES_BASE), v1(ib, io, I_UNTIL_CONTACT), v3(fb, fo, fd, F_ROT), v2(fb, fo, fd, F_POS),
        v2(fb, fo, fd, F_JAC), v2(fb, fo, fd, F_EE_R), v1(fb, fo, F_EE_P), v2(fb, fo, fd, F_J_EE),
        v2(fb, fo, fd, F_J_ANG), v1(fb, fo, F_EE_V), v2(fb, fo, fd, F_PATH_POS), v2(fb, fo, fd, F_PATH_VEL),
        v1(fb, fo, F_Q), v1(fb, fo, F_V), v2(fb, fo, fd, F_BODY_POS), v2(fb, fo, fd, F_BODY_VEL), v1(ib, io, I_KIN_RB),
        v1(ib, io, I_RELEASED), v2(fb, fo, fd, F_HOLD_POS), v1(fb, fo, F_MEMORY), v2(fb, fo, fd, F_FALLBACK),
        v1(fb, fo, F_PREV_ENERGY), v1(fb, fo, F_PREV_RATE), v1(fb, fo, F_LAST_FORCE), v2(fb, fo, fd, F_LAST_DIR),
        v2(fb, fo, fd, F_LAST_POINT), v1(fb, fo, F_PEAK), v1(fb, fo, F_V_REL), v1(ib, io, I_HITS), v1(fb, fo, F_WORK),
        v1(ib, io, I_IWORK), m_upper, bias, grav, t, f_h, goal_base, cmd, lam_min, row, log,
    )  # fmt: skip

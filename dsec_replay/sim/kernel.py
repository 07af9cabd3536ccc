"""The compiled control step of the simulator (numba), one run at a time.

:mod:`dsec_replay.sim.reference` is the plain-Python (numpy) implementation of the same step,
vectorized over a lockstep batch; this module computes the same quantities with scalar loops
compiled by numba, for one run, so that a control step costs microseconds instead of the
~1,400 numpy calls of the reference (the profile in docs/performance.md). The two are tested
against each other (tests/test_sim_kernel.py): same formulas, same order of operations where it
matters, equal to rounding.

Two entry points per control step, called by :mod:`dsec_replay.sim.compiled`:

* :func:`kinematics` — forward kinematics (joint placements), the stacked world Jacobian in
  Pinocchio's WORLD convention, the end effector's pose, Jacobians and velocity, and the
  Pinocchio configuration vector (for Pinocchio's mass matrix and bias torques, which stay
  Pinocchio's: they are one call of a few microseconds);
* :func:`step` — everything else of a control step: closest points, the control torque, the
  law (BEC or DSEC-Aware), actuator limits, impact force and Danger Index, the contact substeps
  with the bodies, the configuration update and the logged row.

Conventions are those of :mod:`dsec_replay.sim.engine` (world frame, SI units). Integer and
float settings travel in two small arrays (``ci``, ``cf``) whose slots are named by the
``CI_*`` / ``CF_*`` constants below.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# joint types of the forward kinematics
J_UNIVERSE, J_REVOLUTE, J_PRISMATIC, J_PLANAR = 0, 1, 2, 3

# integer settings (ci)
CI_NV, CI_CONTROLLER, CI_TRIGGER, CI_BEC_BOUND_DISTANCE, CI_BEC_MASS, CI_MIN_SUB, CI_MAX_SUB = range(7)
CI_IX, CI_IY, CI_IW, CI_HAS_DSEC_DMAX, CI_HAS_BEC_DMAX, CI_FT_JID, CI_N = range(7, 14)
# float settings (cf)
CF_DT, CF_K_TRANS, CF_D_TRANS, CF_K_ROT, CF_D_ROT, CF_JOINT_D, CF_POSTURE, CF_TOTAL_MASS = range(8)
CF_DSEC_DMAX, CF_BEC_DMAX, CF_V_EPS, CF_BEC_BOUND, CF_SUB_RES, CF_MARGIN, CF_N = range(8, 15)
# controllers
C_FI, C_BEC, C_DSEC = 0, 1, 2
# contact laws per body
LAW_NONE, LAW_LINEAR, LAW_HUNT_CROSSLEY = 0, 1, 2

COINCIDENT_TOLERANCE_M = 1e-9  # as model/distance.py
STABILITY_FRACTION = 0.5  # as physics/damping.py
INVERSE_MASS_EPS_PER_KG = 1e-9  # as physics/energy.py
#: Gap (m) beyond which a pair, plus twice its closing over a step, cannot touch within the step.
SUBSTEP_REACH_M = 0.05


@njit(cache=True)
def _mv(a: np.ndarray, x: np.ndarray) -> np.ndarray:
    """a @ x for a small matrix (numba's @ needs SciPy's BLAS)."""
    out = np.zeros(a.shape[0])
    for i in range(a.shape[0]):
        acc = 0.0
        for j in range(a.shape[1]):
            acc += a[i, j] * x[j]
        out[i] = acc
    return out


@njit(cache=True)
def _mtv(a: np.ndarray, x: np.ndarray) -> np.ndarray:
    """a.T @ x for a small matrix."""
    out = np.zeros(a.shape[1])
    for j in range(a.shape[1]):
        acc = 0.0
        for i in range(a.shape[0]):
            acc += a[i, j] * x[i]
        out[j] = acc
    return out


@njit(cache=True)
def _mm(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a @ b for small matrices."""
    out = np.zeros((a.shape[0], b.shape[1]))
    for i in range(a.shape[0]):
        for j in range(b.shape[1]):
            acc = 0.0
            for k in range(a.shape[1]):
                acc += a[i, k] * b[k, j]
            out[i, j] = acc
    return out


@njit(cache=True)
def _rotation_about(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rotation matrix of ``angle`` (rad) about the unit ``axis`` (Rodrigues)."""
    x, y, z = axis[0], axis[1], axis[2]
    c, s = math.cos(angle), math.sin(angle)
    t = 1.0 - c
    out = np.empty((3, 3))
    out[0, 0] = c + x * x * t
    out[0, 1] = x * y * t - z * s
    out[0, 2] = x * z * t + y * s
    out[1, 0] = y * x * t + z * s
    out[1, 1] = c + y * y * t
    out[1, 2] = y * z * t - x * s
    out[2, 0] = z * x * t - y * s
    out[2, 1] = z * y * t + x * s
    out[2, 2] = c + z * z * t
    return out


@njit(cache=True)
def kinematics(
    coords: np.ndarray,
    parent: np.ndarray,
    jtype: np.ndarray,
    axis: np.ndarray,
    place_r: np.ndarray,
    place_t: np.ndarray,
    idx_v: np.ndarray,
    q_plain: np.ndarray,
    v_plain: np.ndarray,
    q_cos: np.ndarray,
    q_sin: np.ndarray,
    v_trig: np.ndarray,
    ee_jid: int,
    ee_rf: np.ndarray,
    ee_tf: np.ndarray,
    ee_mask: np.ndarray,
    v: np.ndarray,
    rot: np.ndarray,
    pos: np.ndarray,
    jac: np.ndarray,
    q_pin: np.ndarray,
    ee_r: np.ndarray,
    ee_p: np.ndarray,
    j_ee: np.ndarray,
    j_ang: np.ndarray,
    ee_v: np.ndarray,
) -> None:
    """Joint placements ``rot``/``pos`` (nj, 3, 3)/(nj, 3), world Jacobian ``jac`` (6, nv), the
    Pinocchio configuration ``q_pin`` (nq,) and the end effector: rotation, position, translational
    and angular Jacobians (3, nv) and velocity (3,), all written in place."""
    nj = parent.shape[0]
    nv = coords.shape[0]
    rot[0] = np.eye(3)
    pos[0] = 0.0
    jac[:, :] = 0.0
    for j in range(1, nj):
        p = parent[j]
        rp = _mm(rot[p], place_r[j])
        tp = pos[p] + _mv(rot[p], place_t[j])
        iv = idx_v[j]
        kind = jtype[j]
        if kind == J_REVOLUTE:
            rot[j] = _mm(rp, _rotation_about(axis[j], coords[iv]))
            pos[j] = tp
            w = _mv(rot[j], axis[j])
            jac[3, iv], jac[4, iv], jac[5, iv] = w[0], w[1], w[2]
            o = pos[j]
            jac[0, iv] = o[1] * w[2] - o[2] * w[1]
            jac[1, iv] = o[2] * w[0] - o[0] * w[2]
            jac[2, iv] = o[0] * w[1] - o[1] * w[0]
        elif kind == J_PRISMATIC:
            rot[j] = rp
            pos[j] = tp + _mv(rp, axis[j] * coords[iv])
            u = _mv(rp, axis[j])
            jac[0, iv], jac[1, iv], jac[2, iv] = u[0], u[1], u[2]
        else:  # planar: (x, y) in the parent joint frame, then yaw about z
            c, s = math.cos(coords[iv + 2]), math.sin(coords[iv + 2])
            rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
            rot[j] = _mm(rp, rz)
            pos[j] = tp + _mv(rp, np.array([coords[iv], coords[iv + 1], 0.0]))
            r = rot[j]
            for k in range(3):
                jac[k, iv] = r[k, 0]
                jac[k, iv + 1] = r[k, 1]
            w = r[:, 2].copy()
            jac[3, iv + 2], jac[4, iv + 2], jac[5, iv + 2] = w[0], w[1], w[2]
            o = pos[j]
            jac[0, iv + 2] = o[1] * w[2] - o[2] * w[1]
            jac[1, iv + 2] = o[2] * w[0] - o[0] * w[2]
            jac[2, iv + 2] = o[0] * w[1] - o[1] * w[0]
    for k in range(q_plain.shape[0]):
        q_pin[q_plain[k]] = coords[v_plain[k]]
    for k in range(q_cos.shape[0]):
        q_pin[q_cos[k]] = math.cos(coords[v_trig[k]])
        q_pin[q_sin[k]] = math.sin(coords[v_trig[k]])
    ee_r[:, :] = _mm(rot[ee_jid], ee_rf)
    ee_p[:] = pos[ee_jid] + _mv(rot[ee_jid], ee_tf)
    _point_jacobian(jac, ee_mask, ee_p, j_ee)
    for a in range(3):
        for i in range(nv):
            j_ang[a, i] = jac[3 + a, i] * ee_mask[i]
    for a in range(3):
        acc = 0.0
        for i in range(nv):
            acc += j_ee[a, i] * v[i]
        ee_v[a] = acc


@njit(cache=True)
def place_bodies(
    path_pos: np.ndarray,
    path_vel: np.ndarray,
    kin_rb: np.ndarray,
    released: np.ndarray,
    hold_pos: np.ndarray,
    attached: np.ndarray,
    attach_axes: np.ndarray,
    attach_off: np.ndarray,
    ee_p: np.ndarray,
    ee_v: np.ndarray,
    body_pos: np.ndarray,
    body_vel: np.ndarray,
) -> None:
    """The bodies at the start of a step, given their paths: kinematic ones on their path,
    released ones pulled towards where they were released, attached ones at the end effector
    along their follow axes (``path_pos``/``path_vel`` become the coupling targets)."""
    for b in range(body_pos.shape[0]):
        if kin_rb[b]:
            body_pos[b] = path_pos[b]
            body_vel[b] = path_vel[b]
        if released[b]:
            path_pos[b] = hold_pos[b]
            path_vel[b] = 0.0
        if attached[b]:
            for k in range(3):
                if attach_axes[b, k]:
                    body_pos[b, k] = ee_p[k] + attach_off[b, k]
                    body_vel[b, k] = ee_v[k]
                else:
                    body_pos[b, k] = path_pos[b, k]
                    body_vel[b, k] = path_vel[b, k]


@njit(cache=True)
def prepare(
    coords: np.ndarray,
    parent: np.ndarray,
    jtype: np.ndarray,
    axis: np.ndarray,
    place_r: np.ndarray,
    place_t: np.ndarray,
    idx_v: np.ndarray,
    q_plain: np.ndarray,
    v_plain: np.ndarray,
    q_cos: np.ndarray,
    q_sin: np.ndarray,
    v_trig: np.ndarray,
    ee_jid: int,
    ee_rf: np.ndarray,
    ee_tf: np.ndarray,
    ee_mask: np.ndarray,
    v: np.ndarray,
    rot: np.ndarray,
    pos: np.ndarray,
    jac: np.ndarray,
    q_pin: np.ndarray,
    ee_r: np.ndarray,
    ee_p: np.ndarray,
    j_ee: np.ndarray,
    j_ang: np.ndarray,
    ee_v: np.ndarray,
    path_pos: np.ndarray,
    path_vel: np.ndarray,
    kin_rb: np.ndarray,
    released: np.ndarray,
    hold_pos: np.ndarray,
    attached: np.ndarray,
    attach_axes: np.ndarray,
    attach_off: np.ndarray,
    body_pos: np.ndarray,
    body_vel: np.ndarray,
) -> None:
    """The start of a control step in one call: :func:`kinematics`, then :func:`place_bodies`."""
    kinematics(
        coords, parent, jtype, axis, place_r, place_t, idx_v, q_plain, v_plain, q_cos, q_sin, v_trig, ee_jid, ee_rf, ee_tf,
        ee_mask, v, rot, pos, jac, q_pin, ee_r, ee_p, j_ee, j_ang, ee_v,
    )  # fmt: skip
    place_bodies(path_pos, path_vel, kin_rb, released, hold_pos, attached, attach_axes, attach_off, ee_p, ee_v, body_pos, body_vel)


@njit(cache=True)
def _point_jacobian(jac: np.ndarray, mask: np.ndarray, p: np.ndarray, out: np.ndarray) -> None:
    """Translational Jacobian (3, nv) of the world point ``p`` on a body moved by ``mask``'s DOFs."""
    for i in range(jac.shape[1]):
        m = mask[i]
        wx, wy, wz = jac[3, i] * m, jac[4, i] * m, jac[5, i] * m
        out[0, i] = jac[0, i] * m + (wy * p[2] - wz * p[1])
        out[1, i] = jac[1, i] * m + (wz * p[0] - wx * p[2])
        out[2, i] = jac[2, i] * m + (wx * p[1] - wy * p[0])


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
def step(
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

    # ---- mass matrix (Pinocchio's crba fills the upper triangle) and its factor
    m = np.empty((nv, nv))
    for i in range(nv):
        for j in range(nv):
            m[i, j] = m_upper[i, j] if j >= i else m_upper[j, i]
    low = np.empty((nv, nv))
    _cholesky(m, low)

    snap_pos = body_pos.copy()
    q_log = q.copy()
    v_log = v.copy()

    # ---- nominal control torque
    yaw = q[iw] if has_base else 0.0
    cy, sy = math.cos(yaw), math.sin(yaw)
    base_r = np.eye(3)
    base_t = np.zeros(3)
    if has_base:
        base_r[0, 0], base_r[0, 1], base_r[1, 0], base_r[1, 1] = cy, -sy, sy, cy
        base_t[0], base_t[1] = q[ix], q[iy]
    x_d = base_t + _mv(base_r, goal_base)
    r_des = _mm(base_r, r_des_base)
    v_xd = np.zeros(3)  # velocity of the base-fixed point x_d
    wz = 0.0
    if has_base:
        wz = v[iw]
        lin = _mv(base_r, np.array([v[ix], v[iy], 0.0]))
        v_xd[0] = lin[0] - wz * (x_d[1] - base_t[1])
        v_xd[1] = lin[1] + wz * (x_d[0] - base_t[0])
    f_task = cf[CF_K_TRANS] * (x_d - ee_p) - cf[CF_D_TRANS] * (ee_v - v_xd)
    omega_ee = _mv(j_ang, v)
    e = _mm(r_des, ee_r.T)
    rot_err = 0.5 * np.array([e[2, 1] - e[1, 2], e[0, 2] - e[2, 0], e[1, 0] - e[0, 1]])
    omega_base = np.array([0.0, 0.0, wz])
    m_task = cf[CF_K_ROT] * rot_err - cf[CF_D_ROT] * (omega_ee - omega_base)
    tau_arm = _mtv(j_ee, f_task) + _mtv(j_ang, m_task)
    tau = np.zeros(nv)
    for k in range(arm_idx.shape[0]):
        i = arm_idx[k]
        tau[i] = tau_arm[i] + grav[i]
        tau[i] += -cf[CF_JOINT_D] * v[i] + cf[CF_POSTURE] * (q_posture[k] - q[i])
    for k in range(base_idx.shape[0]):
        i = base_idx[k]
        tau[i] = min(max(base_gain[k] * (cmd[k] - v[i]), -base_lim[k]), base_lim[k])

    # ---- the wrist sensor's force (last step's contacts beyond it + intent force)
    f_ft = f_h.copy()
    for i in range(n_pairs):
        w_i = last_force[i] * sensed[i]
        if w_i != 0.0:
            for k in range(3):
                f_ft[k] -= w_i * last_dir[i, k]
    tau_known = tau + _mtv(j_ee, f_ft)
    a_free = np.empty(nv)
    _solve(low, tau_known - bias, a_free)

    # ---- closest points and point Jacobians of every pair
    prim_r = np.empty((n_prims, 3, 3))
    prim_t = np.empty((n_prims, 3))
    for p in range(n_prims):
        lr = rot[prim_joint[p]]
        prim_r[p] = _mm(lr, prim_rot[p])
        prim_t[p] = pos[prim_joint[p]] + _mv(lr, prim_off[p])
    rp = np.empty((n_pairs, 3))
    dist = np.empty(n_pairs)
    dirs = np.empty((n_pairs, 3))
    for i in range(n_pairs):
        p = pair_prim[i]
        b = pair_body[i]
        pt = body_pos[b]
        rad = body_radius[b]
        if prim_box[p]:
            r = prim_r[p]
            half = prim_half_ext[p]
            local = _mtv(r, pt - prim_t[p])
            clamped = np.minimum(np.maximum(local, -half), half)
            diff = local - clamped
            core = math.sqrt(diff[0] * diff[0] + diff[1] * diff[1] + diff[2] * diff[2])
            if core < COINCIDENT_TOLERANCE_M:
                depth_faces = half - np.abs(local)
                ax = 0
                for k in range(1, 3):
                    if depth_faces[k] < depth_faces[ax]:
                        ax = k
                sign = 1.0 if local[ax] >= 0.0 else -1.0
                dir_loc = np.zeros(3)
                dir_loc[ax] = sign
                robot_loc = local.copy()
                robot_loc[ax] = sign * half[ax]
                signed = -depth_faces[ax]
            else:
                dir_loc = diff / core
                robot_loc = clamped
                signed = core
            d = _mv(r, dir_loc)
            dirs[i] = d
            rp[i] = _mv(r, robot_loc) + prim_t[p]
            dist[i] = signed - rad
        else:
            half_len = prim_half_len[p]
            rad_p = prim_radius[p]
            a = 0.0
            c = 0.0
            for k in range(3):
                ra = prim_t[p, k] - half_len * prim_r[p, k, 2]
                d1 = (prim_t[p, k] + half_len * prim_r[p, k, 2]) - ra
                a += d1 * d1
                c += d1 * (ra - pt[k])
            s = 0.0
            if not a <= 1e-24:
                s = min(max(-c / a, 0.0), 1.0)
            core_sq = 0.0
            for k in range(3):
                ra = prim_t[p, k] - half_len * prim_r[p, k, 2]
                rb = prim_t[p, k] + half_len * prim_r[p, k, 2]
                rc = ra + s * (rb - ra)
                rp[i, k] = rc  # the core point for now
                dirs[i, k] = pt[k] - rc
                core_sq += dirs[i, k] * dirs[i, k]
            core = math.sqrt(core_sq)
            if core < COINCIDENT_TOLERANCE_M:
                norm = math.sqrt(fallback[i, 0] ** 2 + fallback[i, 1] ** 2 + fallback[i, 2] ** 2)
                usable = math.isfinite(norm) and norm > 1e-12
                for k in range(3):
                    dirs[i, k] = (fallback[i, k] / norm) if usable else (1.0 if k == 0 else 0.0)
            else:
                for k in range(3):
                    dirs[i, k] = dirs[i, k] / core
            for k in range(3):
                rp[i, k] += rad_p * dirs[i, k]
            dist[i] = core - rad_p - rad
    fallback[:, :] = dirs

    # ---- per-pair physics
    pj = np.empty((3, nv))
    ju = np.empty((n_pairs, nv))
    minv_ju = np.empty((n_pairs, nv))
    inv = np.empty(n_pairs)
    v_proj = np.empty(n_pairs)
    inv_c = np.empty(n_pairs)
    m_eff = np.empty(n_pairs)
    e_j = np.zeros(n_pairs)
    e_bar = np.empty(n_pairs)
    e_bar_rate = np.zeros(n_pairs)
    closable = np.empty(n_pairs, dtype=np.bool_)
    for i in range(n_pairs):
        p = pair_prim[i]
        b = pair_body[i]
        _point_jacobian(jac, prim_masks[p], rp[i], pj)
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
        inv_c[i] = max(inv[i], 1.0 / total_mass)
        m_eff[i] = 1.0 / inv_c[i]
        sp = max(v_proj[i], 0.0)
        if not inv_c[i] < INVERSE_MASS_EPS_PER_KG:
            e_j[i] = 0.5 * sp * sp / inv_c[i]
        dd = max(dist[i], 0.0)
        e_bar[i] = e_max[i] * -math.expm1(-lam[i] * dd) + e_min[i]
        if dist[i] > 0.0:
            e_bar_rate[i] = e_max[i] * lam[i] * math.exp(-lam[i] * dd) * -v_rel[i]
        if prim_planar_only[p]:
            bz = body_pos[b, 2]
            br = body_radius[b]
            gap = max(bz - br - prim_z[p, 1], prim_z[p, 0] - (bz + br))
            closable[i] = gap <= 0.0
        else:
            closable[i] = True
    d_dsec = np.zeros(n_pairs)
    feasible = np.ones(n_mon)
    tau_law = np.zeros(nv)
    mv = _mv(m, v)
    ke = 0.5 * _dot(v, mv)
    d_bec = 0.0
    p_ext_model = np.empty(n_pairs)
    for i in range(n_pairs):
        p_ext_model[i] = m_eff[i] * max(v_proj[i], 0.0) * _dot(ju[i], a_free)
    p_ext = p_ext_model.copy()
    if controller == C_DSEC and n_mon > 0:
        if memory[2] > 0.0:
            for i in range(n_pairs):
                if e_j[i] > 0.0 and prev_energy[i] > 0.0:
                    p_ext[i] += (e_j[i] - prev_energy[i]) / dt - prev_rate[i]
        # the law acts at the closest pair of each (link, body) group; ties: the first
        best = np.full(n_groups, np.inf)
        for i in range(n_pairs):
            best[pair_group[i]] = min(best[pair_group[i]], dist[i])
        seen = np.zeros(n_groups, dtype=np.bool_)
        winner = np.zeros(n_pairs, dtype=np.bool_)
        for i in range(n_pairs):
            g = pair_group[i]
            if dist[i] <= best[g] and not seen[g]:
                winner[i] = True
                seen[g] = True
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
            applies = winner[i] and damped[i] and closable[i]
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
        p_total = _dot(v, tau_known - grav)
        mass_weighted = ci[CI_BEC_MASS] == 1
        if ci[CI_HAS_BEC_DMAX]:
            d_max_b = cf[CF_BEC_DMAX]
        elif mass_weighted:
            d_max_b = STABILITY_FRACTION / dt
        else:
            d_max_b = STABILITY_FRACTION * lam_min / dt
        s_b = _dot(v, mv) if mass_weighted else _dot(v, v)
        d_bec, _ = _energy_rate_damping(p_total, ke, bound, rate, s_b, dt, paper, d_max_b, v_eps)
        tau_law = -d_bec * mv if mass_weighted else -d_bec * v
    memory[0] = 1.0
    memory[1] = bound
    p_law = np.empty(n_pairs)
    for i in range(n_pairs):
        p_law[i] = m_eff[i] * max(v_proj[i], 0.0) * _dot(minv_ju[i], tau_law)
    p_damp = np.empty(n_pairs)
    if controller == C_DSEC:
        prev_energy[:] = e_j
        memory[2] = 1.0
        for i in range(n_pairs):
            prev_rate[i] = p_ext_model[i] + p_law[i]
            p_damp[i] = d_dsec[i] * v_proj[i] * v_proj[i]
    else:
        p_damp[:] = -p_law
    # actuator limits; a law whose torque is clipped could not be applied (infeasible step)
    tau_cmd = np.empty(nv)
    saturated = False
    for i in range(nv):
        want = tau[i] + tau_law[i]
        tau_cmd[i] = min(max(want, -limits[i]), limits[i])
        if tau_cmd[i] != want and tau_law[i] != 0.0:
            saturated = True
    if saturated:
        feasible[:] = 0.0
    f_imp = np.empty(n_mon)
    di = np.empty(n_mon)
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
    rhs = tau_cmd - bias + _mtv(j_ee, f_h)
    acc_const = np.empty(nv)
    _solve(low, rhs, acc_const)
    dist_now = dist.copy()
    peak[:] = 0.0
    mean_f = np.zeros(n_pairs)
    v_sum = np.zeros(nv)
    f = np.empty(n_pairs)
    f_body = np.empty((nb, 3))
    any_dynamic = False
    for b in range(nb):
        if not kin_rb[b]:
            any_dynamic = True
    # pairs that can touch within this step: contact-enabled and within reach (a pair without a
    # contact law never carries force; one farther than SUBSTEP_REACH_M plus twice its closing in
    # a step cannot close the gap in the step: both keep f = 0, as in the reference)
    active = np.empty(n_pairs, dtype=np.int64)
    n_active = 0
    for i in range(n_pairs):
        if pair_contact[i] and dist[i] <= SUBSTEP_REACH_M + 2.0 * abs(v_rel[i]) * dt:
            active[n_active] = i
            n_active += 1
    f[:] = 0.0
    dv = np.empty(nv)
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
                if kin_rb[b]:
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
    v_mean = v_sum * inv_n_sub
    q_new = q + v_mean * dt
    if has_base:
        vx, vy, w = v_mean[ix], v_mean[iy], v_mean[iw]
        theta = w * dt
        if abs(theta) < 1e-9:
            dx_local, dy_local = vx * dt, vy * dt
        else:
            s_t, c_t = math.sin(theta), math.cos(theta)
            dx_local = (s_t * vx - (1.0 - c_t) * vy) / w
            dy_local = ((1.0 - c_t) * vx + s_t * vy) / w
        q_new[ix] = q[ix] + cy * dx_local - sy * dy_local
        q_new[iy] = q[iy] + sy * dx_local + cy * dy_local
    q[:] = q_new
    last_force[:] = mean_f
    last_dir[:, :] = dirs
    last_point[:, :] = rp

    # ---- the logged row (engine.Simulator.log_columns order)
    if log:
        jid = ci[CI_FT_JID]
        r_j = rot[jid]
        r_s = _mm(r_j, ft_rf)
        p_s = pos[jid] + _mv(r_j, ft_tf)
        force = f_h.copy()
        lever = ee_p - p_s
        torque = np.array(
            [lever[1] * f_h[2] - lever[2] * f_h[1], lever[2] * f_h[0] - lever[0] * f_h[2], lever[0] * f_h[1] - lever[1] * f_h[0]]
        )
        for i in range(n_pairs):
            fc = -(mean_f[i] * sensed[i]) * dirs[i]
            force += fc
            arm = rp[i] - p_s
            torque[0] += arm[1] * fc[2] - arm[2] * fc[1]
            torque[1] += arm[2] * fc[0] - arm[0] * fc[2]
            torque[2] += arm[0] * fc[1] - arm[1] * fc[0]
        k = 0
        row[k] = t
        k += 1
        for xv in (q_log, v_log, tau_cmd):
            row[k : k + nv] = xv
            k += nv
        for x3 in (cmd, ee_p, ee_v, x_d, _mtv(r_s, force), _mtv(r_s, torque), f_h):
            row[k : k + 3] = x3
            k += 3
        for b in range(nb):
            row[k : k + 3] = snap_pos[b]
            k += 3
        row[k : k + n_pairs] = peak
        k += n_pairs
        row[k] = peak.sum()
        k += 1
        for key in range(13):
            for kk in range(n_mon):
                i = mon[kk]
                if key == 0:
                    x = e_j[i]
                elif key == 1:
                    x = e_bar[i]
                elif key == 2:
                    x = d_dsec[i]
                elif key == 3:
                    x = dist[i]
                elif key == 4:
                    x = v_proj[i]
                elif key == 5:
                    x = f_imp[kk]
                elif key == 6:
                    x = di[kk]
                elif key == 7:
                    x = feasible[kk]
                elif key == 8:
                    x = p_ext[i]
                elif key == 9:
                    x = p_damp[i]
                elif key == 10:
                    x = 1.0 if d_dsec[i] > 0.0 else 0.0
                elif key == 11:
                    x = e_bar_rate[i]
                else:
                    x = 1.0 if (damped[i] and closable[i]) else 0.0
                row[k] = x
                k += 1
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
        if until_contact[b] and not released[b]:
            hold_pos[b] = body_pos[b]
            released[b] = True
            kin_rb[b] = False
    vmax = 0.0
    for i in range(nv):
        a = abs(v[i])
        if not math.isfinite(a):
            return math.inf
        vmax = max(vmax, a)
    return vmax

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
CI_IX, CI_IY, CI_IW, CI_HAS_DSEC_DMAX, CI_HAS_BEC_DMAX, CI_FT_JID, CI_EE_JID, CI_N_GROUPS, CI_N = range(7, 16)
# float settings (cf)
CF_DT, CF_K_TRANS, CF_D_TRANS, CF_K_ROT, CF_D_ROT, CF_JOINT_D, CF_POSTURE, CF_TOTAL_MASS = range(8)
CF_DSEC_DMAX, CF_BEC_DMAX, CF_V_EPS, CF_BEC_BOUND, CF_SUB_RES, CF_MARGIN, CF_N = range(8, 15)
# slots of the packed float (F_*) and int (I_*) buffers: every fixed argument of the kernels
F_BASE_GAIN = 0
F_BASE_LIM = 1
F_LIMITS = 2
F_FT_RF = 3
F_FT_TF = 4
F_PRIM_ROT = 5
F_PRIM_OFF = 6
F_PRIM_HALF_LEN = 7
F_PRIM_RADIUS = 8
F_PRIM_HALF_EXT = 9
F_PRIM_MASKS = 10
F_PRIM_Z = 11
F_E_MAX = 12
F_E_MIN = 13
F_LAM = 14
F_K_C = 15
F_M_H = 16
F_K_CONTACT = 17
F_K_LIN = 18
F_SENSED = 19
F_BODY_RADIUS = 20
F_BODY_MASS = 21
F_LAW_PARAMS = 22
F_COUPLING_K = 23
F_COUPLING_D = 24
F_RESISTANCE = 25
F_AXES_FREE = 26
F_Q_POSTURE = 27
F_R_DES_BASE = 28
F_ROT = 29
F_POS = 30
F_JAC = 31
F_EE_R = 32
F_EE_P = 33
F_J_EE = 34
F_J_ANG = 35
F_EE_V = 36
F_PATH_POS = 37
F_PATH_VEL = 38
F_Q = 39
F_V = 40
F_BODY_POS = 41
F_BODY_VEL = 42
F_HOLD_POS = 43
F_MEMORY = 44
F_FALLBACK = 45
F_PREV_ENERGY = 46
F_PREV_RATE = 47
F_LAST_FORCE = 48
F_LAST_DIR = 49
F_LAST_POINT = 50
F_PEAK = 51
F_V_REL = 52
F_WORK = 53
F_TREE_AXIS = 54
F_TREE_PLACE_R = 55
F_TREE_PLACE_T = 56
F_EE_RF = 57
F_EE_TF = 58
F_EE_MASK = 59
F_Q_PIN = 60
F_ATTACH_OFF = 61
F_N = 62
I_ARM_IDX = 0
I_BASE_IDX = 1
I_PRIM_JOINT = 2
I_PRIM_BOX = 3
I_PRIM_PLANAR_ONLY = 4
I_PAIR_PRIM = 5
I_PAIR_BODY = 6
I_PAIR_GROUP = 7
I_MON = 8
I_DAMPED = 9
I_PAIR_CONTACT = 10
I_BODY_LAW = 11
I_UNTIL_CONTACT = 12
I_KIN_RB = 13
I_RELEASED = 14
I_HITS = 15
I_IWORK = 16
I_TREE_PARENT = 17
I_TREE_JTYPE = 18
I_TREE_IDX_V = 19
I_Q_PLAIN = 20
I_V_PLAIN = 21
I_Q_COS = 22
I_Q_SIN = 23
I_V_TRIG = 24
I_ATTACHED = 25
I_ATTACH_AXES = 26
I_N = 27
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
def _prepare_impl(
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

    # ---- mass matrix (Pinocchio's crba fills the upper triangle) and its factor
    for i in range(nv):
        for j in range(nv):
            m[i, j] = m_upper[i, j] if j >= i else m_upper[j, i]
    _cholesky(m, low)

    snap_pos[:, :] = body_pos
    q_log[:] = q
    v_log[:] = v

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
    f_ft[:] = f_h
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
    for p in range(n_prims):
        lr = rot[prim_joint[p]]
        lt = pos[prim_joint[p]]
        for i in range(3):
            acc_t = lt[i]
            for j in range(3):
                prim_r[p, i, j] = lr[i, 0] * prim_rot[p, 0, j] + lr[i, 1] * prim_rot[p, 1, j] + lr[i, 2] * prim_rot[p, 2, j]
                acc_t += lr[i, j] * prim_off[p, j]
            prim_t[p, i] = acc_t
    for i in range(n_pairs):
        p = pair_prim[i]
        b = pair_body[i]
        rad = body_radius[b]
        if prim_box[p]:
            # the point in the box frame, clamped to the box
            lx0 = 0.0
            lx1 = 0.0
            lx2 = 0.0
            for k in range(3):
                dk = body_pos[b, k] - prim_t[p, k]
                lx0 += prim_r[p, k, 0] * dk
                lx1 += prim_r[p, k, 1] * dk
                lx2 += prim_r[p, k, 2] * dk
            local = (lx0, lx1, lx2)
            h0, h1, h2 = prim_half_ext[p, 0], prim_half_ext[p, 1], prim_half_ext[p, 2]
            c0 = min(max(lx0, -h0), h0)
            c1 = min(max(lx1, -h1), h1)
            c2 = min(max(lx2, -h2), h2)
            e0, e1, e2 = lx0 - c0, lx1 - c1, lx2 - c2
            core = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
            if core < COINCIDENT_TOLERANCE_M:
                # inside: the face with the least depth (ties: the first axis)
                depth0, depth1, depth2 = h0 - abs(lx0), h1 - abs(lx1), h2 - abs(lx2)
                ax = 0
                dmin = depth0
                if depth1 < dmin:
                    ax, dmin = 1, depth1
                if depth2 < dmin:
                    ax, dmin = 2, depth2
                sign = 1.0 if local[ax] >= 0.0 else -1.0
                dl0 = sign if ax == 0 else 0.0
                dl1 = sign if ax == 1 else 0.0
                dl2 = sign if ax == 2 else 0.0
                r0 = sign * h0 if ax == 0 else lx0
                r1 = sign * h1 if ax == 1 else lx1
                r2 = sign * h2 if ax == 2 else lx2
                signed = -dmin
            else:
                dl0, dl1, dl2 = e0 / core, e1 / core, e2 / core
                r0, r1, r2 = c0, c1, c2
                signed = core
            for k in range(3):
                dirs[i, k] = prim_r[p, k, 0] * dl0 + prim_r[p, k, 1] * dl1 + prim_r[p, k, 2] * dl2
                rp[i, k] = (prim_r[p, k, 0] * r0 + prim_r[p, k, 1] * r1 + prim_r[p, k, 2] * r2) + prim_t[p, k]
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
                c += d1 * (ra - body_pos[b, k])
            s = 0.0
            if not a <= 1e-24:
                s = min(max(-c / a, 0.0), 1.0)
            core_sq = 0.0
            for k in range(3):
                ra = prim_t[p, k] - half_len * prim_r[p, k, 2]
                rb = prim_t[p, k] + half_len * prim_r[p, k, 2]
                rc = ra + s * (rb - ra)
                rp[i, k] = rc  # the core point for now
                dirs[i, k] = body_pos[b, k] - rc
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
    inv_total = 1.0 / total_mass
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
            hold_pos[b] = body_pos[b]
            released[b] = 1
            kin_rb[b] = 0
    vmax = 0.0
    for i in range(nv):
        a = abs(v[i])
        if not math.isfinite(a):
            return math.inf
        vmax = max(vmax, a)
    return vmax


@njit(cache=True, inline="always")
def _v1(buf: np.ndarray, off: np.ndarray, k: int) -> np.ndarray:
    return buf[off[k] : off[k + 1]]


@njit(cache=True, inline="always")
def _v2(buf: np.ndarray, off: np.ndarray, dims: np.ndarray, k: int) -> np.ndarray:
    return buf[off[k] : off[k + 1]].reshape((dims[k, 0], dims[k, 1]))


@njit(cache=True, inline="always")
def _v3(buf: np.ndarray, off: np.ndarray, dims: np.ndarray, k: int) -> np.ndarray:
    return buf[off[k] : off[k + 1]].reshape((dims[k, 0], dims[k, 1], dims[k, 2]))


@njit(cache=True)
def prepare(ci: np.ndarray, fb: np.ndarray, fo: np.ndarray, fd: np.ndarray, ib: np.ndarray, io: np.ndarray, idim: np.ndarray) -> None:
    """The start of a control step (:func:`kinematics`, then :func:`place_bodies`) on the packed
    buffers (see :class:`dsec_replay.sim.compiled.Packed`)."""
    _prepare_impl(
        _v1(fb, fo, F_Q), _v1(ib, io, I_TREE_PARENT), _v1(ib, io, I_TREE_JTYPE), _v2(fb, fo, fd, F_TREE_AXIS),
        _v3(fb, fo, fd, F_TREE_PLACE_R), _v2(fb, fo, fd, F_TREE_PLACE_T), _v1(ib, io, I_TREE_IDX_V), _v1(ib, io, I_Q_PLAIN),
        _v1(ib, io, I_V_PLAIN), _v1(ib, io, I_Q_COS), _v1(ib, io, I_Q_SIN), _v1(ib, io, I_V_TRIG), ci[CI_EE_JID],
        _v2(fb, fo, fd, F_EE_RF), _v1(fb, fo, F_EE_TF), _v1(fb, fo, F_EE_MASK), _v1(fb, fo, F_V), _v3(fb, fo, fd, F_ROT),
        _v2(fb, fo, fd, F_POS), _v2(fb, fo, fd, F_JAC), _v1(fb, fo, F_Q_PIN), _v2(fb, fo, fd, F_EE_R), _v1(fb, fo, F_EE_P),
        _v2(fb, fo, fd, F_J_EE), _v2(fb, fo, fd, F_J_ANG), _v1(fb, fo, F_EE_V), _v2(fb, fo, fd, F_PATH_POS),
        _v2(fb, fo, fd, F_PATH_VEL), _v1(ib, io, I_KIN_RB), _v1(ib, io, I_RELEASED), _v2(fb, fo, fd, F_HOLD_POS),
        _v1(ib, io, I_ATTACHED), _v2(ib, io, idim, I_ATTACH_AXES), _v2(fb, fo, fd, F_ATTACH_OFF), _v2(fb, fo, fd, F_BODY_POS),
        _v2(fb, fo, fd, F_BODY_VEL),
    )  # fmt: skip


@njit(cache=True)
def step(
    ci: np.ndarray, cf: np.ndarray, fb: np.ndarray, fo: np.ndarray, fd: np.ndarray, ib: np.ndarray, io: np.ndarray,
    idim: np.ndarray, m_upper: np.ndarray, bias: np.ndarray, grav: np.ndarray, t: float, f_h: np.ndarray,
    goal_base: np.ndarray, cmd: np.ndarray, lam_min: float, row: np.ndarray, log: bool,
) -> float:  # fmt: skip
    """One control step (:func:`_step_impl`) on the packed buffers; returns max |v| after it."""
    return _step_impl(
        ci, cf, _v1(ib, io, I_ARM_IDX), _v1(ib, io, I_BASE_IDX), _v1(fb, fo, F_BASE_GAIN), _v1(fb, fo, F_BASE_LIM),
        _v1(fb, fo, F_LIMITS), _v2(fb, fo, fd, F_FT_RF), _v1(fb, fo, F_FT_TF), _v1(ib, io, I_PRIM_JOINT),
        _v3(fb, fo, fd, F_PRIM_ROT), _v2(fb, fo, fd, F_PRIM_OFF), _v1(ib, io, I_PRIM_BOX), _v1(fb, fo, F_PRIM_HALF_LEN),
        _v1(fb, fo, F_PRIM_RADIUS), _v2(fb, fo, fd, F_PRIM_HALF_EXT), _v2(fb, fo, fd, F_PRIM_MASKS),
        _v1(ib, io, I_PRIM_PLANAR_ONLY), _v2(fb, fo, fd, F_PRIM_Z), _v1(ib, io, I_PAIR_PRIM), _v1(ib, io, I_PAIR_BODY),
        _v1(ib, io, I_PAIR_GROUP), ci[CI_N_GROUPS], _v1(ib, io, I_MON), _v1(ib, io, I_DAMPED), _v1(ib, io, I_PAIR_CONTACT),
        _v1(fb, fo, F_E_MAX), _v1(fb, fo, F_E_MIN), _v1(fb, fo, F_LAM), _v1(fb, fo, F_K_C), _v1(fb, fo, F_M_H),
        _v1(fb, fo, F_K_CONTACT), _v1(fb, fo, F_K_LIN), _v1(fb, fo, F_SENSED), _v1(fb, fo, F_BODY_RADIUS),
        _v1(fb, fo, F_BODY_MASS), _v1(ib, io, I_BODY_LAW), _v2(fb, fo, fd, F_LAW_PARAMS), _v1(fb, fo, F_COUPLING_K),
        _v1(fb, fo, F_COUPLING_D), _v1(fb, fo, F_RESISTANCE), _v2(fb, fo, fd, F_AXES_FREE), _v1(fb, fo, F_Q_POSTURE),
        _v2(fb, fo, fd, F_R_DES_BASE), _v1(ib, io, I_UNTIL_CONTACT), _v3(fb, fo, fd, F_ROT), _v2(fb, fo, fd, F_POS),
        _v2(fb, fo, fd, F_JAC), _v2(fb, fo, fd, F_EE_R), _v1(fb, fo, F_EE_P), _v2(fb, fo, fd, F_J_EE),
        _v2(fb, fo, fd, F_J_ANG), _v1(fb, fo, F_EE_V), _v2(fb, fo, fd, F_PATH_POS), _v2(fb, fo, fd, F_PATH_VEL),
        _v1(fb, fo, F_Q), _v1(fb, fo, F_V), _v2(fb, fo, fd, F_BODY_POS), _v2(fb, fo, fd, F_BODY_VEL), _v1(ib, io, I_KIN_RB),
        _v1(ib, io, I_RELEASED), _v2(fb, fo, fd, F_HOLD_POS), _v1(fb, fo, F_MEMORY), _v2(fb, fo, fd, F_FALLBACK),
        _v1(fb, fo, F_PREV_ENERGY), _v1(fb, fo, F_PREV_RATE), _v1(fb, fo, F_LAST_FORCE), _v2(fb, fo, fd, F_LAST_DIR),
        _v2(fb, fo, fd, F_LAST_POINT), _v1(fb, fo, F_PEAK), _v1(fb, fo, F_V_REL), _v1(ib, io, I_HITS), _v1(fb, fo, F_WORK),
        _v1(ib, io, I_IWORK), m_upper, bias, grav, t, f_h, goal_base, cmd, lam_min, row, log,
    )  # fmt: skip


def workspace_sizes(nv: int, n_pairs: int, n_prims: int, n_bodies: int, n_monitored: int, n_groups: int) -> tuple[int, int]:
    """Lengths of the float and int workspaces :func:`step` carves its scratch arrays from."""
    floats = (
        2 * nv * nv + 3 * nv + 6 * n_bodies + 12 * n_prims + 6 * n_pairs + 2 * n_pairs * nv + 12 * nv + 16 * n_pairs
        + 3 * max(n_monitored, 1) + max(n_groups, 1) + 48 + 36
    )  # fmt: skip
    return floats, 3 * n_pairs + max(n_groups, 1)

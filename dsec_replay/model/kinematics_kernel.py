"""Compiled forward kinematics (numba): what Pinocchio's ``computeJointJacobians`` gives.

Joint placements and the stacked Jacobian in Pinocchio's WORLD convention for revolute,
prismatic and planar joints (the joints :class:`dsec_replay.model.robot.RobotModel` loads), from
the joint tree of :meth:`~dsec_replay.model.robot.RobotModel.kinematic_tree`. Own code because a
measurement asked for it: reading Pinocchio's placements back into numpy (``data.oMi[j]``, one
Python object per joint) cost ~10 us per sample, 10x Pinocchio's own computation; the simulator
calls this once per control step and :meth:`RobotModel.kinematics` once per recorded sample.
Tested against Pinocchio to 1e-12 on the default model, small URDFs and the public robot
descriptions (tests/test_sim_kernel.py).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# joint types of the tree
J_UNIVERSE, J_REVOLUTE, J_PRISMATIC, J_PLANAR = 0, 1, 2, 3


@njit(cache=True)
def point_jacobian(jac: np.ndarray, mask: np.ndarray, p: np.ndarray, out: np.ndarray) -> None:
    """Translational Jacobian (3, nv) of the world point ``p`` on a body moved by ``mask``'s DOFs."""
    for i in range(jac.shape[1]):
        m = mask[i]
        wx, wy, wz = jac[3, i] * m, jac[4, i] * m, jac[5, i] * m
        out[0, i] = jac[0, i] * m + (wy * p[2] - wz * p[1])
        out[1, i] = jac[1, i] * m + (wz * p[0] - wx * p[2])
        out[2, i] = jac[2, i] * m + (wx * p[1] - wy * p[0])



@njit(cache=True)
def joint_placements(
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
    rot: np.ndarray,
    pos: np.ndarray,
    jac: np.ndarray,
    q_pin: np.ndarray,
) -> None:
    """Joint placements ``rot``/``pos`` (nj, 3, 3)/(nj, 3), the world Jacobian ``jac`` (6, nv) and
    the Pinocchio configuration ``q_pin`` (nq,) of coordinates ``coords`` (nv,), in place."""
    nj = parent.shape[0]
    rot[0, :, :] = 0.0
    rot[0, 0, 0] = rot[0, 1, 1] = rot[0, 2, 2] = 1.0
    pos[0, :] = 0.0
    jac[:, :] = 0.0
    rp = np.empty((3, 3))  # the joint frame before its own motion (one allocation per call)
    rj = np.empty((3, 3))  # the joint's own motion
    tp = np.empty(3)
    for j in range(1, nj):
        p = parent[j]
        # rp = R_parent R_placement, tp = t_parent + R_parent t_placement
        for r in range(3):
            acc = pos[p, r]
            for col in range(3):
                rp[r, col] = rot[p, r, 0] * place_r[j, 0, col] + rot[p, r, 1] * place_r[j, 1, col] + rot[p, r, 2] * place_r[j, 2, col]
                acc += rot[p, r, col] * place_t[j, col]
            tp[r] = acc
        iv = idx_v[j]
        kind = jtype[j]
        if kind == J_PRISMATIC:
            for r in range(3):
                rot[j, r, 0], rot[j, r, 1], rot[j, r, 2] = rp[r, 0], rp[r, 1], rp[r, 2]
                u = rp[r, 0] * axis[j, 0] + rp[r, 1] * axis[j, 1] + rp[r, 2] * axis[j, 2]
                pos[j, r] = tp[r] + u * coords[iv]
                jac[r, iv] = u
            continue
        if kind == J_REVOLUTE:
            x, y, z = axis[j, 0], axis[j, 1], axis[j, 2]
            c, s_ = math.cos(coords[iv]), math.sin(coords[iv])
            t1 = 1.0 - c
            rj[0, 0], rj[0, 1], rj[0, 2] = c + x * x * t1, x * y * t1 - z * s_, x * z * t1 + y * s_
            rj[1, 0], rj[1, 1], rj[1, 2] = y * x * t1 + z * s_, c + y * y * t1, y * z * t1 - x * s_
            rj[2, 0], rj[2, 1], rj[2, 2] = z * x * t1 - y * s_, z * y * t1 + x * s_, c + z * z * t1
            lx, ly = 0.0, 0.0
        else:  # planar: (x, y) in the parent joint frame, then yaw about z
            c, s_ = math.cos(coords[iv + 2]), math.sin(coords[iv + 2])
            rj[0, 0], rj[0, 1], rj[0, 2] = c, -s_, 0.0
            rj[1, 0], rj[1, 1], rj[1, 2] = s_, c, 0.0
            rj[2, 0], rj[2, 1], rj[2, 2] = 0.0, 0.0, 1.0
            lx, ly = coords[iv], coords[iv + 1]
        for r in range(3):
            for col in range(3):
                rot[j, r, col] = rp[r, 0] * rj[0, col] + rp[r, 1] * rj[1, col] + rp[r, 2] * rj[2, col]
            pos[j, r] = tp[r] + (rp[r, 0] * lx + rp[r, 1] * ly)
        ox, oy, oz = pos[j, 0], pos[j, 1], pos[j, 2]
        if kind == J_REVOLUTE:
            col_w = iv
            for r in range(3):
                jac[3 + r, iv] = rot[j, r, 0] * axis[j, 0] + rot[j, r, 1] * axis[j, 1] + rot[j, r, 2] * axis[j, 2]
        else:
            col_w = iv + 2
            for r in range(3):
                jac[r, iv] = rot[j, r, 0]
                jac[r, iv + 1] = rot[j, r, 1]
                jac[3 + r, iv + 2] = rot[j, r, 2]
        wx, wy, wz = jac[3, col_w], jac[4, col_w], jac[5, col_w]
        jac[0, col_w] = oy * wz - oz * wy
        jac[1, col_w] = oz * wx - ox * wz
        jac[2, col_w] = ox * wy - oy * wx
    for k in range(q_plain.shape[0]):
        q_pin[q_plain[k]] = coords[v_plain[k]]
    for k in range(q_cos.shape[0]):
        q_pin[q_cos[k]] = math.cos(coords[v_trig[k]])
        q_pin[q_sin[k]] = math.sin(coords[v_trig[k]])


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
    """:func:`joint_placements`, then the end effector: rotation, position, translational and
    angular Jacobians (3, nv) and velocity (3,) at velocities ``v``, all written in place."""
    nv = coords.shape[0]
    joint_placements(
        coords, parent, jtype, axis, place_r, place_t, idx_v, q_plain, v_plain, q_cos, q_sin, v_trig, rot, pos, jac, q_pin
    )
    for r in range(3):
        acc = pos[ee_jid, r]
        for col in range(3):
            ee_r[r, col] = rot[ee_jid, r, 0] * ee_rf[0, col] + rot[ee_jid, r, 1] * ee_rf[1, col] + rot[ee_jid, r, 2] * ee_rf[2, col]
            acc += rot[ee_jid, r, col] * ee_tf[col]
        ee_p[r] = acc
    point_jacobian(jac, ee_mask, ee_p, j_ee)
    for a in range(3):
        for i in range(nv):
            j_ang[a, i] = jac[3 + a, i] * ee_mask[i]
    for a in range(3):
        acc = 0.0
        for i in range(nv):
            acc += j_ee[a, i] * v[i]
        ee_v[a] = acc



@njit(cache=True)
def placements_batch(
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
    rot: np.ndarray,
    pos: np.ndarray,
    jac: np.ndarray,
    q_pin: np.ndarray,
) -> None:
    """:func:`joint_placements` for N samples ``coords`` (N, nv): placements (N, nj, 3, 3) /
    (N, nj, 3), WORLD Jacobians (N, 6, nv) and Pinocchio configurations (N, nq), in place."""
    for n in range(coords.shape[0]):
        joint_placements(
            coords[n], parent, jtype, axis, place_r, place_t, idx_v, q_plain, v_plain, q_cos, q_sin, v_trig, rot[n],
            pos[n], jac[n], q_pin[n],
        )  # fmt: skip


@njit(cache=True)
def mirror_upper(mass: np.ndarray) -> None:
    """(N, n, n) matrices of which the upper triangle is filled (Pinocchio's ``crba``) made
    symmetric in place: the numbers of ``np.triu(m) + np.swapaxes(np.triu(m, 1), -1, -2)`` (each
    entry plus 0.0, as that sum gives it) without the three (N, n, n) temporaries."""
    n = mass.shape[1]
    for k in range(mass.shape[0]):
        m = mass[k]
        for r in range(n):
            for c in range(r, n):
                value = m[r, c] + 0.0
                m[r, c] = value
                m[c, r] = value


@njit(cache=True)
def mass_matrices(
    rot: np.ndarray,
    pos: np.ndarray,
    jac: np.ndarray,
    parent: np.ndarray,
    idx_v: np.ndarray,
    nv_joint: np.ndarray,
    body_mass: np.ndarray,
    body_lever: np.ndarray,
    body_inertia: np.ndarray,
    armature: np.ndarray,
    out: np.ndarray,
) -> None:
    """The joint-space mass matrix M(q) (N, nv, nv) of N samples, in place: Pinocchio's ``crba``
    (composite rigid bodies, the armature added on the diagonal) written in the world frame from
    the placements and WORLD Jacobians of :func:`placements_batch`, both triangles filled.

    Each joint's body (mass m, centre of mass c, rotational inertia I_c) as a spatial inertia about
    the world origin (m, h = m c, I_o = I_c + m (|c|^2 1 - c c^T)); the composite inertia of a
    joint's subtree is the sum of its bodies'; for the motion subspace column S_a = (v_a, w_a) of a
    DOF of joint j, F_a = Ic_j S_a = (m v_a + w_a x h, h x v_a + I_o w_a) and M[a, b] = S_b . F_a
    for every DOF b of j and of its ancestors (0 between DOFs of different branches).

    Args:
        rot, pos, jac: (N, nj, 3, 3) / (N, nj, 3) / (N, 6, nv) as :func:`placements_batch` writes them.
        parent, idx_v: (nj,) the tree (joint 0 the universe; a parent's id below its children's);
            nv_joint: (nj,) DOFs per joint.
        body_mass, body_lever, body_inertia: (nj,) kg, (nj, 3) m and (nj, 3, 3) kg m^2, each
            joint's body in its joint frame (Pinocchio's ``model.inertias``: centre of mass and the
            inertia about it); armature: (nv,) kg or kg m^2 added to M's diagonal.
        out: (N, nv, nv) output.
    """
    n = rot.shape[0]
    comp = np.empty((parent.shape[0], 10))
    for k in range(n):
        body_inertias(rot[k], pos[k], body_mass, body_lever, body_inertia, comp)
        composite_inertias(comp, parent)
        mass_from_composite(comp, jac[k], parent, idx_v, nv_joint, armature, out[k])


@njit(cache=True)
def body_inertias(rot: np.ndarray, pos: np.ndarray, body_mass: np.ndarray, body_lever: np.ndarray,
                  body_inertia: np.ndarray, out: np.ndarray) -> None:  # fmt: skip
    """Each joint's body of one sample as a spatial inertia about the world origin, (nj, 10) in
    place: m, h = m c (3), I_o = I_c + m (|c|^2 1 - c c^T) as xx, yy, zz, xy, xz, yz (joint 0,
    the universe, zero)."""
    out[0, :] = 0.0
    for j in range(1, rot.shape[0]):
        m = body_mass[j]
        r = rot[j]
        c0 = pos[j, 0] + r[0, 0] * body_lever[j, 0] + r[0, 1] * body_lever[j, 1] + r[0, 2] * body_lever[j, 2]
        c1 = pos[j, 1] + r[1, 0] * body_lever[j, 0] + r[1, 1] * body_lever[j, 1] + r[1, 2] * body_lever[j, 2]
        c2 = pos[j, 2] + r[2, 0] * body_lever[j, 0] + r[2, 1] * body_lever[j, 1] + r[2, 2] * body_lever[j, 2]
        ic = body_inertia[j]
        # R I_c R^T: first T = R I_c, then T R^T (symmetric: six entries)
        t00 = r[0, 0] * ic[0, 0] + r[0, 1] * ic[1, 0] + r[0, 2] * ic[2, 0]
        t01 = r[0, 0] * ic[0, 1] + r[0, 1] * ic[1, 1] + r[0, 2] * ic[2, 1]
        t02 = r[0, 0] * ic[0, 2] + r[0, 1] * ic[1, 2] + r[0, 2] * ic[2, 2]
        t10 = r[1, 0] * ic[0, 0] + r[1, 1] * ic[1, 0] + r[1, 2] * ic[2, 0]
        t11 = r[1, 0] * ic[0, 1] + r[1, 1] * ic[1, 1] + r[1, 2] * ic[2, 1]
        t12 = r[1, 0] * ic[0, 2] + r[1, 1] * ic[1, 2] + r[1, 2] * ic[2, 2]
        t20 = r[2, 0] * ic[0, 0] + r[2, 1] * ic[1, 0] + r[2, 2] * ic[2, 0]
        t21 = r[2, 0] * ic[0, 1] + r[2, 1] * ic[1, 1] + r[2, 2] * ic[2, 1]
        t22 = r[2, 0] * ic[0, 2] + r[2, 1] * ic[1, 2] + r[2, 2] * ic[2, 2]
        cc = c0 * c0 + c1 * c1 + c2 * c2
        out[j, 0] = m
        out[j, 1] = m * c0
        out[j, 2] = m * c1
        out[j, 3] = m * c2
        out[j, 4] = t00 * r[0, 0] + t01 * r[0, 1] + t02 * r[0, 2] + m * (cc - c0 * c0)
        out[j, 5] = t10 * r[1, 0] + t11 * r[1, 1] + t12 * r[1, 2] + m * (cc - c1 * c1)
        out[j, 6] = t20 * r[2, 0] + t21 * r[2, 1] + t22 * r[2, 2] + m * (cc - c2 * c2)
        out[j, 7] = t00 * r[1, 0] + t01 * r[1, 1] + t02 * r[1, 2] - m * c0 * c1
        out[j, 8] = t00 * r[2, 0] + t01 * r[2, 1] + t02 * r[2, 2] - m * c0 * c2
        out[j, 9] = t10 * r[2, 0] + t11 * r[2, 1] + t12 * r[2, 2] - m * c1 * c2


@njit(cache=True)
def composite_inertias(comp: np.ndarray, parent: np.ndarray) -> None:
    """Body inertias (nj, 10) -> each joint's composite inertia (its subtree's bodies), in place."""
    for j in range(parent.shape[0] - 1, 0, -1):  # each subtree's bodies into its root's composite inertia
        p = parent[j]
        if p > 0:
            for e in range(10):
                comp[p, e] += comp[j, e]


@njit(cache=True)
def mass_from_composite(comp: np.ndarray, jk: np.ndarray, parent: np.ndarray, idx_v: np.ndarray,
                        nv_joint: np.ndarray, armature: np.ndarray, mk: np.ndarray) -> None:  # fmt: skip
    """M(q) (nv, nv) of one sample, in place, from its composite inertias and WORLD Jacobian
    ``jk`` (6, nv), both triangles filled, the armature on the diagonal (see :func:`mass_matrices`)."""
    nv = jk.shape[1]
    for a in range(nv):
        for b in range(nv):
            mk[a, b] = 0.0
    for j in range(1, parent.shape[0]):
        m, h0, h1, h2 = comp[j, 0], comp[j, 1], comp[j, 2], comp[j, 3]
        ixx, iyy, izz, ixy, ixz, iyz = comp[j, 4], comp[j, 5], comp[j, 6], comp[j, 7], comp[j, 8], comp[j, 9]
        for a in range(idx_v[j], idx_v[j] + nv_joint[j]):
            v0, v1, v2, w0, w1, w2 = jk[0, a], jk[1, a], jk[2, a], jk[3, a], jk[4, a], jk[5, a]
            f0 = m * v0 + (w1 * h2 - w2 * h1)
            f1 = m * v1 + (w2 * h0 - w0 * h2)
            f2 = m * v2 + (w0 * h1 - w1 * h0)
            g0 = (h1 * v2 - h2 * v1) + (ixx * w0 + ixy * w1 + ixz * w2)
            g1 = (h2 * v0 - h0 * v2) + (ixy * w0 + iyy * w1 + iyz * w2)
            g2 = (h0 * v1 - h1 * v0) + (ixz * w0 + iyz * w1 + izz * w2)
            i = j
            while i > 0:
                for b in range(idx_v[i], idx_v[i] + nv_joint[i]):
                    if i == j and b > a:
                        continue  # the other one of the pair writes it
                    val = (jk[0, b] * f0 + jk[1, b] * f1 + jk[2, b] * f2) + (
                        jk[3, b] * g0 + jk[4, b] * g1 + jk[5, b] * g2
                    )
                    mk[a, b] = val
                    mk[b, a] = val
                i = parent[i]
    for a in range(nv):
        mk[a, a] += armature[a]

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

"""Compiled bias and gravity torques (numba): what Pinocchio's ``nonLinearEffects`` and
``computeGeneralizedGravity`` give, for the simulator's control step.

The recursive Newton-Euler algorithm with zero joint acceleration, written in the world frame
(Featherstone, *Rigid Body Dynamics Algorithms*, 2008, sec. 5.3 "in ground coordinates") from the
placements and the stacked WORLD Jacobian of :func:`dsec_replay.model.kinematics_kernel.kinematics`:
every spatial vector is expressed at the world origin, linear part first (Pinocchio's order), so
no frame transform is needed between a body and its parent. For joint j with motion-subspace
columns S_a (the Jacobian's columns of its DOFs; constant in the joint's frame for the revolute,
prismatic and planar joints the kernel supports, so dS_a/dt = v_j x S_a):

    v_j = v_parent + sum_a S_a qd_a,   a_j = a_parent + v_j x (sum_a S_a qd_a),   a_0 = -g
    f_j = I_j a_j + v_j x* (I_j v_j),  then from the leaves:  tau_a = S_a . f_j,  f_parent += f_j

with I_j the body's spatial inertia about the world origin (as in ``mass_matrices``). The bias is
this with the velocities (b = C(q, v) v + g(q)); the gravity torque g(q) is the same with v = 0,
S_a . (Ic_j a_0) with Ic_j the composite inertia of j's subtree.

Own code because a measurement asked for it: the three Pinocchio calls through its Python binding
(``crba``, ``nonLinearEffects``, ``computeGeneralizedGravity``) were 7 us of a guidance replay's ~41 us per 1 ms control step, and each step returned to Python
for them (docs/performance.md, stop 14). Pinocchio is the reference it is tested against (1e-12
relative on the default model, small URDFs and the public robot descriptions, and closed forms:
tests/test_kernel_loop.py).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from dsec_replay.model.kinematics_kernel import (
    body_inertias,
    composite_inertias,
    mass_from_composite,
)

#: Columns of the scratch array (nj, WORK_COLUMNS) :func:`dynamics` takes.
WORK_COLUMNS = 50


@njit(cache=True)
def _apply_inertia(ib: np.ndarray, u0: float, u1: float, u2: float, w0: float, w1: float, w2: float,
                   out: np.ndarray) -> None:  # fmt: skip
    """``out`` = I (u, w): (m u + w x h, h x u + I_o w) for the spatial inertia ``ib`` (10,)."""
    m, h0, h1, h2 = ib[0], ib[1], ib[2], ib[3]
    ixx, iyy, izz, ixy, ixz, iyz = ib[4], ib[5], ib[6], ib[7], ib[8], ib[9]
    out[0] = m * u0 + (w1 * h2 - w2 * h1)
    out[1] = m * u1 + (w2 * h0 - w0 * h2)
    out[2] = m * u2 + (w0 * h1 - w1 * h0)
    out[3] = (h1 * u2 - h2 * u1) + (ixx * w0 + ixy * w1 + ixz * w2)
    out[4] = (h2 * u0 - h0 * u2) + (ixy * w0 + iyy * w1 + iyz * w2)
    out[5] = (h0 * u1 - h1 * u0) + (ixz * w0 + iyz * w1 + izz * w2)


@njit(cache=True)
def dynamics(rot: np.ndarray, pos: np.ndarray, jac: np.ndarray, v: np.ndarray, parent: np.ndarray,
             idx_v: np.ndarray, nv_joint: np.ndarray, body_mass: np.ndarray, body_lever: np.ndarray,
             body_inertia: np.ndarray, armature: np.ndarray, gravity: np.ndarray, work: np.ndarray,
             mass: np.ndarray, bias: np.ndarray, grav: np.ndarray) -> None:  # fmt: skip
    """M(q) (nv, nv, both triangles, the armature on its diagonal: Pinocchio's ``crba``, the
    numbers of ``kinematics_kernel.mass_matrices``), the bias torques b(q, v) = C(q, v) v + g(q)
    and the gravity torques g(q) (nv,) of one state, in place, from one computation of the bodies'
    inertias (see the module docstring).

    Args:
        rot, pos, jac: (nj, 3, 3) / (nj, 3) / (6, nv) joint placements and stacked WORLD Jacobian
            (``kinematics_kernel.kinematics``); v: (nv,) velocities in Pinocchio's convention.
        parent, idx_v, nv_joint: (nj,) the tree (a parent's id below its children's).
        body_mass, body_lever, body_inertia: each joint's body in its joint frame (kg, m, kg m^2);
            armature: (nv,) added to M's diagonal.
        gravity: (3,) the model's gravity (m/s^2, world frame).
        work: (nj, :data:`WORK_COLUMNS`) scratch.
        mass, bias, grav: outputs (nv, nv) and (nv,): kg or kg m^2, N or N m per DOF.
    """
    ib = work[:, 0:10]
    comp = work[:, 40:50]
    body_inertias(rot, pos, body_mass, body_lever, body_inertia, ib)
    for j in range(ib.shape[0]):  # (loops, not a slice assignment: numba compiles seconds of shape-error formatting for those)
        for e in range(10):
            comp[j, e] = ib[j, e]
    composite_inertias(comp, parent)
    mass_from_composite(comp, jac, parent, idx_v, nv_joint, armature, mass)
    _newton_euler(work, jac, v, parent, idx_v, nv_joint, gravity, bias, grav)


@njit(cache=True)
def _newton_euler(work: np.ndarray, jac: np.ndarray, v: np.ndarray, parent: np.ndarray, idx_v: np.ndarray,
                  nv_joint: np.ndarray, gravity: np.ndarray, bias: np.ndarray, grav: np.ndarray) -> None:  # fmt: skip
    """The Newton-Euler passes of :func:`dynamics` (b and g) from the body inertias in ``work[:, 0:10]``."""
    nj = parent.shape[0]
    ib = work[:, 0:10]
    vel = work[:, 10:16]
    acc = work[:, 16:22]
    f = work[:, 22:28]
    fg = work[:, 28:34]
    sq = work[0, 34:40]
    a00, a01, a02 = -gravity[0], -gravity[1], -gravity[2]
    vel[0, :] = 0.0
    acc[0, :] = 0.0
    acc[0, 0], acc[0, 1], acc[0, 2] = a00, a01, a02
    for j in range(1, nj):
        p = parent[j]
        for e in range(6):
            sq[e] = 0.0
        for a in range(idx_v[j], idx_v[j] + nv_joint[j]):
            qd = v[a]
            for e in range(6):
                sq[e] += jac[e, a] * qd
        for e in range(6):
            vel[j, e] = vel[p, e] + sq[e]
        u0, u1, u2, w0, w1, w2 = vel[j, 0], vel[j, 1], vel[j, 2], vel[j, 3], vel[j, 4], vel[j, 5]
        # v_j x (S qd) (motion cross product): (w x s_lin + u x s_ang, w x s_ang)
        acc[j, 0] = acc[p, 0] + (w1 * sq[2] - w2 * sq[1]) + (u1 * sq[5] - u2 * sq[4])
        acc[j, 1] = acc[p, 1] + (w2 * sq[0] - w0 * sq[2]) + (u2 * sq[3] - u0 * sq[5])
        acc[j, 2] = acc[p, 2] + (w0 * sq[1] - w1 * sq[0]) + (u0 * sq[4] - u1 * sq[3])
        acc[j, 3] = acc[p, 3] + (w1 * sq[5] - w2 * sq[4])
        acc[j, 4] = acc[p, 4] + (w2 * sq[3] - w0 * sq[5])
        acc[j, 5] = acc[p, 5] + (w0 * sq[4] - w1 * sq[3])
        # f_j = I a_j + v_j x* (I v_j); the momentum I v_j in fg[j] for now
        _apply_inertia(ib[j], acc[j, 0], acc[j, 1], acc[j, 2], acc[j, 3], acc[j, 4], acc[j, 5], f[j])
        _apply_inertia(ib[j], u0, u1, u2, w0, w1, w2, fg[j])
        p0, p1, p2, n0, n1, n2 = fg[j, 0], fg[j, 1], fg[j, 2], fg[j, 3], fg[j, 4], fg[j, 5]
        # force cross product v x* (p, n) = (w x p, w x n + u x p)
        f[j, 0] += w1 * p2 - w2 * p1
        f[j, 1] += w2 * p0 - w0 * p2
        f[j, 2] += w0 * p1 - w1 * p0
        f[j, 3] += (w1 * n2 - w2 * n1) + (u1 * p2 - u2 * p1)
        f[j, 4] += (w2 * n0 - w0 * n2) + (u2 * p0 - u0 * p2)
        f[j, 5] += (w0 * n1 - w1 * n0) + (u0 * p1 - u1 * p0)
        # the gravity wrench of the body alone: I (a_0, 0)
        _apply_inertia(ib[j], a00, a01, a02, 0.0, 0.0, 0.0, fg[j])
    for j in range(nj - 1, 0, -1):
        for a in range(idx_v[j], idx_v[j] + nv_joint[j]):
            bias[a] = (jac[0, a] * f[j, 0] + jac[1, a] * f[j, 1] + jac[2, a] * f[j, 2]) + (
                jac[3, a] * f[j, 3] + jac[4, a] * f[j, 4] + jac[5, a] * f[j, 5]
            )
            grav[a] = (jac[0, a] * fg[j, 0] + jac[1, a] * fg[j, 1] + jac[2, a] * fg[j, 2]) + (
                jac[3, a] * fg[j, 3] + jac[4, a] * fg[j, 4] + jac[5, a] * fg[j, 5]
            )
        p = parent[j]
        if p > 0:
            for e in range(6):
                f[p, e] += f[j, e]
                fg[p, e] += fg[j, e]

"""The start of a control step, compiled: forward kinematics, the robot's dynamics and the
placement of the bodies.

The forward kinematics are :func:`dsec_replay.model.kinematics_kernel.kinematics` (shared with
:meth:`dsec_replay.model.robot.RobotModel.kinematics`), the dynamics (M, b, g)
:func:`dsec_replay.model.dynamics_kernel.dynamics` (Pinocchio's ``crba``, ``nonLinearEffects``
and ``computeGeneralizedGravity``, tested against them); this module adds the bodies' placement
and the entry point on the packed buffers.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from dsec_replay.model.dynamics_kernel import dynamics
from dsec_replay.model.kinematics_kernel import kinematics
from dsec_replay.sim.kernel_layout import (
    CI_EE_JID,
    F_ARMATURE,
    F_ATTACH_OFF,
    F_BIAS,
    F_BODY_POS,
    F_BODY_VEL,
    F_DYN_WORK,
    F_EE_MASK,
    F_EE_P,
    F_EE_R,
    F_EE_RF,
    F_EE_TF,
    F_EE_V,
    F_GRAV,
    F_GRAVITY,
    F_HOLD_POS,
    F_J_ANG,
    F_J_EE,
    F_JAC,
    F_LINK_INERTIA,
    F_LINK_LEVER,
    F_LINK_MASS,
    F_MASS,
    F_PATH_POS,
    F_PATH_VEL,
    F_POS,
    F_Q,
    F_Q_PIN,
    F_ROT,
    F_TREE_AXIS,
    F_TREE_PLACE_R,
    F_TREE_PLACE_T,
    F_V,
    I_ATTACH_AXES,
    I_ATTACHED,
    I_KIN_RB,
    I_NV_JOINT,
    I_Q_COS,
    I_Q_PLAIN,
    I_Q_SIN,
    I_RELEASED,
    I_TREE_IDX_V,
    I_TREE_JTYPE,
    I_TREE_PARENT,
    I_V_PLAIN,
    I_V_TRIG,
    v1,
    v2,
    v3,
)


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
            for k in range(3):
                body_pos[b, k] = path_pos[b, k]
                body_vel[b, k] = path_vel[b, k]
        if released[b]:
            for k in range(3):
                path_pos[b, k] = hold_pos[b, k]
                path_vel[b, k] = 0.0
        if attached[b]:
            for k in range(3):
                if attach_axes[b, k]:
                    body_pos[b, k] = ee_p[k] + attach_off[b, k]
                    body_vel[b, k] = ee_v[k]
                else:
                    body_pos[b, k] = path_pos[b, k]
                    body_vel[b, k] = path_vel[b, k]


@njit(cache=True)
def prepare(ci: np.ndarray, fb: np.ndarray, fo: np.ndarray, fd: np.ndarray, ib: np.ndarray, io: np.ndarray, idim: np.ndarray) -> None:
    """The start of a control step (:func:`kinematics`, :func:`dynamics` into the M, b and g slots,
    then :func:`place_bodies`) on the packed buffers (see :class:`dsec_replay.sim.compiled.Packed`)."""
    kinematics(
        v1(fb, fo, F_Q), v1(ib, io, I_TREE_PARENT), v1(ib, io, I_TREE_JTYPE), v2(fb, fo, fd, F_TREE_AXIS),
        v3(fb, fo, fd, F_TREE_PLACE_R), v2(fb, fo, fd, F_TREE_PLACE_T), v1(ib, io, I_TREE_IDX_V), v1(ib, io, I_Q_PLAIN),
        v1(ib, io, I_V_PLAIN), v1(ib, io, I_Q_COS), v1(ib, io, I_Q_SIN), v1(ib, io, I_V_TRIG), ci[CI_EE_JID],
        v2(fb, fo, fd, F_EE_RF), v1(fb, fo, F_EE_TF), v1(fb, fo, F_EE_MASK), v1(fb, fo, F_V), v3(fb, fo, fd, F_ROT),
        v2(fb, fo, fd, F_POS), v2(fb, fo, fd, F_JAC), v1(fb, fo, F_Q_PIN), v2(fb, fo, fd, F_EE_R), v1(fb, fo, F_EE_P),
        v2(fb, fo, fd, F_J_EE), v2(fb, fo, fd, F_J_ANG), v1(fb, fo, F_EE_V),
    )  # fmt: skip
    dynamics(
        v3(fb, fo, fd, F_ROT), v2(fb, fo, fd, F_POS), v2(fb, fo, fd, F_JAC), v1(fb, fo, F_V), v1(ib, io, I_TREE_PARENT),
        v1(ib, io, I_TREE_IDX_V), v1(ib, io, I_NV_JOINT), v1(fb, fo, F_LINK_MASS), v2(fb, fo, fd, F_LINK_LEVER),
        v3(fb, fo, fd, F_LINK_INERTIA), v1(fb, fo, F_ARMATURE), v1(fb, fo, F_GRAVITY), v2(fb, fo, fd, F_DYN_WORK),
        v2(fb, fo, fd, F_MASS), v1(fb, fo, F_BIAS), v1(fb, fo, F_GRAV),
    )  # fmt: skip
    place_bodies(
        v2(fb, fo, fd, F_PATH_POS), v2(fb, fo, fd, F_PATH_VEL), v1(ib, io, I_KIN_RB), v1(ib, io, I_RELEASED),
        v2(fb, fo, fd, F_HOLD_POS), v1(ib, io, I_ATTACHED), v2(ib, io, idim, I_ATTACH_AXES), v2(fb, fo, fd, F_ATTACH_OFF),
        v1(fb, fo, F_EE_P), v1(fb, fo, F_EE_V), v2(fb, fo, fd, F_BODY_POS), v2(fb, fo, fd, F_BODY_VEL),
    )  # fmt: skip



"""The joint tree of a Pinocchio model as plain arrays, for compiled code.

:class:`KinematicTree` is what the compiled kinematics (:mod:`dsec_replay.model.kinematics_kernel`)
and the compiled simulator (:mod:`dsec_replay.sim.kernel`) take of a
:class:`~dsec_replay.model.robot.RobotModel` (which builds it once, with
:meth:`~dsec_replay.model.robot.RobotModel.kinematic_tree`): every joint's parent, type, axis
and placement in its parent, and the map from coordinates to Pinocchio's configuration vector
q (:func:`build_q_layout`, which ``RobotModel.to_pinocchio_q`` uses too).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class KinematicTree:
    """The joint tree of a model as arrays (joint 0 is the universe).

    Attributes:
        parent: parent joint id of every joint.
        jtype: 0 universe, 1 revolute, 2 prismatic, 3 planar base.
        axis: unit axis of a revolute or prismatic joint, in its joint frame.
        place_r / place_t: placement of every joint frame in its parent's (rotation, m).
        idx_v: first velocity index of every joint.
        q_plain / v_plain / q_cos / q_sin / v_trig: the map from coordinates to Pinocchio's q
            (copied entries; cos/sin pairs of angles), as :meth:`~dsec_replay.model.robot.RobotModel.to_pinocchio_q`.
    """

    parent: NDArray[np.int64]
    jtype: NDArray[np.int64]
    axis: FloatArray
    place_r: FloatArray
    place_t: FloatArray
    idx_v: NDArray[np.int64]
    q_plain: NDArray[np.int64]
    v_plain: NDArray[np.int64]
    q_cos: NDArray[np.int64]
    q_sin: NDArray[np.int64]
    v_trig: NDArray[np.int64]


def build_q_layout(model: pin.Model) -> tuple[NDArray[np.int64], ...]:
    """Index arrays mapping coordinates to q: copied entries, and (cos, sin) pairs of angles."""
    plain_q: list[int] = []
    plain_v: list[int] = []
    cos_q: list[int] = []
    sin_q: list[int] = []
    trig_v: list[int] = []
    iq = 0
    iv = 0
    for jid in range(1, model.njoints):
        joint = model.joints[jid]
        if joint.shortname() == "JointModelPlanar":
            plain_q += [iq, iq + 1]
            plain_v += [iv, iv + 1]
            cos_q.append(iq + 2)
            sin_q.append(iq + 3)
            trig_v.append(iv + 2)
        elif joint.nq == 2:
            cos_q.append(iq)
            sin_q.append(iq + 1)
            trig_v.append(iv)
        else:
            plain_q.append(iq)
            plain_v.append(iv)
        iq += joint.nq
        iv += joint.nv
    return tuple(np.array(x, dtype=np.int64) for x in (plain_q, plain_v, cos_q, sin_q, trig_v))


def build_kinematic_tree(
    model: pin.Model, q_layout: tuple[NDArray[np.int64], ...]
) -> KinematicTree | None:
    """The joint tree of ``model`` with its :func:`build_q_layout`, or None when a joint's motion is
    not a pure rotation, a pure translation or the planar base (see
    :meth:`~dsec_replay.model.robot.RobotModel.kinematic_tree`)."""
    nj = model.njoints
    data = model.createData()
    q0 = pin.neutral(model)
    pin.computeJointJacobians(model, data, q0)
    jtype = np.zeros(nj, dtype=np.int64)
    axis = np.zeros((nj, 3))
    place_r = np.tile(np.eye(3), (nj, 1, 1))
    place_t = np.zeros((nj, 3))
    idx_v = np.zeros(nj, dtype=np.int64)
    parent = np.zeros(nj, dtype=np.int64)
    for jid in range(1, nj):
        joint = model.joints[jid]
        parent[jid] = int(model.parents[jid])
        place_r[jid] = np.asarray(model.jointPlacements[jid].rotation)
        place_t[jid] = np.asarray(model.jointPlacements[jid].translation)
        idx_v[jid] = int(joint.idx_v)
        if joint.shortname() == "JointModelPlanar":
            jtype[jid] = 3
            continue
        # the motion subspace in the joint frame: (linear; angular) of the one DOF
        s = np.reshape(pin.getJointJacobian(model, data, jid, pin.ReferenceFrame.LOCAL), (6, model.nv))[:, joint.idx_v]
        lin, ang = s[:3], s[3:]
        if np.linalg.norm(ang) > 0.5 and np.linalg.norm(lin) < 1e-12:
            jtype[jid], axis[jid] = 1, ang / np.linalg.norm(ang)
        elif np.linalg.norm(lin) > 0.5 and np.linalg.norm(ang) < 1e-12:
            jtype[jid], axis[jid] = 2, lin / np.linalg.norm(lin)
        else:
            return None
    return KinematicTree(parent, jtype, axis, place_r, place_t, idx_v, *q_layout)

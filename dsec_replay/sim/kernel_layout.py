"""The compiled simulator's data layout: setting slots, packed-buffer slots, scratch sizes.

The kernels (:mod:`dsec_replay.sim.kernel`, :mod:`dsec_replay.sim.kernel_kinematics`) take a run's
fixed arrays packed into one float and one int buffer (:class:`dsec_replay.sim.compiled.Packed`:
numba's dispatch costs about 0.1 us per argument and call, and a step has ~80 arrays); the
``F_*`` / ``I_*`` slots name them, :func:`v1` / :func:`v2` / :func:`v3` view a slot. Integer and
float settings travel in two small arrays (``ci``, ``cf``) whose slots are the ``CI_*`` / ``CF_*``
constants.

The kernels copy arrays with loops, not slice assignments (``a[:, :] = b``): for those numba
compiles its shape-mismatch error message, string formatting included, ~12 of the 66 s the first
compile of the replay took (stop 16, docs/performance.md).
"""

from __future__ import annotations

import numpy as np
from numba import njit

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
# the robot's dynamics (dsec_replay/model/dynamics_kernel.py): each joint's body, the armature, the
# gravity, scratch, and M(q), b(q, v), g(q) of the step
F_LINK_MASS = 62
F_LINK_LEVER = 63
F_LINK_INERTIA = 64
F_ARMATURE = 65
F_GRAVITY = 66
F_DYN_WORK = 67
F_MASS = 68
F_BIAS = 69
F_GRAV = 70
F_N = 71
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
I_NV_JOINT = 27
I_N = 28
# controllers
C_FI, C_BEC, C_DSEC = 0, 1, 2
# contact laws per body
LAW_NONE, LAW_LINEAR, LAW_HUNT_CROSSLEY = 0, 1, 2

COINCIDENT_TOLERANCE_M = 1e-9  # as model/distance.py
STABILITY_FRACTION = 0.5  # as physics/damping.py
INVERSE_MASS_EPS_PER_KG = 1e-9  # as physics/energy.py
#: Gap (m) beyond which a pair, plus twice its closing over a step, cannot touch within the step.
SUBSTEP_REACH_M = 0.05


@njit(cache=True, inline="always")
def v1(buf: np.ndarray, off: np.ndarray, k: int) -> np.ndarray:
    """Slot k of a packed buffer as a 1-D view."""
    return buf[off[k] : off[k + 1]]


@njit(cache=True, inline="always")
def v2(buf: np.ndarray, off: np.ndarray, dims: np.ndarray, k: int) -> np.ndarray:
    """Slot k of a packed buffer as a 2-D view."""
    return buf[off[k] : off[k + 1]].reshape((dims[k, 0], dims[k, 1]))


@njit(cache=True, inline="always")
def v3(buf: np.ndarray, off: np.ndarray, dims: np.ndarray, k: int) -> np.ndarray:
    """Slot k of a packed buffer as a 3-D view."""
    return buf[off[k] : off[k + 1]].reshape((dims[k, 0], dims[k, 1], dims[k, 2]))


def workspace_sizes(nv: int, n_pairs: int, n_prims: int, n_bodies: int, n_monitored: int, n_groups: int) -> tuple[int, int]:
    """Lengths of the float and int workspaces :func:`step` carves its scratch arrays from."""
    floats = (
        2 * nv * nv + 3 * nv + 6 * n_bodies + 12 * n_prims + 6 * n_pairs + 2 * n_pairs * nv + 12 * nv + 16 * n_pairs
        + 3 * max(n_monitored, 1) + max(n_groups, 1) + 48 + 36
    )  # fmt: skip
    return floats, 3 * n_pairs + max(n_groups, 1)


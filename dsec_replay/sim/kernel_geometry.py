"""Compiled closest points of every primitive/body pair at one instant (the simulator's step).

The same formulas as :func:`dsec_replay.model.distance.closest_points_rounded` (a sphere or
capsule against a body point) and :func:`dsec_replay.model.distance.closest_points_box_point`
(a box against a body point: the scalar ``box_point`` shared with the recompute's kernel,
:mod:`dsec_replay.critical_points_kernel`), as scalar loops: the placement of every primitive from its joint,
then per pair the robot point, the unit direction towards the body and the signed distance.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from dsec_replay.critical_points_kernel import box_point
from dsec_replay.sim.kernel_layout import COINCIDENT_TOLERANCE_M


@njit(cache=True)
def closest_points(
    rot: np.ndarray,
    pos: np.ndarray,
    prim_joint: np.ndarray,
    prim_rot: np.ndarray,
    prim_off: np.ndarray,
    prim_box: np.ndarray,
    prim_half_len: np.ndarray,
    prim_radius: np.ndarray,
    prim_half_ext: np.ndarray,
    pair_prim: np.ndarray,
    pair_body: np.ndarray,
    body_pos: np.ndarray,
    body_radius: np.ndarray,
    fallback: np.ndarray,
    prim_r: np.ndarray,
    prim_t: np.ndarray,
    rp: np.ndarray,
    dirs: np.ndarray,
    dist: np.ndarray,
) -> None:
    """Primitive placements ``prim_r`` / ``prim_t``, and per pair the robot point ``rp`` (P, 3),
    the direction ``dirs`` (P, 3) and the distance ``dist`` (P,) in m, written in place; a pair
    whose cores coincide takes its ``fallback`` direction, which becomes this instant's direction."""
    n_prims = prim_joint.shape[0]
    n_pairs = pair_prim.shape[0]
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
            h0, h1, h2 = prim_half_ext[p, 0], prim_half_ext[p, 1], prim_half_ext[p, 2]
            r0, r1, r2, dl0, dl1, dl2, signed = box_point(lx0, lx1, lx2, h0, h1, h2)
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
    for i in range(dirs.shape[0]):
        for k in range(3):
            fallback[i, k] = dirs[i, k]

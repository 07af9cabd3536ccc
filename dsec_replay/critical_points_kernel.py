"""Compiled critical points along a run (numba): the recompute's per-pair geometry and motion.

For every robot primitive x body part pair and every sample of a run, the quantities that
:mod:`dsec_replay.critical_points` computes in numpy (one pair at a time, ~60 array operations per
pair) and :mod:`dsec_replay.recompute` derives from them:

* :func:`pair_geometry`: the primitive's world placement from its joint, the closest robot and
  human points, the unit direction r_hj and the signed distance (eq. 5), for spheres and capsules
  against a body point, sphere or capsule, and boxes against a body point or sphere (the same
  formulas as :func:`dsec_replay.model.distance.closest_points`; a sample whose cores coincide
  takes the pair's last well-defined direction, world +x before there is one, and is flagged);
* :func:`pair_motion`: the robot point's velocity v_j = J_j qdot and the inverse effective mass
  u^T J_j M^-1 J_j^T u (eq. 8) from ONE Cholesky factorization of M per sample shared by every pair
  (numpy's path solves an LU system per pair and sample).

Own code because a measurement asked for it: the numpy path's per-call overhead (30 pairs x ~60
calls) and its per-pair LU solves were 0.3-0.5 s of the guidance fixture's 0.6 s recompute. The
numpy path stays the reference: ``tests/test_critical_points_kernel.py`` holds the two equal to
1e-12 on random placements (outside, inside, on the axis, coincident cores) and on the fixtures.
Box x capsule pairs and mesh hulls stay on the numpy / coal path (:func:`supported`).

Array layout: per-pair outputs are (P, N) and point/direction outputs (3, P, N), so that each
column of the pairs table (``px`` = ``out[0].reshape(-1)``) is a view, in pair blocks.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from dsec_replay.model.distance import COINCIDENT_TOLERANCE_M

#: primitive kinds of :func:`pair_geometry`
KIND_ROUNDED, KIND_BOX = 0, 1
#: squared length (m^2) under which a segment is a point, and the relative parallel test: as numpy's path
_POINT_SEGMENT_SQ_M2 = 1e-24
#: samples per chunk of :func:`pair_motion` (their factors: 256 x nv x nv doubles, ~160 kB for nv = 9)
_MOTION_CHUNK = 256
_PARALLEL_RELATIVE = 1e-12


@njit(cache=True)
def _clip01(x: float) -> float:
    return min(max(x, 0.0), 1.0)


@njit(cache=True)
def _segment_params(
    p1x: float, p1y: float, p1z: float, d1x: float, d1y: float, d1z: float,
    p2x: float, p2y: float, p2z: float, d2x: float, d2y: float, d2z: float,
) -> tuple[float, float]:  # fmt: skip
    """Parameters (s, t) in [0, 1] of the closest points p1 + s d1 and p2 + t d2 of two segments:
    the clamped closed form of :func:`dsec_replay.model.distance._closest_segment_segment`."""
    rx, ry, rz = p1x - p2x, p1y - p2y, p1z - p2z
    a = d1x * d1x + d1y * d1y + d1z * d1z
    e = d2x * d2x + d2y * d2y + d2z * d2z
    b = d1x * d2x + d1y * d2y + d1z * d2z
    c = d1x * rx + d1y * ry + d1z * rz
    f = d2x * rx + d2y * ry + d2z * rz
    point1 = a <= _POINT_SEGMENT_SQ_M2
    point2 = e <= _POINT_SEGMENT_SQ_M2
    safe_a = 1.0 if point1 else a
    safe_e = 1.0 if point2 else e
    denom = a * e - b * b
    parallel = point1 or point2 or denom <= _PARALLEL_RELATIVE * a * e
    s = 0.0 if parallel else _clip01((b * f - c * e) / denom)
    t = (b * s + f) / safe_e
    if t < 0.0:
        s = _clip01(-c / safe_a)
    elif t > 1.0:
        s = _clip01((b - c) / safe_a)
    t = _clip01(t)
    if point1:
        s = 0.0
        t = 0.0 if point2 else _clip01(f / safe_e)
    if point2:
        if not point1:
            s = _clip01(-c / safe_a)
        t = 0.0
    return s, t


@njit(cache=True)
def box_point(
    l0: float, l1: float, l2: float, h0: float, h1: float, h2: float
) -> tuple[float, float, float, float, float, float, float]:
    """The closest point of a box (half extents h, its own frame) to the point l (box frame):
    (box point, unit direction from it towards l, signed distance), all in the box frame. Outside:
    the clamp of l, the direction of the gap; inside (within the coincidence tolerance of the
    surface or deeper): the face with the least depth (ties: the first axis), its outward normal,
    minus the depth. Shared by the simulator's step (``sim/kernel_geometry.py``) and
    :func:`pair_geometry`; :func:`dsec_replay.model.distance.closest_points_box_point` is its numpy form."""
    c0 = min(max(l0, -h0), h0)
    c1 = min(max(l1, -h1), h1)
    c2 = min(max(l2, -h2), h2)
    e0, e1, e2 = l0 - c0, l1 - c1, l2 - c2
    core = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
    if core >= COINCIDENT_TOLERANCE_M:
        return c0, c1, c2, e0 / core, e1 / core, e2 / core, core
    dep0, dep1, dep2 = h0 - abs(l0), h1 - abs(l1), h2 - abs(l2)
    axis = 0
    dmin = dep0
    if dep1 < dmin:
        axis, dmin = 1, dep1
    if dep2 < dmin:
        axis, dmin = 2, dep2
    lx = l0 if axis == 0 else (l1 if axis == 1 else l2)
    sign = 1.0 if lx >= 0.0 else -1.0
    return (
        sign * h0 if axis == 0 else l0,
        sign * h1 if axis == 1 else l1,
        sign * h2 if axis == 2 else l2,
        sign if axis == 0 else 0.0,
        sign if axis == 1 else 0.0,
        sign if axis == 2 else 0.0,
        -dmin,
    )


@njit(cache=True)
def pair_geometry(
    rot: np.ndarray,
    pos: np.ndarray,
    prim_joint: np.ndarray,
    prim_rot: np.ndarray,
    prim_off: np.ndarray,
    prim_kind: np.ndarray,
    prim_half_len: np.ndarray,
    prim_radius: np.ndarray,
    prim_half_ext: np.ndarray,
    pair_prim: np.ndarray,
    pair_body: np.ndarray,
    body_a: np.ndarray,
    body_b: np.ndarray,
    body_radius: np.ndarray,
    robot_point: np.ndarray,
    human_point: np.ndarray,
    direction: np.ndarray,
    distance: np.ndarray,
    degenerate: np.ndarray,
) -> None:
    """Closest points of every pair at every sample, in place.

    Args:
        rot, pos: (N, nj, 3, 3) / (N, nj, 3) world joint placements (``Kinematics``).
        prim_joint: (Pp,) joint of each primitive; prim_rot / prim_off: (Pp, 3, 3) / (Pp, 3) the
            shape frame in that joint's frame (link frame composed with the primitive's origin).
        prim_kind: (Pp,) :data:`KIND_ROUNDED` (sphere: half length 0, capsule) or :data:`KIND_BOX`;
            prim_half_len / prim_radius (Pp,) m; prim_half_ext (Pp, 3) m.
        pair_prim, pair_body: (P,) the primitive and body part of each pair.
        body_a, body_b: (B, N, 3) ends of each body part's core segment (equal for a point), m;
            body_radius (B,) m. A box's body part must be a point (``body_a == body_b``).
        robot_point, human_point, direction: (3, P, N) outputs; distance (P, N) m; degenerate (P, N).
    """
    n = rot.shape[0]
    n_pairs = pair_prim.shape[0]
    for i in range(n_pairs):
        p = pair_prim[i]
        b = pair_body[i]
        jid = prim_joint[p]
        rad_h = body_radius[b]
        half_len = prim_half_len[p]
        rad_r = prim_radius[p]
        box = prim_kind[p] == KIND_BOX
        h0, h1, h2 = prim_half_ext[p, 0], prim_half_ext[p, 1], prim_half_ext[p, 2]
        last0, last1, last2 = 1.0, 0.0, 0.0  # the last well-defined direction (world +x before one)
        for k in range(n):
            lr = rot[k, jid]
            lt = pos[k, jid]
            # shape frame in the world: R = R_j R_s, t = t_j + R_j t_s
            r00 = lr[0, 0] * prim_rot[p, 0, 0] + lr[0, 1] * prim_rot[p, 1, 0] + lr[0, 2] * prim_rot[p, 2, 0]
            r01 = lr[0, 0] * prim_rot[p, 0, 1] + lr[0, 1] * prim_rot[p, 1, 1] + lr[0, 2] * prim_rot[p, 2, 1]
            r02 = lr[0, 0] * prim_rot[p, 0, 2] + lr[0, 1] * prim_rot[p, 1, 2] + lr[0, 2] * prim_rot[p, 2, 2]
            r10 = lr[1, 0] * prim_rot[p, 0, 0] + lr[1, 1] * prim_rot[p, 1, 0] + lr[1, 2] * prim_rot[p, 2, 0]
            r11 = lr[1, 0] * prim_rot[p, 0, 1] + lr[1, 1] * prim_rot[p, 1, 1] + lr[1, 2] * prim_rot[p, 2, 1]
            r12 = lr[1, 0] * prim_rot[p, 0, 2] + lr[1, 1] * prim_rot[p, 1, 2] + lr[1, 2] * prim_rot[p, 2, 2]
            r20 = lr[2, 0] * prim_rot[p, 0, 0] + lr[2, 1] * prim_rot[p, 1, 0] + lr[2, 2] * prim_rot[p, 2, 0]
            r21 = lr[2, 0] * prim_rot[p, 0, 1] + lr[2, 1] * prim_rot[p, 1, 1] + lr[2, 2] * prim_rot[p, 2, 1]
            r22 = lr[2, 0] * prim_rot[p, 0, 2] + lr[2, 1] * prim_rot[p, 1, 2] + lr[2, 2] * prim_rot[p, 2, 2]
            t0 = lt[0] + lr[0, 0] * prim_off[p, 0] + lr[0, 1] * prim_off[p, 1] + lr[0, 2] * prim_off[p, 2]
            t1 = lt[1] + lr[1, 0] * prim_off[p, 0] + lr[1, 1] * prim_off[p, 1] + lr[1, 2] * prim_off[p, 2]
            t2 = lt[2] + lr[2, 0] * prim_off[p, 0] + lr[2, 1] * prim_off[p, 1] + lr[2, 2] * prim_off[p, 2]
            ax, ay, az = body_a[b, k, 0], body_a[b, k, 1], body_a[b, k, 2]
            degen = False
            if box:
                # the body point in the box frame, x_local = R^T (x - t), clamped to the box
                dx, dy, dz = ax - t0, ay - t1, az - t2
                l0 = r00 * dx + r10 * dy + r20 * dz
                l1 = r01 * dx + r11 * dy + r21 * dz
                l2 = r02 * dx + r12 * dy + r22 * dz
                c0, c1, c2, n0, n1, n2, signed = box_point(l0, l1, l2, h0, h1, h2)
                u0 = r00 * n0 + r01 * n1 + r02 * n2
                u1 = r10 * n0 + r11 * n1 + r12 * n2
                u2 = r20 * n0 + r21 * n1 + r22 * n2
                norm = math.sqrt(u0 * u0 + u1 * u1 + u2 * u2)
                u0, u1, u2 = u0 / norm, u1 / norm, u2 / norm
                rc0 = r00 * c0 + r01 * c1 + r02 * c2 + t0
                rc1 = r10 * c0 + r11 * c1 + r12 * c2 + t1
                rc2 = r20 * c0 + r21 * c1 + r22 * c2 + t2
                hc0, hc1, hc2 = ax, ay, az
                rr = 0.0
            else:
                # the capsule's core segment ra-rb along the shape's z axis (a point for a sphere)
                ra0, ra1, ra2 = t0 - half_len * r02, t1 - half_len * r12, t2 - half_len * r22
                rb0, rb1, rb2 = t0 + half_len * r02, t1 + half_len * r12, t2 + half_len * r22
                bx, by, bz = body_b[b, k, 0], body_b[b, k, 1], body_b[b, k, 2]
                s, t = _segment_params(
                    ra0, ra1, ra2, rb0 - ra0, rb1 - ra1, rb2 - ra2, ax, ay, az, bx - ax, by - ay, bz - az
                )
                rc0, rc1, rc2 = ra0 + s * (rb0 - ra0), ra1 + s * (rb1 - ra1), ra2 + s * (rb2 - ra2)
                hc0, hc1, hc2 = ax + t * (bx - ax), ay + t * (by - ay), az + t * (bz - az)
                e0, e1, e2 = hc0 - rc0, hc1 - rc1, hc2 - rc2
                signed = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
                if signed < COINCIDENT_TOLERANCE_M:
                    degen = True
                    u0, u1, u2 = last0, last1, last2
                else:
                    u0, u1, u2 = e0 / signed, e1 / signed, e2 / signed
                rr = rad_r
            if not degen:
                last0, last1, last2 = u0, u1, u2
            direction[0, i, k] = u0
            direction[1, i, k] = u1
            direction[2, i, k] = u2
            robot_point[0, i, k] = rc0 + rr * u0
            robot_point[1, i, k] = rc1 + rr * u1
            robot_point[2, i, k] = rc2 + rr * u2
            human_point[0, i, k] = hc0 - rad_h * u0
            human_point[1, i, k] = hc1 - rad_h * u1
            human_point[2, i, k] = hc2 - rad_h * u2
            distance[i, k] = signed - rr - rad_h
            degenerate[i, k] = degen


@njit(cache=True)
def pair_motion(
    jac: np.ndarray,
    mass: np.ndarray,
    vel: np.ndarray,
    pair_mask: np.ndarray,
    robot_point: np.ndarray,
    direction: np.ndarray,
    v_point: np.ndarray,
    inv_mass: np.ndarray,
) -> int:
    """Velocity of each pair's robot point and its inverse effective mass along r_hj, in place.

    Args:
        jac: (N, 6, nv) world Jacobians (``Kinematics.jacobian_world``); mass: (N, nv, nv) M(q);
            vel: (N, nv) velocities.
        pair_mask: (P, nv) 1.0 on the DOFs that move the pair's link, else 0.0.
        robot_point, direction: (3, P, N) the pair's robot point (m) and unit direction.
        v_point: (3, P, N) output, m/s; inv_mass: (P, N) output, u^T J M^-1 J^T u clamped at 0 (1/kg).

    Returns:
        The number of samples whose M was not positive definite (their ``inv_mass`` is NaN: the
        caller recomputes them with numpy's solver, which raises where M is singular).
    """
    n = jac.shape[0]
    nv = jac.shape[2]
    n_pairs = pair_mask.shape[0]
    # samples in chunks whose factors and Jacobians stay in the cache while every pair reads them
    # (one pass per pair over all samples' M and J streamed ~2 GB on a 60 k-sample run)
    chunk = _MOTION_CHUNK
    low = np.zeros((chunk, nv, nv))  # per sample M = L L^T (lower triangle), the diagonal stored inverted
    ok = np.ones(chunk, dtype=np.bool_)
    ju = np.empty(nv)
    y = np.empty(nv)
    failed = 0
    for k0 in range(0, n, chunk):
        k1 = min(k0 + chunk, n)
        for k in range(k0, k1):
            m = mass[k]
            lk = low[k - k0]
            ok[k - k0] = True
            for c in range(nv):
                acc = m[c, c]
                for j in range(c):
                    acc -= lk[c, j] * lk[c, j]
                if not acc > 0.0:
                    ok[k - k0] = False
                    break
                inv_d = 1.0 / math.sqrt(acc)
                lk[c, c] = inv_d
                for r in range(c + 1, nv):
                    acc2 = m[r, c]
                    for j in range(c):
                        acc2 -= lk[r, j] * lk[c, j]
                    lk[r, c] = acc2 * inv_d
            if not ok[k - k0]:
                failed += 1
        for i in range(n_pairs):
            mask = pair_mask[i]
            for k in range(k0, k1):
                px, py, pz = robot_point[0, i, k], robot_point[1, i, k], robot_point[2, i, k]
                ux, uy, uz = direction[0, i, k], direction[1, i, k], direction[2, i, k]
                jk = jac[k]
                vx = 0.0
                vy = 0.0
                vz = 0.0
                for c in range(nv):
                    mk = mask[c]
                    wx, wy, wz = jk[3, c] * mk, jk[4, c] * mk, jk[5, c] * mk
                    j0 = jk[0, c] * mk + (wy * pz - wz * py)
                    j1 = jk[1, c] * mk + (wz * px - wx * pz)
                    j2 = jk[2, c] * mk + (wx * py - wy * px)
                    qd = vel[k, c]
                    vx += j0 * qd
                    vy += j1 * qd
                    vz += j2 * qd
                    ju[c] = j0 * ux + j1 * uy + j2 * uz
                v_point[0, i, k] = vx
                v_point[1, i, k] = vy
                v_point[2, i, k] = vz
                if not ok[k - k0]:
                    inv_mass[i, k] = np.nan
                    continue
                # ju^T M^-1 ju = |L^-1 ju|^2 (forward substitution only)
                lk = low[k - k0]
                acc3 = 0.0
                for r in range(nv):
                    sr = ju[r]
                    for j in range(r):
                        sr -= lk[r, j] * y[j]
                    y[r] = sr * lk[r, r]
                    acc3 += y[r] * y[r]
                inv_mass[i, k] = max(acc3, 0.0)
    return failed

"""Critical points (eq. 5): closest robot/human points for every primitive x body-part pair.

For each robot collision primitive (on some link) and each monitored human body part, over N
time samples at once: the closest point p_j on the robot primitive's surface, the closest point
p_h on the body part, their signed distance (m), the unit direction r_hj from p_j to p_h, and the
translational Jacobian of p_j as a point fixed to the primitive's link (so that v_j = J_j qdot).

The geometry is :mod:`dsec_replay.model.distance`; the kinematics is
:class:`dsec_replay.model.robot.RobotModel`. When the direction is geometrically undefined at a
sample (cores coincide) the previous sample's direction is used and the sample is flagged.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from dsec_replay.errors import InputError
from dsec_replay.model.distance import ClosestPoints, closest_points, shape_world_placement
from dsec_replay.model.primitives import BodyPart, Box, Capsule, MeshHull, Primitive
from dsec_replay.model.robot import Kinematics, RobotModel

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class HumanTrack:
    """A body part's position over time, world frame.

    Attributes:
        part: name, ISO region and sweep radius (m).
        a_m: (N, 3) tracked point (m), or the first end of a capsule part.
        b_m: (N, 3) the capsule's second end (m), None for a point/sphere part.
    """

    part: BodyPart
    a_m: FloatArray
    b_m: FloatArray | None = None


@dataclass(frozen=True)
class CriticalPair:
    """One robot primitive x body part pair over N samples."""

    name: str
    primitive: Primitive
    part: BodyPart
    points: ClosestPoints
    jacobian: FloatArray  # (N, 3, nv) translational Jacobian of the robot point p_j
    closable: NDArray[np.bool_]  # (N,) the robot can close the pair (see primitive_heights)


def pair_name(primitive: Primitive, part: BodyPart) -> str:
    """Stable pair label ``<primitive>~<part>`` used in tables and timelines."""
    return f"{primitive.name}~{part.name}"


def primitive_heights(prim: Primitive, shape_r: FloatArray, shape_t: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Lowest and highest world z (m) of a placed primitive, (N,) each."""
    return _heights(prim, shape_r[:, 2, :], shape_t[:, 2])


def _heights(prim: Primitive, r_z: FloatArray, t_z: FloatArray) -> tuple[FloatArray, FloatArray]:
    """:func:`primitive_heights` from what it reads of the placement: the shape rotation's z row
    (N, 3) and the shape origin's z (N,)."""
    shape = prim.shape
    if isinstance(shape, MeshHull):
        z = np.einsum("nk,vk->nv", r_z, shape.vertices_m) + t_z[:, None]
        return z.min(axis=1), z.max(axis=1)
    if isinstance(shape, Box):
        half = np.abs(r_z) @ np.asarray(shape.half_extents_m, dtype=float)
    elif isinstance(shape, Capsule):
        half = np.abs(r_z[:, 2]) * 0.5 * shape.length_m + shape.radius_m
    else:
        half = np.full(t_z.shape[0], float(shape.radius_m))  # type: ignore[union-attr]
    return t_z - half, t_z + half


def closable_mask(
    model: RobotModel, prim: Primitive, shape_r: FloatArray, shape_t: FloatArray, track: HumanTrack
) -> NDArray[np.bool_]:
    """Whether the robot can close the pair: always for a primitive the arm moves; for one that
    only the planar base moves (its height never changes) or that nothing moves, only while its
    height range overlaps the body part's (z +- radius). Such a pair never gets DSEC damping."""
    support = model.support_mask(prim.link)
    n = shape_t.shape[0]
    if np.any(support & ~model.base_dof_mask()):
        return np.ones(n, dtype=bool)
    return _height_overlap(prim, shape_r[:, 2, :], shape_t[:, 2], track)


def _height_overlap(prim: Primitive, r_z: FloatArray, t_z: FloatArray, track: HumanTrack) -> NDArray[np.bool_]:
    """:func:`closable_mask` of a primitive the arm does not move, from the z row of its placement
    (see :func:`_heights`)."""
    lo, hi = _heights(prim, r_z, t_z)
    za = track.a_m[:, 2]
    zb = za if track.b_m is None else track.b_m[:, 2]
    r = track.part.radius_m
    gap = np.maximum(np.minimum(za, zb) - r - hi, lo - (np.maximum(za, zb) + r))
    return gap <= 0.0


def _previous_good_directions(first: ClosestPoints) -> FloatArray:
    """Per sample, the last well-defined direction before it (NaN where there is none yet)."""
    good = ~first.degenerate
    idx = np.where(good, np.arange(len(good)), -1)
    np.maximum.accumulate(idx, out=idx)
    filled = np.full(first.direction.shape, np.nan)
    have = idx >= 0
    filled[have] = first.direction[idx[have]]
    return filled


def _check_track(track: HumanTrack, n: int) -> None:
    """A body part's track must cover the N samples with finite positions (one-line error)."""
    if track.a_m.shape != (n, 3) or (track.b_m is not None and track.b_m.shape != (n, 3)):
        msg = f"body part {track.part.name!r}: positions must be ({n}, 3), got {track.a_m.shape}"
        raise InputError(msg)
    if not np.all(np.isfinite(track.a_m)) or (track.b_m is not None and not np.all(np.isfinite(track.b_m))):
        msg = f"body part {track.part.name!r}: positions contain NaN (fill gaps before the physics)"
        raise InputError(msg)


def _numpy_points(
    kin: Kinematics, prim: Primitive, track: HumanTrack, shape_r: FloatArray, shape_t: FloatArray
) -> ClosestPoints:
    """One pair's closest points over the N samples, numpy (coal for a mesh hull)."""
    if isinstance(prim.shape, MeshHull):
        from dsec_replay.model.meshes import closest_points_batch

        hull = prim.shape
        return closest_points_batch(hull.geometry, kin, hull.index, track.a_m, track.b_m, track.part.radius_m)
    args = (prim.shape, shape_r, shape_t, track.a_m, track.b_m)
    pts = closest_points(*args, human_radius_m=track.part.radius_m)
    if pts.degenerate.any():
        # geometry undefined at some samples: redo them with the previous direction
        fallback = _previous_good_directions(pts)
        pts = closest_points(*args, human_radius_m=track.part.radius_m, fallback_direction=fallback)
    return pts


def critical_pairs(
    model: RobotModel,
    kin: Kinematics,
    primitives: Sequence[Primitive],
    humans: Mapping[str, HumanTrack],
) -> list[CriticalPair]:
    """Every primitive x body-part pair for the kinematics batch ``kin`` (N samples), numpy: the
    reference of the compiled :func:`pair_geometry` (which the recompute uses)."""
    n = kin.jacobian_world.shape[0]
    placements: dict[str, tuple[FloatArray, FloatArray]] = {}
    out: list[CriticalPair] = []
    for track in humans.values():
        _check_track(track, n)
    for prim in primitives:
        if prim.link not in placements:
            placements[prim.link] = model.link_placement(kin, prim.link)
        link_r, link_t = placements[prim.link]
        shape_r, shape_t = shape_world_placement(link_r, link_t, prim)
        for track in humans.values():
            pts = _numpy_points(kin, prim, track, shape_r, shape_t)
            jac = model.point_jacobians(kin, prim.link, pts.robot_point_m)
            closable = closable_mask(model, prim, shape_r, shape_t, track)
            out.append(CriticalPair(pair_name(prim, track.part), prim, track.part, pts, jac, closable))
    return out


@dataclass(frozen=True)
class PairGeometry:
    """Every pair's critical points over N samples, stacked (P pairs): the compiled path.

    Point and direction arrays are (3, P, N) and per-sample arrays (P, N), so that a pairs-table
    column in pair blocks is a view (``robot_point_m[0].reshape(-1)`` is ``px``).

    Attributes:
        names, primitives, parts: per pair, in the order of :func:`critical_pairs`.
        robot_point_m, human_point_m, direction: (3, P, N) world points (m) and unit r_hj.
        distance_m: (P, N) signed distance (m); degenerate / closable: (P, N) as in :class:`CriticalPair`.
        v_point_mps: (3, P, N) velocity of the robot point (m/s), J_j qdot.
        inverse_mass_per_kg: (P, N) u^T J_j M^-1 J_j^T u along r_hj (1/kg, eq. 8).
    """

    names: list[str]
    primitives: list[Primitive]
    parts: list[BodyPart]
    robot_point_m: FloatArray
    human_point_m: FloatArray
    direction: FloatArray
    distance_m: FloatArray
    degenerate: NDArray[np.bool_]
    closable: NDArray[np.bool_]
    v_point_mps: FloatArray
    inverse_mass_per_kg: FloatArray

    def points(self, i: int) -> ClosestPoints:
        """Pair ``i``'s closest points as :class:`ClosestPoints` ((N, 3) views)."""
        return ClosestPoints(self.robot_point_m[:, i].T, self.human_point_m[:, i].T, self.distance_m[i],
                             self.direction[:, i].T, self.degenerate[i])  # fmt: skip


def _compiled_shape(prim: Primitive, track: HumanTrack) -> bool:
    """Whether the compiled closest points cover this pair (boxes: against a body point only)."""
    if isinstance(prim.shape, MeshHull):
        return False
    return not (isinstance(prim.shape, Box) and track.b_m is not None)


@dataclass(frozen=True)
class _Points:
    """The closest points of every pair (see :class:`PairGeometry`) and the pairs' indices."""

    pairs: list[tuple[int, int]]
    robot_point_m: FloatArray
    human_point_m: FloatArray
    direction: FloatArray
    distance_m: FloatArray
    degenerate: NDArray[np.bool_]


class _Placements:
    """Primitives' world placements (numpy's formula), computed on first use: the heights of
    :func:`closable_mask` and the numpy pairs need them, most primitives never do."""

    def __init__(self, model: RobotModel, kin: Kinematics, prims: list[Primitive]) -> None:
        self._model, self._kin, self._prims = model, kin, prims
        self._done: dict[int, tuple[FloatArray, FloatArray]] = {}
        self._z: dict[int, tuple[FloatArray, FloatArray]] = {}

    def __call__(self, pi: int) -> tuple[FloatArray, FloatArray]:
        if pi not in self._done:
            prim = self._prims[pi]
            self._done[pi] = shape_world_placement(*self._model.link_placement(self._kin, prim.link), prim)
        return self._done[pi]

    def z_row(self, pi: int) -> tuple[FloatArray, FloatArray]:
        """The z row (N, 3) of primitive ``pi``'s world shape rotation and its origin's z (N,):
        what :func:`closable_mask` reads, from the joint's z row alone (the full (N, 3, 3)
        placement's two stacked matrix products were 0.7 ms per primitive on 5 k samples)."""
        if pi in self._done:
            shape_r, shape_t = self._done[pi]
            return shape_r[:, 2, :], shape_t[:, 2]
        if pi not in self._z:
            prim = self._prims[pi]
            jids, f_rot, f_off = self._model.link_frames([prim.link])
            r_jz = self._kin.joint_rotation[:, jids[0], 2, :]  # (N, 3)
            link_rz = r_jz @ f_rot[0]
            link_tz = self._kin.joint_translation_m[:, jids[0], 2] + r_jz @ f_off[0]
            self._z[pi] = (link_rz @ prim.rotation, link_tz + link_rz @ prim.translation_m)
        return self._z[pi]


def _points(model: RobotModel, kin: Kinematics, prims: list[Primitive], tracks: list[HumanTrack],
            placement: _Placements) -> _Points:  # fmt: skip
    """Every (primitive, body part) pair's closest points over the N samples: compiled where
    :func:`_compiled_shape` allows, numpy / coal for the others."""
    from dsec_replay import critical_points_kernel as K

    n = kin.jacobian_world.shape[0]
    pairs = [(pi, bi) for pi in range(len(prims)) for bi in range(len(tracks))]
    n_pairs = len(pairs)
    rp = np.empty((3, n_pairs, n))
    hp = np.empty((3, n_pairs, n))
    dirs = np.empty((3, n_pairs, n))
    dist = np.empty((n_pairs, n))
    degen = np.zeros((n_pairs, n), dtype=bool)
    compiled = [i for i, (pi, bi) in enumerate(pairs) if _compiled_shape(prims[pi], tracks[bi])]
    if prims:
        jids, f_rot, f_off = model.link_frames([p.link for p in prims])
        prim_rot = np.einsum("pij,pjk->pik", f_rot, np.stack([p.rotation for p in prims]))
        prim_off = f_off + np.einsum("pij,pj->pi", f_rot, np.stack([p.translation_m for p in prims]))
    if compiled:
        kind = np.array([K.KIND_BOX if isinstance(p.shape, Box) else K.KIND_ROUNDED for p in prims], dtype=np.int64)
        half_len = np.array([0.5 * p.shape.length_m if isinstance(p.shape, Capsule) else 0.0 for p in prims])
        radius = np.array([0.0 if isinstance(p.shape, Box | MeshHull) else float(p.shape.radius_m) for p in prims])
        half_ext = np.array([p.shape.half_extents_m if isinstance(p.shape, Box) else (0.0, 0.0, 0.0) for p in prims],
                            dtype=float).reshape(len(prims), 3)  # fmt: skip
        body_a = np.ascontiguousarray(np.stack([t.a_m for t in tracks]), dtype=float)
        body_b = np.ascontiguousarray(np.stack([t.a_m if t.b_m is None else t.b_m for t in tracks]), dtype=float)
        body_r = np.array([t.part.radius_m for t in tracks], dtype=float)
        sel = np.asarray(compiled, dtype=np.int64)
        every = sel.size == n_pairs  # the usual case: the kernel writes the outputs themselves
        c_rp, c_hp, c_dir = (rp, hp, dirs) if every else (np.empty((3, sel.size, n)) for _ in range(3))
        c_dist, c_deg = (dist, degen) if every else (np.empty((sel.size, n)), np.empty((sel.size, n), dtype=bool))
        K.pair_geometry(
            np.ascontiguousarray(kin.joint_rotation), np.ascontiguousarray(kin.joint_translation_m), jids, prim_rot,
            prim_off, kind, half_len, radius, half_ext, np.array([pairs[i][0] for i in compiled], dtype=np.int64),
            np.array([pairs[i][1] for i in compiled], dtype=np.int64), body_a, body_b, body_r,
            c_rp, c_hp, c_dir, c_dist, c_deg,
        )  # fmt: skip
        if not every:
            rp[:, sel], hp[:, sel], dirs[:, sel], dist[sel], degen[sel] = c_rp, c_hp, c_dir, c_dist, c_deg
    for i in sorted(set(range(n_pairs)) - set(compiled)):
        pi, bi = pairs[i]
        pts = _numpy_points(kin, prims[pi], tracks[bi], *placement(pi))
        rp[:, i], hp[:, i], dirs[:, i] = pts.robot_point_m.T, pts.human_point_m.T, pts.direction.T
        dist[i], degen[i] = pts.distance_m, pts.degenerate
    return _Points(pairs, rp, hp, dirs, dist, degen)


def pair_distances(
    model: RobotModel, kin: Kinematics, primitives: Sequence[Primitive], humans: Mapping[str, HumanTrack]
) -> FloatArray:
    """(P, N) signed surface distances (m) of every primitive x body-part pair (the order of
    :func:`pair_geometry`), without the pairs' motion: what a contact-gap test needs."""
    n = kin.jacobian_world.shape[0]
    tracks = list(humans.values())
    for track in tracks:
        _check_track(track, n)
    prims = list(primitives)
    return _points(model, kin, prims, tracks, _Placements(model, kin, prims)).distance_m


def pair_geometry(
    model: RobotModel,
    kin: Kinematics,
    primitives: Sequence[Primitive],
    humans: Mapping[str, HumanTrack],
    velocities: FloatArray,
) -> PairGeometry:
    """Every primitive x body-part pair for the kinematics batch ``kin`` (N samples), with the robot
    points' velocities and inverse effective masses: the numbers of :func:`critical_pairs` (and of
    ``J qdot`` / :meth:`RobotModel.inverse_directional_mass` on them) from the compiled kernels of
    :mod:`dsec_replay.critical_points_kernel`; mesh hulls and box x capsule pairs on the numpy path."""
    from dsec_replay import critical_points_kernel as K

    n = kin.jacobian_world.shape[0]
    tracks = list(humans.values())
    for track in tracks:
        _check_track(track, n)
    prims = list(primitives)
    placement = _Placements(model, kin, prims)  # shared: a base-only numpy pair needs it twice
    pts = _points(model, kin, prims, tracks, placement)
    pairs, rp, hp, dirs, dist, degen = (pts.pairs, pts.robot_point_m, pts.human_point_m, pts.direction,
                                        pts.distance_m, pts.degenerate)  # fmt: skip
    n_pairs = len(pairs)
    closable = np.empty((n_pairs, n), dtype=bool)
    arm = ~model.base_dof_mask()
    for i, (pi, bi) in enumerate(pairs):
        prim, track = prims[pi], tracks[bi]
        if np.any(model.support_mask(prim.link) & arm):
            closable[i] = True  # what closable_mask gives a primitive the arm moves, without its placement
        else:
            closable[i] = _height_overlap(prim, *placement.z_row(pi), track)
    v_point = np.empty((3, n_pairs, n))
    inv_mass = np.empty((n_pairs, n))
    if n_pairs:
        masks = np.stack([model.support_mask(prims[pi].link) for pi, _ in pairs]).astype(float)
        vel = np.ascontiguousarray(velocities, dtype=float)
        failed = K.pair_motion(np.ascontiguousarray(kin.jacobian_world), np.ascontiguousarray(kin.mass_matrix), vel,
                               masks, rp, dirs, v_point, inv_mass)  # fmt: skip
        if failed:  # M not positive definite at some samples: numpy's solver (raises where singular)
            bad = np.flatnonzero(np.isnan(inv_mass).any(axis=0))
            sub = Kinematics(kin.joint_rotation[bad], kin.joint_translation_m[bad], kin.jacobian_world[bad],
                             kin.mass_matrix[bad])  # fmt: skip
            for i, (pi, _) in enumerate(pairs):
                jac = model.point_jacobians(sub, prims[pi].link, rp[:, i, bad].T)
                inv_mass[i, bad] = RobotModel.inverse_directional_mass(sub, jac, dirs[:, i, bad].T)
    return PairGeometry(
        [pair_name(prims[pi], tracks[bi].part) for pi, bi in pairs], [prims[pi] for pi, _ in pairs],
        [tracks[bi].part for _, bi in pairs], rp, hp, dirs, dist, degen, closable, v_point, inv_mass,
    )  # fmt: skip

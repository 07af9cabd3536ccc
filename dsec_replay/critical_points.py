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
    shape = prim.shape
    if isinstance(shape, MeshHull):
        z = np.einsum("nk,vk->nv", shape_r[:, 2, :], shape.vertices_m) + shape_t[:, 2:3]
        return z.min(axis=1), z.max(axis=1)
    if isinstance(shape, Box):
        half = np.abs(shape_r[:, 2, :]) @ np.asarray(shape.half_extents_m, dtype=float)
    elif isinstance(shape, Capsule):
        half = np.abs(shape_r[:, 2, 2]) * 0.5 * shape.length_m + shape.radius_m
    else:
        half = np.full(shape_t.shape[0], float(shape.radius_m))  # type: ignore[union-attr]
    return shape_t[:, 2] - half, shape_t[:, 2] + half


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
    lo, hi = primitive_heights(prim, shape_r, shape_t)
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


def critical_pairs(
    model: RobotModel,
    kin: Kinematics,
    primitives: Sequence[Primitive],
    humans: Mapping[str, HumanTrack],
) -> list[CriticalPair]:
    """Every primitive x body-part pair for the kinematics batch ``kin`` (N samples)."""
    n = kin.jacobian_world.shape[0]
    placements: dict[str, tuple[FloatArray, FloatArray]] = {}
    out: list[CriticalPair] = []
    for track in humans.values():
        if track.a_m.shape != (n, 3) or (track.b_m is not None and track.b_m.shape != (n, 3)):
            msg = f"body part {track.part.name!r}: positions must be ({n}, 3), got {track.a_m.shape}"
            raise InputError(msg)
        if not np.all(np.isfinite(track.a_m)) or (track.b_m is not None and not np.all(np.isfinite(track.b_m))):
            msg = f"body part {track.part.name!r}: positions contain NaN (fill gaps before the physics)"
            raise InputError(msg)
    for prim in primitives:
        if prim.link not in placements:
            placements[prim.link] = model.link_placement(kin, prim.link)
        link_r, link_t = placements[prim.link]
        shape_r, shape_t = shape_world_placement(link_r, link_t, prim)
        for track in humans.values():
            if isinstance(prim.shape, MeshHull):
                from dsec_replay.model.meshes import closest_points_batch

                hull = prim.shape
                pts = closest_points_batch(hull.geometry, kin, hull.index, track.a_m, track.b_m, track.part.radius_m)
                jac = model.point_jacobians(kin, prim.link, pts.robot_point_m)
                closable = closable_mask(model, prim, shape_r, shape_t, track)
                out.append(CriticalPair(pair_name(prim, track.part), prim, track.part, pts, jac, closable))
                continue
            args = (prim.shape, shape_r, shape_t, track.a_m, track.b_m)
            pts = closest_points(*args, human_radius_m=track.part.radius_m)
            if pts.degenerate.any():
                # geometry undefined at some samples: redo them with the previous direction
                fallback = _previous_good_directions(pts)
                pts = closest_points(*args, human_radius_m=track.part.radius_m, fallback_direction=fallback)
            jac = model.point_jacobians(kin, prim.link, pts.robot_point_m)
            closable = closable_mask(model, prim, shape_r, shape_t, track)
            out.append(CriticalPair(pair_name(prim, track.part), prim, track.part, pts, jac, closable))
    return out

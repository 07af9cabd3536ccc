"""The plain per-sample reference of :func:`dsec_replay.model.meshes.closest_points_batch`.

Each sample on its own, as the batch did before stop 17: new coal transforms and a new result
per ``coal.distance`` call, then the checks and the direction chosen for that sample alone. The
batch keeps the coal calls in a loop and does the rest on the whole batch at once; it must give
the same numbers, bit for bit (``tests/test_meshes.py``), and ``bench/bench_meshes.py`` times
the two in the same run. Not used by the pipeline.
"""

from __future__ import annotations

import math

import coal
import numpy as np

from dsec_replay.errors import ModelError
from dsec_replay.model.distance import COINCIDENT_TOLERANCE_M, ClosestPoints
from dsec_replay.model.meshes import (
    _POINT_SEGMENT_M,
    _WORLD_X,
    CollisionGeometry,
    FloatArray,
    _frames_from_z,
)
from dsec_replay.model.robot import Kinematics


def direction_one(
    d: float, p1: FloatArray, p2: FloatArray, normal: FloatArray, fallback: FloatArray
) -> tuple[FloatArray, bool]:
    """One sample's unit direction from the robot towards the human and whether it is degenerate
    (what :func:`dsec_replay.model.meshes._directions` computes for a whole batch)."""
    gap = p2 - p1
    gap_norm = float(np.linalg.norm(gap))
    normal_norm = float(np.linalg.norm(normal)) if np.all(np.isfinite(normal)) else 0.0
    if d > COINCIDENT_TOLERANCE_M and gap_norm > COINCIDENT_TOLERANCE_M:
        return gap / gap_norm, False
    if normal_norm > 0.5:
        return normal / normal_norm, False
    if gap_norm > COINCIDENT_TOLERANCE_M:
        return gap / gap_norm * (1.0 if d >= 0.0 else -1.0), False
    return np.asarray(fallback, dtype=float), True


def closest_points_reference(
    geometry: CollisionGeometry,
    kinematics_or_coords: Kinematics | FloatArray,
    object_index: int | str,
    human_a_m: FloatArray,
    human_b_m: FloatArray | None = None,
    human_radius_m: float = 0.0,
) -> ClosestPoints:
    """What :func:`~dsec_replay.model.meshes.closest_points_batch` returns (without its argument
    checks and ``fallback_direction``: world +x), one sample at a time."""
    index = geometry._index(object_index)
    obj = geometry.objects[index]
    ha = np.asarray(human_a_m, dtype=float)
    n = ha.shape[0]
    hb = None if human_b_m is None else np.asarray(human_b_m, dtype=float)
    radius = float(human_radius_m)
    rot, trans = geometry.object_placement(kinematics_or_coords, index)
    robot_pt = np.empty((n, 3))
    human_pt = np.empty((n, 3))
    dist = np.empty(n)
    direction = np.empty((n, 3))
    degenerate = np.zeros(n, dtype=bool)
    if hb is None:
        seg_len = np.zeros(n)
        seg_rot = np.broadcast_to(np.eye(3), (n, 3, 3))
        centre = ha
    else:
        seg = hb - ha
        seg_len = np.linalg.norm(seg, axis=1)
        is_seg = seg_len > _POINT_SEGMENT_M
        safe = np.where(is_seg, seg_len, 1.0)
        unit = np.where(is_seg[:, None], seg / safe[:, None], np.array([0.0, 0.0, 1.0]))
        seg_rot = _frames_from_z(unit)
        centre = np.where(is_seg[:, None], 0.5 * (ha + hb), ha)
    sphere = coal.Sphere(radius)
    capsule = coal.Capsule(radius, 1.0)
    for i in range(n):
        if seg_len[i] > _POINT_SEGMENT_M:
            capsule.halfLength = 0.5 * float(seg_len[i])
            human_shape = capsule
        else:
            human_shape = sphere
        result = coal.DistanceResult()
        d = coal.distance(obj.shape, coal.Transform3s(rot[i], trans[i]), human_shape,
                          coal.Transform3s(seg_rot[i], centre[i]), geometry.request, result)  # fmt: skip
        p1 = np.asarray(result.getNearestPoint1(), dtype=float)
        p2 = np.asarray(result.getNearestPoint2(), dtype=float)
        if not (math.isfinite(d) and np.all(np.isfinite(p1)) and np.all(np.isfinite(p2))):
            msg = f"coal returned a non-finite distance for {obj.name} at sample {i}"
            raise ModelError(msg)
        direction[i], degenerate[i] = direction_one(d, p1, p2, np.asarray(result.normal, dtype=float), _WORLD_X)
        robot_pt[i] = p1
        human_pt[i] = p2
        dist[i] = d
    return ClosestPoints(robot_point_m=robot_pt, human_point_m=human_pt, distance_m=dist, direction=direction,
                         degenerate=degenerate)  # fmt: skip

"""Closest points robot primitive / human part: hand calculations, coal, properties."""

from __future__ import annotations

import coal
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dsec_replay.model.distance import ClosestPoints, closest_points, shape_world_placement
from dsec_replay.model.primitives import Box, Capsule, Primitive, Shape, Sphere, rpy_to_matrix

FloatArray = np.ndarray

EYE = np.eye(3)
# A non-trivial shape placement used to check that hand cases hold in any frame.
ROT = rpy_to_matrix((0.3, -0.7, 1.9))
TRANS = np.array([0.4, -1.2, 0.8])


def _one(
    shape: Shape,
    rot: FloatArray,
    trans: FloatArray,
    a: FloatArray,
    b: FloatArray | None = None,
    radius: float = 0.0,
    fallback: FloatArray | None = None,
) -> ClosestPoints:
    """Single-sample call with (3,3)/(3,) inputs."""
    return closest_points(
        shape,
        rot[None],
        trans[None],
        np.asarray(a, dtype=float)[None],
        None if b is None else np.asarray(b, dtype=float)[None],
        radius,
        None if fallback is None else np.asarray(fallback, dtype=float)[None],
    )


def _local(
    shape: Shape,
    a_loc: list[float],
    b_loc: list[float] | None = None,
    radius: float = 0.0,
) -> tuple[ClosestPoints, ClosestPoints]:
    """The same case in the shape frame and in the placed frame (ROT, TRANS)."""
    a = np.asarray(a_loc, dtype=float)
    b = None if b_loc is None else np.asarray(b_loc, dtype=float)
    plain = _one(shape, EYE, np.zeros(3), a, b, radius)
    placed = _one(shape, ROT, TRANS, ROT @ a + TRANS, None if b is None else ROT @ b + TRANS, radius)
    return plain, placed


def _check(
    shape: Shape,
    a_loc: list[float],
    b_loc: list[float] | None,
    radius: float,
    distance: float,
    robot_loc: list[float] | None = None,
    human_loc: list[float] | None = None,
    direction_loc: list[float] | None = None,
) -> None:
    """Assert a hand-computed result, in the shape frame and in a rotated/translated frame."""
    for res, rot, trans in zip(_local(shape, a_loc, b_loc, radius), (EYE, ROT), (np.zeros(3), TRANS), strict=False):
        assert res.distance_m[0] == pytest.approx(distance, abs=1e-12)
        assert not res.degenerate[0]
        if robot_loc is not None:
            expected = rot @ np.asarray(robot_loc) + trans
            np.testing.assert_allclose(res.robot_point_m[0], expected, atol=1e-12)
        if human_loc is not None:
            expected = rot @ np.asarray(human_loc) + trans
            np.testing.assert_allclose(res.human_point_m[0], expected, atol=1e-12)
        if direction_loc is not None:
            np.testing.assert_allclose(res.direction[0], rot @ np.asarray(direction_loc), atol=1e-12)


# --- hand-computed cases -------------------------------------------------------------------


def test_sphere_point_and_sphere_sphere() -> None:
    _check(Sphere(0.1), [0, 0, 0.5], None, 0.0, 0.4, [0, 0, 0.1], [0, 0, 0.5], [0, 0, 1])
    _check(Sphere(0.1), [0, 0, 0.5], None, 0.05, 0.35, [0, 0, 0.1], [0, 0, 0.45], [0, 0, 1])
    # 3-4-5 offset, overlapping spheres: depth 0.2 + 0.4 - 0.5 = 0.1.
    _check(Sphere(0.2), [0.3, 0.4, 0], None, 0.4, -0.1, [0.12, 0.16, 0], [0.06, 0.08, 0], [0.6, 0.8, 0])


def test_capsule_point_middle_and_beyond_each_end() -> None:
    cap = Capsule(0.1, 1.0)  # axis from z = -0.5 to z = +0.5
    _check(cap, [0.5, 0, 0.2], None, 0.0, 0.4, [0.1, 0, 0.2], [0.5, 0, 0.2], [1, 0, 0])
    _check(cap, [0.3, 0, 0.9], None, 0.0, 0.5 - 0.1, [0.06, 0, 0.58], [0.3, 0, 0.9], [0.6, 0, 0.8])
    _check(cap, [0, -0.4, -0.8], None, 0.02, 0.5 - 0.12, [0, -0.08, -0.56], [0, -0.384, -0.788], [0, -0.8, -0.6])


def test_capsule_segment_parallel_overlapping() -> None:
    cap = Capsule(0.1, 1.0)
    for res, rot, trans in zip(_local(cap, [0.5, 0, -0.2], [0.5, 0, 2.0], 0.05), (EYE, ROT), (np.zeros(3), TRANS), strict=False):
        assert res.distance_m[0] == pytest.approx(0.35, abs=1e-12)
        np.testing.assert_allclose(res.direction[0], rot @ [1.0, 0.0, 0.0], atol=1e-12)
        # Not unique: any height in the overlap [-0.2, 0.5]; both points at the same height.
        robot = rot.T @ (res.robot_point_m[0] - trans)
        human = rot.T @ (res.human_point_m[0] - trans)
        assert -0.2 - 1e-12 <= robot[2] <= 0.5 + 1e-12
        np.testing.assert_allclose(robot, [0.1, 0.0, robot[2]], atol=1e-12)
        np.testing.assert_allclose(human, [0.45, 0.0, robot[2]], atol=1e-12)


def test_capsule_segment_parallel_disjoint_and_antiparallel() -> None:
    cap = Capsule(0.1, 1.0)
    expected = np.hypot(0.3, 0.5) - 0.1
    _check(cap, [0.3, 0, 1.0], [0.3, 0, 2.0], 0.0, expected, None, [0.3, 0, 1.0])
    _check(cap, [0.3, 0, 2.0], [0.3, 0, 1.0], 0.0, expected, None, [0.3, 0, 1.0])


def test_capsule_segment_crossing_and_skew() -> None:
    cap = Capsule(0.1, 1.0)
    _check(cap, [0.4, -1, 0.2], [0.4, 1, 0.2], 0.0, 0.3, [0.1, 0, 0.2], [0.4, 0, 0.2], [1, 0, 0])
    # Skew: line through (0.5, 0, 0.3) along (1, 1, 0)/sqrt(2); foot of the z-axis (0.25, -0.25).
    h = 0.25 * np.sqrt(2.0)
    c = 1.0 / np.sqrt(2.0)
    _check(cap, [0.0, -0.5, 0.3], [1.0, 0.5, 0.3], 0.0, h - 0.1, [0.1 * c, -0.1 * c, 0.3], [0.25, -0.25, 0.3])
    # Skew, both closest points clamped at ends: segment above the capsule's top end.
    _check(cap, [0.2, 0.0, 0.9], [0.2, 1.0, 1.9], 0.0, np.hypot(0.2, 0.4) - 0.1, None, [0.2, 0.0, 0.9])


def test_box_point_outside_face_edge_corner() -> None:
    box = Box((0.1, 0.2, 0.3))
    _check(box, [0.5, 0.0, 0.1], None, 0.0, 0.4, [0.1, 0.0, 0.1], [0.5, 0.0, 0.1], [1, 0, 0])
    _check(box, [0.4, -0.6, 0.0], None, 0.0, 0.5, [0.1, -0.2, 0.0], [0.4, -0.6, 0.0], [0.6, -0.8, 0])
    corner = np.sqrt(0.3**2 + 0.4**2 + 0.6**2)  # sqrt of the sum of squared excesses
    _check(box, [-0.4, 0.6, 0.9], None, 0.1, corner - 0.1, [-0.1, 0.2, 0.3])


def test_box_point_inside_uses_nearest_face() -> None:
    box = Box((0.1, 0.2, 0.3))
    # Face distances: x 0.05 (nearest, +x), y 0.2, z 0.2.
    _check(box, [0.05, 0.0, 0.1], None, 0.0, -0.05, [0.1, 0.0, 0.1], [0.05, 0.0, 0.1], [1, 0, 0])
    _check(box, [0.05, 0.0, 0.1], None, 0.02, -0.07, [0.1, 0.0, 0.1], [0.03, 0.0, 0.1], [1, 0, 0])
    # Nearest face -y at depth 0.03.
    _check(box, [0.0, -0.17, -0.1], None, 0.0, -0.03, [0.0, -0.2, -0.1], [0.0, -0.17, -0.1], [0, -1, 0])


def test_box_point_distance_is_continuous_across_the_surface() -> None:
    box = Box((0.1, 0.2, 0.3))
    for offset in (1e-7, 1e-10, 0.0, -1e-10, -1e-7):
        for res, _rot, _trans in zip(_local(box, [0.1 + offset, 0.05, 0.0]), (EYE, ROT), (0, 0), strict=False):
            assert res.distance_m[0] == pytest.approx(offset, abs=1e-12)
            assert not res.degenerate[0]


def test_box_segment_crossing_a_corner_region() -> None:
    box = Box((0.1, 0.1, 0.1))
    # Segment x + y = 0.3 at z = 0.2: minimum of (x-0.1)^2 + (0.2-x)^2 + 0.1^2 at x = 0.15.
    _check(box, [0.3, 0.0, 0.2], [0.0, 0.3, 0.2], 0.0, np.sqrt(0.015), [0.1, 0.1, 0.1], [0.15, 0.15, 0.2])
    # The same segment extended so the minimum stays interior, with a human radius.
    _check(box, [0.6, -0.3, 0.2], [-0.3, 0.6, 0.2], 0.01, np.sqrt(0.015) - 0.01, [0.1, 0.1, 0.1])


def test_box_segment_penetrating_through_a_face() -> None:
    box = Box((0.1, 0.1, 0.1))
    # Segment along x through the box at z = 0.05: nearest exit is +z, depth 0.05.
    _check(box, [-0.5, 0.0, 0.05], [0.5, 0.0, 0.05], 0.01, -0.06, [0.0, 0.0, 0.1], [0.0, 0.0, 0.04], [0, 0, 1])
    # Segment poking in at an angle: the deepest end (0, 0.03, 0.07) exits through +z, depth 0.03.
    _check(box, [0.0, 0.03, 0.07], [0.0, 0.33, 0.37], 0.0, -0.03, [0.0, 0.03, 0.1], [0.0, 0.03, 0.07], [0, 0, 1])


def test_box_segment_penetrating_across_an_edge() -> None:
    box = Box((0.1, 0.1, 0.1))
    # Line x + y = 0.16 cuts off the edge x = y = 0.1: the separating direction is (1, 1, 0)/sqrt 2,
    # depth (0.2 - 0.16)/sqrt 2 < any face depth.
    depth = 0.04 / np.sqrt(2.0)
    c = 1.0 / np.sqrt(2.0)
    _check(box, [-0.42, 0.58, 0.0], [0.58, -0.42, 0.0], 0.0, -depth, [0.1, 0.1, 0.0], [0.08, 0.08, 0.0], [c, c, 0])


def test_zero_length_segments_equal_points() -> None:
    a = np.array([0.3, -0.2, 0.45])
    for shape in (Sphere(0.1), Capsule(0.1, 0.4), Box((0.1, 0.2, 0.3))):
        point = _one(shape, ROT, TRANS, a, None, 0.05)
        seg = _one(shape, ROT, TRANS, a, a.copy(), 0.05)
        np.testing.assert_allclose(seg.robot_point_m, point.robot_point_m, atol=1e-14)
        np.testing.assert_allclose(seg.distance_m, point.distance_m, atol=1e-14)
    # A zero-length capsule is a sphere.
    seg_end = a + np.array([0.2, 0.1, -0.3])
    cap0 = _one(Capsule(0.1, 0.0), ROT, TRANS, a, seg_end, 0.02)
    sph = _one(Sphere(0.1), ROT, TRANS, a, seg_end, 0.02)
    np.testing.assert_allclose(cap0.human_point_m, sph.human_point_m, atol=1e-14)
    np.testing.assert_allclose(cap0.distance_m, sph.distance_m, atol=1e-14)


def test_shape_world_placement_composes_link_and_origin() -> None:
    yaw90 = rpy_to_matrix((0.0, 0.0, np.pi / 2))
    prim = Primitive("p", "link", Sphere(0.1), xyz_m=(1.0, 0.0, 0.5), rpy_rad=(np.pi / 2, 0.0, 0.0))
    rot, trans = shape_world_placement(yaw90[None], np.array([[2.0, 3.0, 0.0]]), prim)
    np.testing.assert_allclose(trans[0], [2.0, 4.0, 0.5], atol=1e-12)
    # Shape z = link -y after the roll, = world +x after the yaw.
    np.testing.assert_allclose(rot[0] @ [0.0, 0.0, 1.0], [1.0, 0.0, 0.0], atol=1e-12)


# --- against coal --------------------------------------------------------------------------


def _random_rotations(rng: np.random.Generator, n: int) -> FloatArray:
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], axis=-1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], axis=-1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], axis=-1),
        ],
        axis=1,
    )


def _z_to(direction: FloatArray) -> FloatArray:
    """A rotation taking +z to the unit vector of ``direction`` (coal capsules lie along z)."""
    d = direction / np.linalg.norm(direction)
    v = np.cross([0.0, 0.0, 1.0], d)
    c = d[2]
    if np.linalg.norm(v) < 1e-12:
        return EYE.copy() if c > 0 else np.diag([1.0, -1.0, -1.0])
    vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return EYE + vx + vx @ vx / (1.0 + c)


def _coal_geometry(shape: Shape) -> coal.ShapeBase:
    if isinstance(shape, Sphere):
        return coal.Sphere(shape.radius_m)
    if isinstance(shape, Capsule):
        # coal 3: Capsule(radius, lz) with lz the FULL length (halfLength = lz / 2), read in
        # include/coal/shape/geometric_shapes.h; same axis convention (local z) as ours.
        return coal.Capsule(shape.radius_m, shape.length_m)
    # coal.Box takes the full side lengths (halfSide = sides / 2).
    return coal.Box(*(2.0 * np.asarray(shape.half_extents_m)))


def test_coal_capsule_and_box_conventions() -> None:
    cap = coal.Capsule(0.1, 0.6)
    assert cap.halfLength == pytest.approx(0.3)
    np.testing.assert_allclose(coal.Box(1.0, 2.0, 3.0).halfSide, [0.5, 1.0, 1.5])


@pytest.mark.parametrize("kind", ["sphere", "capsule", "box"])
def test_against_coal_random(kind: str) -> None:
    """300 random cases per shape type (fixed seed), separated and overlapping, against coal.

    coal's convention (include/coal/collision_data.h): ``normal`` points from o1 to o2 and
    ``p2 - p1 = dist * normal`` with ``dist`` signed; with robot = o1 and human = o2 this is
    exactly our ``direction`` and ``human_point - robot_point = distance * direction``.
    Random continuous configurations are generic, so the closest points are unique there.
    """
    rng = np.random.default_rng({"sphere": 11, "capsule": 12, "box": 13}[kind])
    n_shapes, n_samples = 20, 15
    req = coal.DistanceRequest()
    req.enable_signed_distance = True
    req.gjk_tolerance = 1e-12
    req.gjk_max_iterations = 1000
    req.epa_tolerance = 1e-12
    req.epa_max_iterations = 1000
    n_apart = n_overlap = 0
    for _ in range(n_shapes):
        if kind == "sphere":
            shape: Shape = Sphere(float(rng.uniform(0.02, 0.3)))
        elif kind == "capsule":
            shape = Capsule(float(rng.uniform(0.02, 0.2)), float(rng.uniform(0.0, 0.6)))
        else:
            shape = Box(tuple(float(v) for v in rng.uniform(0.03, 0.4, 3)))
        rot = _random_rotations(rng, n_samples)
        trans = rng.uniform(-0.3, 0.3, (n_samples, 3))
        a = rng.uniform(-0.5, 0.5, (n_samples, 3))
        is_segment = rng.random() < 0.6
        b = a + rng.uniform(-0.5, 0.5, (n_samples, 3)) if is_segment else None
        radius = float(rng.uniform(0.01, 0.1))
        res = closest_points(shape, rot, trans, a, b, radius)
        geom = _coal_geometry(shape)
        for i in range(n_samples):
            if b is None:
                human = coal.Sphere(radius)
                human_tf = coal.Transform3s(EYE, a[i])
            else:
                human = coal.Capsule(radius, float(np.linalg.norm(b[i] - a[i])))
                human_tf = coal.Transform3s(_z_to(b[i] - a[i]), 0.5 * (a[i] + b[i]))
            out = coal.DistanceResult()
            dist = coal.distance(geom, coal.Transform3s(rot[i], trans[i]), human, human_tf, req, out)
            if abs(dist) < 1e-4:
                continue  # touching: the normal is ill-conditioned for an iterative solver
            n_apart += dist > 0
            n_overlap += dist < 0
            assert res.distance_m[i] == pytest.approx(dist, abs=1e-6)
            np.testing.assert_allclose(res.robot_point_m[i], out.getNearestPoint1(), atol=1e-5)
            np.testing.assert_allclose(res.human_point_m[i], out.getNearestPoint2(), atol=1e-5)
            np.testing.assert_allclose(res.direction[i], out.normal, atol=1e-5)
    assert n_apart > 100
    assert n_overlap > 20


# --- vectorization, degenerate cases, validation -------------------------------------------


@pytest.mark.parametrize("shape", [Sphere(0.15), Capsule(0.1, 0.5), Box((0.1, 0.2, 0.15))])
def test_vectorized_equals_single_calls(shape: Shape) -> None:
    rng = np.random.default_rng(5)
    n = 40
    rot = _random_rotations(rng, n)
    trans = rng.uniform(-0.2, 0.2, (n, 3))
    a = rng.uniform(-0.5, 0.5, (n, 3))
    b = a + rng.uniform(-0.4, 0.4, (n, 3))
    a[3] = trans[3]  # a degenerate sample for sphere/capsule (core point on the core)
    b[3] = trans[3]
    fallback = rng.normal(size=(n, 3))
    batch = closest_points(shape, rot, trans, a, b, 0.03, fallback)
    assert np.any(batch.distance_m < 0) and np.any(batch.distance_m > 0)
    for i in range(n):
        one = slice(i, i + 1)
        single = closest_points(shape, rot[one], trans[one], a[one], b[one], 0.03, fallback[one])
        np.testing.assert_array_equal(single.distance_m, batch.distance_m[i : i + 1])
        np.testing.assert_array_equal(single.robot_point_m, batch.robot_point_m[i : i + 1])
        np.testing.assert_array_equal(single.human_point_m, batch.human_point_m[i : i + 1])
        np.testing.assert_array_equal(single.direction, batch.direction[i : i + 1])
        np.testing.assert_array_equal(single.degenerate, batch.degenerate[i : i + 1])


def test_degenerate_coincident_cores_use_fallback() -> None:
    centre = np.array([[0.1, 0.2, 0.3], [0.1, 0.2, 0.3], [0.1, 0.2, 0.3]])
    rot = np.broadcast_to(EYE, (3, 3, 3))
    fallback = np.array([[0.0, 0.0, 2.0], [np.nan, 0.0, 0.0], [0.0, 0.0, 0.0]])
    res = closest_points(Sphere(0.2), rot, centre, centre, None, 0.05, fallback)
    assert res.degenerate.tolist() == [True, True, True]
    # Row 0 uses its (normalized) fallback; unusable rows (NaN, zero) fall back to world +x.
    np.testing.assert_allclose(res.direction, [[0, 0, 1], [1, 0, 0], [1, 0, 0]], atol=1e-15)
    np.testing.assert_allclose(res.distance_m, -0.25, atol=1e-15)
    np.testing.assert_allclose(res.robot_point_m[0], [0.1, 0.2, 0.5], atol=1e-15)
    np.testing.assert_allclose(res.human_point_m[0], [0.1, 0.2, 0.25], atol=1e-15)
    for arr in (res.robot_point_m, res.human_point_m, res.distance_m, res.direction):
        assert np.all(np.isfinite(arr))
    # No fallback at all: world +x.
    res = _one(Sphere(0.2), EYE, centre[0], centre[0])
    assert res.degenerate[0]
    np.testing.assert_allclose(res.direction[0], [1, 0, 0])
    # Capsule axis crossed by the human segment: cores intersect.
    end_a = TRANS + ROT @ [-0.5, 0, 0.2]
    end_b = TRANS + ROT @ [0.5, 0, 0.2]
    res = _one(Capsule(0.1, 1.0), ROT, TRANS, end_a, end_b, 0.0, np.array([0.0, 1.0, 0.0]))
    assert res.degenerate[0]
    assert res.distance_m[0] == pytest.approx(-0.1, abs=1e-12)
    np.testing.assert_allclose(res.direction[0], [0, 1, 0])


def test_box_centre_is_not_degenerate() -> None:
    res = _one(Box((0.3, 0.1, 0.2)), ROT, TRANS, TRANS, None, 0.05)
    assert not res.degenerate[0]
    assert res.distance_m[0] == pytest.approx(-0.15, abs=1e-12)
    assert abs(abs(float(res.direction[0] @ ROT[:, 1])) - 1.0) < 1e-12


def test_empty_input() -> None:
    empty = np.zeros((0, 3))
    res = closest_points(Box((0.1, 0.1, 0.1)), np.zeros((0, 3, 3)), empty, empty, empty)
    assert res.distance_m.shape == (0,)
    assert res.direction.shape == (0, 3)


def test_input_validation() -> None:
    one = np.zeros((1, 3))
    rot = EYE[None]
    with pytest.raises(ValueError, match="shape_translation_m"):
        closest_points(Sphere(0.1), rot, np.zeros(3), one)
    with pytest.raises(ValueError, match="shape_rotation"):
        closest_points(Sphere(0.1), EYE, one, one)
    with pytest.raises(ValueError, match="human_a_m"):
        closest_points(Sphere(0.1), rot, one, np.zeros((2, 3)))
    with pytest.raises(ValueError, match="human_b_m"):
        closest_points(Sphere(0.1), rot, one, one, np.zeros((1, 2)))
    with pytest.raises(ValueError, match="non-finite"):
        closest_points(Sphere(0.1), rot, one, np.array([[np.nan, 0.0, 0.0]]))
    with pytest.raises(ValueError, match="proper rotation"):
        closest_points(Sphere(0.1), 2.0 * rot, one, one)
    with pytest.raises(ValueError, match="proper rotation"):
        closest_points(Sphere(0.1), np.diag([1.0, 1.0, -1.0])[None], one, one)
    with pytest.raises(ValueError, match="human_radius_m"):
        closest_points(Sphere(0.1), rot, one, one, None, -0.1)
    with pytest.raises(ValueError, match="fallback_direction"):
        closest_points(Sphere(0.1), rot, one, one, None, 0.0, np.zeros((2, 3)))
    with pytest.raises(ValueError, match="link_translation_m"):
        shape_world_placement(rot, np.zeros(3), Primitive("p", "l", Sphere(0.1)))


# --- properties ----------------------------------------------------------------------------

_coord = st.floats(-0.6, 0.6, allow_nan=False, allow_infinity=False)
_vec = st.tuples(_coord, _coord, _coord)
_shapes = st.one_of(
    st.builds(Sphere, st.floats(0.01, 0.3)),
    st.builds(Capsule, st.floats(0.01, 0.2), st.floats(0.0, 0.8)),
    st.builds(Box, st.tuples(st.floats(0.01, 0.4), st.floats(0.01, 0.4), st.floats(0.01, 0.4))),
)


@settings(max_examples=250, deadline=None)
@given(
    shape=_shapes,
    rpy=st.tuples(st.floats(-3.2, 3.2), st.floats(-3.2, 3.2), st.floats(-3.2, 3.2)),
    trans=_vec,
    a=_vec,
    b=st.one_of(st.none(), _vec),
    radius=st.floats(0.0, 0.2),
    rpy2=st.tuples(st.floats(-3.2, 3.2), st.floats(-3.2, 3.2), st.floats(-3.2, 3.2)),
    trans2=_vec,
)
def test_properties(
    shape: Shape,
    rpy: tuple[float, float, float],
    trans: tuple[float, float, float],
    a: tuple[float, float, float],
    b: tuple[float, float, float] | None,
    radius: float,
    rpy2: tuple[float, float, float],
    trans2: tuple[float, float, float],
) -> None:
    rot = rpy_to_matrix(rpy)
    t = np.asarray(trans)
    pa = np.asarray(a)
    pb = None if b is None else np.asarray(b)
    res = _one(shape, rot, t, pa, pb, radius)
    for arr in (res.robot_point_m, res.human_point_m, res.distance_m, res.direction):
        assert np.all(np.isfinite(arr))
    assert np.linalg.norm(res.direction[0]) == pytest.approx(1.0, abs=1e-12)
    gap = res.human_point_m[0] - res.robot_point_m[0]
    # Exact to rounding; degenerate samples to the 1e-9 m coincidence tolerance.
    tol = 3e-9 if res.degenerate[0] else 1e-12
    np.testing.assert_allclose(gap, res.distance_m[0] * res.direction[0], atol=tol)
    assert abs(res.distance_m[0]) == pytest.approx(np.linalg.norm(gap), abs=tol)
    # A common rigid transform of robot and human moves the result rigidly.
    rot2 = rpy_to_matrix(rpy2)
    t2 = np.asarray(trans2)
    moved_b = None if pb is None else rot2 @ pb + t2
    moved = _one(shape, rot2 @ rot, rot2 @ t + t2, rot2 @ pa + t2, moved_b, radius)
    assert moved.distance_m[0] == pytest.approx(res.distance_m[0], abs=1e-9)
    # The witness points lie on the surfaces (they need not be unique, e.g. at ties, so
    # they are not compared across frames): the robot point is at distance 0 from the
    # primitive; the human point is in the human part, on its surface when apart.
    # (Degenerate samples put the robot point at core + radius * fallback, which is on a
    # capsule's surface only if the fallback is normal to its axis.)
    if not res.degenerate[0]:
        on_robot = _one(shape, rot, t, res.robot_point_m[0])
        assert on_robot.distance_m[0] == pytest.approx(0.0, abs=1e-9)
    seg_b = pa if pb is None else pb
    axis = seg_b - pa
    length_sq = float(axis @ axis)
    lam = 0.0
    if length_sq > 0.0:
        lam = float(np.clip((res.human_point_m[0] - pa) @ axis / length_sq, 0.0, 1.0))
    from_core = float(np.linalg.norm(res.human_point_m[0] - (pa + lam * axis)))
    assert from_core <= radius + 1e-9
    if res.distance_m[0] > 0.0:
        assert from_core == pytest.approx(radius, abs=1e-9)


def test_rounded_batch_equals_per_shape_calls() -> None:
    """closest_points_rounded (many primitives, one instant) == closest_points per primitive."""
    from dsec_replay.model.distance import closest_points_rounded
    from dsec_replay.model.primitives import Capsule as _Capsule
    from dsec_replay.model.primitives import Sphere as _Sphere

    rng = np.random.default_rng(42)
    shapes = [_Sphere(0.1), _Capsule(0.05, 0.4), _Capsule(0.08, 0.0), _Sphere(0.02)]
    rots, trans, ra, rb, rr = [], [], [], [], []
    for shp in shapes:
        q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        q *= np.sign(np.linalg.det(q))
        t = rng.normal(size=3)
        half = 0.5 * getattr(shp, "length_m", 0.0)
        rots.append(q)
        trans.append(t)
        ra.append(t - half * q[:, 2])
        rb.append(t + half * q[:, 2])
        rr.append(shp.radius_m)
    ha = rng.normal(size=(4, 3))
    hb = ha + rng.normal(scale=0.2, size=(4, 3))
    got = closest_points_rounded(np.array(ra), np.array(rb), np.array(rr), ha, hb, np.full(4, 0.03))
    for i, shp in enumerate(shapes):
        one = closest_points(shp, rots[i][None], trans[i][None], ha[i : i + 1], hb[i : i + 1], human_radius_m=0.03)
        assert got.distance_m[i] == pytest.approx(one.distance_m[0], abs=1e-12)
        assert got.robot_point_m[i] == pytest.approx(one.robot_point_m[0], abs=1e-12)
        assert got.direction[i] == pytest.approx(one.direction[0], abs=1e-12)


def test_box_point_batch_equals_per_shape_calls() -> None:
    """closest_points_box_point (many boxes, one instant) == closest_points per box, inside too."""
    from dsec_replay.model.distance import closest_points_box_point

    rng = np.random.default_rng(7)
    n = 60
    rots, trans, halves, pts = [], [], [], []
    for _ in range(n):
        q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        q *= np.sign(np.linalg.det(q))
        rots.append(q)
        trans.append(rng.normal(size=3))
        halves.append(rng.uniform(0.05, 0.5, size=3))
        pts.append(trans[-1] + q @ (halves[-1] * rng.uniform(-1.6, 1.6, size=3)))  # some inside
    rad = rng.uniform(0.0, 0.05, size=n)
    got = closest_points_box_point(np.array(rots), np.array(trans), np.array(halves), np.array(pts), rad)
    inside = 0
    for i in range(n):
        one = closest_points(Box(tuple(halves[i])), rots[i][None], trans[i][None], pts[i][None], human_radius_m=rad[i])
        inside += int(one.distance_m[0] + rad[i] < 0)
        assert got.distance_m[i] == pytest.approx(one.distance_m[0], abs=1e-12)
        assert got.robot_point_m[i] == pytest.approx(one.robot_point_m[0], abs=1e-12)
        assert got.human_point_m[i] == pytest.approx(one.human_point_m[0], abs=1e-12)
        assert got.direction[i] == pytest.approx(one.direction[0], abs=1e-12)
    assert inside > 3, "the sample must include points inside the box"

"""Collision geometry of a URDF through coal (dsec_replay.model.meshes).

Each check is against an independent computation: Pinocchio's own geometry placements and a
direct ``coal.distance`` call, the triangle-soup (BVH) distance, the STL file parsed with
numpy, the URDF's numbers.
"""

from __future__ import annotations

import struct
from pathlib import Path

import coal
import numpy as np
import pinocchio as pin
import pytest

from dsec_replay.errors import ModelError
from dsec_replay.model.mesh_reference import closest_points_reference, direction_one
from dsec_replay.model.meshes import _directions, closest_points_batch, load_collision_geometry
from dsec_replay.model.robot import RobotModel

DATA = Path(__file__).parent / "data" / "meshes"
ROBOTS = Path(__file__).resolve().parents[2] / "shared" / "data" / "robots"
PANDA = ROBOTS / "example-robot-data" / "robots" / "panda_description" / "urdf" / "panda.urdf"

needs_panda = pytest.mark.skipif(
    not PANDA.is_file(),
    reason=f"Panda URDF of example-robot-data not found at {PANDA} (../shared/data absent)",
)


def _stl_vertices(path: Path) -> np.ndarray:
    """Unique vertices (m) of a binary STL, parsed with numpy only."""
    raw = path.read_bytes()
    (count,) = struct.unpack_from("<I", raw, 80)
    rec = np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("attr", "<u2")])
    tris = np.frombuffer(raw, dtype=rec, count=count, offset=84)
    return np.unique(tris["v"].reshape(-1, 3).astype(float), axis=0)


@pytest.fixture(scope="module")
def panda() -> tuple[RobotModel, object]:
    if not PANDA.is_file():
        pytest.skip(
            f"Panda URDF of example-robot-data not found at {PANDA} (../shared/data absent)"
        )
    model = RobotModel.from_urdf_file(PANDA, base="fixed")
    return model, load_collision_geometry(model, PANDA, [ROBOTS])


def _random_coords(model: RobotModel, rng: np.random.Generator, n: int) -> np.ndarray:
    lo = np.asarray(model._model.lowerPositionLimit, dtype=float)
    hi = np.asarray(model._model.upperPositionLimit, dtype=float)
    return rng.uniform(lo, hi, size=(n, model.nv))


# --------------------------------------------------------------------------- (a) report
@needs_panda
@pytest.mark.shared_data
def test_panda_links_get_hulls_and_boxes(panda) -> None:
    _model, geom = panda
    by_link = {lk.link: lk for lk in geom.links}
    for k in range(8):
        link = by_link[f"panda_link{k}"]
        assert link.kinds == ("mesh",), link
        obj = geom.objects[link.object_indices[0]]
        assert obj.mesh_path is not None and obj.mesh_path.endswith(f"collision/link{k}.stl")
        assert isinstance(obj.shape, coal.Convex)
        # The hull's vertices are vertices of the STL, and they span the same bounding box.
        stl = _stl_vertices(Path(obj.mesh_path))
        hull = np.asarray(obj.shape.points(), dtype=float)
        assert obj.hull_vertices == hull.shape[0] >= 4
        gap = np.min(np.linalg.norm(hull[:, None, :] - stl[None, :, :], axis=2), axis=1)
        assert gap.max() < 1e-6
        np.testing.assert_allclose(hull.min(axis=0), stl.min(axis=0), atol=1e-6)
        np.testing.assert_allclose(hull.max(axis=0), stl.max(axis=0), atol=1e-6)
        assert f"link{k}.stl (convex hull, {obj.hull_vertices} vertices)" in geom.report()
    assert by_link["panda_hand"].kinds == ("mesh",)
    # URDF: each finger has 4 boxes, the first one 22 x 15 x 20 mm.
    for side in ("left", "right"):
        fingers = by_link[f"panda_{side}finger"]
        assert fingers.kinds == ("box",) * 4
        first = geom.objects[fingers.object_indices[0]].shape
        np.testing.assert_allclose(
            2.0 * np.asarray(first.halfSide), [0.022, 0.015, 0.020], atol=1e-12
        )
        assert f"panda_{side}finger: box 0.022 x 0.015 x 0.02 m" in geom.report()
    assert by_link["panda_link8"].summary == "none"
    assert any("'panda_link8'" in w for w in geom.warnings)
    assert any("'panda_hand_tcp'" in w for w in geom.warnings)
    assert len(geom.objects) == 17


# --------------------------------------------------------------- (b) batch == direct coal
@needs_panda
@pytest.mark.shared_data
def test_batch_equals_direct_coal(panda) -> None:
    model, geom = panda
    rng = np.random.default_rng(7)
    coords = _random_coords(model, rng, 6)
    # Pinocchio's own geometry model and placements, hulls rebuilt from its meshes.
    gm = pin.buildGeomFromUrdf(
        model._model, str(PANDA), pin.GeometryType.COLLISION, package_dirs=[str(ROBOTS)]
    )
    gd = pin.GeometryData(gm)
    data = model._model.createData()
    names = ["panda_link2_0", "panda_link4_0", "panda_hand_0", "panda_leftfinger_2"]
    human_a = rng.uniform([-0.6, -0.6, 0.0], [0.6, 0.6, 1.1], size=(6, 3))
    human_b = human_a + rng.normal(size=(6, 3)) * 0.2
    kin = model.kinematics(coords)
    for name in names:
        gid = gm.getGeometryId(name)
        ref_geom = gm.geometryObjects[gid].geometry
        if isinstance(ref_geom, coal.BVHModelBase):
            ref_geom.buildConvexHull(True, "Qt")
            ref_geom = ref_geom.convex
        for capsule in (False, True):
            b = human_b if capsule else None
            got = closest_points_batch(geom, coords, name, human_a, b, 0.04)
            got_kin = closest_points_batch(geom, kin, name, human_a, b, 0.04)
            np.testing.assert_array_equal(got.distance_m, got_kin.distance_m)
            for i in range(len(coords)):
                pin.updateGeometryPlacements(
                    model._model, data, gm, gd, model.to_pinocchio_q(coords[i])
                )
                m = gd.oMg[gid]
                if capsule:
                    axis = human_b[i] - human_a[i]
                    length = float(np.linalg.norm(axis))
                    quat = pin.Quaternion.FromTwoVectors(np.array([0.0, 0.0, 1.0]), axis / length)
                    human = coal.Capsule(0.04, length)
                    t2 = coal.Transform3s(quat.matrix(), 0.5 * (human_a[i] + human_b[i]))
                else:
                    human = coal.Sphere(0.04)
                    t2 = coal.Transform3s(np.eye(3), human_a[i])
                res = coal.DistanceResult()
                d = coal.distance(
                    ref_geom,
                    coal.Transform3s(m.rotation, m.translation),
                    human,
                    t2,
                    coal.DistanceRequest(),
                    res,
                )
                assert abs(got.distance_m[i] - d) < 1e-9, (name, i)
                np.testing.assert_allclose(got.robot_point_m[i], res.getNearestPoint1(), atol=1e-9)
                np.testing.assert_allclose(got.human_point_m[i], res.getNearestPoint2(), atol=1e-9)
            # Conventions: unit direction, human - robot = distance * direction.
            np.testing.assert_allclose(np.linalg.norm(got.direction, axis=1), 1.0, atol=1e-12)
            np.testing.assert_allclose(
                got.human_point_m - got.robot_point_m,
                got.distance_m[:, None] * got.direction,
                atol=1e-6,
            )


@needs_panda
@pytest.mark.shared_data
def test_planar_base_moves_the_geometry() -> None:
    """With a planar base at (x, y, yaw), the distance equals the fixed-base one to the moved-back human."""
    planar = RobotModel.from_urdf_file(PANDA, base="planar")
    fixed = RobotModel.from_urdf_file(PANDA, base="fixed")
    gp = load_collision_geometry(planar, PANDA, [ROBOTS])
    gf = load_collision_geometry(fixed, PANDA, [ROBOTS])
    rng = np.random.default_rng(3)
    arm = _random_coords(fixed, rng, 4)
    base = np.array([[0.3, -0.2, 0.7], [1.0, 2.0, -2.5], [0.0, 0.0, 0.0], [-0.5, 0.4, 3.0]])
    human = rng.uniform(-0.5, 0.5, size=(4, 3)) + np.array([0.0, 0.0, 0.5])
    world_human = np.empty_like(human)
    for i, (x, y, yaw) in enumerate(base):
        c, s = np.cos(yaw), np.sin(yaw)
        world_human[i] = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]) @ human[i] + [x, y, 0.0]
    for name in ("panda_link0_0", "panda_link5_0", "panda_rightfinger_0"):
        dp = closest_points_batch(gp, np.hstack([base, arm]), name, world_human, None, 0.05)
        df = closest_points_batch(gf, arm, name, human, None, 0.05)
        np.testing.assert_allclose(dp.distance_m, df.distance_m, atol=1e-7)


# ------------------------------------------------------------------ (c) hull vs BVH mesh
@needs_panda
@pytest.mark.shared_data
def test_hull_distance_bounds_the_mesh_distance(panda) -> None:
    model, geom = panda
    rng = np.random.default_rng(11)
    coords = _random_coords(model, rng, 20)
    req = coal.DistanceRequest()
    worst = 0.0
    outside = no_interior = 0
    for idx, obj in enumerate(geom.objects):
        if obj.mesh is None:
            continue
        rot, trans = geom.object_placement(coords, idx)
        # A human sphere 5-30 cm from the link's origin, in a random direction.
        dirs = rng.normal(size=(20, 3))
        dirs /= np.linalg.norm(dirs, axis=1)[:, None]
        human = trans + dirs * rng.uniform(0.05, 0.3, size=(20, 1))
        hull = closest_points_batch(geom, coords, idx, human, None, 0.03)
        for i in range(20):
            res = coal.DistanceResult()
            d_mesh = coal.distance(
                obj.mesh,
                coal.Transform3s(rot[i], trans[i]),
                coal.Sphere(0.03),
                coal.Transform3s(np.eye(3), human[i]),
                req,
                res,
            )
            # The hull contains the mesh: never farther (to GJK's tolerance, 1e-6 relative).
            assert hull.distance_m[i] <= d_mesh + 1e-5, (obj.name, i)
            if hull.distance_m[i] > 0.0:  # outside the hull, hence outside the mesh
                worst = max(worst, d_mesh - hull.distance_m[i])
                outside += 1
            elif d_mesh > 0.0:
                no_interior += 1  # inside the solid, yet the triangle soup reports a gap
    # Panda's collision meshes are convex already: hull and mesh agree to GJK's tolerance.
    assert outside >= 100
    assert worst < 0.003, worst
    # The reason for the hull: a sphere inside a link is at a positive BVH distance.
    assert no_interior >= 1, no_interior


# -------------------------------------------------- (d) copied mesh, relative and package://
def test_tiny_urdf_relative_and_package_paths() -> None:
    urdf = DATA / "tiny_link4.urdf"
    model = RobotModel.from_urdf_file(urdf, base="fixed")
    stl = _stl_vertices(DATA / "panda_link4.stl")
    rel = load_collision_geometry(model, urdf)  # relative to the URDF's folder
    text = urdf.read_text().replace(
        'filename="panda_link4.stl"', 'filename="package://meshes/panda_link4.stl"'
    )
    pkg = load_collision_geometry(model, text, [DATA.parent])  # DATA.parent holds meshes/
    for geom in (rel, pkg):
        (obj,) = geom.objects
        assert obj.link == "arm" and obj.kind == "mesh"
        assert Path(obj.mesh_path or "").resolve() == (DATA / "panda_link4.stl").resolve()
        hull = np.asarray(obj.shape.points(), dtype=float)
        np.testing.assert_allclose(hull.max(axis=0), stl.max(axis=0), atol=1e-6)
    # Placement: joint at z = 0.1, collision origin x = 0.05, yaw 0.3, then j1 = 0.5 rad.
    rot, trans = rel.object_placement(np.array([[0.5]]), 0)
    c, s = np.cos(0.8), np.sin(0.8)
    np.testing.assert_allclose(rot[0], [[c, -s, 0], [s, c, 0], [0, 0, 1]], atol=1e-12)
    np.testing.assert_allclose(trans[0], [0.05 * np.cos(0.5), 0.05 * np.sin(0.5), 0.1], atol=1e-12)
    # A far sphere straight above: the hull lies below its top vertex (distance >= the
    # height gap) and its nearest vertex is no closer than the hull (distance <= that).
    top = 0.1 + stl[:, 2].max()
    far = closest_points_batch(rel, np.array([[0.0]]), 0, np.array([[0.0, 0.0, 2.0]]), None, 0.1)
    nearest_vertex = np.min(np.linalg.norm(_hull_world(rel) - [0.0, 0.0, 2.0], axis=1))
    assert 2.0 - top - 0.1 - 1e-9 <= far.distance_m[0] <= nearest_vertex - 0.1 + 1e-9


def _hull_world(geom) -> np.ndarray:
    rot, trans = geom.object_placement(np.array([[0.0]]), 0)
    return np.asarray(geom.objects[0].shape.points(), dtype=float) @ rot[0].T + trans[0]


def test_penetration_is_negative_with_coal_normal() -> None:
    urdf = DATA / "tiny_link4.urdf"
    model = RobotModel.from_urdf_file(urdf, base="fixed")
    geom = load_collision_geometry(model, urdf)
    centre = _hull_world(geom).mean(axis=0)
    got = closest_points_batch(
        geom,
        np.zeros((3, 1)),
        0,
        np.tile(centre, (3, 1)),
        np.tile(centre + np.array([0.0, 0.0, 0.02]), (3, 1)),
        0.01,
    )
    assert np.all(got.distance_m < 0.0)
    assert np.all(np.isfinite(got.direction)) and not got.degenerate.any()
    np.testing.assert_allclose(np.linalg.norm(got.direction, axis=1), 1.0, atol=1e-9)
    np.testing.assert_allclose(
        got.human_point_m - got.robot_point_m, got.distance_m[:, None] * got.direction, atol=1e-6
    )


# ------------------------------------------- (f) the batch against its per-sample reference
def _assert_same_points(got, ref) -> None:
    for name in ("robot_point_m", "human_point_m", "distance_m", "direction", "degenerate"):
        np.testing.assert_array_equal(getattr(got, name), getattr(ref, name), err_msg=name)


def _human_samples(rng: np.random.Generator, n: int, inside: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Human ends: scattered around the robot, every 4th sphere centre at ``inside`` (penetration),
    every 5th capsule of zero length (a sphere)."""
    a = rng.uniform([-0.6, -0.6, -0.1], [0.6, 0.6, 1.1], size=(n, 3))
    a[::4] = inside[::4]
    b = a + rng.normal(size=(n, 3)) * 0.15
    b[::5] = a[::5]
    return a, b


def test_batch_is_the_per_sample_reference_bit_for_bit() -> None:
    urdf = DATA / "tiny_link4.urdf"
    model = RobotModel.from_urdf_file(urdf, base="fixed")
    geom = load_collision_geometry(model, urdf)
    rng = np.random.default_rng(11)
    n = 400
    coords = rng.uniform(-3.0, 3.0, size=(n, 1))
    _, trans = geom.object_placement(coords, 0)
    a, b = _human_samples(rng, n, trans)
    for cap in (None, b):
        got = closest_points_batch(geom, coords, 0, a, cap, 0.03)
        ref = closest_points_reference(geom, coords, 0, a, cap, 0.03)
        assert (got.distance_m < 0.0).any() and (got.distance_m > 0.0).any()
        _assert_same_points(got, ref)


def test_batch_is_the_reference_on_the_surface_and_inside() -> None:
    """A point human (radius 0) on the hull's vertices (distance 0), at its centroid (inside) and
    around it, as a point, a 1e-13 m capsule and a zero-length one: coal reaches its zero-distance
    and penetration answers, and the batch still equals the per-sample reference bit for bit."""
    urdf = DATA / "tiny_link4.urdf"
    model = RobotModel.from_urdf_file(urdf, base="fixed")
    geom = load_collision_geometry(model, urdf)
    verts = _hull_world(geom)
    rng = np.random.default_rng(3)
    a = np.concatenate([verts[:40], np.tile(verts.mean(axis=0), (10, 1)), verts.mean(axis=0) + rng.normal(size=(30, 3)) * 0.2])
    coords = np.zeros((len(a), 1))
    for cap in (None, a + np.array([0.0, 0.0, 1e-13]), a.copy()):
        got = closest_points_batch(geom, coords, 0, a, cap, 0.0)
        _assert_same_points(got, closest_points_reference(geom, coords, 0, a, cap, 0.0))
        d = got.distance_m
        assert (np.abs(d) <= 1e-9).sum() >= 30 and (d < -1e-9).sum() >= 10 and (d > 1e-9).any()
        assert np.isfinite(got.direction).all()


@needs_panda
@pytest.mark.shared_data
def test_panda_batch_is_the_per_sample_reference_bit_for_bit(panda) -> None:
    model, geom = panda
    rng = np.random.default_rng(12)
    n = 150
    kin = model.kinematics(_random_coords(model, rng, n))
    for k, _obj in enumerate(geom.objects):
        _, trans = geom.object_placement(kin, k)
        a, b = _human_samples(rng, n, trans)
        for cap in (None, b):
            _assert_same_points(closest_points_batch(geom, kin, k, a, cap, 0.04),
                                closest_points_reference(geom, kin, k, a, cap, 0.04))  # fmt: skip


def test_directions_follow_the_per_sample_rule() -> None:
    """Every branch of the direction rule, batch against one sample at a time: apart; inside
    with coal's unit normal; inside with a NaN or short normal (the signed difference); coincident
    points (the fallback, degenerate)."""
    p1 = np.array([[0.0, 0.0, 0.0]] * 6)
    p2 = np.array([[0.3, 0.4, 0.0], [0.0, 0.0, -0.01], [0.0, 0.0, -0.01], [0.0, 0.0, 0.01], [0.0, 0.0, 0.0],
                   [0.0, 0.0, 0.0]])  # fmt: skip
    dist = np.array([0.5, -0.01, -0.01, 0.0, 0.0, 0.0])
    normal = np.array([[0.6, 0.8, 0.0], [0.0, 1.0, 0.0], [np.nan, 0.0, 0.0], [0.1, 0.0, 0.0], [0.2, 0.0, 0.0],
                       [0.0, 0.0, 1.0]])  # fmt: skip
    fallback = np.tile([0.0, 1.0, 0.0], (6, 1))
    got, degenerate = _directions(dist, p1, p2, normal, fallback)
    for i in range(6):
        want, want_degenerate = direction_one(float(dist[i]), p1[i], p2[i], normal[i], fallback[i])
        np.testing.assert_array_equal(got[i], want, err_msg=f"sample {i}")
        assert degenerate[i] == want_degenerate, i
    # the branches taken: apart, normal, signed difference (twice), fallback, normal at coincidence
    np.testing.assert_array_equal(got[:5], [[0.6, 0.8, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 1.0],
                                            [0.0, 1.0, 0.0]])  # fmt: skip
    assert degenerate.tolist() == [False, False, False, False, True, False]
    assert np.isfinite(got).all()


# ------------------------------------------------------------ (e) warnings and errors
def test_links_without_geometry_are_named() -> None:
    urdf = DATA / "tiny_link4.urdf"
    geom = load_collision_geometry(RobotModel.from_urdf_file(urdf, base="fixed"), urdf)
    assert "link 'tool' has no collision geometry" in geom.warnings
    assert "link 'root' has no collision geometry" in geom.warnings
    assert "tool: none" in geom.report().splitlines()
    assert geom.link_objects("tool") == []


def test_missing_mesh_is_a_model_error(tmp_path: Path) -> None:
    urdf = DATA / "tiny_link4.urdf"
    model = RobotModel.from_urdf_file(urdf, base="fixed")
    text = urdf.read_text()
    with pytest.raises(
        ModelError,
        match=r"'package://meshes/panda_link4\.stl' of link 'arm' not found.*package_dirs",
    ):
        load_collision_geometry(
            model, text.replace('"panda_link4.stl"', '"package://meshes/panda_link4.stl"')
        )
    moved = tmp_path / "tiny.urdf"
    moved.write_text(text.replace('"panda_link4.stl"', '"missing_part.stl"'))
    with pytest.raises(
        ModelError, match=r"'missing_part\.stl' of link 'arm' not found relative to"
    ) as err:
        load_collision_geometry(model, moved)
    assert "\n" not in str(err.value)


def test_bad_inputs_raise() -> None:
    urdf = DATA / "tiny_link4.urdf"
    geom = load_collision_geometry(RobotModel.from_urdf_file(urdf, base="fixed"), urdf)
    with pytest.raises(ValueError, match="human_radius_m"):
        closest_points_batch(geom, np.zeros((1, 1)), 0, np.zeros((1, 3)), None, -1.0)
    with pytest.raises(ValueError, match="non-finite"):
        closest_points_batch(geom, np.zeros((1, 1)), 0, np.full((1, 3), np.nan), None, 0.1)
    with pytest.raises(ModelError, match="unknown collision object"):
        closest_points_batch(geom, np.zeros((1, 1)), "nope", np.zeros((1, 3)), None, 0.1)

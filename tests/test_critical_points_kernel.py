"""The compiled critical points (dsec_replay/critical_points_kernel.py) against the numpy path.

Reference: :func:`dsec_replay.critical_points.critical_pairs` (numpy closest points per pair, coal for
mesh hulls) with ``J qdot`` and :meth:`RobotModel.inverse_directional_mass` (an LU solve per pair and
sample) on its Jacobians. Cases: spheres, capsules and boxes on every link of the default model at
random placements, body points, spheres and capsules; samples built to sit inside a box, on a
capsule's axis and exactly on its core (coincident cores: the fallback direction), the numpy-only
pairs (box x capsule part, mesh hulls), a mass matrix that is not positive definite.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from dsec_replay.critical_points import HumanTrack, PairGeometry, critical_pairs, pair_geometry
from dsec_replay.errors import InputError
from dsec_replay.model.primitives import BodyPart, Box, Capsule, Primitive, Sphere
from dsec_replay.model.robot import Kinematics, RobotModel

MODEL = RobotModel.default()
MESH_URDF = Path(__file__).parent / "data" / "meshes" / "tiny_link4.urdf"


def _assert_equal_to_reference(model: RobotModel, kin: Kinematics, prims: list[Primitive],
                               humans: dict[str, HumanTrack], v: np.ndarray) -> PairGeometry:  # fmt: skip
    geo = pair_geometry(model, kin, prims, humans, v)
    ref = critical_pairs(model, kin, prims, humans)
    assert geo.names == [p.name for p in ref]
    for i, pair in enumerate(ref):
        pts, mine = pair.points, geo.points(i)
        for field in ("robot_point_m", "human_point_m", "distance_m", "direction"):
            np.testing.assert_allclose(getattr(mine, field), getattr(pts, field), rtol=0, atol=1e-12, err_msg=field)
        np.testing.assert_array_equal(mine.degenerate, pts.degenerate)
        np.testing.assert_array_equal(geo.closable[i], pair.closable)
        np.testing.assert_allclose(geo.v_point_mps[:, i].T, np.einsum("nkv,nv->nk", pair.jacobian, v), rtol=0, atol=1e-12)
        inv = RobotModel.inverse_directional_mass(kin, pair.jacobian, pts.direction)
        np.testing.assert_allclose(geo.inverse_mass_per_kg[i], inv, rtol=1e-10, atol=1e-14)
    return geo


def _random_coords(rng: np.random.Generator, n: int) -> np.ndarray:
    q = rng.uniform(-1.5, 1.5, (n, MODEL.nv))
    q[:, :2] = rng.uniform(-0.5, 0.5, (n, 2))
    return q


def _primitives(rng: np.random.Generator) -> list[Primitive]:
    out: list[Primitive] = []
    for k, link in enumerate(MODEL.link_names[1:]):
        xyz = tuple(float(x) for x in rng.uniform(-0.1, 0.1, 3))
        rpy = tuple(float(x) for x in rng.uniform(-np.pi, np.pi, 3))
        shape = [Sphere(0.05), Capsule(0.04, 0.3), Box((0.2, 0.1, 0.05))][k % 3]
        out.append(Primitive(f"p{k}", link, shape, xyz, rpy))  # type: ignore[arg-type]
    return out


def _run(seed: int, n: int) -> tuple[np.random.Generator, np.ndarray, Kinematics, list[Primitive], np.ndarray]:
    """Random coordinates and velocities of the default model, their kinematics, random primitives
    and a random body point track (``n`` samples)."""
    rng = np.random.default_rng(seed)
    q = _random_coords(rng, n)
    v = rng.normal(0.0, 0.5, (n, MODEL.nv))
    kin = MODEL.kinematics(q)
    prims = _primitives(rng)
    a = rng.uniform(-1.0, 1.0, (n, 3)) + np.array([0.5, 0.0, 0.8])
    return rng, v, kin, prims, a


def test_random_placements_equal_the_numpy_path() -> None:
    n = 400
    rng, v, kin, prims, a = _run(11, n)
    humans = {
        "point": HumanTrack(BodyPart("point", "hand", 0.0), a),
        "sphere": HumanTrack(BodyPart("sphere", "chest", 0.12), a[::-1].copy()),
        "forearm": HumanTrack(BodyPart("forearm", "forearm", 0.04), a, a + rng.normal(0.0, 0.2, (n, 3))),
    }
    geo = _assert_equal_to_reference(MODEL, kin, prims, humans, v)
    assert np.isfinite(geo.inverse_mass_per_kg).all() and (geo.inverse_mass_per_kg >= 0.0).all()


def test_inside_boxes_and_coincident_cores_equal_the_numpy_path() -> None:
    rng = np.random.default_rng(5)
    n = 60
    q = _random_coords(rng, n)
    v = rng.normal(0.0, 0.5, (n, MODEL.nv))
    kin = MODEL.kinematics(q)
    link = MODEL.link_names[-1]
    box = Primitive("box", link, Box((0.2, 0.1, 0.05)), (0.01, 0.02, 0.03), (0.1, 0.2, 0.3))
    cap = Primitive("cap", link, Capsule(0.04, 0.3), (0.0, 0.0, 0.05), (0.0, 0.4, 0.0))
    # a body point inside the box (local offsets within the half extents), then on the capsule's
    # core (coincident: samples 10-19, before any well-defined direction at 0-4 too), then apart
    rot, pos = MODEL.link_placement(kin, link)
    inside = pos + np.einsum("nij,j->ni", rot, np.array([0.06, 0.0, 0.04]))
    on_core = pos + np.einsum("nij,j->ni", rot, cap.translation_m + cap.rotation @ [0.0, 0.0, 0.1])
    pts = inside.copy()
    pts[:5] = on_core[:5]
    pts[10:20] = on_core[10:20]
    humans = {"hand": HumanTrack(BodyPart("hand", "hand", 0.02), pts)}
    geo = _assert_equal_to_reference(MODEL, kin, [box, cap], humans, v)
    assert (geo.distance_m[0, 5:10] < 0.0).all()  # inside the box: penetration depth
    degenerate = geo.degenerate[1]
    assert degenerate[:5].all() and degenerate[10:20].all() and not degenerate[5:10].any()
    np.testing.assert_allclose(geo.direction[:, 1, :5].T, np.tile([1.0, 0.0, 0.0], (5, 1)))  # world +x before one
    np.testing.assert_allclose(geo.direction[:, 1, 10:20].T, np.tile(geo.direction[:, 1, 9], (10, 1)))


def test_base_only_primitives_closable_equal_the_numpy_path() -> None:
    """Primitives only the planar base moves (closable while the heights overlap, from the z row
    of their placement): tilted boxes, capsules and spheres against parts swept through their
    height range, the numpy path's full placement the reference."""
    rng = np.random.default_rng(8)
    n = 400
    q = _random_coords(rng, n)
    kin = MODEL.kinematics(q)
    base_links = [lk for lk in MODEL.link_names if not np.any(MODEL.support_mask(lk) & ~MODEL.base_dof_mask())]
    prims = [
        Primitive(f"b{k}", base_links[k % len(base_links)], shape, (0.05, -0.03, 0.2 + 0.1 * k), (0.4, -0.7, 0.3 * k))
        for k, shape in enumerate([Box((0.3, 0.1, 0.05)), Capsule(0.05, 0.4), Sphere(0.1), Box((0.05, 0.2, 0.1))])
    ]
    z = np.linspace(-0.3, 1.2, n)
    a = np.column_stack([rng.uniform(-1.0, 1.0, (n, 2)), z])
    humans = {"hand": HumanTrack(BodyPart("hand", "hand", 0.03), a),
              "chest": HumanTrack(BodyPart("chest", "chest", 0.1), a[::-1].copy())}  # fmt: skip
    geo = _assert_equal_to_reference(MODEL, kin, prims, humans, rng.normal(0.0, 0.5, (n, MODEL.nv)))
    assert geo.closable.any() and not geo.closable.all(axis=1).any()  # every pair both ways


def test_numpy_only_pairs_and_meshes_keep_their_path() -> None:
    n = 50
    rng, v, kin, prims, a = _run(3, n)
    humans = {  # boxes x a capsule part: numpy's segment-box closest points, inside the same run
        "hand": HumanTrack(BodyPart("hand", "hand", 0.03), a),
        "forearm": HumanTrack(BodyPart("forearm", "forearm", 0.04), a, a + rng.normal(0.0, 0.2, (n, 3))),
    }
    _assert_equal_to_reference(MODEL, kin, prims, humans, v)


def test_mesh_hulls_equal_the_numpy_path() -> None:
    from dsec_replay.model.meshes import load_collision_geometry, mesh_primitives

    model = RobotModel.from_urdf_file(MESH_URDF, base="fixed")
    prims = mesh_primitives(load_collision_geometry(model, MESH_URDF))
    assert prims
    rng = np.random.default_rng(2)
    n = 40
    q = rng.uniform(-2.0, 2.0, (n, model.nv))
    kin = model.kinematics(q)
    a = rng.uniform(-0.4, 0.4, (n, 3)) + np.array([0.0, 0.0, 0.3])
    humans = {"hand": HumanTrack(BodyPart("hand", "hand", 0.03), a),
              "arm": HumanTrack(BodyPart("arm", "forearm", 0.04), a, a + 0.1)}  # fmt: skip
    _assert_equal_to_reference(model, kin, prims, humans, rng.normal(0.0, 0.5, (n, model.nv)))


def test_a_mass_matrix_that_is_not_positive_definite_goes_to_numpy() -> None:
    rng = np.random.default_rng(9)
    n = 8
    q = _random_coords(rng, n)
    v = rng.normal(0.0, 0.5, (n, MODEL.nv))
    kin = MODEL.kinematics(q)
    mass = kin.mass_matrix.copy()
    mass[3] = -mass[3]  # invertible, not positive definite: Cholesky refuses, LU solves
    odd = Kinematics(kin.joint_rotation, kin.joint_translation_m, kin.jacobian_world, mass)
    prims = _primitives(rng)[:3]
    humans = {"hand": HumanTrack(BodyPart("hand", "hand", 0.03), rng.uniform(-1.0, 1.0, (n, 3)))}
    geo = pair_geometry(MODEL, odd, prims, humans, v)
    ref = critical_pairs(MODEL, odd, prims, humans)
    for i, pair in enumerate(ref):
        inv = RobotModel.inverse_directional_mass(odd, pair.jacobian, pair.points.direction)
        np.testing.assert_allclose(geo.inverse_mass_per_kg[i], inv, rtol=1e-10, atol=1e-14)
        np.testing.assert_allclose(geo.v_point_mps[:, i].T, np.einsum("nkv,nv->nk", pair.jacobian, v), atol=1e-12)
    assert np.isfinite(geo.inverse_mass_per_kg).all()


def test_bad_tracks_are_input_errors() -> None:
    kin = MODEL.kinematics(np.zeros((3, MODEL.nv)))
    prims = [Primitive("s", MODEL.link_names[-1], Sphere(0.05), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))]
    nan = np.zeros((3, 3))
    nan[1, 2] = np.nan
    with pytest.raises(InputError, match="contain NaN"):
        pair_geometry(MODEL, kin, prims, {"h": HumanTrack(BodyPart("h", "hand", 0.0), nan)}, np.zeros((3, MODEL.nv)))
    with pytest.raises(InputError, match="must be"):
        pair_geometry(MODEL, kin, prims, {"h": HumanTrack(BodyPart("h", "hand", 0.0), np.zeros((2, 3)))},
                      np.zeros((3, MODEL.nv)))  # fmt: skip

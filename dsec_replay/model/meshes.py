"""The collision geometry of any URDF, as it is, through coal (shipped with Pinocchio).

:func:`load_collision_geometry` loads every ``<collision>`` element of a URDF onto the same
Pinocchio model a :class:`~dsec_replay.model.robot.RobotModel` wraps (so the placements agree
with its kinematics, planar or fixed base alike):

* a ``<mesh>`` becomes the **convex hull** of its vertices (``coal.Convex``, qhull ``"Qt"``).
  A mesh as loaded is a BVH triangle soup: it has no interior, so a human part inside it
  would be reported at a positive distance from the nearest triangle. The hull is a solid
  that contains the mesh: its distance is never larger than the mesh's (conservative), it
  has a well-defined penetration depth, and coal's GJK/EPA on it is about 5x faster than the
  BVH query. The BVH is kept (:attr:`CollisionObject.mesh`) for reference computations;
* ``<box>``, ``<sphere>``, ``<cylinder>`` stay exact coal shapes (``Box``, ``Sphere``,
  ``Cylinder``; a ``coal.Capsule`` is reported as ``capsule``, but plain URDF has no capsule:
  urdfdom drops such an element and a warning says so).

Mesh file names are resolved here, before Pinocchio sees them: ``package://PKG/rest`` against
``package_dirs`` (each a folder holding ``PKG/``) and then ``ROS_PACKAGE_PATH``; ``file://``
and absolute paths as they are; relative paths against the URDF file's folder, then
``package_dirs``. A file that cannot be found raises :class:`~dsec_replay.errors.ModelError`
with one line naming the file, the link and the option that fixes it.

:func:`closest_points_batch` gives, for one collision object and a human sphere or capsule
over N samples, the :class:`~dsec_replay.model.distance.ClosestPoints` of
:mod:`dsec_replay.model.distance` (same conventions): ``distance_m`` signed (< 0 at
penetration, from coal's EPA), ``direction`` the unit vector from the robot towards the
human with ``human_point_m - robot_point_m == distance_m * direction`` (to coal's tolerance).
It makes one ``coal.distance`` call per sample (a few microseconds each, see docs/meshes.md).
"""

from __future__ import annotations

import math
import os
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import coal
import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from dsec_replay.errors import ModelError
from dsec_replay.model.distance import COINCIDENT_TOLERANCE_M, ClosestPoints
from dsec_replay.model.primitives import MeshHull, Primitive
from dsec_replay.model.robot import Kinematics, RobotModel
from dsec_replay.model.urdf import _captured_native_stderr

__all__ = [
    "CollisionGeometry",
    "CollisionObject",
    "LinkGeometry",
    "closest_points_batch",
    "load_collision_geometry",
]

FloatArray = NDArray[np.float64]

#: qhull options for the mesh hulls ("Qt": triangulated output).
HULL_QHULL_OPTIONS = "Qt"
#: Segment length (m) below which a human capsule is treated as a sphere.
_POINT_SEGMENT_M = 1e-12
_URDF_GEOMETRIES = ("mesh", "box", "sphere", "cylinder")
_UNSAFE_XML = re.compile(r"<!\s*(DOCTYPE|ENTITY)", re.IGNORECASE)
_WORLD_X = np.array([1.0, 0.0, 0.0])


@dataclass(frozen=True)
class CollisionObject:
    """One ``<collision>`` element of the URDF, as a coal shape fixed to a Pinocchio joint.

    Attributes:
        name: Pinocchio's geometry name (``<link>_<k>``).
        link: the URDF link carrying it.
        kind: ``"mesh"`` (convex hull of the mesh), ``"mesh_bvh"`` (hull failed: triangle
            soup), ``"box"``, ``"sphere"``, ``"cylinder"``, ``"capsule"`` or ``"other"``.
        shape: the coal shape used for distances (the hull for a mesh).
        mesh: the BVH triangle soup as loaded (meshes only, else ``None``).
        mesh_path: the resolved mesh file (meshes only).
        hull_vertices: number of hull vertices (meshes only).
        parent_joint: Pinocchio joint id the object moves with (0 = world).
        rotation: (3, 3) orientation of the shape frame in the parent joint frame.
        translation_m: (3,) origin of the shape frame in the parent joint frame (m).
        description: one line for reports.
    """

    name: str
    link: str
    kind: str
    shape: Any
    mesh: Any
    mesh_path: str | None
    hull_vertices: int | None
    parent_joint: int
    rotation: FloatArray
    translation_m: FloatArray
    description: str


@dataclass(frozen=True)
class LinkGeometry:
    """What one URDF link got: its objects' indices and a one-line summary per object."""

    link: str
    kinds: tuple[str, ...]
    object_indices: tuple[int, ...]
    descriptions: tuple[str, ...]

    @property
    def summary(self) -> str:
        """``"none"`` or the objects' descriptions joined by ``"; "``."""
        return "; ".join(self.descriptions) if self.descriptions else "none"


@dataclass
class CollisionGeometry:
    """The collision objects of a robot, the per-link report and the loading warnings."""

    model: RobotModel
    objects: list[CollisionObject]
    links: list[LinkGeometry]
    warnings: list[str]
    request: Any = field(default_factory=coal.DistanceRequest)
    _pin_data: Any = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self._pin_data = self.model._model.createData()

    def object_index(self, name: str) -> int:
        """Index of the object called ``name`` (ModelError listing the names otherwise)."""
        for i, obj in enumerate(self.objects):
            if obj.name == name:
                return i
        msg = f"unknown collision object {name!r}; the geometry has: {', '.join(o.name for o in self.objects)}"
        raise ModelError(msg)

    def link_objects(self, link: str) -> list[int]:
        """Indices of the objects on ``link`` (empty when it has no collision geometry)."""
        return [i for i, obj in enumerate(self.objects) if obj.link == link]

    def report(self) -> str:
        """One line per link (``link: geometry``) followed by the warnings."""
        lines = [f"{lk.link}: {lk.summary}" for lk in self.links]
        lines += [f"warning: {w}" for w in self.warnings]
        return "\n".join(lines)

    def joint_placements(
        self, kinematics_or_coords: Kinematics | FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        """World placements (N, nj, 3, 3) and (N, nj, 3) of every Pinocchio joint.

        A :class:`Kinematics` batch is used as it is; coordinates (N, nv) or (nv,) go through
        ``RobotModel.joint_placements`` (the compiled forward kinematics, the same numbers as
        ``RobotModel.kinematics``), or ``pin.forwardKinematics`` where those do not cover the model.
        """
        if isinstance(kinematics_or_coords, Kinematics):
            return kinematics_or_coords.joint_rotation, kinematics_or_coords.joint_translation_m
        coords = np.atleast_2d(np.asarray(kinematics_or_coords, dtype=float))
        if not np.all(np.isfinite(coords)):
            msg = "coordinates contain NaN or infinite values"
            raise ModelError(msg)
        compiled = self.model.joint_placements(coords)  # the compiled forward kinematics
        if compiled is not None:
            return compiled
        qs = self.model.to_pinocchio_q(coords)
        model, data = self.model._model, self._pin_data
        n, nj = qs.shape[0], model.njoints
        rot = np.empty((n, nj, 3, 3))
        pos = np.empty((n, nj, 3))
        for i in range(n):
            pin.forwardKinematics(model, data, qs[i])
            for jid in range(nj):
                rot[i, jid] = data.oMi[jid].rotation
                pos[i, jid] = data.oMi[jid].translation
        return rot, pos

    def object_placement(
        self, kinematics_or_coords: Kinematics | FloatArray, object_index: int | str
    ) -> tuple[FloatArray, FloatArray]:
        """World placement ``(R (N, 3, 3), t (N, 3))`` of one object's shape frame."""
        obj = self.objects[self._index(object_index)]
        rot, pos = self.joint_placements(kinematics_or_coords)
        r_j = rot[:, obj.parent_joint]
        t_j = pos[:, obj.parent_joint]
        return r_j @ obj.rotation, t_j + r_j @ obj.translation_m

    def _index(self, object_index: int | str) -> int:
        if isinstance(object_index, str):
            return self.object_index(object_index)
        if not 0 <= int(object_index) < len(self.objects):
            msg = f"collision object index {object_index} out of range (0..{len(self.objects) - 1})"
            raise ModelError(msg)
        return int(object_index)


# ----------------------------------------------------------------------------- loading
def _read_urdf(urdf_path_or_text: Path | str) -> tuple[str, Path | None]:
    """The URDF text and its file (``None`` when text was given)."""
    if isinstance(urdf_path_or_text, str) and urdf_path_or_text.lstrip().startswith("<"):
        return urdf_path_or_text, None
    path = Path(urdf_path_or_text)
    try:
        return path.read_text(encoding="utf-8"), path
    except (OSError, UnicodeDecodeError) as err:
        msg = f"cannot read URDF {path}: {err}"
        raise ModelError(msg) from err


def _search_dirs(package_dirs: list[Path]) -> list[Path]:
    extra = [Path(p) for p in os.environ.get("ROS_PACKAGE_PATH", "").split(os.pathsep) if p]
    return [*package_dirs, *extra]


def _resolve_mesh(
    filename: str, link: str, urdf_file: Path | None, package_dirs: list[Path]
) -> Path:
    """The existing file a URDF mesh ``filename`` refers to, or a one-line ModelError."""
    searched = ", ".join(str(d) for d in package_dirs) or "none"
    if filename.startswith("package://"):
        rest = filename.removeprefix("package://")
        pkg, _, sub = rest.partition("/")
        for d in _search_dirs(package_dirs):
            for cand in (d / pkg / sub, d / sub if d.name == pkg else None):
                if cand is not None and cand.is_file():
                    return cand.resolve()
        msg = (
            f"collision mesh {filename!r} of link {link!r} not found: pass package_dirs=[DIR] "
            f"with DIR the folder that holds {pkg + '/'!r} (package_dirs searched: {searched})"
        )
        raise ModelError(msg)
    plain = filename.removeprefix("file://")
    path = Path(plain)
    if path.is_absolute():
        if path.is_file():
            return path
        msg = (
            f"collision mesh {filename!r} of link {link!r} not found (absolute path): fix the URDF"
        )
        raise ModelError(msg)
    bases = ([urdf_file.parent] if urdf_file is not None else []) + list(package_dirs)
    for base in bases:
        if (base / path).is_file():
            return (base / path).resolve()
    where = f"the URDF's folder {urdf_file.parent} or " if urdf_file is not None else ""
    msg = (
        f"collision mesh {filename!r} of link {link!r} not found relative to {where}package_dirs "
        f"({searched}): pass package_dirs=[DIR] with DIR the folder it is relative to"
    )
    raise ModelError(msg)


def _scan_and_rewrite(
    text: str, urdf_file: Path | None, package_dirs: list[Path]
) -> tuple[str, list[str], dict[str, list[str]], list[str]]:
    """Resolve mesh files to absolute paths; list links and their collision geometry kinds.

    Returns ``(rewritten URDF text, link names, {link: [kinds]}, warnings)``.
    """
    if _UNSAFE_XML.search(text):
        msg = "URDF refused: it declares a DOCTYPE or ENTITY (not allowed in URDF)"
        raise ModelError(msg)
    try:
        root = ET.fromstring(text)
    except ET.ParseError as err:
        msg = f"cannot parse URDF: {err}"
        raise ModelError(msg) from err
    links: list[str] = []
    kinds: dict[str, list[str]] = {}
    warnings: list[str] = []
    for link_el in root.iter("link"):
        name = link_el.get("name", "")
        links.append(name)
        kinds[name] = []
        for col in link_el.findall("collision"):
            geom = col.find("geometry")
            children = list(geom) if geom is not None else []
            if not children or children[0].tag not in _URDF_GEOMETRIES:
                tag = children[0].tag if children else "nothing"
                warnings.append(
                    f"link {name!r}: a <collision> with <{tag}> geometry is not URDF "
                    f"(mesh, box, sphere, cylinder): dropped"
                )
                continue
            kinds[name].append(children[0].tag)
            if children[0].tag == "mesh":
                filename = children[0].get("filename", "")
                children[0].set(
                    "filename", str(_resolve_mesh(filename, name, urdf_file, package_dirs))
                )
    return ET.tostring(root, encoding="unicode"), links, kinds, warnings


def _describe(kind: str, shape: Any, mesh_path: str | None, hull_vertices: int | None) -> str:
    if kind == "mesh":
        return f"mesh {Path(mesh_path or '').name} (convex hull, {hull_vertices} vertices)"
    if kind == "mesh_bvh":
        return f"mesh {Path(mesh_path or '').name} (BVH triangle soup: hull failed)"
    if kind == "box":
        size = 2.0 * np.asarray(shape.halfSide, dtype=float)
        return f"box {size[0]:.4g} x {size[1]:.4g} x {size[2]:.4g} m"
    if kind == "sphere":
        return f"sphere r={shape.radius:.4g} m"
    if kind in ("cylinder", "capsule"):
        return f"{kind} r={shape.radius:.4g} m, length {2.0 * shape.halfLength:.4g} m"
    return f"{type(shape).__name__}"


_COAL_KINDS: dict[type, str] = {
    coal.Box: "box",
    coal.Sphere: "sphere",
    coal.Cylinder: "cylinder",
    coal.Capsule: "capsule",
}


def load_collision_geometry(
    model: RobotModel,
    urdf_path_or_text: Path | str,
    package_dirs: list[Path] | list[str] | tuple[Path | str, ...] = (),
) -> CollisionGeometry:
    """Load every ``<collision>`` element of a URDF onto ``model``'s Pinocchio model.

    Args:
        model: the robot (its Pinocchio model places the objects; the URDF must be the one
            it was built from, or one with the same links).
        urdf_path_or_text: a URDF file (``Path`` or a path string) or the URDF XML itself.
        package_dirs: folders searched for ``package://PKG/...`` (each holding ``PKG/``) and
            for relative mesh paths (after the URDF file's folder).

    Returns:
        The :class:`CollisionGeometry`: meshes as convex hulls, primitives as coal shapes, a
        report per link and warnings naming the links without collision geometry.

    Raises:
        ModelError: unreadable URDF, a mesh file that cannot be found (one line naming it
            and the ``package_dirs`` that would fix it), or Pinocchio refusing the geometry.
    """
    text, urdf_file = _read_urdf(urdf_path_or_text)
    dirs = [Path(d) for d in package_dirs]
    rewritten, link_names, kinds, warnings = _scan_and_rewrite(text, urdf_file, dirs)
    pmodel = model._model
    try:
        with _captured_native_stderr():
            gmodel = pin.buildGeomFromUrdfString(
                pmodel, rewritten, pin.GeometryType.COLLISION, package_dirs=[]
            )
    except (RuntimeError, ValueError) as err:
        first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        msg = f"cannot load the collision geometry: {first}"
        raise ModelError(msg) from err

    objects: list[CollisionObject] = []
    for go in gmodel.geometryObjects:
        link = str(pmodel.frames[go.parentFrame].name)
        geom = go.geometry
        mesh = None
        mesh_path = None
        hull_vertices = None
        if isinstance(geom, coal.BVHModelBase):
            mesh = geom
            mesh_path = str(go.meshPath)
            try:
                geom.buildConvexHull(True, HULL_QHULL_OPTIONS)
                shape = geom.convex
                hull_vertices = int(shape.num_points)
                kind = "mesh"
            except Exception as err:  # qhull refuses flat or degenerate meshes
                shape = geom
                kind = "mesh_bvh"
                warnings.append(
                    f"link {link!r}: convex hull of {mesh_path} failed ({err}): BVH used"
                )
        else:
            shape = geom
            kind = _COAL_KINDS.get(type(geom), "other")
        placement = go.placement
        objects.append(
            CollisionObject(
                name=str(go.name),
                link=link,
                kind=kind,
                shape=shape,
                mesh=mesh,
                mesh_path=mesh_path,
                hull_vertices=hull_vertices,
                parent_joint=int(go.parentJoint),
                rotation=np.array(placement.rotation, dtype=float),
                translation_m=np.array(placement.translation, dtype=float).reshape(3),
                description=_describe(kind, shape, mesh_path, hull_vertices),
            )
        )

    reports: list[LinkGeometry] = []
    for name in link_names:
        idx = tuple(i for i, o in enumerate(objects) if o.link == name)
        reports.append(
            LinkGeometry(
                link=name,
                kinds=tuple(objects[i].kind for i in idx),
                object_indices=idx,
                descriptions=tuple(objects[i].description for i in idx),
            )
        )
        if not idx:
            warnings.append(f"link {name!r} has no collision geometry")
        elif len(idx) != len(kinds.get(name, [])):
            warnings.append(
                f"link {name!r}: {len(kinds.get(name, []))} <collision> elements in the URDF, "
                f"{len(idx)} loaded"
            )
    orphans = sorted({o.link for o in objects} - set(link_names))
    if orphans:
        warnings.append(
            f"collision objects on frames that are not URDF links: {', '.join(orphans)}"
        )
    return CollisionGeometry(model=model, objects=objects, links=reports, warnings=warnings)


# ----------------------------------------------------------------------------- distances
def _frames_from_z(axis: FloatArray) -> FloatArray:
    """Rotations (N, 3, 3) whose z columns are the unit vectors ``axis`` (N, 3)."""
    z = axis
    helper = np.where((np.abs(z[:, 0]) < 0.9)[:, None], _WORLD_X, np.array([0.0, 1.0, 0.0]))
    x = np.cross(helper, z)
    x /= np.linalg.norm(x, axis=1)[:, None]
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=2)


def _points(name: str, value: Any, n: int | None) -> FloatArray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim != 2 or arr.shape[1] != 3 or (n is not None and arr.shape[0] != n):
        want = f"({n}, 3)" if n is not None else "(N, 3)"
        msg = f"{name} must have shape {want}, got {arr.shape}"
        raise ValueError(msg)
    if not np.all(np.isfinite(arr)):
        msg = f"{name} contains non-finite values"
        raise ValueError(msg)
    return arr


def _directions(
    dist: FloatArray, robot_pt: FloatArray, human_pt: FloatArray, normal: FloatArray, fallback: FloatArray
) -> tuple[FloatArray, NDArray[np.bool_]]:
    """Per sample the unit direction from the robot towards the human, and where none is defined:
    apart, the closest points' difference; else coal's normal where it is a unit vector
    (penetration); else the difference, signed by the distance; else ``fallback`` (degenerate)."""
    gap = human_pt - robot_pt
    gap_norm = np.linalg.norm(gap, axis=1)  # the same sums as the norm of each row alone
    normal_ok = np.asarray(np.isfinite(normal).all(axis=1), dtype=bool)
    safe_normal = np.where(normal_ok[:, None], normal, 0.0)
    normal_norm = np.linalg.norm(safe_normal, axis=1)
    apart = (dist > COINCIDENT_TOLERANCE_M) & (gap_norm > COINCIDENT_TOLERANCE_M)
    by_normal = ~apart & (normal_norm > 0.5)
    by_gap = ~apart & ~by_normal & (gap_norm > COINCIDENT_TOLERANCE_M)
    unit_gap = gap / np.where(gap_norm > 0.0, gap_norm, 1.0)[:, None]
    unit_normal = safe_normal / np.where(normal_norm > 0.0, normal_norm, 1.0)[:, None]
    direction = np.where(apart[:, None], unit_gap, fallback)
    direction = np.where(by_normal[:, None], unit_normal, direction)
    direction = np.where(by_gap[:, None], unit_gap * np.where(dist >= 0.0, 1.0, -1.0)[:, None], direction)
    return direction, ~(apart | by_normal | by_gap)


def closest_points_batch(
    geometry: CollisionGeometry,
    kinematics_or_coords: Kinematics | FloatArray,
    object_index: int | str,
    human_a_m: FloatArray,
    human_b_m: FloatArray | None = None,
    human_radius_m: float = 0.0,
    fallback_direction: FloatArray | None = None,
) -> ClosestPoints:
    """Closest points between one collision object and a human sphere or capsule, N samples.

    Args:
        geometry: from :func:`load_collision_geometry`.
        kinematics_or_coords: a :class:`Kinematics` batch of N samples, or coordinates
            (N, nv) in ``RobotModel.coordinate_names`` order.
        object_index: index into ``geometry.objects`` or the object's name.
        human_a_m: (N, 3) sphere centre, or first end of the capsule axis (m, world).
        human_b_m: (N, 3) second end of the capsule axis (m, world); ``None`` for a sphere.
        human_radius_m: the human radius (m, >= 0; 0 gives a point or a segment).
        fallback_direction: (N, 3) or (3,) direction where coal's gives none (see
            :mod:`dsec_replay.model.distance`); world +x where absent or unusable.

    Returns:
        :class:`ClosestPoints` with the robot as coal's ``o1`` and the human as ``o2``:
        ``distance_m`` signed (coal's EPA depth at penetration, < 0), ``direction`` from the
        robot towards the human (``(p2 - p1) / |p2 - p1|`` when apart, coal's ``normal`` at
        penetration), never NaN.

    Raises:
        ValueError: wrong array shapes, non-finite values or a negative radius.
        ModelError: unknown object, bad coordinates.
    """
    obj = geometry.objects[geometry._index(object_index)]
    ha = _points("human_a_m", human_a_m, None)
    n = ha.shape[0]
    hb = None if human_b_m is None else _points("human_b_m", human_b_m, n)
    radius = float(human_radius_m)
    if not (math.isfinite(radius) and radius >= 0.0):
        msg = f"human_radius_m must be a finite value >= 0 m, got {human_radius_m}"
        raise ValueError(msg)
    rot, trans = geometry.object_placement(kinematics_or_coords, geometry.objects.index(obj))
    if rot.shape[0] != n:
        msg = f"{rot.shape[0]} robot samples but {n} human samples"
        raise ValueError(msg)
    fallback = np.broadcast_to(_WORLD_X, (n, 3)).copy()
    if fallback_direction is not None:
        fb = np.broadcast_to(np.asarray(fallback_direction, dtype=float), (n, 3))
        with np.errstate(invalid="ignore", over="ignore"):
            norm = np.linalg.norm(fb, axis=1)
        usable = np.isfinite(norm) & (norm > 1e-12)
        fallback[usable] = fb[usable] / norm[usable, None]

    robot_pt = np.empty((n, 3))
    human_pt = np.empty((n, 3))
    dist = np.empty(n)
    normal = np.empty((n, 3))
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
    request = geometry.request
    shape = obj.shape
    half = (0.5 * seg_len).tolist()
    capsules = (seg_len > _POINT_SEGMENT_M).tolist()
    # the loop only calls coal and keeps what it returns, in objects made once (a transform set
    # in place, a result cleared: the same numbers as new ones); the checks and the directions
    # are computed on the whole batch below (per-sample numpy calls on 3-vectors and the new
    # objects were ~70 % of the time: docs/meshes.md, "Speed")
    robot_tf = coal.Transform3s()
    human_tf = coal.Transform3s()
    result = coal.DistanceResult()
    for i in range(n):
        if capsules[i]:
            capsule.halfLength = half[i]
            human_shape = capsule
        else:
            human_shape = sphere
        robot_tf.setTransform(rot[i], trans[i])
        human_tf.setTransform(seg_rot[i], centre[i])
        result.clear()
        dist[i] = coal.distance(shape, robot_tf, human_shape, human_tf, request, result)
        robot_pt[i] = result.getNearestPoint1()
        human_pt[i] = result.getNearestPoint2()
        normal[i] = result.normal
    finite = np.isfinite(dist) & np.isfinite(robot_pt).all(axis=1) & np.isfinite(human_pt).all(axis=1)
    if not finite.all():
        msg = f"coal returned a non-finite distance for {obj.name} at sample {int(np.argmin(finite))}"
        raise ModelError(msg)
    direction, degenerate = _directions(dist, robot_pt, human_pt, normal, fallback)
    return ClosestPoints(
        robot_point_m=robot_pt,
        human_point_m=human_pt,
        distance_m=dist,
        direction=direction,
        degenerate=degenerate,
    )


def mesh_primitives(geometry: CollisionGeometry) -> list[Primitive]:
    """The mesh objects of ``geometry`` as primitives (shape :class:`MeshHull`) placed on their
    links, so the critical-point pipeline treats them like spheres, capsules and boxes."""
    out: list[Primitive] = []
    model = geometry.model
    for i, obj in enumerate(geometry.objects):
        if obj.kind != "mesh" or obj.link not in model.link_names:
            continue
        jids, f_rot, f_off = model.link_frames([obj.link])
        if int(jids[0]) != int(obj.parent_joint):
            continue  # a frame on another joint than the object's: not a rigid link placement
        rot = f_rot[0].T @ obj.rotation
        xyz = f_rot[0].T @ (obj.translation_m - f_off[0])
        rpy = pin.rpy.matrixToRpy(rot)
        verts = np.asarray(obj.shape.points(), dtype=float)
        shape = MeshHull(geometry, i, verts, obj.description)
        out.append(Primitive(obj.name, obj.link, shape, tuple(float(v) for v in xyz),  # type: ignore[arg-type]
                             tuple(float(v) for v in rpy)))  # type: ignore[arg-type]
    return out

"""Collision primitives attached to robot links, and human body parts.

Geometry convention (all lengths in metres, all angles in radians):

* ``Sphere(radius_m)``: centred on the primitive's origin.
* ``Capsule(radius_m, length_m)``: the set of points within ``radius_m`` of the segment
  from ``(0, 0, -length_m/2)`` to ``(0, 0, +length_m/2)`` in the primitive's frame
  (the same convention as URDF's cylinder axis and coal's ``Capsule``).
* ``Box(half_extents_m)``: axis-aligned in the primitive's frame, centred on its origin.

A :class:`Primitive` places one shape on one link: ``xyz_m`` / ``rpy_rad`` give the shape
frame in the link frame, exactly like a URDF ``<origin>`` element (fixed-axis roll, pitch,
yaw about x, y, z).

A :class:`BodyPart` is a human part swept by a sphere of ``radius_m``: a point (radius 0),
a sphere, or a capsule between two tracked points (for example a forearm from elbow to
wrist). Its ``region`` is a key of the ISO/TS 15066 body model
(:mod:`dsec_replay.physics.body_model`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Sphere:
    """A sphere of radius ``radius_m`` (m) centred on the primitive origin."""

    radius_m: float

    def __post_init__(self) -> None:
        if not self.radius_m > 0.0:
            msg = f"sphere radius must be > 0 m, got {self.radius_m}"
            raise ValueError(msg)


@dataclass(frozen=True)
class Capsule:
    """A capsule: segment of ``length_m`` (m) along local z, swept by ``radius_m`` (m)."""

    radius_m: float
    length_m: float

    def __post_init__(self) -> None:
        if not self.radius_m > 0.0 or not self.length_m >= 0.0:
            msg = f"capsule needs radius > 0 m and length >= 0 m, got {self.radius_m}, {self.length_m}"
            raise ValueError(msg)


@dataclass(frozen=True)
class Box:
    """An axis-aligned box with half extents ``half_extents_m`` (m) along local x, y, z."""

    half_extents_m: tuple[float, float, float]

    def __post_init__(self) -> None:
        if len(self.half_extents_m) != 3 or min(self.half_extents_m) <= 0.0:
            msg = f"box half extents must be three values > 0 m, got {self.half_extents_m}"
            raise ValueError(msg)


@dataclass(frozen=True, eq=False)
class MeshHull:
    """The convex hull of a URDF collision mesh, distances by coal (:mod:`dsec_replay.model.meshes`).

    Attributes:
        geometry: the ``CollisionGeometry`` the hull belongs to.
        index: the object's index in ``geometry.objects``.
        vertices_m: (V, 3) hull vertices in the primitive's frame (m).
        description: the mesh file and its vertex count.
    """

    geometry: Any
    index: int
    vertices_m: FloatArray
    description: str = ""


Shape = Sphere | Capsule | Box | MeshHull


def rpy_to_matrix(rpy_rad: tuple[float, float, float]) -> FloatArray:
    """Rotation matrix of URDF fixed-axis roll-pitch-yaw: R = Rz(yaw) Ry(pitch) Rx(roll)."""
    r, p, y = rpy_rad
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ],
    )


@dataclass(frozen=True)
class Primitive:
    """One collision shape fixed to one robot link.

    Attributes:
        name: unique name of the primitive (used as the critical pair's robot side).
        link: URDF link name the shape is attached to.
        shape: the shape, in its own frame.
        xyz_m: shape-frame origin in the link frame (m).
        rpy_rad: shape-frame orientation in the link frame (rad, URDF convention).
    """

    name: str
    link: str
    shape: Shape
    xyz_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rpy_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)

    @property
    def rotation(self) -> FloatArray:
        """Shape-frame rotation in the link frame (3x3)."""
        return rpy_to_matrix(self.rpy_rad)

    @property
    def translation_m(self) -> FloatArray:
        """Shape-frame origin in the link frame (m, shape (3,))."""
        return np.asarray(self.xyz_m, dtype=float)


@dataclass(frozen=True)
class BodyPart:
    """A monitored human body part.

    Attributes:
        name: part name, e.g. ``"right_hand"``.
        region: ISO/TS 15066 body-region key, e.g. ``"hand"``, ``"lower_arm"``.
        radius_m: radius (m) of the sphere that sweeps the tracked point or segment.
    """

    name: str
    region: str
    radius_m: float = field(default=0.0)

    def __post_init__(self) -> None:
        if self.radius_m < 0.0:
            msg = f"body part radius must be >= 0 m, got {self.radius_m}"
            raise ValueError(msg)

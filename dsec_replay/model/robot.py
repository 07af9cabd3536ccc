"""A small typed adapter over Pinocchio: :class:`RobotModel` and its :class:`Kinematics` batches.

Pinocchio's Python API is camelCase, untyped and stateful (``model``/``data`` pairs). This
module wraps it once so the rest of the code sees plain numpy arrays with units. Reading the
URDF into a Pinocchio model (its checks, the base joint, the default armature) is
:mod:`dsec_replay.model.urdf`; the joint tree as arrays for compiled code is
:mod:`dsec_replay.model.kinematic_tree`.

Coordinates
-----------
The adapter exposes *coordinates*, one position coordinate per velocity degree of freedom,
in the order of Pinocchio's velocity vector:

* a planar base (``base="planar"``, the default for mobile manipulators) contributes
  ``base_x, base_y`` (m, world frame) and ``base_yaw`` (rad); its velocities are
  ``base_x, base_y`` = the base's linear velocity **in the base frame** (m/s, the convention
  of ``nav_msgs/Odometry`` twists and of Pinocchio's planar joint) and ``base_yaw`` = yaw
  rate (rad/s);
* each revolute/prismatic joint contributes its angle (rad) or displacement (m); a
  continuous (unbounded) joint contributes its angle, converted to Pinocchio's (cos, sin).

``base="fixed"`` attaches the URDF root link to the world (and drops its mass: give a mobile
robot a planar base, see :mod:`dsec_replay.model.urdf`).

Frames and Jacobians
--------------------
All positions, directions and Jacobians are in the world frame. ``point_jacobians`` returns
the translational Jacobian ``J_p`` (3 x nv, m/s per unit joint velocity) of a point rigidly
attached to a link, so that the point's world velocity is ``J_p @ v``.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from dsec_replay.errors import ModelError
from dsec_replay.model.kinematic_tree import KinematicTree, build_kinematic_tree, build_q_layout
from dsec_replay.model.urdf import DEFAULT_ARMATURE_KGM2, build_model, read_urdf_file

FloatArray = NDArray[np.float64]

BASE_COORDINATES = ("base_x", "base_y", "base_yaw")


@dataclass(frozen=True)
class Kinematics:
    """Per-sample kinematic and dynamic quantities of a batch of N configurations.

    Attributes:
        joint_rotation: (N, nj, 3, 3) world orientation of each Pinocchio joint frame.
        joint_translation_m: (N, nj, 3) world position (m) of each joint frame origin.
        jacobian_world: (N, 6, nv) stacked joint Jacobian in Pinocchio's WORLD convention:
            rows 0-2 give the linear velocity of the point at the world origin, rows 3-5
            the angular velocity (rad/s); column masking by ``RobotModel.support_mask``
            selects one body's Jacobian.
        mass_matrix: (N, nv, nv) joint-space mass matrix M(q) (kg, kg m, kg m^2 blocks).
    """

    joint_rotation: FloatArray
    joint_translation_m: FloatArray
    jacobian_world: FloatArray
    mass_matrix: FloatArray


class RobotModel:
    """A URDF robot loaded into Pinocchio, with a planar or fixed base.

    Build with :meth:`from_urdf_file` or :meth:`from_urdf_string`.
    """

    def __init__(self, model: pin.Model, urdf_text: str, base: str, name: str) -> None:
        self._model = model
        self._data = model.createData()
        self.urdf_text = urdf_text
        self.urdf_sha256 = hashlib.sha256(urdf_text.encode()).hexdigest()
        self.base = base
        self.name = name
        self.nq: int = int(model.nq)
        self.nv: int = int(model.nv)
        self._coord_names, self._continuous = self._describe_coordinates()
        self._link_frame: dict[str, int] = {}
        for fid, frame in enumerate(model.frames):
            if frame.type == pin.FrameType.BODY:
                self._link_frame.setdefault(frame.name, fid)
        self._support_mask = self._build_support_masks()
        self._q_layout = build_q_layout(model)
        self.armature: dict[str, float] = {}

    # ------------------------------------------------------------------ loading
    @classmethod
    def from_urdf_string(cls, urdf_text: str, *, base: str = "planar", name: str | None = None) -> RobotModel:
        """Load a URDF document.

        Args:
            urdf_text: the URDF XML.
            base: ``"planar"`` (x, y, yaw root joint added in front of the root link) or
                ``"fixed"`` (root link fixed to the world).
            name: a label for reports; defaults to the URDF robot name.

        Raises:
            ModelError: the document is not a loadable URDF, or ``base`` is unknown.
        """
        model = build_model(urdf_text, base)
        return cls(model, urdf_text, base, name or str(model.name))

    @classmethod
    def from_urdf_file(cls, path: Path, *, base: str = "planar", name: str | None = None) -> RobotModel:
        """Load a URDF file (see :meth:`from_urdf_string`)."""
        text = read_urdf_file(path)
        return cls.from_urdf_string(text, base=base, name=name)

    @classmethod
    def default(cls, *, base: str = "planar") -> RobotModel:
        """The packaged ``ridgeback_6dof`` model (Ridgeback base + UR5e-class arm)."""
        from importlib.resources import files

        text = files("dsec_replay.model").joinpath("data/ridgeback_6dof.urdf").read_text(encoding="utf-8")
        robot = cls.from_urdf_string(text, base=base, name="ridgeback_6dof")
        robot.set_armature(DEFAULT_ARMATURE_KGM2)
        return robot

    def set_armature(self, armature: dict[str, float]) -> None:
        """Add reflected rotor inertia (kg m^2, or kg for prismatic DOFs) on the named joints.

        URDF has no field for it, but a geared joint's motor rotor, seen through the gear ratio
        N, adds I_rotor N^2 to the joint's diagonal of M: with N ~ 100 this is of the order of the
        link inertias and it matters both for impacts (it is part of the reflected mass) and for
        the stability of a discrete controller on the light wrist joints.
        """
        arm = np.asarray(self._model.armature, dtype=float).copy()
        if arm.shape != (self.nv,):
            arm = np.zeros(self.nv)
        for name, value in armature.items():
            if name not in self._coord_names:
                msg = f"armature for unknown joint {name!r}"
                raise ModelError(msg)
            if not value >= 0.0:
                msg = f"armature of {name!r} must be >= 0, got {value}"
                raise ModelError(msg)
            arm[self._coord_names.index(name)] = value
        self._model.armature = arm
        self._data = self._model.createData()
        self.armature = {n: float(a) for n, a in zip(self._coord_names, arm, strict=True) if a > 0.0}

    # --------------------------------------------------------------- description
    def _describe_coordinates(self) -> tuple[list[str], list[bool]]:
        names: list[str] = []
        continuous: list[bool] = []
        for jid in range(1, self._model.njoints):
            joint = self._model.joints[jid]
            jname = str(self._model.names[jid])
            short = joint.shortname()
            if short == "JointModelPlanar":
                names.extend(BASE_COORDINATES)
                continuous.extend([False, False, False])
            elif joint.nv == 1 and joint.nq in (1, 2):
                names.append(jname)
                continuous.append(joint.nq == 2)
            else:
                msg = f"joint {jname!r} of type {short} is not supported (planar, revolute, prismatic, continuous are)"
                raise ModelError(msg)
        return names, continuous

    def _build_support_masks(self) -> NDArray[np.bool_]:
        masks = np.zeros((self._model.njoints, self.nv), dtype=bool)
        for jid in range(1, self._model.njoints):
            for sid in self._model.supports[jid]:
                if sid == 0:
                    continue
                joint = self._model.joints[sid]
                masks[jid, joint.idx_v : joint.idx_v + joint.nv] = True
        return masks

    @property
    def coordinate_names(self) -> list[str]:
        """One name per velocity DOF: ``base_x, base_y, base_yaw`` then the joint names."""
        return list(self._coord_names)

    @property
    def joint_names(self) -> list[str]:
        """URDF joint names of the movable joints (without the planar base)."""
        return [n for n in self._coord_names if n not in BASE_COORDINATES]

    @property
    def link_names(self) -> list[str]:
        """URDF link names known to the model."""
        return list(self._link_frame)

    @property
    def total_mass_kg(self) -> float:
        """Total mass of the moving bodies (kg)."""
        return float(pin.computeTotalMass(self._model))

    def support_mask(self, link: str) -> NDArray[np.bool_]:
        """Boolean (nv,) mask of the velocity DOFs that move ``link``."""
        return self._support_mask[self._parent_joint(link)].copy()

    def _parent_joint(self, link: str) -> int:
        try:
            fid = self._link_frame[link]
        except KeyError:
            msg = f"unknown link {link!r}; the model has: {', '.join(sorted(self._link_frame))}"
            raise ModelError(msg) from None
        return int(self._model.frames[fid].parentJoint)

    def velocity_limits(self) -> FloatArray:
        """Velocity limits per DOF from the URDF (m/s or rad/s; base DOFs as parsed)."""
        return np.asarray(self._model.velocityLimit, dtype=float).copy()

    def effort_limits(self) -> FloatArray:
        """Effort limits per DOF from the URDF (N or N m)."""
        return np.asarray(self._model.effortLimit, dtype=float).copy()

    # --------------------------------------------------------------- coordinates
    def neutral_coordinates(self) -> FloatArray:
        """All-zero coordinates (base at the origin, joints at 0), shape (nv,)."""
        return np.zeros(self.nv)

    def to_pinocchio_q(self, coords: FloatArray) -> FloatArray:
        """Convert coordinates (..., nv) to Pinocchio configuration vectors (..., nq)."""
        coords = np.asarray(coords, dtype=float)
        if coords.shape[-1] != self.nv:
            msg = f"expected {self.nv} coordinates ({', '.join(self._coord_names)}), got {coords.shape[-1]}"
            raise ModelError(msg)
        out = np.empty((*coords.shape[:-1], self.nq))
        plain_q, plain_v, cos_q, sin_q, trig_v = self._q_layout
        out[..., plain_q] = coords[..., plain_v]
        out[..., cos_q] = np.cos(coords[..., trig_v])
        out[..., sin_q] = np.sin(coords[..., trig_v])
        return out

    # ---------------------------------------------------------------- dynamics
    def kinematics(self, coords: FloatArray) -> Kinematics:
        """Joint placements, stacked world Jacobian and mass matrix for N samples.

        Args:
            coords: (N, nv) or (nv,) coordinates.

        Returns:
            A :class:`Kinematics` batch (leading axis N; N = 1 for a single sample).
        """
        coords = np.atleast_2d(np.asarray(coords, dtype=float))
        if not np.all(np.isfinite(coords)):
            msg = "coordinates contain NaN or infinite values"
            raise ModelError(msg)
        n = coords.shape[0]
        nj = self._model.njoints
        rot = np.empty((n, nj, 3, 3))
        pos = np.empty((n, nj, 3))
        jac = np.empty((n, 6, self.nv))
        mass = np.empty((n, self.nv, self.nv))
        model, data = self._model, self._data
        tree = self._tree()
        if tree is not None:
            # placements, Jacobians and the mass matrix compiled (model/kinematics_kernel.py:
            # reading data.oMi back cost 10x Pinocchio's computation; a crba call per sample was
            # 2 us, the compiled one 0.4 us), tested against Pinocchio (tests/test_sim_kernel.py)
            from dsec_replay.model.kinematics_kernel import mass_matrices, placements_batch

            qs = np.empty((n, self.nq))
            placements_batch(
                np.ascontiguousarray(coords), tree.parent, tree.jtype, tree.axis, tree.place_r, tree.place_t, tree.idx_v,
                tree.q_plain, tree.v_plain, tree.q_cos, tree.q_sin, tree.v_trig, rot, pos, jac, qs,
            )  # fmt: skip
            mass_matrices(rot, pos, jac, tree.parent, tree.idx_v, *self.body_inertias(), mass)
            return Kinematics(rot, pos, jac, mass)
        qs = self.to_pinocchio_q(coords)
        for i in range(n):
            pin.computeJointJacobians(model, data, qs[i])
            pin.crba(model, data, qs[i])
            jac[i] = np.reshape(data.J, (6, self.nv))
            mass[i] = np.reshape(data.M, (self.nv, self.nv))
            for jid in range(nj):
                placement = data.oMi[jid]
                rot[i, jid] = placement.rotation
                pos[i, jid] = placement.translation
        from dsec_replay.model.kinematics_kernel import mirror_upper

        mirror_upper(mass)  # crba fills the upper triangle: M exactly symmetric
        return Kinematics(rot, pos, jac, mass)

    def joint_placements(self, coords: FloatArray) -> tuple[FloatArray, FloatArray] | None:
        """World placements (N, nj, 3, 3) / (N, nj, 3) of every joint for coordinates (N, nv), the
        same numbers as :meth:`kinematics` without the mass matrix; None when the compiled
        kinematics do not cover the model (the caller asks Pinocchio)."""
        tree = self._tree()
        if tree is None:
            return None
        from dsec_replay.model.kinematics_kernel import placements_batch

        coords = np.ascontiguousarray(np.atleast_2d(np.asarray(coords, dtype=float)))
        n, nj = coords.shape[0], self._model.njoints
        rot, pos = np.empty((n, nj, 3, 3)), np.empty((n, nj, 3))
        placements_batch(
            coords, tree.parent, tree.jtype, tree.axis, tree.place_r, tree.place_t, tree.idx_v, tree.q_plain,
            tree.v_plain, tree.q_cos, tree.q_sin, tree.v_trig, rot, pos, np.empty((n, 6, self.nv)), np.empty((n, self.nq)),
        )  # fmt: skip
        return rot, pos

    def link_placement(self, kin: Kinematics, link: str) -> tuple[FloatArray, FloatArray]:
        """World placement (rotation (N,3,3), translation (N,3) in m) of a link frame."""
        fid = self._link_frame.get(link)
        if fid is None:
            self._parent_joint(link)  # raises the one-line error
        frame = self._model.frames[fid]
        jid = int(frame.parentJoint)
        r_f = np.asarray(frame.placement.rotation)
        t_f = np.asarray(frame.placement.translation)
        r_j = kin.joint_rotation[:, jid]
        t_j = kin.joint_translation_m[:, jid]
        return r_j @ r_f, t_j + r_j @ t_f

    def point_jacobians(self, kin: Kinematics, link: str, points_world_m: FloatArray) -> FloatArray:
        """Translational Jacobians (N, 3, nv) of world points rigidly attached to ``link``.

        The velocity of a point p on the body is v_p = v_O + omega x p, with (v_O, omega)
        the body's spatial velocity at the world origin (Pinocchio WORLD convention), so
        J_p = J_lin - [p]x J_ang restricted to the DOFs that move the link.
        """
        jid = self._parent_joint(link)
        mask = self._support_mask[jid]
        p = np.asarray(points_world_m, dtype=float)
        j_lin = kin.jacobian_world[:, :3, :] * mask
        j_ang = kin.jacobian_world[:, 3:, :] * mask
        # -[p]x @ j_ang, written out: cross(j_ang column, p) for each column.
        cross = np.stack(
            [
                j_ang[:, 1, :] * p[:, 2, None] - j_ang[:, 2, :] * p[:, 1, None],
                j_ang[:, 2, :] * p[:, 0, None] - j_ang[:, 0, :] * p[:, 2, None],
                j_ang[:, 0, :] * p[:, 1, None] - j_ang[:, 1, :] * p[:, 0, None],
            ],
            axis=1,
        )
        return j_lin + cross

    @staticmethod
    def inverse_directional_mass(kin: Kinematics, jacobians: FloatArray, directions: FloatArray) -> FloatArray:
        """u^T J M^-1 J^T u (1/kg) per sample: the inverse of the effective mass along u (eq. 8).

        Args:
            kin: batch with the mass matrices (N, nv, nv).
            jacobians: (N, 3, nv) translational Jacobians of the points.
            directions: (N, 3) unit directions u.
        """
        ju = np.einsum("nkv,nk->nv", jacobians, directions)  # (N, nv) = J^T u
        x = np.linalg.solve(kin.mass_matrix, ju[..., None])[..., 0]  # M^-1 J^T u
        return np.maximum(np.einsum("nv,nv->n", ju, x), 0.0)

    @staticmethod
    def kinetic_energy(kin: Kinematics, velocities: FloatArray) -> FloatArray:
        """Whole-body kinetic energy 1/2 v^T M v (J) per sample; velocities (N, nv)."""
        v = np.atleast_2d(np.asarray(velocities, dtype=float))
        return 0.5 * np.einsum("ni,nij,nj->n", v, kin.mass_matrix, v)

    # ------------------------------------------------------- single-state dynamics
    def dynamics(self, coords: FloatArray, velocities: FloatArray) -> tuple[Kinematics, FloatArray, FloatArray]:
        """Kinematics batch of one state plus its bias and gravity torques, for simulation.

        Returns:
            (kin, bias, gravity): ``kin`` with N = 1 (mass matrix symmetrized), the bias
            b(q, v) = C(q, v) v + g(q) (N or N m, shape (nv,)) and the gravity torque g(q).
        """
        coords = np.asarray(coords, dtype=float)
        v = np.asarray(velocities, dtype=float)
        q = self.to_pinocchio_q(coords)
        model, data = self._model, self._data
        pin.computeAllTerms(model, data, q, v)
        nj = model.njoints
        rot = np.empty((1, nj, 3, 3))
        pos = np.empty((1, nj, 3))
        for jid in range(nj):
            placement = data.oMi[jid]
            rot[0, jid] = placement.rotation
            pos[0, jid] = placement.translation
        mass = np.reshape(np.array(data.M), (self.nv, self.nv))
        mass = np.triu(mass) + np.triu(mass, 1).T
        jac = np.reshape(np.array(data.J), (1, 6, self.nv))
        bias = np.array(data.nle, dtype=float)
        gravity = np.array(pin.computeGeneralizedGravity(model, data, q), dtype=float)
        return Kinematics(rot, pos, jac, mass[None]), bias, gravity

    def integrate(self, coords: FloatArray, velocities: FloatArray, dt_s: float) -> FloatArray:
        """Coordinates after moving with constant velocities for ``dt_s`` (s).

        The planar base moves along the exact SE(2) exponential of its base-frame twist
        (Pinocchio's ``integrate``); its yaw is kept continuous (not wrapped to (-pi, pi]).
        """
        coords = np.asarray(coords, dtype=float)
        v = np.asarray(velocities, dtype=float)
        q_next = pin.integrate(self._model, self.to_pinocchio_q(coords), v * dt_s)
        out = coords + v * dt_s  # exact for revolute, prismatic and continuous joints, and yaw
        iq = 0
        iv = 0
        for jid in range(1, self._model.njoints):
            joint = self._model.joints[jid]
            if joint.shortname() == "JointModelPlanar":
                out[iv] = q_next[iq]
                out[iv + 1] = q_next[iq + 1]
            iq += joint.nq
            iv += joint.nv
        return out

    def base_dof_mask(self) -> NDArray[np.bool_]:
        """(nv,) True for the planar base's three DOFs."""
        return np.array([n in BASE_COORDINATES for n in self._coord_names])

    def rigid_descendants(self, link: str) -> set[str]:
        """``link`` and every link fixed to it further from the root (no joint in between)."""
        root = self._link_frame.get(link)
        if root is None:
            self._parent_joint(link)  # raises the one-line error
        out = {link}
        for name, fid in self._link_frame.items():
            cur = fid
            while True:
                frame = self._model.frames[cur]
                if cur == root:
                    out.add(name)
                    break
                parent = int(frame.parentFrame)
                if parent == cur or frame.type == pin.FrameType.JOINT:
                    break
                cur = parent
        return out

    def link_frames(self, links: list[str]) -> tuple[NDArray[np.int64], FloatArray, FloatArray]:
        """For ``links``: parent joint ids, and the link frames' fixed rotations/offsets in them.

        With these, ``R = kin.joint_rotation[:, jid] @ R_f`` and ``t = kin.joint_translation_m[:, jid]
        + kin.joint_rotation[:, jid] @ t_f`` place many links at once (see :meth:`link_placement`).
        """
        jids = np.array([self._parent_joint(lk) for lk in links], dtype=np.int64)
        frames = [self._model.frames[self._link_frame[lk]] for lk in links]
        rot = np.stack([np.asarray(f.placement.rotation) for f in frames])
        off = np.stack([np.asarray(f.placement.translation) for f in frames])
        return jids, rot, off

    def dynamics_batch(self, coords: FloatArray, velocities: FloatArray) -> tuple[Kinematics, FloatArray, FloatArray]:
        """:meth:`dynamics` for T independent states at once: (kin with N = T, bias (T, nv), g (T, nv))."""
        coords = np.atleast_2d(np.asarray(coords, dtype=float))
        v = np.atleast_2d(np.asarray(velocities, dtype=float))
        qs = self.to_pinocchio_q(coords)
        model, data = self._model, self._data
        n = qs.shape[0]
        nj = model.njoints
        rot = np.empty((n, nj, 3, 3))
        pos = np.empty((n, nj, 3))
        mass = np.empty((n, self.nv, self.nv))
        jac = np.empty((n, 6, self.nv))
        bias = np.empty((n, self.nv))
        grav = np.empty((n, self.nv))
        for i in range(n):
            pin.computeAllTerms(model, data, qs[i], v[i])
            for jid in range(nj):
                placement = data.oMi[jid]
                rot[i, jid] = placement.rotation
                pos[i, jid] = placement.translation
            mass[i] = data.M
            jac[i] = data.J
            bias[i] = data.nle
            grav[i] = pin.computeGeneralizedGravity(model, data, qs[i])
        mass = np.triu(mass) + np.swapaxes(np.triu(mass, 1), -1, -2)
        return Kinematics(rot, pos, jac, mass), bias, grav

    def body_inertias(self) -> tuple[NDArray[np.int64], FloatArray, FloatArray, FloatArray, FloatArray]:
        """What :func:`~dsec_replay.model.kinematics_kernel.mass_matrices` takes of the model, read
        now (``set_armature`` changes the armature): DOFs per joint, each joint's body mass (kg),
        centre of mass (m) and inertia about it (kg m^2) in its joint frame, the armature (nv,)."""
        model = self._model
        joints = range(model.njoints)
        return (
            np.array([model.joints[j].nv for j in joints], dtype=np.int64),
            np.array([model.inertias[j].mass for j in joints], dtype=float),
            np.array([np.asarray(model.inertias[j].lever) for j in joints], dtype=float).reshape(-1, 3),
            np.array([np.asarray(model.inertias[j].inertia) for j in joints], dtype=float).reshape(-1, 3, 3),
            np.asarray(model.armature, dtype=float).copy(),
        )

    def _tree(self) -> KinematicTree | None:
        """:meth:`kinematic_tree`, computed once."""
        if not hasattr(self, "_tree_cache"):
            self._tree_cache = self.kinematic_tree()
        return self._tree_cache

    def kinematic_tree(self) -> KinematicTree | None:
        """The joint tree as arrays for the compiled simulator (:mod:`dsec_replay.sim.kernel`),
        or None when a joint's motion is not a pure rotation, a pure translation or the planar
        base (the simulator then runs its reference implementation)."""
        return build_kinematic_tree(self._model, self._q_layout)

    @property
    def gravity_mps2(self) -> FloatArray:
        """The model's gravity (3,) in m/s^2, world frame (Pinocchio's ``model.gravity``)."""
        return np.asarray(self._model.gravity.linear, dtype=float).copy()

    def integrate_batch(self, coords: FloatArray, velocities: FloatArray, dt_s: float) -> FloatArray:
        """:meth:`integrate` for T states at once, with the planar base's SE(2) exponential in closed form."""
        coords = np.atleast_2d(np.asarray(coords, dtype=float))
        v = np.atleast_2d(np.asarray(velocities, dtype=float))
        out = coords + v * dt_s
        if "base_yaw" not in self._coord_names:
            return out
        ix, iy, iw = (self._coord_names.index(n) for n in BASE_COORDINATES)
        yaw = coords[:, iw]
        vx, vy, w = v[:, ix], v[:, iy], v[:, iw]
        theta = w * dt_s
        small = np.abs(theta) < 1e-9
        safe = np.where(small, 1.0, w)
        s_t, c_t = np.sin(theta), np.cos(theta)
        dx_local = np.where(small, vx * dt_s, (s_t * vx - (1.0 - c_t) * vy) / safe)
        dy_local = np.where(small, vy * dt_s, ((1.0 - c_t) * vx + s_t * vy) / safe)
        c, s = np.cos(yaw), np.sin(yaw)
        out[:, ix] = coords[:, ix] + c * dx_local - s * dy_local
        out[:, iy] = coords[:, iy] + s * dx_local + c * dy_local
        return out

    # ------------------------------------------------- momentum-observer terms
    def _state_batch(self, coords: FloatArray, velocities: FloatArray | None) -> tuple[FloatArray, FloatArray]:
        """Validated Pinocchio configurations (N, nq) and velocities (N, nv) of a batch."""
        coords = np.atleast_2d(np.asarray(coords, dtype=float))
        v = np.zeros_like(coords) if velocities is None else np.atleast_2d(np.asarray(velocities, dtype=float))
        if v.shape != coords.shape:
            msg = f"velocities must have the coordinates' shape {coords.shape}, got {v.shape}"
            raise ModelError(msg)
        if not (np.all(np.isfinite(coords)) and np.all(np.isfinite(v))):
            msg = "coordinates or velocities contain NaN or infinite values"
            raise ModelError(msg)
        return self.to_pinocchio_q(coords), v

    def coriolis_matrix_batch(self, coords: FloatArray, velocities: FloatArray) -> FloatArray:
        """Coriolis/centrifugal matrices C(q, v) (N, nv, nv) of Pinocchio's ``computeCoriolisMatrix``.

        C is the Christoffel-symbol factorization: ``C v`` is the velocity part of the bias
        b = C v + g of :meth:`dynamics_batch`, and ``Mdot = C + C^T`` (the property the
        momentum observer needs: p_dot = tau + C^T v - g + tau_ext). Velocities are in the
        same convention as :meth:`dynamics_batch` (planar base: linear velocity in the base
        frame, yaw rate). Units: N s (per m/s or rad/s of velocity), by block.
        """
        qs, v = self._state_batch(coords, velocities)
        model, data = self._model, self._data
        out = np.empty((qs.shape[0], self.nv, self.nv))
        for i in range(qs.shape[0]):
            out[i] = np.reshape(pin.computeCoriolisMatrix(model, data, qs[i], v[i]), (self.nv, self.nv))
        return out

    def gravity_batch(self, coords: FloatArray) -> FloatArray:
        """Generalized gravity torques g(q) (N, nv) in N (base x, y) and N m (yaw, joints)."""
        qs, _ = self._state_batch(coords, None)
        model, data = self._model, self._data
        out = np.empty((qs.shape[0], self.nv))
        for i in range(qs.shape[0]):
            out[i] = pin.computeGeneralizedGravity(model, data, qs[i])
        return out

    def momentum_terms_batch(
        self, coords: FloatArray, velocities: FloatArray
    ) -> tuple[Kinematics, FloatArray, FloatArray]:
        """Everything the momentum observer needs for N samples, in one pass over the batch.

        Returns:
            ``(kin, coriolis, gravity)``: a :class:`Kinematics` batch (placements, world
            Jacobian, symmetrized mass matrix with the armature, as :meth:`dynamics_batch`),
            C(q, v) (N, nv, nv) as :meth:`coriolis_matrix_batch` and g(q) (N, nv).
        """
        qs, v = self._state_batch(coords, velocities)
        model, data = self._model, self._data
        n = qs.shape[0]
        nj = model.njoints
        rot = np.empty((n, nj, 3, 3))
        pos = np.empty((n, nj, 3))
        mass = np.empty((n, self.nv, self.nv))
        jac = np.empty((n, 6, self.nv))
        cor = np.empty((n, self.nv, self.nv))
        grav = np.empty((n, self.nv))
        for i in range(n):
            pin.computeAllTerms(model, data, qs[i], v[i])
            for jid in range(nj):
                placement = data.oMi[jid]
                rot[i, jid] = placement.rotation
                pos[i, jid] = placement.translation
            # np.reshape: with nv = 1 the bindings return 1-D arrays
            mass[i] = np.reshape(data.M, (self.nv, self.nv))
            jac[i] = np.reshape(data.J, (6, self.nv))
            cor[i] = np.reshape(pin.computeCoriolisMatrix(model, data, qs[i], v[i]), (self.nv, self.nv))
            grav[i] = pin.computeGeneralizedGravity(model, data, qs[i])
        mass = np.triu(mass) + np.swapaxes(np.triu(mass, 1), -1, -2)
        return Kinematics(rot, pos, jac, mass), cor, grav

"""Closed-loop rigid-body simulation of the mobile manipulator under FI, BEC or DSEC-Aware.

Plant: the robot model's rigid-body dynamics (Pinocchio, planar base included)

    M(q) vdot + b(q, v) = tau_ctrl + sum_c J_c^T f_c + J_ee^T f_h

with contact forces f_c on the robot's collision primitives and the human intent force f_h at
the end effector. Bodies (human parts, objects) are point masses with a contact radius; each
follows its scripted path through a coupling spring-damper (or kinematically).

Controller (fixed 1 kHz step ``dt``), all torques held over the step:

* gravity compensation g(q) on the arm;
* task-space impedance at the end effector (eq. 1, translation and orientation):
  f = K_d (x_d - x) - D_d xdot on the arm joints (tau = J_ee,arm^T f); the desired inertia M_d
  is the arm's own task-space inertia (no force-feedback inertia shaping), the usual torque
  implementation. x_d is given in the base frame, so the arm holds its pose while the base moves;
* joint damping D_q on the arm joints and a weak posture spring K_q towards the initial posture;
* the base follows its base-frame velocity command through a proportional velocity loop with
  force/torque limits (the Ridgeback's wheel-level loop seen from the chassis);
* the added damping of the chosen law, computed by :mod:`dsec_replay.physics.damping`:
  none (``fi``), BEC's global scalar damping (``bec``), DSEC-Aware's directional damping at
  every critical point (``dsec``). P_ext for the laws comes from the controller's own
  prediction: the acceleration without added damping from the known torques and the measured
  wrist wrench (a real controller does not know contact forces away from its F/T sensor);
* arm torques are clipped to the URDF effort limits.

Integration: within each control step, M, b, the Jacobians and contact normals are held at
their start-of-step values; velocities, contact forces and bodies are integrated with
semi-implicit (symplectic) Euler substeps while any contact-enabled pair is within
``contact_margin_m``, else with one substep. The number of substeps is chosen so that
omega h <= ``substep_resolution`` for the stiffest active contact (omega = sqrt(k_c / mu), mu the
reduced mass of robot point and body), at most ``substeps``; this resolves the contact
oscillation (a hand contact, k_c = 75 N/mm on 0.6 kg, has a half period of about 9 ms). The
configuration is then advanced along the mean velocity of the step, with the model's exact
SE(2) integration for the base. Contacts are frictionless and act along the normal of the
closest points.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from dsec_replay.errors import PhysicsError
from dsec_replay.model.distance import closest_points_box_point, closest_points_rounded
from dsec_replay.model.primitives import Box, Capsule, Primitive
from dsec_replay.model.robot import Kinematics, RobotModel
from dsec_replay.physics import damping, energy, impact
from dsec_replay.physics.energy import BoundParams
from dsec_replay.physics.params import LawParams
from dsec_replay.sim.contact import ContactLaw, LinearSpring

FloatArray = NDArray[np.float64]
Controller = Literal["fi", "bec", "dsec"]
CONTROLLERS: tuple[Controller, ...] = ("fi", "bec", "dsec")
WRENCH_COLUMNS = ("wrench_fx_n", "wrench_fy_n", "wrench_fz_n", "wrench_tx_nm", "wrench_ty_nm", "wrench_tz_nm")

#: A scripted path: time (s) -> (position (3,) m, velocity (3,) m/s), world frame.
Path = Callable[[float], tuple[FloatArray, FloatArray]]


@dataclass(frozen=True)
class Body:
    """A point-mass body with a contact radius: a human body part or an object.

    Attributes:
        name: unique name (a body part name such as ``right_hand``, or ``dummy``).
        radius_m: contact radius (m).
        mass_kg: effective mass (kg); for human parts ISO/TS 15066's m_h of the region.
        contact: the contact law with the robot's primitives (None: never touches the robot,
            e.g. a hand holding the guidance handle, whose force is the intent force).
        path: scripted path; the body is pulled towards it by the coupling.
        coupling_npm / coupling_nspm: coupling spring (N/m) and damper (N s/m) to the path;
            ``coupling_npm = inf`` makes the body kinematic (it follows the path exactly).
        resistance_n: constant force (N) opposing horizontal motion (rolling resistance of a
            wheeled object), smoothed below 1 cm/s.
        region: ISO region id for human parts (monitored by DSEC-Aware), None for objects.
        attach_to_ee_m: if set, the body is kinematic and sits at this offset (m, world axes)
            from the end effector: a hand holding the guidance handle and the body behind it.
        follow_axes: with ``attach_to_ee_m``, which world axes follow the end effector; the
            others follow ``path`` (a forearm lying along a wall: only the along-wall axis).
        motion_axes: world axes along which a dynamic body can move (a dummy on rails: x only).
        kinematic_until_contact: the body follows its path exactly until its first contact with
            the robot, then moves under the coupling to the position it had at that moment (a
            replayed person: the recorded track is their actual motion up to the contact).
    """

    name: str
    radius_m: float
    mass_kg: float
    contact: ContactLaw | None
    path: Path
    coupling_npm: float = 0.0
    coupling_nspm: float = 0.0
    resistance_n: float = 0.0
    region: str | None = None
    attach_to_ee_m: tuple[float, float, float] | None = None
    follow_axes: tuple[bool, bool, bool] = (True, True, True)
    motion_axes: tuple[bool, bool, bool] = (True, True, True)
    kinematic_until_contact: bool = False

    @property
    def kinematic(self) -> bool:
        return bool(np.isinf(self.coupling_npm)) or self.attach_to_ee_m is not None


@dataclass(frozen=True)
class ImpedanceParams:
    """Arm impedance (eq. 1) and base velocity loop.

    Attributes:
        k_trans_npm / d_trans_nspm: translational stiffness (N/m) and damping (N s/m) at the EE.
        k_rot_nmprad / d_rot_nmsprad: rotational stiffness (N m/rad) and damping (N m s/rad).
        joint_damping_nmsprad: damping on every arm joint (N m s/rad).
        posture_nmprad: posture spring towards the initial arm posture (N m/rad).
        base_gain: base velocity-loop gains (N s/m, N s/m, N m s/rad) on (vx, vy, yaw rate).
        base_limit: base force/torque limits (N, N, N m).
    """

    k_trans_npm: float = 600.0
    d_trans_nspm: float = 120.0
    k_rot_nmprad: float = 40.0
    d_rot_nmsprad: float = 4.0
    joint_damping_nmsprad: float = 1.5
    posture_nmprad: float = 4.0
    base_gain: tuple[float, float, float] = (1500.0, 1500.0, 300.0)
    base_limit: tuple[float, float, float] = (600.0, 600.0, 200.0)


@dataclass(frozen=True)
class SimInputs:
    """Everything that drives a run and does not depend on the controller.

    Attributes:
        duration_s: run length (s).
        coords0: initial coordinates (nv,) in model order.
        ee_goal_base: time (s) -> desired EE position (3,) m in the base frame; the desired
            orientation is the initial one (in the base frame).
        base_cmd: time (s), state -> base-frame velocity command (vx, vy, yaw rate).
        intent_force: time (s), state -> human intent force (3,) N at the EE, world frame.
        bodies: human parts and objects.
        done: optional task-completion predicate on the state (guidance); the run stops
            ``settle_s`` after it first holds.
        velocities0: initial velocities (nv,); None starts at rest.
        stop_after_contact_s: end the run this long (s) after the first contact with a human
            part (collision scenarios measure the impact, not what follows).
    """

    duration_s: float
    coords0: FloatArray
    ee_goal_base: Callable[[float], FloatArray]
    base_cmd: Callable[[float, SimState], FloatArray]
    intent_force: Callable[[float, SimState], FloatArray]
    bodies: Sequence[Body]
    done: Callable[[float, SimState], bool] | None = None
    settle_s: float = 0.2
    velocities0: FloatArray | None = None
    stop_after_contact_s: float | None = None


@dataclass
class SimState:
    """The state seen by the input callbacks (read-only by convention)."""

    t_s: float
    coords: FloatArray
    velocities: FloatArray
    ee_pos_m: FloatArray
    ee_vel_mps: FloatArray
    body_pos_m: dict[str, FloatArray]
    body_vel_mps: dict[str, FloatArray]


@dataclass(frozen=True)
class SimConfig:
    """Numerical settings and the law.

    Attributes:
        controller: ``fi``, ``bec`` or ``dsec``.
        dt_s: control step (s), 1 kHz by default.
        substeps: the most contact substeps per control step.
        substep_resolution: target omega h per substep for the stiffest active contact.
        min_substeps: integration substeps per control step outside contact (the control
            period stays ``dt_s``; a convergence check halves the integration step with 2).
        contact_margin_m: a pair closer than this (m) plus 1.5 control steps of closing motion is
            integrated with contact substeps.
        law: damping-law parameters (shared with the replay).
        ee_link: end-effector link (tool centre point).
        ft_link: link of the wrist force/torque sensor; contacts on links distal to it and
            the intent force are what it measures.
        decimate: keep every ``decimate``-th control step in the output table.
    """

    controller: Controller = "dsec"
    dt_s: float = 1e-3
    substeps: int = 100
    substep_resolution: float = 0.01
    min_substeps: int = 1
    contact_margin_m: float = 0.001
    law: LawParams = field(default_factory=LawParams)
    impedance: ImpedanceParams = field(default_factory=ImpedanceParams)
    ee_link: str = "ee_link"
    ft_link: str = "arm_ft_link"
    decimate: int = 1

    def __post_init__(self) -> None:
        if self.controller not in CONTROLLERS:
            msg = f"unknown controller {self.controller!r} (use fi, bec or dsec)"
            raise PhysicsError(msg)
        if not (self.dt_s > 0.0 and self.substeps >= 1 and self.decimate >= 1):
            msg = "simulation needs dt > 0 s, substeps >= 1 and decimate >= 1"
            raise PhysicsError(msg)


@dataclass(frozen=True)
class SimResult:
    """One simulated run.

    Attributes:
        frame: one row per kept control step (int64 ns index ``time_ns``): coordinates
            ``q_<coord>``, velocities ``v_<coord>``, commanded torques ``tau_<coord>``, base
            command, EE pose, the wrist wrench (sensor frame), body positions
            ``<body>_x/_y/_z``, per-pair contact force ``fc_<primitive>~<body>`` (peak over the
            step, N), and the controller state: per monitored pair energy, bound, damping,
            distance, projected speed; kinetic energy, BEC damping.
        contacts: one row per contact event (pair, start/end time, peak force, speed at impact).
        pairs: names of the monitored (DSEC) pairs in column order.
        completed_s: task completion time (s) when the inputs define one, else None.
    """

    frame: pd.DataFrame
    contacts: pd.DataFrame
    pairs: list[str]
    completed_s: float | None


def _cross(a: FloatArray, b: FloatArray) -> FloatArray:
    """a x b along the last axis (numpy's cross is slow on tiny arrays)."""
    return np.stack(
        [
            a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
            a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
            a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0],
        ],
        axis=-1,
    )


def _rotation_error_batch(r_des: FloatArray, r: FloatArray) -> FloatArray:
    """Axis-angle vectors (rad, world) rotating each ``r`` onto ``r_des``, (T, 3)."""
    e = r_des @ np.swapaxes(r, 1, 2)
    return 0.5 * np.stack([e[:, 2, 1] - e[:, 1, 2], e[:, 0, 2] - e[:, 2, 0], e[:, 1, 0] - e[:, 0, 1]], axis=1)


class _Layout:
    """Static per-run arrays: primitives, bodies and their pairs."""

    def __init__(self, model: RobotModel, primitives: Sequence[Primitive], bodies: Sequence[Body]) -> None:
        self.prims = list(primitives)
        jids, f_rot, f_off = model.link_frames([p.link for p in self.prims])
        self.prim_joint = jids
        # shape frame in its parent joint frame: (R_f R_p, t_f + R_f t_p)
        self.prim_rot = np.einsum("pij,pjk->pik", f_rot, np.stack([p.rotation for p in self.prims]))
        self.prim_off = f_off + np.einsum("pij,pj->pi", f_rot, np.stack([p.translation_m for p in self.prims]))
        self.is_box = np.array([isinstance(p.shape, Box) for p in self.prims])
        self.half_len = np.array([0.5 * p.shape.length_m if isinstance(p.shape, Capsule) else 0.0 for p in self.prims])
        self.radius = np.array([0.0 if isinstance(p.shape, Box) else p.shape.radius_m for p in self.prims])  # type: ignore[union-attr]
        self.masks = np.stack([model.support_mask(p.link) for p in self.prims]).astype(float)
        base = model.base_dof_mask()
        # primitives that only the planar base moves (or nothing moves): their height never changes
        self.planar_only = np.array([not np.any(m[~base]) for m in self.masks.astype(bool)], dtype=bool)
        nb = len(bodies)
        self.pair_prim = np.repeat(np.arange(len(self.prims)), nb)
        self.pair_body = np.tile(np.arange(nb), len(self.prims))
        self.names = [f"{self.prims[i].name}~{bodies[b].name}" for i, b in zip(self.pair_prim, self.pair_body, strict=True)]
        self.round_pairs = np.where(~self.is_box[self.pair_prim])[0]
        self.box_pairs = np.where(self.is_box[self.pair_prim])[0]
        self.half_extents = np.array(
            [p.shape.half_extents_m if isinstance(p.shape, Box) else (0.0, 0.0, 0.0) for p in self.prims], dtype=float
        )
        self.body_radius = np.array([b.radius_m for b in bodies])
        self.monitored = np.array([bodies[b].region is not None for b in self.pair_body], dtype=bool)
        self.body_names = [b.name for b in bodies]
        self.contact = np.array([bodies[b].contact is not None for b in self.pair_body], dtype=bool)
        # groups of pairs sharing (link, body): the law acts at the closest pair of each group
        keys = [(self.prims[p].link, int(b)) for p, b in zip(self.pair_prim, self.pair_body, strict=True)]
        uniq = sorted(set(keys))
        self.group = np.array([uniq.index(k) for k in keys])
        self.n_groups = len(uniq)

    def closest_of_link(self, distance: FloatArray) -> FloatArray:
        """(T, P) 1.0 where the pair is its (link, body) group's closest one at this step, else 0.0."""
        n_runs = distance.shape[0]
        best = np.full((n_runs, self.n_groups), np.inf)
        np.minimum.at(best, (slice(None), self.group), distance)  # type: ignore[arg-type]  # numpy stubs: tuple index
        winner = distance <= best[:, self.group]
        # ties: keep the first pair of the group only
        out = np.zeros_like(distance)
        seen = np.zeros((n_runs, self.n_groups), dtype=bool)
        for p in range(distance.shape[1]):
            g = self.group[p]
            take = winner[:, p] & ~seen[:, g]
            out[take, p] = 1.0
            seen[:, g] |= take
        return out


@dataclass
class _Geometry:
    robot_point: FloatArray  # (P, 3)
    human_point: FloatArray
    distance: FloatArray  # (P,)
    direction: FloatArray  # (P, 3)
    jac: FloatArray  # (P, 3, nv)


class Simulator:
    """One robot model, its primitives and a configuration; :meth:`run` simulates inputs."""

    def __init__(
        self,
        model: RobotModel,
        primitives: Sequence[Primitive],
        config: SimConfig,
        bound_of_region: Callable[[str], tuple[BoundParams, float, float]],
    ) -> None:
        """
        Args:
            model: robot model with a planar base (a fixed base works, without base loop).
            primitives: collision primitives of the robot.
            config: numerical settings and the law.
            bound_of_region: region id -> (DSEC bound, k_c (N/m), m_h (kg)) for monitored parts.
        """
        self.model = model
        self.primitives = list(primitives)
        # the derived defaults (E_max, E_BEC) follow the robot's total mass (physics/params.py)
        self.config = replace(config, law=config.law.resolve(model.total_mass_kg))
        self.bound_of_region = bound_of_region
        self._names = model.coordinate_names
        self._base = model.base_dof_mask()
        self._arm = ~self._base
        eff = model.effort_limits()
        self._effort = np.where(np.isfinite(eff) & (eff > 0), eff, np.inf)
        for link in (config.ee_link, config.ft_link):
            if link not in model.link_names:
                msg = f"link {link!r} not in the model"
                raise PhysicsError(msg)
        self._sensed_links = model.rigid_descendants(config.ft_link)
        jids, f_rot, f_off = model.link_frames([config.ft_link])
        self._ft_frame = (int(jids[0]), f_rot[0], f_off[0])
        self._ee_mask = model.support_mask(config.ee_link).astype(float)

    # ------------------------------------------------------------------ geometry
    def _ee(self, kin: Kinematics) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """EE rotation (T,3,3), position (T,3), translational (T,3,nv) and angular (T,3,nv) Jacobians."""
        rot, pos = self.model.link_placement(kin, self.config.ee_link)
        jp = self.model.point_jacobians(kin, self.config.ee_link, pos)
        jw = kin.jacobian_world[:, 3:, :] * self._ee_mask
        return rot, pos, jp, jw

    # ------------------------------------------------------------------ run
    def run(self, inputs: SimInputs) -> SimResult:
        """Simulate one run (see :meth:`run_batch`)."""
        return self.run_batch([inputs])[0]

    def run_batch(self, batch: Sequence[SimInputs]) -> list[SimResult]:
        """Simulate several runs of the same body layout in lockstep; each result is its own run.

        The runs share one loop so that numpy works on arrays of all runs at once; every
        quantity keeps a leading run axis and no run influences another (each has its own
        substep count and stops on its own), so a run's result does not depend on the batch
        it is simulated in.
        """
        cfg = self.config
        model = self.model
        imp = cfg.impedance
        law = cfg.law
        nv = model.nv
        dt = cfg.dt_s
        n_runs = len(batch)
        if n_runs == 0:
            return []
        bodies = list(batch[0].bodies)
        for inp in batch:
            if [b.name for b in inp.bodies] != [b.name for b in bodies]:
                msg = "runs in one batch must have the same bodies"
                raise PhysicsError(msg)
        n_steps = round(max(inp.duration_s for inp in batch) / dt)
        last_step = np.array([round(inp.duration_s / dt) for inp in batch])
        nb = len(bodies)
        lay = _Layout(model, self.primitives, bodies)
        n_pairs = len(lay.names)
        mon = np.where(lay.monitored)[0]
        # pairs DSEC-Aware may damp: monitored and allowed by the law's exclude/include patterns
        damped = np.array(
            [bool(lay.monitored[i]) and law.monitors(lay.prims[lay.pair_prim[i]].name, lay.prims[lay.pair_prim[i]].link,
                                                     lay.body_names[lay.pair_body[i]]) for i in range(n_pairs)],
            dtype=bool,
        )  # fmt: skip
        # per pair: bound parameters and region constants (monitored pairs only)
        e_max = np.zeros(n_pairs)
        e_min = np.ones(n_pairs)
        lam = np.ones(n_pairs)
        k_c = np.ones(n_pairs)
        m_h = np.ones(n_pairs)
        for i in mon:
            bp, kc, mh = self.bound_of_region(str(bodies[lay.pair_body[i]].region))
            e_max[i], e_min[i], lam[i], k_c[i], m_h[i] = bp.e_max_j, bp.e_min_j, bp.decay_per_m, kc, mh
        k_contact = np.array(
            [getattr(bodies[b].contact, "k_npm", getattr(bodies[b].contact, "k", 0.0)) for b in lay.pair_body], dtype=float
        )
        contact_pair = lay.contact.astype(float)
        body_mass = np.array([b.mass_kg for b in bodies], dtype=float)
        kinematic = np.array([b.kinematic for b in bodies], dtype=bool)
        until_contact = np.array([b.kinematic_until_contact and not b.kinematic for b in bodies], dtype=bool)
        free_object = np.array([b.coupling_npm == 0.0 and b.attach_to_ee_m is None for b in bodies], dtype=bool)
        coupling_k = np.array([0.0 if b.kinematic else b.coupling_npm for b in bodies], dtype=float)
        coupling_d = np.array([0.0 if b.kinematic else b.coupling_nspm for b in bodies], dtype=float)
        resistance = np.array([b.resistance_n for b in bodies], dtype=float)
        axes_free = np.array([b.motion_axes for b in bodies], dtype=float).reshape(nb, 3)
        axes_free[free_object, 2] = 0.0  # free objects roll on the floor
        linear_body = np.array([isinstance(b.contact, LinearSpring) for b in bodies], dtype=bool)
        nonlinear_bodies = [i for i, b in enumerate(bodies) if b.contact is not None and not linear_body[i]]
        k_lin = np.where(linear_body[lay.pair_body], k_contact, 0.0) * contact_pair
        sensed_pair = np.array([lay.prims[p].link in self._sensed_links for p in lay.pair_prim], dtype=float)
        base_idx = np.where(self._base)[0]
        arm_idx = np.where(self._arm)[0]
        gain = np.asarray(imp.base_gain)
        lim = np.asarray(imp.base_limit)
        self._limits = self._effort.copy()
        if base_idx.size:  # a fixed-base model has no base drive
            self._limits[base_idx] = lim

        q = np.stack([np.asarray(inp.coords0, dtype=float) for inp in batch])
        v = np.stack([np.zeros(nv) if inp.velocities0 is None else np.asarray(inp.velocities0, dtype=float) for inp in batch])
        q_posture = q[:, arm_idx].copy()
        body_pos = np.array([[b.path(0.0)[0] for b in inp.bodies] for inp in batch], dtype=float).reshape(n_runs, nb, 3)
        body_vel = np.zeros((n_runs, nb, 3))
        kin0, _, _ = model.dynamics_batch(q, v)
        r_ee0, p_ee0, _, _ = self._ee(kin0)
        # heights (m) of the primitives only the planar base moves: constant over the run
        prim_z = self._primitive_heights(lay, kin0)  # (T, Pp, 2) low/high
        base_r0 = self._base_rotation_batch(q)
        r_des_base = np.einsum("tji,tjk->tik", base_r0, r_ee0)
        attach = [(i, np.asarray(b.follow_axes), np.asarray(b.attach_to_ee_m)) for i, b in enumerate(bodies)
                  if b.attach_to_ee_m is not None]  # fmt: skip
        for i, axes, off in attach:
            body_pos[:, i] = np.where(axes, p_ee0 + off, body_pos[:, i])
        # per run and body: follows its path exactly (kinematic), or moves under the coupling
        kin_rb = np.tile(kinematic | until_contact, (n_runs, 1))
        released = np.zeros((n_runs, nb), dtype=bool)
        hold_pos = np.zeros((n_runs, nb, 3))
        fallback = np.tile(np.array([1.0, 0.0, 0.0]), (n_runs * n_pairs, 1))
        prev_bec_bound: FloatArray | None = None
        prev_energy: FloatArray | None = None
        prev_rate = np.zeros((n_runs, n_pairs))
        columns = self._log_columns(bodies, lay, mon)
        logs: list[list[FloatArray]] = [[] for _ in range(n_runs)]
        events: list[list[dict[str, object]]] = [[] for _ in range(n_runs)]
        open_events: list[dict[int, dict[str, object]]] = [{} for _ in range(n_runs)]
        last_force = np.zeros((n_runs, n_pairs))
        last_dir = np.zeros((n_runs, n_pairs, 3))
        last_point = np.zeros((n_runs, n_pairs, 3))
        first_contact: list[float | None] = [None] * n_runs
        done_at: list[float | None] = [None] * n_runs
        running = np.ones(n_runs, dtype=bool)
        np.arange(n_runs)

        for step in range(n_steps + 1):
            t = step * dt
            running &= step <= last_step
            if not running.any():
                break
            kin, bias, grav = model.dynamics_batch(q, v)
            m = kin.mass_matrix
            ee_r, ee_p, j_ee, j_ang = self._ee(kin)
            ee_v = np.einsum("tkv,tv->tk", j_ee, v)
            paths = [[b.path(t) for b in inp.bodies] for inp in batch]
            path_pos = np.array([[pp[0] for pp in run_paths] for run_paths in paths]).reshape(n_runs, nb, 3)
            path_vel = np.array([[pp[1] for pp in run_paths] for run_paths in paths]).reshape(n_runs, nb, 3)
            body_pos[kin_rb] = path_pos[kin_rb]
            body_vel[kin_rb] = path_vel[kin_rb]
            path_pos = np.where(released[..., None], hold_pos, path_pos)
            path_vel = np.where(released[..., None], 0.0, path_vel)
            for i, axes, off in attach:
                body_pos[:, i] = np.where(axes, ee_p + off, path_pos[:, i])
                body_vel[:, i] = np.where(axes, ee_v, path_vel[:, i])
            states = [
                SimState(
                    t, q[r].copy(), v[r].copy(), ee_p[r].copy(), ee_v[r].copy(),
                    {b.name: body_pos[r, i].copy() for i, b in enumerate(bodies)},
                    {b.name: body_vel[r, i].copy() for i, b in enumerate(bodies)},
                )
                for r in range(n_runs)
            ]  # fmt: skip
            snap_pos = body_pos.copy()
            q_log = q.copy()
            v_log = v.copy()
            f_h = np.array([np.asarray(inp.intent_force(t, st), dtype=float) for inp, st in zip(batch, states, strict=True)])
            # ---- nominal control torque
            tau = np.zeros((n_runs, nv))
            base_r = self._base_rotation_batch(q)
            goal_base = np.array([np.asarray(inp.ee_goal_base(t), dtype=float) for inp in batch])
            x_d = self._base_translation_batch(q) + np.einsum("tij,tj->ti", base_r, goal_base)
            r_des = base_r @ r_des_base
            f_task = imp.k_trans_npm * (x_d - ee_p) - imp.d_trans_nspm * (ee_v - self._base_point_velocity_batch(q, v, x_d))
            omega_ee = np.einsum("tkv,tv->tk", j_ang, v)
            m_task = imp.k_rot_nmprad * _rotation_error_batch(r_des, ee_r) - imp.d_rot_nmsprad * (omega_ee - self._base_omega_batch(v))
            tau_arm = np.einsum("tkv,tk->tv", j_ee, f_task) + np.einsum("tkv,tk->tv", j_ang, m_task)
            tau[:, arm_idx] = tau_arm[:, arm_idx] + grav[:, arm_idx]
            tau[:, arm_idx] += -imp.joint_damping_nmsprad * v[:, arm_idx] + imp.posture_nmprad * (q_posture - q[:, arm_idx])
            cmd = np.zeros((n_runs, 3))
            if base_idx.size:
                cmd = np.array([np.asarray(inp.base_cmd(t, st), dtype=float) for inp, st in zip(batch, states, strict=True)])
                tau[:, base_idx] = np.clip(gain * (cmd - v[:, base_idx]), -lim, lim)
            # ---- the wrist sensor's force (last step's contacts beyond it + intent force)
            f_ft = f_h - np.einsum("tp,tpk->tk", last_force * sensed_pair, last_dir)
            tau_known = tau + np.einsum("tkv,tk->tv", j_ee, f_ft)
            a_free = np.linalg.solve(m, (tau_known - bias)[..., None])[..., 0]
            geo = self._geometry_batch(lay, kin, body_pos, fallback)
            fallback = geo.direction.reshape(-1, 3)
            # ---- per-pair physics, arrays (T, P)
            ju = np.einsum("tpkv,tpk->tpv", geo.jac, geo.direction)
            minv_ju = np.linalg.solve(m, np.swapaxes(ju, 1, 2))  # (T, nv, P)
            inv = np.maximum(np.einsum("tpv,tvp->tp", ju, minv_ju), 0.0)
            v_pt = np.einsum("tpkv,tv->tpk", geo.jac, v)
            v_proj = np.einsum("tpv,tv->tp", ju, v)
            v_body = body_vel[:, lay.pair_body]
            v_rel = np.einsum("tpk,tpk->tp", v_pt - v_body, geo.direction)
            # the robot mass used for E_j, P_ext and the clip is capped at the robot's total mass:
            # E_j -> 0 as v_proj -> 0 in every direction (physics/energy.py)
            inv_c = impact.capped_inverse_mass_per_kg(inv, model.total_mass_kg)
            m_eff = 1.0 / inv_c
            e_j = energy.directional_energy_j(v_proj, inv_c)
            e_bar = energy.bound_from_arrays_j(geo.distance, e_max, e_min, lam)
            d_rate = -v_rel
            e_bar_rate = energy.bound_rate_from_arrays_jps(geo.distance, d_rate, e_max, lam)
            # a pair the robot cannot close (a primitive only the planar base moves, at a height
            # that does not overlap the body part's) is never damped
            closable = self._closable(lay, prim_z, body_pos)
            d_dsec = np.zeros((n_runs, n_pairs))
            feasible = np.ones((n_runs, mon.size))
            tau_law = np.zeros((n_runs, nv))
            ke = 0.5 * np.einsum("ti,tij,tj->t", v, m, v)
            d_bec = np.zeros(n_runs)
            # P_ext of every pair: the power into E_j of everything but the added damping, from
            # the controller's own prediction of the acceleration (known torques, wrist wrench)
            p_ext_model = m_eff * np.maximum(v_proj, 0.0) * np.einsum("tpv,tv->tp", ju, a_free)
            p_ext = p_ext_model.copy()
            if cfg.controller == "dsec" and mon.size:
                # one-step observer of what the rigid prediction leaves out (m_eff and r_hj change
                # with the configuration, Jdot qdot): last step's actual energy change minus the
                # change predicted from all the torques applied then, added to P_ext
                if prev_energy is not None:
                    p_ext = p_ext + np.where((e_j > 0.0) & (prev_energy > 0.0), (e_j - prev_energy) / dt - prev_rate, 0.0)
                d_max = damping.stable_dsec_d_max_nspm(inv_c, dt) if law.dsec_d_max_nspm is None else law.dsec_d_max_nspm
                res = damping.dsec_damping(
                    p_ext[:, mon], e_j[:, mon], e_bar[:, mon], e_bar_rate[:, mon], v_proj[:, mon], dt,
                    trigger=law.trigger, d_max_nspm=np.broadcast_to(d_max, inv.shape)[:, mon], v_eps_mps=law.v_eps_mps,
                )  # fmt: skip
                # the paper's critical point is the closest boundary point of each LINK to a body
                # part: of a link's primitives only the closest one per body part applies damping
                applies = lay.closest_of_link(geo.distance)[:, mon] * damped[mon] * closable[:, mon]
                d_dsec[:, mon] = res.damping * applies
                feasible = res.feasible.astype(float)
                tau_law = -np.einsum("tpv,tp->tv", ju, d_dsec * v_proj)
            bound = np.full(n_runs, law.bec_bound_value_j)
            if law.bec_bound == "distance" and mon.size:
                bound = np.min(e_bar[:, mon], axis=1)
            if cfg.controller == "bec":
                rate = np.zeros(n_runs) if prev_bec_bound is None else (bound - prev_bec_bound) / dt
                p_total = np.einsum("tv,tv->t", v, tau_known - grav)
                d_max_b = damping.stable_bec_d_max(m, dt, law.bec_weighting) if law.bec_d_max is None else law.bec_d_max
                res = damping.bec_damping(
                    p_total, ke, bound, rate, v, dt, mass_matrix=m, weighting=law.bec_weighting,
                    trigger=law.trigger, d_max=d_max_b, v_eps=law.v_eps_mps,
                )  # fmt: skip
                d_bec = res.damping
                tau_law = damping.bec_joint_torque(d_bec, v, m if law.bec_weighting == "mass" else None)
            prev_bec_bound = bound
            # rate of each pair's energy under ALL the added damping applied this step (W)
            p_law = m_eff * np.maximum(v_proj, 0.0) * np.einsum("tvp,tv->tp", minv_ju, tau_law)
            if cfg.controller == "dsec":
                prev_energy = e_j.copy()
                prev_rate = p_ext_model + p_law
                p_damp = d_dsec * v_proj**2  # eq. 16, the pair's own dissipated power
            else:
                p_damp = -p_law  # BEC: what the global damping removes from E_j; FI: 0
            controlled = (damped[None, :] & closable).astype(float)
            # actuator limits: arm efforts from the URDF, base drive limits; a law whose torque
            # is clipped could not be applied, and the step is reported as infeasible
            tau_cmd = np.clip(tau + tau_law, -self._limits, self._limits)
            saturated = np.any((tau_cmd != tau + tau_law) & (tau_law != 0.0), axis=1)
            feasible = feasible * ~saturated[:, None]
            inv_capped = impact.capped_inverse_mass_per_kg(inv[:, mon], model.total_mass_kg)
            f_imp = impact.impact_force_from_inverse_mass_n(v_rel[:, mon], k_c[mon], m_h[mon], inv_capped)
            di = impact.danger_index_j(f_imp, k_c[mon], m_h[mon], inv_capped)
            # ---- contacts and integration over the step (per-run substep counts)
            closing = np.maximum(v_rel, 0.0)
            soon = (geo.distance < 1.5 * closing * dt + cfg.contact_margin_m) & lay.contact[None, :]
            mu = 1.0 / (1.0 / body_mass[lay.pair_body][None, :] + inv)
            omega = np.where(soon, np.sqrt(k_contact[None, :] / mu), 0.0)
            n_sub = np.clip(
                np.ceil(np.max(omega, axis=1) * dt / cfg.substep_resolution), cfg.min_substeps, max(cfg.substeps, cfg.min_substeps)
            ).astype(int)
            n_sub[~running] = 1
            h = dt / n_sub  # (T,)
            minv = np.linalg.inv(m)
            acc_const = np.einsum("tij,tj->ti", minv, tau_cmd - bias + np.einsum("tkv,tk->tv", j_ee, f_h))
            dist_now = geo.distance.copy()
            normals = geo.direction
            peak = np.zeros((n_runs, n_pairs))
            mean_f = np.zeros((n_runs, n_pairs))
            v_sum = np.zeros((n_runs, nv))
            for k in range(int(n_sub.max())):
                act = (k < n_sub)[:, None]  # runs still substepping
                hh = np.where(act[:, 0], h, 0.0)
                f = k_lin * np.maximum(-dist_now, 0.0)
                for b in nonlinear_bodies:
                    cols = lay.pair_body == b
                    rate_pen = v_proj[:, cols] * 0.0 + np.einsum("tpv,tv->tp", ju[:, cols], v) - np.einsum(
                        "tk,tpk->tp", body_vel[:, b], normals[:, cols]
                    )
                    law_b = bodies[b].contact
                    f[:, cols] = np.vectorize(law_b.force_n)(-dist_now[:, cols], rate_pen)  # type: ignore[union-attr]
                f = f * act
                peak = np.maximum(peak, f)
                mean_f += f / n_sub[:, None] * act
                v = v + hh[:, None] * (acc_const - np.einsum("tvp,tp->tv", minv_ju, f))
                f_body = np.zeros((n_runs, nb, 3))
                np.add.at(f_body, (slice(None), lay.pair_body), normals * f[..., None])  # type: ignore[arg-type]  # numpy stubs: tuple index
                dyn_rb = ~kin_rb
                if dyn_rb.any():
                    f_tot = f_body + coupling_k[None, :, None] * (path_pos - body_pos) + coupling_d[None, :, None] * (path_vel - body_vel)
                    if resistance.any():
                        vh = body_vel.copy()
                        vh[..., 2] = 0.0
                        speed = np.maximum(np.linalg.norm(vh, axis=-1), 0.01)
                        f_tot -= resistance[None, :, None] * vh / speed[..., None]
                    acc_b = f_tot / body_mass[None, :, None] * axes_free[None]
                    upd = dyn_rb[:, :, None] & act[:, :, None]
                    body_vel = np.where(upd, body_vel + hh[:, None, None] * acc_b, body_vel)
                    body_pos = np.where(upd, body_pos + hh[:, None, None] * body_vel, body_pos)
                rel = np.einsum("tpk,tpk->tp", body_vel[:, lay.pair_body], normals) - np.einsum("tpv,tv->tp", ju, v)
                dist_now = dist_now + hh[:, None] * rel
                v_sum += np.where(act, v, 0.0)
            q_new = model.integrate_batch(q, v_sum / n_sub[:, None], dt)
            q = np.where(running[:, None], q_new, q)
            # replayed people move on their own once the robot touches them
            if until_contact.any():
                touched = np.zeros((n_runs, nb), dtype=bool)
                np.logical_or.at(touched, (slice(None), lay.pair_body), peak > 0.0)  # type: ignore[arg-type]  # numpy stubs: tuple index
                release = touched & until_contact[None, :] & ~released
                if release.any():
                    hold_pos[release] = body_pos[release]
                    released |= release
                    kin_rb &= ~release
            last_force = mean_f
            last_dir = geo.direction
            last_point = geo.robot_point
            # ---- logs (all runs at once), contact events and stopping, per run
            if step % cfg.decimate == 0:
                wrench = self._ft_wrench_batch(kin, f_h, ee_p, last_force * sensed_pair, last_dir, last_point)
                log_rows = np.concatenate(
                    [
                        np.full((n_runs, 1), t), q_log, v_log, tau_cmd, cmd, ee_p, ee_v, x_d, wrench, f_h,
                        snap_pos.reshape(n_runs, -1), peak, peak.sum(axis=1, keepdims=True),
                        e_j[:, mon], e_bar[:, mon], d_dsec[:, mon], geo.distance[:, mon], v_proj[:, mon], f_imp, di,
                        feasible, p_ext[:, mon], p_damp[:, mon], (d_dsec[:, mon] > 0.0).astype(float),
                        e_bar_rate[:, mon], controlled[:, mon], ke[:, None], d_bec[:, None], bound[:, None],
                    ],
                    axis=1,
                )  # fmt: skip
            for r in np.where(running)[0]:
                hits = np.where(peak[r] > 0.0)[0]
                for pi in hits:
                    ev = open_events[r].get(int(pi))
                    if ev is None:
                        b = int(lay.pair_body[pi])
                        ev = {
                            "pair": lay.names[pi], "primitive": lay.prims[lay.pair_prim[pi]].name,
                            "body": bodies[b].name, "region": bodies[b].region, "start_s": t, "end_s": t + dt,
                            "peak_force_n": 0.0, "impact_speed_mps": float(v_rel[r, pi]),
                        }  # fmt: skip
                        events[r].append(ev)
                        open_events[r][int(pi)] = ev
                        if bodies[b].region is not None and first_contact[r] is None:
                            first_contact[r] = t
                    ev["end_s"] = t + dt
                    ev["peak_force_n"] = max(float(ev["peak_force_n"]), float(peak[r, pi]))  # type: ignore[arg-type]
                for pi in list(open_events[r]):
                    if peak[r, pi] <= 0.0:
                        del open_events[r][pi]
                if step % cfg.decimate == 0:
                    logs[r].append(log_rows[r])
                inp = batch[r]
                if inp.done is not None and done_at[r] is None and inp.done(t, states[r]):
                    done_at[r] = t
                fc = first_contact[r]
                if (done_at[r] is not None and t >= done_at[r] + inp.settle_s) or (
                    inp.stop_after_contact_s is not None and fc is not None and t >= fc + inp.stop_after_contact_s
                ):
                    running[r] = False
            if not np.all(np.isfinite(v)) or float(np.max(np.abs(v))) > 1e3:
                msg = f"simulation diverged at t = {t:.3f} s (|v| > 1000): step too large for the contact stiffness"
                raise PhysicsError(msg)
        out: list[SimResult] = []
        for r in range(n_runs):
            frame = pd.DataFrame(np.vstack(logs[r]), columns=columns)
            frame["time_ns"] = np.round(frame["time_ns"].to_numpy() * 1e9).astype(np.int64)
            contacts = pd.DataFrame(
                events[r],
                columns=["pair", "primitive", "body", "region", "start_s", "end_s", "peak_force_n", "impact_speed_mps"],
            )
            out.append(SimResult(frame.set_index("time_ns"), contacts, [lay.names[i] for i in mon], done_at[r]))
        return out

    def _geometry_batch(self, lay: _Layout, kin: Kinematics, body_pos: FloatArray, fallback: FloatArray) -> _Geometry:
        """Closest points and point Jacobians of every pair in every run: arrays (T, P, ...)."""
        n_runs = body_pos.shape[0]
        n_pairs = len(lay.names)
        link_r = kin.joint_rotation[:, lay.prim_joint]  # (T, Pp, 3, 3)
        link_t = kin.joint_translation_m[:, lay.prim_joint]
        rot = link_r @ lay.prim_rot[None]
        trans = link_t + np.einsum("tpij,pj->tpi", link_r, lay.prim_off)
        rp = np.empty((n_runs, n_pairs, 3))
        hp = np.empty((n_runs, n_pairs, 3))
        dist = np.empty((n_runs, n_pairs))
        dirs = np.empty((n_runs, n_pairs, 3))
        fb = fallback.reshape(n_runs, n_pairs, 3)
        idx = lay.round_pairs
        if idx.size:
            pp = lay.pair_prim[idx]
            axis = rot[:, pp][..., 2]
            centre = trans[:, pp]
            half = lay.half_len[pp][None, :, None]
            hb = body_pos[:, lay.pair_body[idx]]
            k = idx.size
            cp = closest_points_rounded(
                (centre - half * axis).reshape(-1, 3),
                (centre + half * axis).reshape(-1, 3),
                np.tile(lay.radius[pp], n_runs),
                hb.reshape(-1, 3),
                hb.reshape(-1, 3),
                np.tile(lay.body_radius[lay.pair_body[idx]], n_runs),
                fallback_direction=fb[:, idx].reshape(-1, 3),
            )
            rp[:, idx] = cp.robot_point_m.reshape(n_runs, k, 3)
            hp[:, idx] = cp.human_point_m.reshape(n_runs, k, 3)
            dist[:, idx] = cp.distance_m.reshape(n_runs, k)
            dirs[:, idx] = cp.direction.reshape(n_runs, k, 3)
        bidx = lay.box_pairs
        if bidx.size:
            pp = lay.pair_prim[bidx]
            k = bidx.size
            cp = closest_points_box_point(
                rot[:, pp].reshape(-1, 3, 3),
                trans[:, pp].reshape(-1, 3),
                np.tile(lay.half_extents[pp], (n_runs, 1)),
                body_pos[:, lay.pair_body[bidx]].reshape(-1, 3),
                np.tile(lay.body_radius[lay.pair_body[bidx]], n_runs),
            )
            rp[:, bidx] = cp.robot_point_m.reshape(n_runs, k, 3)
            hp[:, bidx] = cp.human_point_m.reshape(n_runs, k, 3)
            dist[:, bidx] = cp.distance_m.reshape(n_runs, k)
            dirs[:, bidx] = cp.direction.reshape(n_runs, k, 3)
        jw = kin.jacobian_world  # (T, 6, nv)
        masks = lay.masks[lay.pair_prim][None, :, None, :]
        j_lin = jw[:, None, :3, :] * masks
        j_ang = jw[:, None, 3:, :] * masks
        p = rp
        cross = np.stack(
            [
                j_ang[:, :, 1, :] * p[..., 2, None] - j_ang[:, :, 2, :] * p[..., 1, None],
                j_ang[:, :, 2, :] * p[..., 0, None] - j_ang[:, :, 0, :] * p[..., 2, None],
                j_ang[:, :, 0, :] * p[..., 1, None] - j_ang[:, :, 1, :] * p[..., 0, None],
            ],
            axis=2,
        )
        return _Geometry(rp, hp, dist, dirs, j_lin + cross)

    def _primitive_heights(self, lay: _Layout, kin: Kinematics) -> FloatArray:
        """(T, Pp, 2) lowest and highest world z (m) of every primitive at ``kin``."""
        link_r = kin.joint_rotation[:, lay.prim_joint]
        link_t = kin.joint_translation_m[:, lay.prim_joint]
        rot = link_r @ lay.prim_rot[None]
        centre_z = (link_t + np.einsum("tpij,pj->tpi", link_r, lay.prim_off))[..., 2]
        # box: sum_k |R_zk| h_k; capsule: |axis_z| L/2 + r; sphere: r
        box_half = np.einsum("tpk,pk->tp", np.abs(rot[:, :, 2, :]), lay.half_extents)
        round_half = np.abs(rot[:, :, 2, 2]) * lay.half_len[None] + lay.radius[None]
        half = np.where(lay.is_box[None], box_half, round_half)
        return np.stack([centre_z - half, centre_z + half], axis=-1)

    def _closable(self, lay: _Layout, prim_z: FloatArray, body_pos: FloatArray) -> NDArray[np.bool_]:
        """(T, P) whether the robot can close the pair: always for primitives the arm moves; for
        one only the planar base moves (constant height), when its height range overlaps the
        body part's (z +- radius)."""
        bz = body_pos[:, lay.pair_body, 2]
        br = lay.body_radius[lay.pair_body][None, :]
        pz = prim_z[:, lay.pair_prim]
        gap = np.maximum(bz - br - pz[..., 1], pz[..., 0] - (bz + br))
        return ~lay.planar_only[lay.pair_prim][None, :] | (gap <= 0.0)

    def _log_columns(self, bodies: Sequence[Body], lay: _Layout, mon: NDArray[np.int64]) -> list[str]:
        cols = ["time_ns"]
        cols += [f"q_{nm}" for nm in self._names] + [f"v_{nm}" for nm in self._names] + [f"tau_{nm}" for nm in self._names]
        cols += ["cmd_vx_mps", "cmd_vy_mps", "cmd_wz_radps", "ee_x", "ee_y", "ee_z", "ee_vx", "ee_vy", "ee_vz"]
        cols += ["ee_goal_x", "ee_goal_y", "ee_goal_z", *WRENCH_COLUMNS, "intent_fx_n", "intent_fy_n", "intent_fz_n"]
        cols += [f"{b.name}_{ax}" for b in bodies for ax in ("x", "y", "z")]
        cols += [f"fc~{name}" for name in lay.names] + ["contact_force_n"]
        for key in ("E", "Ebar", "d", "dist", "vproj", "fimp", "di", "feasible", "pext", "pdamp", "bind", "ebrate", "ctl"):
            cols += [f"{key}~{lay.names[i]}" for i in mon]
        cols += ["kinetic_energy_j", "d_bec", "bec_bound_j"]
        return cols

    # ------------------------------------------------------------------ base helpers
    def _base_rotation_batch(self, q: FloatArray) -> FloatArray:
        n = q.shape[0]
        if not self._base.any():
            return np.tile(np.eye(3), (n, 1, 1))
        yaw = q[:, self._names.index("base_yaw")]
        c, s = np.cos(yaw), np.sin(yaw)
        out = np.zeros((n, 3, 3))
        out[:, 0, 0], out[:, 0, 1], out[:, 1, 0], out[:, 1, 1], out[:, 2, 2] = c, -s, s, c, 1.0
        return out

    def _base_translation_batch(self, q: FloatArray) -> FloatArray:
        out = np.zeros((q.shape[0], 3))
        if self._base.any():
            out[:, 0] = q[:, self._names.index("base_x")]
            out[:, 1] = q[:, self._names.index("base_y")]
        return out

    def _base_omega_batch(self, v: FloatArray) -> FloatArray:
        out = np.zeros((v.shape[0], 3))
        if self._base.any():
            out[:, 2] = v[:, self._names.index("base_yaw")]
        return out

    def _base_point_velocity_batch(self, q: FloatArray, v: FloatArray, point: FloatArray) -> FloatArray:
        """World velocity (m/s) of points rigidly attached to the base frame, (T, 3)."""
        out = np.zeros_like(point)
        if not self._base.any():
            return out
        r = self._base_rotation_batch(q)
        local = np.zeros((q.shape[0], 3))
        local[:, 0] = v[:, self._names.index("base_x")]
        local[:, 1] = v[:, self._names.index("base_y")]
        lin = np.einsum("tij,tj->ti", r, local)
        rel = point - self._base_translation_batch(q)
        wz = v[:, self._names.index("base_yaw")]
        out[:, 0] = lin[:, 0] - wz * rel[:, 1]
        out[:, 1] = lin[:, 1] + wz * rel[:, 0]
        return out

    def _ft_wrench_batch(
        self, kin: Kinematics, f_h: FloatArray, ee_p: FloatArray, forces: FloatArray, dirs: FloatArray, points: FloatArray
    ) -> FloatArray:
        """Wrist wrench (N, N m) in the sensor frame for all runs, (T, 6): intent force + contacts beyond it."""
        jid, f_rot, f_off = self._ft_frame
        r_j = kin.joint_rotation[:, jid]
        r_s = r_j @ f_rot
        p_s = kin.joint_translation_m[:, jid] + r_j @ f_off
        f_c = -forces[..., None] * dirs  # (T, P, 3) forces on the robot
        force = f_h + f_c.sum(axis=1)
        torque = _cross(ee_p - p_s, f_h) + _cross(points - p_s[:, None, :], f_c).sum(axis=1)
        return np.concatenate([np.einsum("tji,tj->ti", r_s, force), np.einsum("tji,tj->ti", r_s, torque)], axis=1)


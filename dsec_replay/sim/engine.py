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

Implementation: :mod:`dsec_replay.sim.compiled` runs the control loop of one run around the
numba step of :mod:`dsec_replay.sim.kernel` (the default, ``SimConfig.kernel = "compiled"``);
:mod:`dsec_replay.sim.reference` is the plain-Python numpy implementation it is tested against.
The run's description (bodies, inputs, configuration, result) is :mod:`dsec_replay.sim.spec`.
"""


from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

from dsec_replay.errors import PhysicsError
from dsec_replay.model.kinematic_tree import KinematicTree
from dsec_replay.model.primitives import Primitive
from dsec_replay.model.robot import RobotModel
from dsec_replay.physics.energy import BoundParams
from dsec_replay.sim.constants import Layout, primitive_heights
from dsec_replay.sim.spec import (
    CONTACT_COLUMNS,
    CONTROLLERS,
    WRENCH_COLUMNS,
    Body,
    Controller,
    ImpedanceParams,
    Kernel,
    Path,
    SimConfig,
    SimInputs,
    SimResult,
    SimState,
)

__all__ = [
    "CONTACT_COLUMNS", "CONTROLLERS", "WRENCH_COLUMNS", "Body", "Controller", "ImpedanceParams", "Kernel", "Path",
    "SimConfig", "SimInputs", "SimResult", "SimState", "Simulator",
]  # fmt: skip

FloatArray = NDArray[np.float64]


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
        self.names = model.coordinate_names
        self.base_mask = model.base_dof_mask()
        for link in (config.ee_link, config.ft_link):
            if link not in model.link_names:
                msg = f"link {link!r} not in the model"
                raise PhysicsError(msg)
        self.sensed_links = model.rigid_descendants(config.ft_link)
        jids, f_rot, f_off = model.link_frames([config.ft_link])
        self.ft_frame = (int(jids[0]), f_rot[0], f_off[0])
        jids, f_rot, f_off = model.link_frames([config.ee_link])
        self.ee_frame = (int(jids[0]), f_rot[0], f_off[0])
        self.ee_mask = model.support_mask(config.ee_link).astype(float)
        # actuator limits: arm efforts from the URDF, the base drive's force/torque limits
        eff = model.effort_limits()
        self.limits = np.where(np.isfinite(eff) & (eff > 0), eff, np.inf)
        if self.base_mask.any():  # a fixed-base model has no base drive
            self.limits[self.base_mask] = np.asarray(self.config.impedance.base_limit, dtype=float)
        self.tree: KinematicTree | None = model.kinematic_tree()

    @property
    def kernel(self) -> Kernel:
        """The implementation that runs: ``compiled`` unless configured or forced by the model."""
        return "compiled" if self.config.kernel == "compiled" and self.tree is not None else "reference"

    # ------------------------------------------------------------------ run
    def run(self, inputs: SimInputs) -> SimResult:
        """Simulate one run (see :meth:`run_batch`)."""
        return self.run_batch([inputs])[0]

    def run_batch(self, batch: Sequence[SimInputs]) -> list[SimResult]:
        """Simulate several runs of the same body layout; each result is its own run and does not
        depend on the batch it is simulated in (compiled: one run after the other; reference:
        in lockstep)."""
        if not batch:
            return []
        bodies = list(batch[0].bodies)
        for inp in batch:
            if [b.name for b in inp.bodies] != [b.name for b in bodies]:
                msg = "runs in one batch must have the same bodies"
                raise PhysicsError(msg)
        if self.kernel == "reference":
            from dsec_replay.sim.reference import run_batch_reference

            return run_batch_reference(self, batch)
        from dsec_replay.sim.compiled import run_one
        from dsec_replay.sim.constants import run_constants

        assert self.tree is not None
        consts = run_constants(self, bodies)
        return [run_one(consts, self.tree, inp) for inp in batch]

    # ------------------------------------------------------------------ shared helpers
    def primitive_heights_at(self, lay: Layout, rot: FloatArray, pos: FloatArray) -> FloatArray:
        """(Pp, 2) lowest and highest world z (m) of every primitive at joint placements (nj, 3, 3) / (nj, 3)."""
        return np.ascontiguousarray(primitive_heights(lay, rot[None], pos[None])[0])

    def log_columns(self, bodies: Sequence[Body], lay: Layout, mon: NDArray[np.int64]) -> list[str]:
        cols = ["time_ns"]
        cols += [f"q_{nm}" for nm in self.names] + [f"v_{nm}" for nm in self.names] + [f"tau_{nm}" for nm in self.names]
        cols += ["cmd_vx_mps", "cmd_vy_mps", "cmd_wz_radps", "ee_x", "ee_y", "ee_z", "ee_vx", "ee_vy", "ee_vz"]
        cols += ["ee_goal_x", "ee_goal_y", "ee_goal_z", *WRENCH_COLUMNS, "intent_fx_n", "intent_fy_n", "intent_fz_n"]
        cols += [f"{b.name}_{ax}" for b in bodies for ax in ("x", "y", "z")]
        cols += [f"fc~{name}" for name in lay.names] + ["contact_force_n"]
        for key in ("E", "Ebar", "d", "dist", "vproj", "fimp", "di", "feasible", "pext", "pdamp", "bind", "ebrate", "ctl"):
            cols += [f"{key}~{lay.names[i]}" for i in mon]
        cols += ["kinetic_energy_j", "d_bec", "bec_bound_j"]
        return cols


"""What a simulation is: the bodies, the inputs, the configuration and the result (SI units).

The simulator itself is :mod:`dsec_replay.sim.engine`; its physics is described there.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Literal

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from dsec_replay.errors import PhysicsError
from dsec_replay.physics.params import LawParams
from dsec_replay.sim.contact import ContactLaw

if TYPE_CHECKING:
    from dsec_replay.sim.kernel_inputs import InputTables

FloatArray = NDArray[np.float64]
Controller = Literal["fi", "bec", "dsec"]
Kernel = Literal["compiled", "reference"]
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
        tables: the same goal, base command and intent force (and, when they cover it, the
            completion) as tables the compiled simulator evaluates itself, in compiled code
            (:mod:`dsec_replay.sim.kernel_inputs`: the callbacks' numbers bit for bit); the
            callbacks stay the reference, which the plain-Python engine calls.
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
    tables: InputTables | None = None

    def as_callbacks(self) -> SimInputs:
        """The same run with its inputs and bodies' paths as plain callables (no tables, no
        samplers): the compiled simulator's Python loop calls them at every step, the form every
        run took before the inputs were tabulated (the reference of the tables, and the
        benchmark's baseline)."""
        def path_of(p: Path) -> Path:
            return lambda t: p(t)

        def of_state(f: Callable[[float, SimState], FloatArray]) -> Callable[[float, SimState], FloatArray]:
            if isinstance(f, TimeFunction):  # its function itself, as a callback of time
                fn = f.fn
                return lambda t, s: fn(t)
            return lambda t, s: f(t, s)

        goal = self.ee_goal_base
        goal_fn = goal.fn if isinstance(goal, TimeFunction) else goal
        return replace(
            self, tables=None, bodies=[replace(b, path=path_of(b.path)) for b in self.bodies],
            ee_goal_base=lambda t: goal_fn(t), base_cmd=of_state(self.base_cmd), intent_force=of_state(self.intent_force),
        )  # fmt: skip


@dataclass(frozen=True, eq=False)
class TimeFunction:
    """An input of time alone, s -> (3,): the goal, base command or intent force of a run whose
    inputs do not react to its state. Callable as every input callback (``(t)`` or
    ``(t, state)``, the state unused); :meth:`sample` evaluates it on many times at once, so the
    compiled simulator tabulates it on its control grid (``kernel_inputs.open_loop_tables``) and
    calls no Python per step."""

    fn: Callable[[float], FloatArray]
    #: the same function on an array of times (the calls' numbers); None: called per time
    vectorized: Callable[[FloatArray], FloatArray] | None = None

    @staticmethod
    def constant(value: FloatArray) -> TimeFunction:
        """The function that is ``value`` (3,) at every time."""
        fixed = np.array(value, dtype=float)
        return TimeFunction(lambda t: fixed.copy(), lambda times: np.tile(fixed, (len(times), 1)))

    def __call__(self, t: float, state: SimState | None = None) -> FloatArray:
        return np.asarray(self.fn(t), dtype=float)

    def sample(self, times_s: FloatArray) -> FloatArray:
        """The values (len(times_s), 3) at every time: the calls' numbers."""
        n = len(times_s)
        if self.vectorized is not None:
            values = np.asarray(self.vectorized(times_s), dtype=float)
        else:
            values = np.array([self(t) for t in times_s.tolist()], dtype=float)
        if values.shape != (n, 3):
            msg = f"an input of time gave values of shape {values.shape} for {n} times (expected ({n}, 3))"
            raise PhysicsError(msg)
        return values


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
        kernel: ``"compiled"`` (default: the numba step of :mod:`dsec_replay.sim.kernel`, one run
            at a time) or ``"reference"`` (the plain-Python numpy implementation of
            :mod:`dsec_replay.sim.reference`, lockstep over a batch; the compiled step is tested
            against it). A model whose joints the compiled kinematics do not cover (a joint that
            is neither a rotation, a translation nor the planar base) runs the reference.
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
    kernel: Kernel = "compiled"

    def __post_init__(self) -> None:
        if self.controller not in CONTROLLERS:
            msg = f"unknown controller {self.controller!r} (use fi, bec or dsec)"
            raise PhysicsError(msg)
        if self.kernel not in ("compiled", "reference"):
            msg = f"unknown simulator kernel {self.kernel!r} (use compiled or reference)"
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


def float_columns(frame: pd.DataFrame) -> dict[str, FloatArray]:
    """The numeric columns of a frame (a simulated run's :attr:`SimResult.frame`, float64 only) by
    name, as 1-D float arrays: the values ``frame[name].to_numpy(dtype=float)`` gives, without a pandas
    Series per column (~0.25 ms each: a replay's physics read ~400 of them). Views of the frame's
    memory where it is one float block (``compiled.log_frame``); a frame with columns of other
    dtypes gives each column converted to float one by one, leaving out those that cannot be
    (text)."""
    if all(dtype == np.float64 for dtype in frame.dtypes):
        values = frame.to_numpy()
        return {str(name): values[:, i] for i, name in enumerate(frame.columns)}
    out: dict[str, FloatArray] = {}
    for name in frame.columns:
        try:
            out[str(name)] = frame[name].to_numpy(dtype=float)
        except (TypeError, ValueError):
            continue
    return out



#: Columns of :attr:`SimResult.contacts`.
CONTACT_COLUMNS = ("pair", "primitive", "body", "region", "start_s", "end_s", "peak_force_n", "impact_speed_mps")

"""The paper's scenarios as data (``data/scenarios.toml``) turned into simulation inputs.

A scenario fixes the task (arm posture, end-effector goal, base command or the operator's
guidance), the bodies (human parts from the ISO/TS 15066 body model, objects) and the ranges its
parameters are drawn from. :func:`build_inputs` draws one trial: the generator is seeded by
``(seed, trial)``, so trials are different from each other and reproducible.

The inputs are Python callbacks (the reference the plain-Python engine calls) in a form the
compiled simulator runs without calling them per step: a collision's inputs depend on time alone
(:class:`~dsec_replay.sim.spec.TimeFunction`, tabulated on the control grid) and the guidance
operator's reaction comes as tables too (:func:`~dsec_replay.sim.kernel_inputs.speed_tracking_tables`:
the callbacks' operations, compiled; tests/test_scenario_tables.py holds them bit for bit).
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from importlib.resources import files
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dsec_replay.errors import UsageError
from dsec_replay.model.robot import RobotModel
from dsec_replay.physics.body_model import BodyModel
from dsec_replay.sim.contact import LinearSpring
from dsec_replay.sim.engine import Body, SimInputs, SimState
from dsec_replay.sim.kernel_inputs import speed_tracking_tables
from dsec_replay.sim.spec import TimeFunction

FloatArray = NDArray[np.float64]

#: Scenarios whose peak impact force is compared in Table II.
COLLISION_SCENARIOS = ("ee_hand", "elbow_body", "platform_foot", "unexpected_obstacle")


@dataclass(frozen=True)
class Trial:
    """One drawn trial: its inputs and the values drawn (for the run-info record)."""

    scenario: str
    trial: int
    seed: int
    inputs: SimInputs
    drawn: dict[str, Any]
    task_distance_m: float | None = None


def load_scenarios() -> dict[str, dict[str, Any]]:
    """All scenario definitions, by id."""
    text = files("dsec_replay.sim").joinpath("data/scenarios.toml").read_text(encoding="utf-8")
    return tomllib.loads(text)


def scenario_ids() -> list[str]:
    """Scenario ids in file order."""
    return list(load_scenarios())


class _Draw:
    """Draws [lo, hi] ranges uniformly and records what was drawn."""

    def __init__(self, seed: int, trial: int) -> None:
        self.rng = np.random.default_rng([seed, trial])
        self.drawn: dict[str, Any] = {}

    def value(self, key: str, spec: Any) -> Any:
        val: Any
        if isinstance(spec, list) and len(spec) == 2 and all(isinstance(x, int | float) for x in spec):
            val = float(self.rng.uniform(spec[0], spec[1]))
        elif isinstance(spec, list) and spec and all(isinstance(x, list) for x in spec):
            val = [float(self.rng.uniform(a, b)) for a, b in spec]
        else:
            val = spec
        self.drawn[key] = val
        return val


def _coords0(model: RobotModel, arm_rad: list[float]) -> FloatArray:
    coords = np.zeros(model.nv)
    arm = model.joint_names
    for name, val in zip(arm, arm_rad, strict=False):
        coords[model.coordinate_names.index(name)] = val
    return coords


def _initial_ee_base(model: RobotModel, coords: FloatArray, ee_link: str = "ee_link") -> FloatArray:
    kin = model.kinematics(coords)
    _, t = model.link_placement(kin, ee_link)
    return t[0].copy()  # the base starts at the origin with yaw 0: world = base frame


@dataclass(frozen=True, eq=False)
class StaticPath:
    """A body's path that stays at ``final_m`` (m, world)."""

    final_m: FloatArray

    def __call__(self, t: float) -> tuple[FloatArray, FloatArray]:
        return self.final_m.copy(), np.zeros(3)

    def sample(self, times_s: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Positions and velocities (len(times_s), 3): the calls' numbers."""
        n = len(times_s)
        return np.tile(self.final_m, (n, 1)), np.zeros((n, 3))


@dataclass(frozen=True, eq=False)
class AppearingPath:
    """A body's path that arrives at ``final_m`` from ``final_m + offset_m`` between ``appear_s``
    and ``appear_s + span_s`` (smoothstep), then stays."""

    final_m: FloatArray
    appear_s: float
    offset_m: FloatArray
    span_s: float

    def __call__(self, t: float) -> tuple[FloatArray, FloatArray]:
        span = self.span_s
        s = min(max((t - self.appear_s) / span, 0.0), 1.0)
        smooth = 3 * s * s - 2 * (s * s * s)  # products, not pow: the same bits as numpy's elementwise
        dsmooth = (6 * s - 6 * s * s) / span if 0.0 < s < 1.0 else 0.0
        return self.final_m + self.offset_m * (1.0 - smooth), -self.offset_m * dsmooth

    def sample(self, times_s: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Positions and velocities (len(times_s), 3): the calls' operations elementwise."""
        span = self.span_s
        s = np.minimum(np.maximum((times_s - self.appear_s) / span, 0.0), 1.0)
        smooth = 3 * s * s - 2 * (s * s * s)
        dsmooth = np.where((s > 0.0) & (s < 1.0), (6 * s - 6 * s * s) / span, 0.0)
        return self.final_m + self.offset_m * (1.0 - smooth)[:, None], -self.offset_m * dsmooth[:, None]


def _body(spec: dict[str, Any], draw: _Draw, body_model: BodyModel) -> Body:
    name = str(spec["name"])
    region_id = spec.get("region")
    region = body_model.region(region_id) if region_id else None
    mass = float(spec.get("mass_kg", region.m_h_kg if region else 1.0))
    k = float(spec.get("k_npm", region.k_n_per_m if region else 1e4))
    coupling = spec.get("coupling_npm", 0.0)
    coupling = math.inf if coupling == "inf" else float(coupling)
    attach = spec.get("attach_to_ee_m")
    follow = (True, True, True)
    if spec.get("slides_along_y"):
        attach, follow = [0.0, 0.0, 0.0], (False, True, False)
    pos_spec = spec.get("position_m", [[0.0, 0.0]] * 3)
    final = np.asarray(draw.value(f"{name}.position_m", pos_spec), dtype=float)
    appear = spec.get("appear_s")
    path: StaticPath | AppearingPath = StaticPath(final)
    if appear is not None:
        t_app = float(draw.value(f"{name}.appear_s", appear))
        span = float(spec.get("appear_duration_s", 0.25))
        if not span > 0.0:
            msg = f"body {name!r}: appear_duration_s must be > 0 s (got {span}); a body that appears at once has no appear_s"
            raise UsageError(msg)
        path = AppearingPath(final, t_app, np.asarray(spec["appear_from_m"], dtype=float), span)
    return Body(
        name=name,
        radius_m=float(spec["radius_m"]),
        mass_kg=mass,
        contact=None if attach is not None and not spec.get("slides_along_y") else LinearSpring(k),
        path=path,
        coupling_npm=coupling,
        coupling_nspm=float(spec.get("coupling_nspm", 0.0)),
        resistance_n=float(spec.get("resistance_n", 0.0)),
        region=region.id if region else None,
        attach_to_ee_m=None if attach is None else (float(attach[0]), float(attach[1]), float(attach[2])),
        follow_axes=follow,
        motion_axes=tuple(bool(a) for a in spec.get("motion_axes", (True, True, True))),  # type: ignore[arg-type]
    )


def build_inputs(scenario: str, model: RobotModel, body_model: BodyModel, *, trial: int = 0, seed: int = 0) -> Trial:
    """Draw trial ``trial`` of ``scenario`` for ``model`` (the default model's joint layout)."""
    all_specs = load_scenarios()
    if scenario not in all_specs:
        msg = f"unknown scenario {scenario!r}; known: {', '.join(all_specs)}"
        raise UsageError(msg)
    spec = all_specs[scenario]
    draw = _Draw(seed, trial)
    coords0 = _coords0(model, spec["arm_rad"])
    goal_spec = spec.get("ee_goal_base_m", "initial")
    goal = _initial_ee_base(model, coords0) if goal_spec == "initial" else np.asarray(goal_spec, dtype=float)
    bodies = [_body(b, draw, body_model) for b in spec.get("body", [])]
    duration = float(spec["duration_s"])

    if scenario == "guidance":
        names = model.coordinate_names
        yaw_idx = names.index("base_yaw") if "base_yaw" in names else -1
        return _guidance(spec, draw, coords0, goal, bodies, duration, trial, seed, yaw_idx)

    speed = float(draw.value("base_speed_mps", spec["base_speed_mps"]))
    lateral = bool(spec.get("lateral", False))
    stop = float(spec.get("base_stop_s", 99.0))
    ramp = 0.3  # s, command ramp: a joystick is not a step

    moving = bool(spec.get("start_moving", False))

    axis = 1 if lateral else 0

    def base_cmd(t: float) -> FloatArray:
        level = speed * (1.0 if moving else min(t / ramp, 1.0)) * (1.0 if t < stop else 0.0)
        return np.array([0.0, level, 0.0]) if lateral else np.array([level, 0.0, 0.0])

    def base_cmds(times: FloatArray) -> FloatArray:  # base_cmd's operations elementwise
        level = speed * (1.0 if moving else np.minimum(times / ramp, 1.0)) * np.where(times < stop, 1.0, 0.0)
        out = np.zeros((len(times), 3))
        out[:, axis] = level
        return out

    v0 = np.zeros(model.nv)
    if moving:
        v0[model.coordinate_names.index("base_y" if lateral else "base_x")] = speed
    stop_after = spec.get("stop_after_contact_s")
    inputs = SimInputs(
        duration_s=duration,
        coords0=coords0,
        ee_goal_base=TimeFunction.constant(goal),
        base_cmd=TimeFunction(base_cmd, base_cmds),
        intent_force=TimeFunction.constant(np.zeros(3)),
        bodies=bodies,
        velocities0=v0,
        stop_after_contact_s=None if stop_after is None else float(stop_after),
    )
    return Trial(scenario, trial, seed, inputs, draw.drawn)


def _guidance(
    spec: dict[str, Any],
    draw: _Draw,
    coords0: FloatArray,
    goal_base: FloatArray,
    bodies: list[Body],
    duration: float,
    trial: int,
    seed: int,
    yaw_idx: int,
) -> Trial:
    distance = float(draw.value("target_distance_m", spec["target_distance_m"]))
    v_pref = float(draw.value("preferred_speed_mps", spec["preferred_speed_mps"]))
    f_max = float(draw.value("intent_max_n", spec["intent_max_n"]))
    gain = float(spec["intent_gain_nspm"])
    adm = float(spec["admittance_nspm"])
    tol = float(spec["done_tolerance_m"])
    dummy = next(b for b in bodies if b.name == "dummy")
    start_x = float(dummy.path(0.0)[0][0])
    target_x = start_x + distance
    slow_m = 0.6  # the operator slows down over the last 0.6 m (a comfortable stop, not a crash stop)
    done_speed = 0.05  # m/s: the dummy at rest

    def wanted_speed(state: SimState) -> float:
        remaining = target_x - float(state.body_pos_m["dummy"][0])
        return max(0.0, min(v_pref, v_pref * remaining / slow_m))

    def intent_force(t: float, state: SimState) -> FloatArray:
        v_ee = float(state.ee_vel_mps[0])
        f = min(max(gain * (wanted_speed(state) - v_ee), -f_max), f_max)
        return np.array([f, 0.0, 0.0])

    def base_cmd(t: float, state: SimState) -> FloatArray:
        f = intent_force(t, state)
        yaw = float(state.coords[yaw_idx]) if yaw_idx >= 0 else 0.0
        fx = math.cos(yaw) * f[0] + math.sin(yaw) * f[1]
        fy = -math.sin(yaw) * f[0] + math.cos(yaw) * f[1]
        return np.array([fx / adm, fy / adm, 0.0])

    def done(t: float, state: SimState) -> bool:
        x = float(state.body_pos_m["dummy"][0])
        vx, vy, vz = (float(c) for c in state.body_vel_mps["dummy"])
        # the speed as the compiled completion computes it (until stop 15 np.linalg.norm, whose BLAS
        # dot may round the last bit otherwise: the completion could move by one step at 0.05 m/s)
        speed = math.sqrt(vx * vx + vy * vy + vz * vz)
        return abs(target_x - x) < tol and speed < done_speed

    ee_goal_base = TimeFunction.constant(goal_base)
    inputs = SimInputs(
        duration_s=duration,
        coords0=coords0,
        ee_goal_base=ee_goal_base,
        base_cmd=base_cmd,
        intent_force=intent_force,
        bodies=bodies,
        done=done,
        tables=speed_tracking_tables(
            goal_base, body=dummy.name, target_x_m=target_x, v_pref_mps=v_pref, slow_m=slow_m, f_max_n=f_max,
            gain_nspm=gain, admittance_nspm=adm, yaw_idx=yaw_idx, tolerance_m=tol, done_speed_mps=done_speed,
            mirrors=(ee_goal_base, base_cmd, intent_force, done),
        ),
    )
    return Trial("guidance", trial, seed, inputs, draw.drawn, task_distance_m=distance)

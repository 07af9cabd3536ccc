"""Counterfactual replay: "what would BEC, or DSEC-Aware, have done on this very run?".

A recording's run table yields the inputs that do not depend on the controller, and the engine
re-simulates the run under another law from the same initial state:

* initial state: the first row's coordinates and velocities (base pose from odometry or TF);
* base command: the recorded ``/cmd_vel`` (zero-order hold); where none was recorded, the
  recorded base velocity stands in for the command;
* task goal: the impedance controller's equilibrium where the recording carries it (role
  ``ee_goal``, e.g. ``/impedance_controller/equilibrium_pose``: what the controller was asked to
  do, exactly); otherwise reconstructed from the recorded end-effector path in the base frame
  (forward kinematics of the recorded joints), held from the first contact with a body part and smoothed over 1 s, so the
  replayed arm wants to go where the recorded arm went when nothing pushed it, without the
  recorded controller's own short deflections; an arm that held its pose (its EE moved less
  than 3 cm in the base frame before the contact) gets its initial pose as the goal, since what
  it shows is the impedance's lag under the base's accelerations, not a command;
* human intent force: the recorded wrist wrench (world frame) while no non-guiding body part is
  near the sensed links (the wrench is then the operator's own force), held otherwise;
* body parts: their recorded tracks (gaps bridged linearly, ends held, smoothed over 0.2 s
  against tracking noise by a causal line fit over 0.2 s (no future leaks into the approach),
  held from their first recorded contact on: after it the track shows
  the robot pushing the part, not where the person meant to be), each a point mass of its
  ISO/TS 15066 region that follows its track exactly until the robot first touches it and from
  then on moves under a region default spring-damper coupling to where it was; a part that
  stays at the tool for most of the run (a hand on the guidance handle) is attached to the end
  effector instead and applies the intent force, as in the guidance scenario.

* task: where a target ball is given (:class:`dsec_replay.metrics.completion.Target`: from the
  config's ``[task]`` table, or derived from the recorded completion), the replay is done when
  the target link is inside the ball and slower than 0.05 m/s (the guidance scenario's
  criterion), and stops 0.2 s later; its ``completed_s`` is the completion time. A guidance
  replay with a target is *synchronized* (:class:`ProgressClock`): the operator's inputs
  (intent force, base command, goal) are read at the recorded instant that matches the
  replayed tool's progress along the recorded path, not at the clock time, since an operator
  closes the loop (a controller that resists gets the push later, one that lets the tool move
  gets it sooner) and an open-loop push tuned to the recorded controller would carry another
  controller's tool short of the target or far past it. The operator also reacts to a tool
  speed that differs from the recorded one at that progress, with the guidance scenario's
  operator law ``F = 120 N s/m (v_want - v)``, and steers back to the recorded path:
  ``F = F_rec + 120 N s/m ((v_rec - v) + (x_rec - x) / 1 s)`` (horizontal; ``v_rec``, ``x_rec``
  the recorded tool's velocity and place at the operator's clock; |F| at most the recorded
  peak), the base command changed by the extra force over the scenario's 60 N s/m admittance;
  on a self-replay the correction nearly vanishes. Such a
  replay may last up to twice the recording. Collision replays are not synchronized. In
  a guidance replay contacts are part of the task (``sustained``: the wall slide's forearm):
  a body part keeps following its recorded track after its first contact and the run is not
  cut 0.3 s after it.

For a guidance run the intent force is how the operator's push is carried into the replay: an
external force at the tool (world frame), as in the guidance scenario, not a contact with a
body part; the replayed wrist wrench is then the recorded one wherever the replayed arm does
not touch anything the recording did not, which is what ``peak_operator_force_n`` compares.

Objects that are not body parts (for example the guidance dummy) are not in the profile and are
not re-simulated. The counterfactual runs up to 1 s longer than the recording (inputs held) so
that a slower controller can still reach the contact, and ends 0.3 s after its first contact with
a body part. The result is returned in the run-table form of an ingested recording
(:func:`sim_frame_to_run_frame`), so downstream code treats recorded and counterfactual runs
alike.
"""

from __future__ import annotations

import bisect
import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from dsec_replay.critical_points import HumanTrack, pair_distances
from dsec_replay.errors import InputError
from dsec_replay.io.runtable import RunTable
from dsec_replay.metrics.completion import DONE_SPEED_MPS, Target
from dsec_replay.model.primitives import BodyPart, Primitive
from dsec_replay.model.robot import BASE_COORDINATES, Kinematics, RobotModel
from dsec_replay.physics.body_model import BodyModel
from dsec_replay.physics.params import LawParams
from dsec_replay.sim.contact import LinearSpring
from dsec_replay.sim.engine import (
    Body,
    Controller,
    ImpedanceParams,
    Kernel,
    SimConfig,
    SimInputs,
    SimResult,
    SimState,
    Simulator,
)
from dsec_replay.sim.kernel_inputs import input_tables
from dsec_replay.sim.replay_time import ProgressClock, TrackPath
from dsec_replay.sim.runner import region_table
from dsec_replay.tracks import causal_linear_fit

FloatArray = NDArray[np.float64]

#: Coupling (N/m, N s/m) of a body part to its track, by ISO region: the values of the
#: scenarios (dsec_replay/sim/data/scenarios.toml), so that a replay of a simulated run uses the
#: human model it was recorded with.
REGION_COUPLING = {
    "hand": (300.0, 25.0),
    "abdomen": (2000.0, 500.0),
    "chest": (2000.0, 400.0),
    "lower_arm": (600.0, 60.0),
    "upper_arm": (800.0, 80.0),
    "lower_leg": (3000.0, 900.0),
    "thigh_knee": (3000.0, 900.0),
}
DEFAULT_COUPLING = (2000.0, 400.0)
#: A part within this distance (m) of the tool for most of the run is the guiding hand.
GUIDING_DISTANCE_M = 0.08
#: Body-part tracks are smoothed over this window (s) before use (tracking noise, 30 Hz).
SMOOTHING_S = 0.2
#: The task goal (recorded EE path in the base frame) is smoothed over this window (s).
GOAL_SMOOTHING_S = 1.0
#: An arm whose EE moved less than this (m) in the base frame before contact was holding its pose.
HOLD_POSE_M = 0.03
#: A recorded part closer than this (m) to the robot is taken to be in contact.
CONTACT_GAP_M = 0.005
#: The operator of a synchronized guidance replay reacts to a speed differing from the recorded
#: one at the same progress with this gain (N s/m) and moves the base through this admittance
#: damping (N s/m): the guidance scenario's operator model (dsec_replay/sim/data/scenarios.toml).
OPERATOR_GAIN_NSPM = 120.0
OPERATOR_ADMITTANCE_NSPM = 60.0
#: ... and steers back to the recorded path, closing a place error over this time (s).
OPERATOR_PATH_S = 1.0
#: Like the collision scenarios, a counterfactual ends this long (s) after its first contact.
STOP_AFTER_CONTACT_S = 0.3


@dataclass(frozen=True)
class Counterfactual:
    """A counterfactual run: the simulation and its run-table form."""

    controller: str
    result: SimResult
    frame: pd.DataFrame


def _interp(t_src: FloatArray, values: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Fill NaN rows by linear interpolation in time, hold the ends (per column)."""
    out = values.copy()
    for k in range(values.shape[1]):
        col = values[:, k]
        ok = np.isfinite(col)
        if not ok.any():
            msg = "a recorded body-part track has no valid sample"
            raise InputError(msg)
        out[:, k] = np.interp(t_src, t_src[ok], col[ok])
    return t_src, out


def _coords(rt: RunTable, model: RobotModel) -> tuple[FloatArray, FloatArray]:
    q = np.zeros((len(rt.frame), model.nv))
    v = np.zeros((len(rt.frame), model.nv))
    for i, name in enumerate(model.coordinate_names):
        qc = name if name in BASE_COORDINATES else f"q_{name}"
        vc = f"v_{name}"
        if qc in rt.frame:
            q[:, i] = rt.frame[qc].to_numpy()
        if vc in rt.frame:
            v[:, i] = rt.frame[vc].to_numpy()
    t = (rt.frame.index.to_numpy() - rt.frame.index[0]) * 1e-9
    _, q = _interp(t, q)
    _, v = _interp(t, v)
    return q, v


def _smooth(track: FloatArray, window: int) -> FloatArray:
    """Centred moving average over ``window`` samples (offline: the whole track is known)."""
    if window <= 1:
        return track
    pad = window // 2
    padded = np.pad(track, ((pad, window - 1 - pad), (0, 0)), mode="edge")
    kernel = np.ones(window) / window
    return np.stack([np.convolve(padded[:, k], kernel, mode="valid") for k in range(3)], axis=1)


def _min_gap(model: RobotModel, kin: Kinematics, primitives: Sequence[Primitive], name: str, region: str,
             track: FloatArray, radius: float) -> FloatArray:  # fmt: skip
    """Smallest surface distance (m) between a body-part track and any robot primitive, per sample
    (the compiled critical points, :func:`dsec_replay.critical_points.pair_distances`)."""
    if not primitives:
        return np.full(track.shape[0], np.inf)
    part = HumanTrack(BodyPart(name, region, radius), np.ascontiguousarray(track, dtype=float))
    return pair_distances(model, kin, primitives, {name: part}).min(axis=0)


def _held_index(held: NDArray[np.bool_]) -> NDArray[np.intp]:
    """Per sample the index whose value it carries when held samples repeat the previous one
    (``x[i] = x[i - 1]`` where ``held[i]``, for i >= 1; the first sample is its own): the last
    sample at or before i that is not held, else 0."""
    idx = np.arange(len(held))
    own = ~np.asarray(held, dtype=bool)
    if len(own):
        own[0] = True
    return np.maximum.accumulate(np.where(own, idx, 0))


def is_guiding(track_m: FloatArray, ee_m: FloatArray) -> bool:
    """Whether a body part is the guiding hand: within GUIDING_DISTANCE_M of the tool (m, world,
    (N, 3) each) for more than half of the run."""
    dist = np.linalg.norm(np.asarray(track_m, dtype=float) - np.asarray(ee_m, dtype=float), axis=1)
    return float(np.mean(dist < GUIDING_DISTANCE_M)) > 0.5


def _done(model: RobotModel, target: Target, ee_link: str) -> Callable[[float, SimState], bool]:
    """The replay's completion: the target link inside the ball and slower than DONE_SPEED_MPS."""
    center = np.asarray(target.xyz_m, dtype=float)
    link = target.link or ee_link
    prev: dict[str, Any] = {}

    def done(t: float, state: SimState) -> bool:
        if link == ee_link:
            v_ = state.ee_vel_mps.tolist()  # Python floats: numpy's scalars cost ~0.1 us an operation
            pos, speed = state.ee_pos_m, math.sqrt(v_[0] * v_[0] + v_[1] * v_[1] + v_[2] * v_[2])
        else:
            _, trans = model.link_placement(model.kinematics(state.coords[None, :]), link)
            pos = trans[0]
            last = prev.get("p")
            speed = np.inf if last is None or t <= last[0] else float(np.linalg.norm(pos - last[1]) / (t - last[0]))
            prev["p"] = (t, pos.copy())
        if speed >= DONE_SPEED_MPS:  # the cheap test first (this runs at every control step)
            return False
        d = (pos - center).tolist()  # the distance as the compiled inputs compute it (kernel_inputs)
        return math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]) <= target.radius_m

    return done


def inputs_from_run_table(
    rt: RunTable,
    model: RobotModel,
    body_model: BodyModel,
    primitives: Sequence[Primitive],
    *,
    ee_link: str = "ee_link",
    ft_link: str = "arm_ft_link",
    extend_s: float = 1.0,
    synchronize: bool = False,
    sustained: bool = False,
) -> SimInputs:
    """The controller-independent inputs of a recorded run (see the module docstring and
    :func:`recorded_inputs`), as one replay's inputs."""
    return sim_inputs(recorded_inputs(rt, model, body_model, primitives, ee_link=ee_link, ft_link=ft_link,
                                      extend_s=extend_s, synchronize=synchronize, sustained=sustained))  # fmt: skip


def recorded_inputs(
    rt: RunTable,
    model: RobotModel,
    body_model: BodyModel,
    primitives: Sequence[Primitive],
    *,
    ee_link: str = "ee_link",
    ft_link: str = "arm_ft_link",
    extend_s: float = 1.0,
    synchronize: bool = False,
    sustained: bool = False,
    kinematics: tuple[FloatArray, Kinematics] | None = None,
) -> RecordedInputs:
    """The controller-independent inputs of a recorded run (see the module docstring).

    ``sustained`` (guidance tasks): contacts are part of the task (a forearm the tool slides
    along): a body part keeps following its recorded track after its first contact, and the
    run is not cut 0.3 s after it.

    ``synchronize``: the operator's inputs (intent force, base command, goal) follow the
    replay's progress along the recorded tool path, not the clock (:class:`ProgressClock`;
    guidance replays with a target), and the run may last up to twice the recording.

    ``kinematics``: ``(coords, model.kinematics(coords))`` when the caller has them (the recorded
    run's recompute: on a long run the costliest step here); used when ``coords`` are these
    inputs' coordinates (equal arrays), else the kinematics are computed here."""
    frame = rt.frame
    if len(frame) < 2:
        msg = "the run table has fewer than two rows"
        raise InputError(msg)
    t = (frame.index.to_numpy() - frame.index[0]) * 1e-9
    q, v = _coords(rt, model)
    if kinematics is not None and kinematics[0].shape == q.shape and np.array_equal(kinematics[0], q):
        kin = kinematics[1]
    else:
        kin = model.kinematics(q)
    _, ee = model.link_placement(kin, ee_link)
    base_xy = np.zeros((len(t), 3))
    yaw = np.zeros(len(t))
    if "base_x" in model.coordinate_names:
        base_xy[:, 0] = q[:, model.coordinate_names.index("base_x")]
        base_xy[:, 1] = q[:, model.coordinate_names.index("base_y")]
        yaw = q[:, model.coordinate_names.index("base_yaw")]
    c, s = np.cos(yaw), np.sin(yaw)
    rel = ee - base_xy
    ee_base = np.stack([c * rel[:, 0] + s * rel[:, 1], -s * rel[:, 0] + c * rel[:, 1], rel[:, 2]], axis=1)

    parts = rt.human_parts()
    t_list = t.tolist()  # the per-step callbacks look times up with bisect (numpy's scalar calls cost microseconds)
    bodies: list[Body] = []
    near_any = np.zeros(len(t), dtype=bool)
    for name, part in parts.items():
        raw = part.point_m
        if not np.isfinite(raw).any():
            continue
        _, raw_track = _interp(t, raw)
        # a causal line fit, not a centred average: a centred window leaks the post-contact push
        # into the approach and the replayed part would retreat before the impact (dsec_replay/tracks.py)
        track = causal_linear_fit(raw_track, t, SMOOTHING_S)
        region = body_model.region(part.region)
        radius = part.radius_m
        guiding = is_guiding(track, ee)
        if not guiding:
            # the person's own motion is known up to the first contact; after it the track shows
            # the robot pushing the part, so the part's intended position is held from there
            gap = _min_gap(model, kin, primitives, name, part.region, track, radius)
            touching = np.where(gap < CONTACT_GAP_M)[0]
            if touching.size:
                if not sustained:
                    track[touching[0] :] = track[touching[0]]
                near_any[touching[0] :] = True
        path = TrackPath(t, track, np.gradient(track, t, axis=0), t_list)
        k_b, d_b = REGION_COUPLING.get(region.id, DEFAULT_COUPLING)
        if guiding:
            offset = tuple(float(x) for x in np.median(track - ee, axis=0))
            bodies.append(Body(name, radius, region.m_h_kg, None, path, region=region.id, attach_to_ee_m=offset))  # type: ignore[arg-type]
        else:
            bodies.append(
                Body(
                    name, radius, region.m_h_kg, LinearSpring(region.k_n_per_m), path, k_b, d_b,
                    region=region.id, kinematic_until_contact=True,
                )
            )  # fmt: skip
    # the goal: recorded EE path in the base frame, held while a body part is at the tool
    # (smoothed over GOAL_SMOOTHING_S: the recorded path also carries the recorded controller's
    # own deflections, which the goal of the replayed controller must not inherit)
    goal = ee_base[_held_index(near_any)]
    pre = ~near_any
    spread = float(np.max(np.ptp(ee_base[pre], axis=0))) if pre.sum() > 1 else 0.0
    recorded_goal = _recorded_goal_base(frame, t, base_xy, yaw)
    if recorded_goal is not None:
        # the controller's own equilibrium was recorded: replay exactly what it was asked to do
        goal = recorded_goal
    elif spread < HOLD_POSE_M:
        # the arm held its pose in the base frame: what it shows is the impedance's lag under the
        # base's accelerations, not a commanded motion; the goal is the initial pose
        goal[:] = ee_base[0]
    else:
        goal = _smooth(goal, max(1, round(GOAL_SMOOTHING_S / max(float(np.median(np.diff(t))), 1e-6))))
    cmd_cols = ["cmd_vx_mps", "cmd_vy_mps", "cmd_wz_radps"]
    if all(cname in frame for cname in cmd_cols) and np.isfinite(frame[cmd_cols].to_numpy()).any():
        _, cmd = _interp(t, frame[cmd_cols].to_numpy(dtype=float))
    else:
        base_idx = [model.coordinate_names.index(n) for n in BASE_COORDINATES if n in model.coordinate_names]
        cmd = v[:, base_idx] if base_idx else np.zeros((len(t), 3))
    wrench_cols = ["wrench_fx_n", "wrench_fy_n", "wrench_fz_n"]
    intent = np.zeros((len(t), 3))
    if all(cname in frame for cname in wrench_cols):
        _, f_local = _interp(t, frame[wrench_cols].to_numpy(dtype=float))
        rot, _ = model.link_placement(kin, ft_link)
        f_world = np.einsum("nij,nj->ni", rot, f_local)
        intent = f_world[_held_index(near_any)]

    dt_med = max(float(np.median(np.diff(t))), 1e-6)
    v_rec = np.gradient(_smooth(ee, max(1, round(0.1 / dt_med))), t, axis=0)
    return RecordedInputs(
        t=t, t_list=t_list, goal=goal, cmd=cmd, intent=intent,
        f_max=float(np.max(np.linalg.norm(intent, axis=1))) if len(intent) else 0.0,
        v_rec=np.asarray(v_rec, dtype=float), ee=ee,
        clock=ProgressClock(t, ee) if synchronize else None,
        yaw_idx=model.coordinate_names.index("base_yaw") if "base_yaw" in model.coordinate_names else None,
        bodies=bodies,
        duration_s=float(t[-1]) + (max(extend_s, float(t[-1])) if synchronize else extend_s),
        stop_after_contact_s=STOP_AFTER_CONTACT_S if near_any.any() and not sustained else None,
        coords0=q[0].copy(), velocities0=v[0].copy(),
    )  # fmt: skip


@dataclass(frozen=True)
class RecordedInputs:
    """What :func:`recorded_inputs` takes from a recorded run, on the recording's time grid
    ``t`` (s from the first row): the same for every controller; :func:`sim_inputs` turns it
    into one replay's inputs (with its own operator's clock)."""

    t: FloatArray
    t_list: list[float]
    goal: FloatArray
    cmd: FloatArray
    intent: FloatArray
    #: the largest recorded intent force (N): the operator's push is clipped to it
    f_max: float
    #: the recorded tool's velocity (m/s) and position (m, world), (N, 3) each
    v_rec: FloatArray
    ee: FloatArray
    #: the operator's clock at its start (synchronized replays; :meth:`ProgressClock.fresh` per replay)
    clock: ProgressClock | None
    yaw_idx: int | None
    bodies: list[Body]
    duration_s: float
    stop_after_contact_s: float | None
    coords0: FloatArray
    velocities0: FloatArray


def sim_inputs(rec: RecordedInputs) -> SimInputs:
    """One replay's inputs: the recorded inputs behind the input callbacks, and (synchronized)
    a fresh operator's clock (state: one set per controller)."""
    t_list, goal, cmd, intent, yaw_idx = rec.t_list, rec.goal, rec.cmd, rec.intent, rec.yaw_idx
    last_index = len(t_list) - 1

    def at(series: FloatArray, tt: float) -> FloatArray:
        i = min(max(bisect.bisect_right(t_list, tt) - 1, 0), last_index)
        return series[i].copy()

    clock = rec.clock.fresh() if rec.clock is not None else None
    f_max = rec.f_max
    # the operator's rows as Python floats, made on the first call of a synchronized operator
    # (the compiled simulator reads the tables and never calls it: kernel_inputs)
    rows: list[list[list[float]]] = []

    memo: list[object] = [None, None, None]  # (time, state, result) of the last call

    def operator(tt: float, state: SimState) -> tuple[FloatArray, FloatArray]:
        """(intent force, world; base command) at one instant, computed once per control step
        (base_cmd and intent_force ask for the same instant and state; the clock's update is
        idempotent at a repeated instant, so this is the same value)."""
        if memo[0] == tt and memo[1] is state:
            return memo[2]  # type: ignore[return-value]
        out = _operator(tt, state)
        memo[:] = [tt, state, out]
        return out

    def _operator(tt: float, state: SimState) -> tuple[FloatArray, FloatArray]:
        """(intent force, world; base command): recorded at the operator's clock, plus the
        operator's reaction to a speed that differs from the recorded one at that progress."""
        if clock is None:
            return at(intent, tt), at(cmd, tt)
        # scalar math on Python floats (this runs at every control step; numpy's scalars cost
        # ~0.1 us an operation): the same IEEE operations, the same numbers
        if not rows:
            rows.extend(np.asarray(x, dtype=float).tolist() for x in (intent, cmd, rec.v_rec, rec.ee))
        intent_rows, cmd_rows, v_rec_rows, ee_rows = rows
        ev, ep = state.ee_vel_mps.tolist(), state.ee_pos_m.tolist()
        tau = clock.update(tt, ep)
        i = min(max(bisect.bisect_right(t_list, tau) - 1, 0), last_index)  # at(series, tau)
        f_rec, c_rec = intent_rows[i], cmd_rows[i]
        # the speed and place the recorded tool had at this progress (horizontal: the arm holds z):
        # f = f_rec + G (dv + dx / T) on x and y
        vr, er = v_rec_rows[i], ee_rows[i]
        fx = f_rec[0] + OPERATOR_GAIN_NSPM * ((vr[0] - ev[0]) + (er[0] - ep[0]) / OPERATOR_PATH_S)
        fy = f_rec[1] + OPERATOR_GAIN_NSPM * ((vr[1] - ev[1]) + (er[1] - ep[1]) / OPERATOR_PATH_S)
        fz = f_rec[2]
        norm = math.sqrt(fx * fx + fy * fy + fz * fz)
        if norm > f_max > 0.0:
            scale = f_max / norm
            fx, fy, fz = fx * scale, fy * scale, fz * scale
        f = np.array([fx, fy, fz])
        if yaw_idx is None:
            return f, np.array(c_rec)
        dfx, dfy = fx - f_rec[0], fy - f_rec[1]
        yaw = float(state.coords[yaw_idx])
        c, s_ = math.cos(yaw), math.sin(yaw)
        return f, np.array([
            c_rec[0] + (c * dfx + s_ * dfy) / OPERATOR_ADMITTANCE_NSPM,
            c_rec[1] + (-s_ * dfx + c * dfy) / OPERATOR_ADMITTANCE_NSPM,
            c_rec[2],
        ])  # fmt: skip

    def base_cmd(tt: float, state: SimState) -> FloatArray:
        return operator(tt, state)[1]

    def intent_force(tt: float, state: SimState) -> FloatArray:
        return operator(tt, state)[0]

    def ee_goal(tt: float) -> FloatArray:
        return at(goal, tt if clock is None else clock.tau_s)

    synchronized = rec.clock is not None
    tables = input_tables(
        rec.t, goal, cmd, intent, yaw_idx=yaw_idx,
        clock=(rec.clock.progress_m, rec.clock.origin, rec.clock.axis, ProgressClock.GAIN_PER_S, ProgressClock.MAX_RATE,
               ProgressClock.LEAD_M) if rec.clock is not None else None,
        operator=(rec.v_rec, rec.ee, f_max, OPERATOR_GAIN_NSPM, OPERATOR_PATH_S, OPERATOR_ADMITTANCE_NSPM)
        if synchronized else None,
    )  # fmt: skip
    tables = replace(tables, mirrors=(ee_goal, base_cmd, intent_force, None))
    return SimInputs(
        duration_s=rec.duration_s,
        stop_after_contact_s=rec.stop_after_contact_s,
        coords0=rec.coords0.copy(),
        velocities0=rec.velocities0.copy(),
        ee_goal_base=ee_goal,
        base_cmd=base_cmd,
        intent_force=intent_force,
        bodies=list(rec.bodies),
        tables=tables,
    )


def _recorded_goal_base(frame: pd.DataFrame, t: FloatArray, base_xy: FloatArray, yaw: FloatArray) -> FloatArray | None:
    """The recorded impedance equilibrium (role ``ee_goal``, world frame) in the base frame, or
    None when the recording does not carry it."""
    cols = ["ee_goal_x", "ee_goal_y", "ee_goal_z"]
    if not all(c in frame for c in cols):
        return None
    raw = frame[cols].to_numpy(dtype=float)
    if not np.isfinite(raw).any(axis=1).any():
        return None
    _, world = _interp(t, raw)
    c, s = np.cos(yaw), np.sin(yaw)
    rel = world - base_xy
    return np.stack([c * rel[:, 0] + s * rel[:, 1], -s * rel[:, 0] + c * rel[:, 1], rel[:, 2]], axis=1)


def sim_frame_to_run_frame(result: SimResult, start_ns: int = 0) -> pd.DataFrame:
    """A simulated frame in the column names of an ingested run table (base as base_x, ...).

    No copy of the data: under pandas' copy-on-write (pandas 3) the renamed frame shares the
    simulation's block until either is written to (pandas 2's ``rename`` copies); its index is
    its own."""
    frame = result.frame.rename(columns={f"q_{n}": n for n in BASE_COORDINATES})
    frame.index = frame.index + int(start_ns)
    return frame


def replay(
    rt: RunTable,
    model: RobotModel,
    primitives: Sequence[Primitive],
    body_model: BodyModel,
    controllers: Sequence[Controller],
    *,
    law: LawParams | None = None,
    ee_link: str = "ee_link",
    ft_link: str = "arm_ft_link",
    impedance: ImpedanceParams | None = None,
    target: Target | None = None,
    synchronize: bool = False,
    sustained: bool = False,
    kernel: Kernel = "compiled",
    recorded: RecordedInputs | None = None,
) -> list[Counterfactual]:
    """Re-simulate a recorded run under each controller from the same human inputs.

    ``ee_link`` is the tool point of the impedance, ``ft_link`` the link of the wrist force
    sensor (the intent force is read from its wrench); both must be links of ``model``.
    ``target``: the task's target ball, when there is one (the replays' ``completed_s``);
    ``synchronize`` (guidance tasks, with a target): the operator's inputs follow the replay's
    progress (:class:`ProgressClock`); ``sustained`` (guidance tasks): see
    :func:`inputs_from_run_table`. ``kernel``: the simulator's implementation
    (:class:`~dsec_replay.sim.engine.SimConfig`; the reference is for verification).
    ``recorded``: the run's :func:`replay_inputs` for these arguments when the caller computed
    them once for several replays (e.g. one per process), else computed here.
    """
    law = law or LawParams()
    out: list[Counterfactual] = []
    if not controllers:
        return out
    if recorded is None:
        recorded = replay_inputs(rt, model, body_model, primitives, ee_link=ee_link, ft_link=ft_link, target=target,
                                 synchronize=synchronize, sustained=sustained)  # fmt: skip
    for controller in controllers:
        # the inputs carry the operator's clock (state): one set per controller, from the same tables
        inputs = _inputs(recorded, model, target, ee_link)
        config = SimConfig(controller=controller, law=law, ee_link=ee_link, ft_link=ft_link,
                           impedance=impedance or ImpedanceParams(), kernel=kernel)
        sim = Simulator(model, primitives, config, region_table(body_model, law, model.total_mass_kg))
        result = sim.run(inputs)
        out.append(Counterfactual(controller, result, sim_frame_to_run_frame(result, int(rt.frame.index[0]))))
    return out


def simulator_settings(impedance: ImpedanceParams | None = None) -> dict[str, object]:
    """The replays' numerical settings and arm impedance, for provenance (metrics.json)."""
    cfg = SimConfig(impedance=impedance or ImpedanceParams())
    return {
        "kernel": cfg.kernel, "dt_s": cfg.dt_s, "substeps_max": cfg.substeps, "substep_resolution": cfg.substep_resolution,
        "min_substeps": cfg.min_substeps, "contact_margin_m": cfg.contact_margin_m,
        "impedance": dataclasses.asdict(cfg.impedance),
    }  # fmt: skip


def replay_inputs(
    rt: RunTable, model: RobotModel, body_model: BodyModel, primitives: Sequence[Primitive], *,
    ee_link: str = "ee_link", ft_link: str = "arm_ft_link", target: Target | None = None, synchronize: bool = False,
    sustained: bool = False, kinematics: tuple[FloatArray, Kinematics] | None = None,
) -> RecordedInputs:  # fmt: skip
    """The recorded inputs :func:`replay` gives every controller, for the same arguments
    (``kinematics``: see :func:`recorded_inputs`)."""
    if target is not None and target.link is not None and target.link not in model.link_names:
        msg = f"the task's target link {target.link!r} is not a link of the model {model.name!r}"
        raise InputError(msg)
    return recorded_inputs(rt, model, body_model, primitives, ee_link=ee_link, ft_link=ft_link,
                           synchronize=synchronize and target is not None, sustained=sustained,
                           kinematics=kinematics)  # fmt: skip


def _inputs(recorded: RecordedInputs, model: RobotModel, target: Target | None, ee_link: str) -> SimInputs:
    inputs = sim_inputs(recorded)
    if target is not None:
        tables = inputs.tables
        done = _done(model, target, ee_link)
        if tables is not None and (target.link or ee_link) == ee_link:  # the completion in the tables too
            tables = tables.with_done(np.asarray(target.xyz_m, dtype=float), target.radius_m, DONE_SPEED_MPS, done)
        inputs = replace(inputs, done=done, tables=tables)
    return inputs

"""The recorder's run plan: every topic's messages of a simulated run, format-independent.

:func:`plan_run` turns a :class:`~dsec_replay.sim.engine.SimResult` (1 kHz frame, simulation
time from 0) into the topics of the ``ridgeback-6dof`` profile at realistic rates
(:data:`RATES_HZ`), with sensor noise (:class:`Noise`) drawn from
``numpy.random.default_rng(seed)`` and tracking dropouts on the human body-part topics (a
separate, per-part generator: :func:`human_dropouts`). The message times are exact multiples of
each topic's period (``round(k * 1e9 / rate)`` ns after ``start_ns``); values at times that are
not on the 1 kHz grid (30 Hz, 15 Hz) are linearly interpolated between the two neighbouring
control steps. Header stamps equal log times (one clock).

The plan (:class:`RunPlan`: one :class:`TopicPlan` per topic, the run-info object with the body
model of :func:`body_info`, the dropout masks) has its noise drawn once, so every format
:func:`~dsec_replay.sim.recorder.write_plan` writes it in carries the same values (see
docs/recorder.md).
"""

from __future__ import annotations

import json
import math
import zlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from dsec_replay.errors import UsageError
from dsec_replay.sim.engine import SimResult
from dsec_replay.sim.recorder_messages import (
    CONTROLLER_STATE_TYPE,
    _Factory,
    _json_default,
    static_transforms,
)

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

#: Default wall-clock time of the first message (ns): 1_700_000_000 s after the epoch.
DEFAULT_START_NS = 1_700_000_000 * 1_000_000_000

GRAVITY_MPS2 = 9.80665

#: Topic rates (Hz). Latched topics (one message at the start) are not listed.
RATES_HZ: dict[str, float] = {
    "/joint_states": 500.0,
    "/wrist_ft": 1000.0,
    "/odometry/filtered": 50.0,
    "/ridgeback_velocity_controller/odom": 50.0,
    "/imu/data": 100.0,
    "/cmd_vel": 50.0,
    "/impedance_controller/equilibrium_pose": 100.0,
    "/tf": 50.0,
    "/dsec_controller/state": 100.0,
    "human": 30.0,
    "/camera/image/compressed": 15.0,
}

#: Latched topics (ROS 1 ``latching: 1``; ROS 2 transient-local durability).
LATCHED = ("/tf_static", "/robot_description", "/run_info")

#: Single-sample dropout probability of a tracked body part (per sample).
DROP_PROBABILITY = 0.01
#: Rate of tracking gaps (occlusions) per body part (1/s); each lasts U(0.2, 0.4) s.
GAP_RATE_PER_S = 0.3
GAP_DURATION_S = (0.2, 0.4)


@dataclass(frozen=True)
class Noise:
    """Standard deviations of the white Gaussian sensor noise.

    Attributes:
        joint_position_rad: joint position (rad).
        joint_velocity_radps: joint velocity (rad/s).
        joint_effort_nm: joint effort (N m).
        force_n: wrist force (N).
        torque_nm: wrist torque (N m).
        odom_position_m: odometry position (m).
        odom_yaw_rad: odometry yaw (rad).
        odom_velocity_mps: odometry linear velocity (m/s).
        odom_yaw_rate_radps: odometry yaw rate (rad/s).
        imu_gyro_radps: IMU angular velocity (rad/s).
        imu_accel_mps2: IMU linear acceleration (m/s^2).
        imu_yaw_rad: IMU orientation (yaw) (rad).
        tracking_m: body-part (and object) position tracking (m).
    """

    joint_position_rad: float = 1e-4
    joint_velocity_radps: float = 2e-3
    joint_effort_nm: float = 0.05
    force_n: float = 0.2
    torque_nm: float = 0.01
    odom_position_m: float = 1e-3
    odom_yaw_rad: float = 1e-3
    odom_velocity_mps: float = 1e-3
    odom_yaw_rate_radps: float = 1e-3
    imu_gyro_radps: float = 1e-3
    imu_accel_mps2: float = 0.02
    imu_yaw_rad: float = 1e-3
    tracking_m: float = 5e-3


NOISE = Noise()


# ----------------------------------------------------------------------------- timing


def sample_times_ns(last_ns: int, rate_hz: float) -> IntArray:
    """Times (ns, relative to the first control step) of a ``rate_hz`` topic: ``round(k e9/rate)``
    for every k whose time is at most ``last_ns`` (the last control step).

    Raises:
        UsageError: a non-positive rate.
    """
    if not rate_hz > 0.0:
        msg = f"topic rate must be positive, got {rate_hz} Hz"
        raise UsageError(msg)
    if last_ns < 0:
        return np.zeros(0, dtype=np.int64)
    n = math.floor(last_ns * rate_hz / 1e9 + 1e-9) + 1
    k = np.arange(n, dtype=np.float64)
    t = np.rint(k * (1e9 / rate_hz)).astype(np.int64)
    return t[t <= last_ns]


def human_dropouts(n: int, rate_hz: float, seed: int, part: str) -> NDArray[np.bool_]:
    """(n,) True where body part ``part``'s sample is dropped by the tracker.

    Deterministic from ``(seed, part)`` (``default_rng([seed, crc32(part)])``), independent of
    the noise generator: single drops with probability :data:`DROP_PROBABILITY` per sample,
    plus occlusion gaps starting as a Poisson process of rate :data:`GAP_RATE_PER_S` (1/s),
    each lasting U(0.2, 0.4) s. Sample k is at ``k / rate_hz`` s.
    """
    rng = np.random.default_rng([int(seed), zlib.crc32(part.encode())])
    dropped = rng.random(n) < DROP_PROBABILITY
    t = np.arange(n, dtype=np.float64) / rate_hz
    duration_s = n / rate_hz
    start = float(rng.exponential(1.0 / GAP_RATE_PER_S))
    while start < duration_s:
        length = float(rng.uniform(*GAP_DURATION_S))
        dropped |= (t >= start) & (t < start + length)
        start += length + float(rng.exponential(1.0 / GAP_RATE_PER_S))
    return dropped


def _sample(times_ns: IntArray, values: FloatArray, at_ns: IntArray) -> FloatArray:
    """Values of a 1 kHz column at ``at_ns``: exact on grid points, linear in between."""
    i = np.searchsorted(times_ns, at_ns, side="right") - 1
    i = np.clip(i, 0, len(times_ns) - 1)
    j = np.minimum(i + 1, len(times_ns) - 1)
    span = (times_ns[j] - times_ns[i]).astype(np.float64)
    w = np.divide((at_ns - times_ns[i]).astype(np.float64), span, out=np.zeros(len(at_ns)), where=span > 0)
    on_grid = w == 0.0
    vi, vj = values[i], values[j]
    return np.where(on_grid, vi, vi + w * (np.where(on_grid, vi, vj) - vi))


# ----------------------------------------------------------------------------- the plan


@dataclass
class TopicPlan:
    """One topic to write.

    Attributes:
        topic: topic name.
        msgtype: ``pkg/msg/Name``.
        times_ns: (n,) absolute log = header times (ns).
        build: (message factory, sample index) -> message object of ``msgtype``.
        latched: one message at the start, latched / transient local.
    """

    topic: str
    msgtype: str
    times_ns: IntArray
    build: Callable[[_Factory, int], Any]
    latched: bool = False


@dataclass
class RunPlan:
    """Everything :func:`~dsec_replay.sim.recorder.write_run` writes, format-independent (noise already drawn).

    Attributes:
        topics: the topics in registration order.
        run_info: the run-info object (JSON) of ``/run_info`` and the ``run_info`` metadata.
        dropped: body part -> (n,) dropout mask over its 30 Hz samples.
    """

    topics: list[TopicPlan]
    run_info: dict[str, Any]
    dropped: dict[str, NDArray[np.bool_]] = field(default_factory=dict)

    def counts(self) -> dict[str, int]:
        """topic -> number of messages."""
        return {t.topic: len(t.times_ns) for t in self.topics}



#: ControllerState per-pair array field -> prefix of its frame columns ``<prefix>~<pair>``.
CONTROLLER_ARRAYS: dict[str, str] = {
    "energy_j": "E",
    "energy_bound_j": "Ebar",
    "damping_nspm": "d",
    "distance_m": "dist",
    "v_proj_mps": "vproj",
    "f_imp_n": "fimp",
    "danger_index": "di",
    "p_ext_w": "pext",
    "p_damp_w": "pdamp",
    "binding": "bind",
    "energy_bound_rate_jps": "ebrate",
}

#: Array fields a frame may lack (frames of simulators that predate them): written as zeros and
#: listed in the run info's ``recorder.zero_filled``.
OPTIONAL_CONTROLLER_ARRAYS = ("p_ext_w", "p_damp_w", "binding", "energy_bound_rate_jps")


def _missing_controller_fields(frame: pd.DataFrame, pairs: Sequence[str]) -> list[str]:
    """The optional controller-state fields the frame has no column for (any pair).

    Raises:
        UsageError: a field's columns exist for some pairs but not for others.
    """
    missing: list[str] = []
    if not pairs:
        return missing
    for fld in OPTIONAL_CONTROLLER_ARRAYS:
        pre = CONTROLLER_ARRAYS[fld]
        have = [p for p in pairs if f"{pre}~{p}" in frame.columns]
        if not have:
            missing.append(fld)
        elif len(have) != len(pairs):
            lacking = [p for p in pairs if f"{pre}~{p}" not in frame.columns]
            msg = f"simulated frame has {pre}~ columns for some monitored pairs but not for: {', '.join(lacking)}"
            raise UsageError(msg)
    return missing


def body_info(bodies: Sequence[tuple[str, str | None, float]]) -> dict[str, dict[str, dict[str, Any]]]:
    """The run-info entries ``humans`` and ``objects`` of a run's tracked bodies.

    ``humans``: body part name -> ``{"region": ISO region id, "radius_m": m, "capsule": False}``
    for every body with a region (the recorder writes one point per part: a sphere);
    ``objects``: name -> ``{"radius_m": m}`` for bodies without a region (e.g. the guidance dummy).
    """
    humans: dict[str, dict[str, Any]] = {}
    objects: dict[str, dict[str, Any]] = {}
    for name, region, radius in bodies:
        if region:
            humans[str(name)] = {"region": str(region), "radius_m": float(radius), "capsule": False}
        else:
            objects[str(name)] = {"radius_m": float(radius)}
    return {"humans": humans, "objects": objects}


def _column(frame: pd.DataFrame, name: str) -> FloatArray:
    if name not in frame.columns:
        msg = f"simulated frame has no column {name!r} (not a SimResult frame?)"
        raise UsageError(msg)
    return frame[name].to_numpy(dtype=np.float64)


def plan_run(
    result: SimResult,
    *,
    run_info: dict[str, Any],
    urdf_text: str,
    bodies: Sequence[tuple[str, str | None, float]],
    start_ns: int = DEFAULT_START_NS,
    seed: int = 0,
    camera: bool = False,
    noise: Noise = NOISE,
) -> RunPlan:
    """Draw the noise and dropouts and lay out every topic's messages (see :func:`~dsec_replay.sim.recorder.write_run`).

    Raises:
        UsageError: the frame lacks a needed column, or is empty.
    """
    frame = result.frame
    missing_base = [c for c in ("q_base_x", "q_base_y", "q_base_yaw", "v_base_x", "v_base_y", "v_base_yaw")
                    if c not in frame.columns]  # fmt: skip
    if len(missing_base) == 6:
        # a fixed-base model: the base stands still at the odom origin (odometry and TF say so)
        frame = frame.assign(**{c: 0.0 for c in missing_base})
    if len(frame) == 0:
        msg = "simulated frame is empty: nothing to record"
        raise UsageError(msg)
    t_rel = np.asarray(frame.index, dtype=np.int64)
    if len(t_rel) > 1 and not np.all(np.diff(t_rel) > 0):
        msg = "simulated frame's time_ns index is not strictly increasing"
        raise UsageError(msg)
    t_rel = t_rel - t_rel[0]  # the first control step is at start_ns
    last = int(t_rel[-1])
    rng = np.random.default_rng(seed)

    def col(name: str) -> FloatArray:
        return _column(frame, name)
    coords = [c[2:] for c in frame.columns if c.startswith("q_")]
    arm = [c for c in coords if not c.startswith("base_")]
    topics: list[TopicPlan] = []
    t0 = int(start_ns)

    def at(name: str, ts: IntArray) -> FloatArray:
        return _sample(t_rel, col(name), ts)

    # ---- /joint_states (500 Hz): arm joints only.
    ts = sample_times_ns(last, RATES_HZ["/joint_states"])
    q = np.stack([at(f"q_{j}", ts) for j in arm], axis=1) + rng.normal(0, noise.joint_position_rad, (len(ts), len(arm)))
    v = np.stack([at(f"v_{j}", ts) for j in arm], axis=1) + rng.normal(0, noise.joint_velocity_radps, (len(ts), len(arm)))
    e = np.stack([at(f"tau_{j}", ts) for j in arm], axis=1) + rng.normal(0, noise.joint_effort_nm, (len(ts), len(arm)))
    js_abs = ts + t0

    def b_js(f: _Factory, i: int) -> Any:
        return f.types["sensor_msgs/msg/JointState"](
            header=f.header(int(js_abs[i]), "", "/joint_states"),
            name=list(arm),
            position=q[i].copy(),
            velocity=v[i].copy(),
            effort=e[i].copy(),
        )

    topics.append(TopicPlan("/joint_states", "sensor_msgs/msg/JointState", js_abs, b_js))

    # ---- /wrist_ft (1 kHz), sensor frame arm_ft_link.
    ts = sample_times_ns(last, RATES_HZ["/wrist_ft"])
    wcols = ["wrench_fx_n", "wrench_fy_n", "wrench_fz_n", "wrench_tx_nm", "wrench_ty_nm", "wrench_tz_nm"]
    w = np.stack([at(c, ts) for c in wcols], axis=1)
    w[:, :3] += rng.normal(0, noise.force_n, (len(ts), 3))
    w[:, 3:] += rng.normal(0, noise.torque_nm, (len(ts), 3))
    w_abs = ts + t0

    def b_w(f: _Factory, i: int) -> Any:
        W = f.types["geometry_msgs/msg/Wrench"]
        return f.types["geometry_msgs/msg/WrenchStamped"](
            header=f.header(int(w_abs[i]), "arm_ft_link", "/wrist_ft"),
            wrench=W(force=f.vec(*w[i, :3]), torque=f.vec(*w[i, 3:])),
        )

    topics.append(TopicPlan("/wrist_ft", "geometry_msgs/msg/WrenchStamped", w_abs, b_w))

    # ---- odometry (50 Hz): pose in odom, twist in base_link; two independent estimates.
    ts = sample_times_ns(last, RATES_HZ["/odometry/filtered"])
    odom_abs = ts + t0
    base_true = np.stack([at(c, ts) for c in ("q_base_x", "q_base_y", "q_base_yaw", "v_base_x", "v_base_y", "v_base_yaw")], axis=1)
    sig = np.array([noise.odom_position_m, noise.odom_position_m, noise.odom_yaw_rad,
                    noise.odom_velocity_mps, noise.odom_velocity_mps, noise.odom_yaw_rate_radps])  # fmt: skip
    odoms: dict[str, FloatArray] = {}
    for topic in ("/odometry/filtered", "/ridgeback_velocity_controller/odom"):
        odoms[topic] = base_true + rng.normal(0, 1, base_true.shape) * sig
    pose_cov = np.zeros(36)
    twist_cov = np.zeros(36)
    for k, s2 in zip((0, 7, 14, 21, 28, 35), (sig[0] ** 2, sig[1] ** 2, 1e6, 1e6, 1e6, sig[2] ** 2), strict=True):
        pose_cov[k] = s2
    for k, s2 in zip((0, 7, 14, 21, 28, 35), (sig[3] ** 2, sig[4] ** 2, 1e6, 1e6, 1e6, sig[5] ** 2), strict=True):
        twist_cov[k] = s2

    def odom_builder(topic: str) -> Callable[[_Factory, int], Any]:
        o = odoms[topic]

        def b(f: _Factory, i: int) -> Any:
            T = f.types
            pose = f.Pose(position=f.Point(x=float(o[i, 0]), y=float(o[i, 1]), z=0.0), orientation=f.quat_yaw(float(o[i, 2])))
            twist = f.Twist(linear=f.vec(o[i, 3], o[i, 4], 0.0), angular=f.vec(0.0, 0.0, o[i, 5]))
            return T["nav_msgs/msg/Odometry"](
                header=f.header(int(odom_abs[i]), "odom", topic),
                child_frame_id="base_link",
                pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=pose_cov.copy()),
                twist=T["geometry_msgs/msg/TwistWithCovariance"](twist=twist, covariance=twist_cov.copy()),
            )

        return b

    for topic in ("/odometry/filtered", "/ridgeback_velocity_controller/odom"):
        topics.append(TopicPlan(topic, "nav_msgs/msg/Odometry", odom_abs, odom_builder(topic)))

    # ---- /imu/data (100 Hz): orientation from yaw, gyro z, specific force in the IMU frame.
    statics = static_transforms(urdf_text)
    imu = next(((p, c, tr) for p, c, tr, _ in statics if c == "imu_link" and p == "base_link"), None)
    imu_frame = "imu_link" if imu is not None else "base_link"
    rx, ry = (imu[2][0], imu[2][1]) if imu is not None else (0.0, 0.0)
    vx, vy, wz = col("v_base_x"), col("v_base_y"), col("v_base_yaw")

    def deriv(y: FloatArray) -> FloatArray:
        return np.gradient(y, t_rel.astype(np.float64) / 1e9) if len(y) > 1 else np.zeros_like(y)

    dwz = deriv(wz)
    # Base-frame acceleration of the base origin: dv_b/dt + w x v_b (planar), then the lever arm
    # to the IMU: alpha x r + w x (w x r).
    ax = deriv(vx) - wz * vy - dwz * ry - wz * wz * rx
    ay = deriv(vy) + wz * vx + dwz * rx - wz * wz * ry
    ts = sample_times_ns(last, RATES_HZ["/imu/data"])
    imu_abs = ts + t0
    yaw_i = at("q_base_yaw", ts)
    gyro = _sample(t_rel, wz, ts) + rng.normal(0, noise.imu_gyro_radps, len(ts))
    acc = np.stack([_sample(t_rel, ax, ts), _sample(t_rel, ay, ts), np.full(len(ts), GRAVITY_MPS2)], axis=1)
    acc += rng.normal(0, noise.imu_accel_mps2, acc.shape)
    gyro_xy = rng.normal(0, noise.imu_gyro_radps, (len(ts), 2))
    yaw_i = yaw_i + rng.normal(0, noise.imu_yaw_rad, len(ts))
    ocov = np.diag([noise.imu_yaw_rad**2] * 3).ravel()
    gcov = np.diag([noise.imu_gyro_radps**2] * 3).ravel()
    acov = np.diag([noise.imu_accel_mps2**2] * 3).ravel()

    def b_imu(f: _Factory, i: int) -> Any:
        return f.types["sensor_msgs/msg/Imu"](
            header=f.header(int(imu_abs[i]), imu_frame, "/imu/data"),
            orientation=f.quat_yaw(float(yaw_i[i])),
            orientation_covariance=ocov.copy(),
            angular_velocity=f.vec(gyro_xy[i, 0], gyro_xy[i, 1], gyro[i]),
            angular_velocity_covariance=gcov.copy(),
            linear_acceleration=f.vec(*acc[i]),
            linear_acceleration_covariance=acov.copy(),
        )

    topics.append(TopicPlan("/imu/data", "sensor_msgs/msg/Imu", imu_abs, b_imu))

    # ---- /impedance_controller/equilibrium_pose (100 Hz), noise-free: the impedance's equilibrium
    # x_d in the world (odom) frame, what the controller was asked to do (the counterfactual's goal).
    if all(c in frame.columns for c in ("ee_goal_x", "ee_goal_y", "ee_goal_z")):
        ts = sample_times_ns(last, RATES_HZ["/impedance_controller/equilibrium_pose"])
        goal = np.stack([at(c, ts) for c in ("ee_goal_x", "ee_goal_y", "ee_goal_z")], axis=1)
        goal_abs = ts + t0

        def b_goal(f: _Factory, i: int) -> Any:
            return f.types["geometry_msgs/msg/PoseStamped"](
                header=f.header(int(goal_abs[i]), "odom", "/impedance_controller/equilibrium_pose"),
                pose=f.Pose(position=f.Point(x=float(goal[i, 0]), y=float(goal[i, 1]), z=float(goal[i, 2])),
                            orientation=f.quat_yaw(0.0)),
            )

        topics.append(TopicPlan("/impedance_controller/equilibrium_pose", "geometry_msgs/msg/PoseStamped", goal_abs, b_goal))

    # ---- /cmd_vel (50 Hz), noise-free.
    ts = sample_times_ns(last, RATES_HZ["/cmd_vel"])
    cmd = np.stack([at(c, ts) for c in ("cmd_vx_mps", "cmd_vy_mps", "cmd_wz_radps")], axis=1)

    def b_cmd(f: _Factory, i: int) -> Any:
        return f.Twist(linear=f.vec(cmd[i, 0], cmd[i, 1], 0.0), angular=f.vec(0.0, 0.0, cmd[i, 2]))

    topics.append(TopicPlan("/cmd_vel", "geometry_msgs/msg/Twist", ts + t0, b_cmd))

    # ---- /tf (50 Hz): odom -> base_link, the filtered odometry's pose.
    filt = odoms["/odometry/filtered"]

    def b_tf(f: _Factory, i: int) -> Any:
        T = f.types
        tr = T["geometry_msgs/msg/TransformStamped"](
            header=f.header(int(odom_abs[i]), "odom", "/tf.odom"),
            child_frame_id="base_link",
            transform=f.Transform(translation=f.vec(filt[i, 0], filt[i, 1], 0.0), rotation=f.quat_yaw(float(filt[i, 2]))),
        )
        return T["tf2_msgs/msg/TFMessage"](transforms=[tr])

    topics.append(TopicPlan("/tf", "tf2_msgs/msg/TFMessage", odom_abs, b_tf))

    # ---- latched: /tf_static, /robot_description, /run_info.
    first = np.array([t0], dtype=np.int64)

    def b_static(f: _Factory, i: int) -> Any:
        T = f.types
        trs = [
            T["geometry_msgs/msg/TransformStamped"](
                header=f.header(t0, parent, "/tf_static.each"),
                child_frame_id=child,
                transform=f.Transform(translation=f.vec(*xyz), rotation=f.Quaternion(x=qq[0], y=qq[1], z=qq[2], w=qq[3])),
            )
            for parent, child, xyz, qq in statics
        ]
        return T["tf2_msgs/msg/TFMessage"](transforms=trs)

    topics.append(TopicPlan("/tf_static", "tf2_msgs/msg/TFMessage", first, b_static, latched=True))

    def b_urdf(f: _Factory, i: int) -> Any:
        return f.types["std_msgs/msg/String"](data=urdf_text)

    topics.append(TopicPlan("/robot_description", "std_msgs/msg/String", first, b_urdf, latched=True))

    from dsec_replay import __version__

    # ---- /dsec_controller/state arrays (written below): which fields the frame lacks.
    pairs = list(result.pairs)
    zero_filled = _missing_controller_fields(frame, pairs)

    info: dict[str, Any] = dict(run_info)
    info.setdefault("tool_version", __version__)
    info.setdefault("recorder", {"noise_seed": int(seed), "start_ns": t0, "duration_s": last / 1e9})
    if zero_filled and isinstance(info["recorder"], dict):
        # placeholder zeros are always declared, also in a caller's own recorder entry
        info["recorder"] = {**info["recorder"], "zero_filled": zero_filled}
    for key, val in body_info(bodies).items():
        info.setdefault(key, val)
    info_text = json.dumps(info, sort_keys=True, default=_json_default)

    def b_info(f: _Factory, i: int) -> Any:
        return f.types["std_msgs/msg/String"](data=info_text)

    topics.append(TopicPlan("/run_info", "std_msgs/msg/String", first, b_info, latched=True))

    # ---- /human/<part>, /objects/<name> (30 Hz PoseStamped in odom).
    ts = sample_times_ns(last, RATES_HZ["human"])
    dropped: dict[str, NDArray[np.bool_]] = {}
    for name, region, _radius in bodies:
        pos = np.stack([at(f"{name}_{a}", ts) for a in "xyz"], axis=1)
        pos += rng.normal(0, noise.tracking_m, pos.shape)  # drawn for every sample: dropouts never shift the noise
        if region:
            topic = f"/human/{name}"
            mask = human_dropouts(len(ts), RATES_HZ["human"], seed, name)
            dropped[name] = mask
        else:
            topic = f"/objects/{name}"
            mask = np.zeros(len(ts), dtype=bool)
        keep = np.flatnonzero(~mask)
        kept_abs = ts[keep] + t0
        kept_pos = pos[keep]

        def b_pose(f: _Factory, i: int, p: FloatArray = kept_pos, tt: IntArray = kept_abs, tp: str = topic) -> Any:
            return f.types["geometry_msgs/msg/PoseStamped"](
                header=f.header(int(tt[i]), "odom", tp),
                pose=f.Pose(position=f.Point(x=float(p[i, 0]), y=float(p[i, 1]), z=float(p[i, 2])), orientation=f.quat_yaw(0.0)),
            )

        topics.append(TopicPlan(topic, "geometry_msgs/msg/PoseStamped", kept_abs, b_pose))

    # ---- /dsec_controller/state (100 Hz), exact controller values (no noise).
    ts = sample_times_ns(last, RATES_HZ["/dsec_controller/state"])
    cs_abs = ts + t0
    arrays = {
        fld: (np.stack([at(f"{pre}~{p}", ts) for p in pairs], axis=1) if pairs else np.zeros((len(ts), 0)))
        for fld, pre in CONTROLLER_ARRAYS.items()
        if fld not in zero_filled
    }
    arrays.update({fld: np.zeros((len(ts), len(pairs))) for fld in zero_filled})
    scalars = {fld: at(c, ts) for fld, c in (("kinetic_energy_j", "kinetic_energy_j"), ("bec_damping", "d_bec"), ("bec_bound_j", "bec_bound_j"))}
    controller = str(run_info.get("controller", ""))

    def b_cs(f: _Factory, i: int) -> Any:
        kw: dict[str, Any] = {k: a[i].copy() for k, a in arrays.items()}
        kw.update({k: float(s[i]) for k, s in scalars.items()})
        return f.types[CONTROLLER_STATE_TYPE](
            header=f.header(int(cs_abs[i]), "base_link", "/dsec_controller/state"), controller=controller, pairs=list(pairs), **kw
        )

    topics.append(TopicPlan("/dsec_controller/state", CONTROLLER_STATE_TYPE, cs_abs, b_cs))

    # ---- optional camera (15 Hz, ~60 kB random bytes; its own generator: the noise is unchanged).
    if camera:
        ts = sample_times_ns(last, RATES_HZ["/camera/image/compressed"])
        cam_abs = ts + t0
        cam_rng = np.random.default_rng([int(seed), 15])
        sizes = cam_rng.integers(55_000, 65_000, len(ts))
        images = [
            np.frombuffer(b"\xff\xd8\xff\xe0" + cam_rng.bytes(int(s) - 6) + b"\xff\xd9", dtype=np.uint8) for s in sizes
        ]

        def b_cam(f: _Factory, i: int) -> Any:
            return f.types["sensor_msgs/msg/CompressedImage"](
                header=f.header(int(cam_abs[i]), "camera_optical_frame", "/camera/image/compressed"), format="jpeg", data=images[i]
            )

        topics.append(TopicPlan("/camera/image/compressed", "sensor_msgs/msg/CompressedImage", cam_abs, b_cam))

    return RunPlan(topics, info, dropped)

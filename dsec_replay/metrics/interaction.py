"""Interaction metrics of a guidance task: the "controllable force" of the paper's Table III.

The paper (Table III: BEC 8.3 ± 1.5 N, DSEC-Aware 15.1 ± 1.1 N in the guidance task) never
defines "controllable force", and no source in the research notes does (§3.3). This module
fixes one definition, documented with its reasoning in ``docs/metrics.md``:

    **controllable force** (N) = the median, over the *guiding* samples, of the operator's
    force component along the end-effector's direction of motion, ``F_h · v / |v|``.

A guiding sample is one outside every contact window (``contact_mask`` widened by
``margin_s`` on both sides: a collision force is not a guidance input), at which the
end-effector moves faster than ``min_speed_mps`` (below it the direction of motion is
undefined: ``v / |v|`` is singular as ``v -> 0``), and at which the force is finite.

``F_h`` is the force the operator exerts **on** the robot, world frame (N). A handle F/T
sensor that reports the force the robot exerts on the environment must be negated first
(``sign=-1``). ``F_h · v/|v| = P_h / |v|`` is the part of the operator's force that does work
on the motion (the operator's power ``P_h = F_h · v`` divided by the speed); the lateral part
does no work and only loads the operator. The median makes it robust to short transients.
Positive values mean the operator's force drives the motion; negative values that the robot
moves against the operator (for instance while it is being braked).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from dsec_replay.errors import InputError

#: Below this end-effector speed (m/s) the direction of motion is undefined.
DEFAULT_MIN_SPEED_MPS = 0.02
#: Fewer guiding samples than this give no metric.
MIN_GUIDING_SAMPLES = 3


@dataclass(frozen=True)
class GuidanceForce:
    """Statistics of the operator's force over the guiding samples (N, s)."""

    controllable_force_n: float
    """Median of ``F_h · v/|v|`` (N)."""
    mean_along_motion_n: float
    """Mean of ``F_h · v/|v|`` (N)."""
    median_magnitude_n: float
    """Median of ``|F_h|`` (N)."""
    efficiency: float
    """Median of ``F_h · v/|v| / |F_h|`` (-), in [-1, 1]; 1 = all of the force along the motion."""
    guiding_time_s: float
    """Total duration of the guiding samples (s)."""
    samples: int
    """Number of guiding samples."""


def _as_force(wrench_world_n: npt.ArrayLike) -> np.ndarray:
    w = np.asarray(wrench_world_n, dtype=float)
    if w.ndim != 2 or w.shape[1] not in (3, 6):
        msg = f"wrench must have shape (N, 3) or (N, 6) (force first, N), got {w.shape}"
        raise InputError(msg)
    return w[:, :3]


def _guiding_mask(
    force_n: np.ndarray,
    velocity_mps: np.ndarray,
    contact_mask: np.ndarray,
    times_ns: np.ndarray | None,
    min_speed_mps: float,
    margin_s: float,
) -> np.ndarray:
    n = force_n.shape[0]
    if velocity_mps.shape != (n, 3) or contact_mask.shape != (n,):
        msg = (
            f"wrench ({n} samples), velocity {velocity_mps.shape} and contact mask "
            f"{contact_mask.shape} must have the same length (velocity (N, 3))"
        )
        raise InputError(msg)
    excluded = contact_mask.astype(bool).copy()
    if margin_s > 0.0 and excluded.any():
        if times_ns is None or times_ns.shape != (n,):
            msg = "a contact margin needs the time stamps (ns) of every sample"
            raise InputError(msg)
        t_s = (times_ns - times_ns[0]).astype(float) * 1e-9
        hit_s = t_s[excluded]
        # distance (s) from every sample to the nearest contact sample
        pos = np.searchsorted(hit_s, t_s)
        left = np.abs(t_s - hit_s[np.clip(pos - 1, 0, hit_s.size - 1)])
        right = np.abs(hit_s[np.clip(pos, 0, hit_s.size - 1)] - t_s)
        excluded |= np.minimum(left, right) <= margin_s
    speed = np.linalg.norm(velocity_mps, axis=1)
    finite = np.isfinite(force_n).all(axis=1) & np.isfinite(velocity_mps).all(axis=1)
    with np.errstate(invalid="ignore"):
        moving = speed > min_speed_mps
    return finite & moving & ~excluded


def guidance_force(
    wrench_world_n: npt.ArrayLike,
    contact_mask: npt.ArrayLike,
    ee_velocity_mps: npt.ArrayLike,
    *,
    times_ns: npt.ArrayLike | None = None,
    min_speed_mps: float = DEFAULT_MIN_SPEED_MPS,
    margin_s: float = 0.0,
    sign: float = 1.0,
) -> GuidanceForce | None:
    """Operator-force statistics over the guiding samples; ``None`` when there are too few.

    ``wrench_world_n``: (N, 3) force or (N, 6) wrench (force first), world frame, N (N·m),
    exerted by the operator on the robot (``sign=-1`` flips a sensor with the other
    convention). ``contact_mask``: (N,) True during a collision / unintended contact.
    ``ee_velocity_mps``: (N, 3) end-effector velocity, world frame, m/s. ``times_ns``: (N,)
    time stamps (ns), needed for ``margin_s`` (s) and the guiding time (else 0).
    ``min_speed_mps`` (m/s): slower samples have no direction of motion and are skipped.
    """
    if not math.isfinite(min_speed_mps) or min_speed_mps <= 0.0:
        msg = f"min_speed_mps must be a positive speed (m/s), got {min_speed_mps!r}"
        raise InputError(msg)
    if sign not in (1.0, -1.0):
        msg = f"sign must be +1 or -1, got {sign!r}"
        raise InputError(msg)
    force = sign * _as_force(wrench_world_n)
    velocity = np.asarray(ee_velocity_mps, dtype=float)
    mask = np.asarray(contact_mask).astype(bool)
    t_ns = None if times_ns is None else np.asarray(times_ns, dtype=np.int64).ravel()
    guiding = _guiding_mask(force, velocity, mask, t_ns, min_speed_mps, margin_s)
    count = int(guiding.sum())
    if count < MIN_GUIDING_SAMPLES:
        return None
    f = force[guiding]
    v = velocity[guiding]
    direction = v / np.linalg.norm(v, axis=1)[:, None]  # |v| > min_speed_mps > 0
    along = np.einsum("ij,ij->i", f, direction)
    magnitude = np.linalg.norm(f, axis=1)
    nonzero = magnitude > 0.0
    efficiency = float(np.median(along[nonzero] / magnitude[nonzero])) if nonzero.any() else 0.0
    guiding_time_s = 0.0
    if t_ns is not None and t_ns.size == force.shape[0] and t_ns.size > 1:
        dt_s = np.diff(t_ns).astype(float) * 1e-9
        dt_s = np.r_[dt_s, np.median(dt_s)]  # the last sample lasts one median period
        guiding_time_s = float(dt_s[guiding].sum())
    return GuidanceForce(
        controllable_force_n=float(np.median(along)),
        mean_along_motion_n=float(np.mean(along)),
        median_magnitude_n=float(np.median(magnitude)),
        efficiency=efficiency,
        guiding_time_s=guiding_time_s,
        samples=count,
    )


def controllable_force_n(
    wrench_world_n: npt.ArrayLike,
    contact_mask: npt.ArrayLike,
    ee_velocity_mps: npt.ArrayLike,
    *,
    times_ns: npt.ArrayLike | None = None,
    min_speed_mps: float = DEFAULT_MIN_SPEED_MPS,
    margin_s: float = 0.0,
    sign: float = 1.0,
) -> float | None:
    """Controllable force (N): median of ``F_h · v/|v|`` over the guiding samples.

    Arguments as :func:`guidance_force`. ``None`` when fewer than
    :data:`MIN_GUIDING_SAMPLES` samples guide (no wrench, no motion, or all in contact).
    """
    stats = guidance_force(
        wrench_world_n,
        contact_mask,
        ee_velocity_mps,
        times_ns=times_ns,
        min_speed_mps=min_speed_mps,
        margin_s=margin_s,
        sign=sign,
    )
    return None if stats is None else stats.controllable_force_n

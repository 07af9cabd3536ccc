"""A built-in approach run on the default model, for the quick start and as a smoke test.

The Ridgeback drives straight towards a standing person (smooth start and stop, peak speed
0.5 m/s, 1.6 m in 6 s) while the arm unfolds towards the person's hand. Body parts: the right
hand (held in front of the robot), the chest and the right foot (ISO region lower leg, the
closest region ISO/TS 15066 has for a foot). Nothing is recorded or read: this is pure
physics on a known trajectory, so every number in the demo table can be recomputed by hand.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from dsec_replay.critical_points import HumanTrack
from dsec_replay.model.primitives import BodyPart
from dsec_replay.model.robot import RobotModel

FloatArray = NDArray[np.float64]

#: Arm posture at the start and at the end of the run (rad), UR5e joint order.
ARM_START_RAD = np.array([0.0, -2.2, 2.3, -1.6, -1.57, 0.0])
ARM_END_RAD = np.array([0.0, -1.3, 1.5, -1.8, -1.57, 0.0])


@dataclass(frozen=True)
class DemoRun:
    """Samples of the demo run: times (ns), coordinates, velocities and body parts."""

    time_ns: NDArray[np.int64]
    coords: FloatArray
    velocities: FloatArray
    humans: dict[str, HumanTrack]


def _smoothstep(s: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Quintic 0->1 profile and its derivative in s (zero speed and acceleration at both ends)."""
    s = np.clip(s, 0.0, 1.0)
    return 10 * s**3 - 15 * s**4 + 6 * s**5, 30 * s**2 - 60 * s**3 + 30 * s**4


def demo_run(model: RobotModel, *, duration_s: float = 6.0, rate_hz: float = 100.0) -> DemoRun:
    """Build the approach run for ``model`` (the default model's coordinate names are expected)."""
    n = round(float(duration_s * rate_hz)) + 1
    t = np.arange(n) / rate_hz
    s, ds = _smoothstep(t / duration_s)
    names = model.coordinate_names
    coords = np.zeros((n, model.nv))
    vel = np.zeros((n, model.nv))
    travel_m = 1.6  # quintic peak speed: 15/8 * 1.6 m / 6 s = 0.5 m/s
    if "base_x" in names:
        i = names.index("base_x")
        coords[:, i] = -travel_m + travel_m * s
        vel[:, i] = travel_m * ds / duration_s
    arm = [nm for nm in names if nm.startswith("arm_")]
    for k, nm in enumerate(arm[: len(ARM_START_RAD)]):
        i = names.index(nm)
        coords[:, i] = ARM_START_RAD[k] + (ARM_END_RAD[k] - ARM_START_RAD[k]) * s
        vel[:, i] = (ARM_END_RAD[k] - ARM_START_RAD[k]) * ds / duration_s
    ones = np.ones((n, 1))
    humans = {
        "right_hand": HumanTrack(BodyPart("right_hand", "hand", 0.04), ones * np.array([[1.25, -0.1, 1.05]])),
        "chest": HumanTrack(BodyPart("chest", "chest", 0.15), ones * np.array([[1.55, 0.0, 1.3]])),
        "right_foot": HumanTrack(BodyPart("right_foot", "lower_leg", 0.05), ones * np.array([[0.75, -0.15, 0.05]])),
    }
    time_ns = np.round(t * 1e9).astype(np.int64)
    return DemoRun(time_ns=time_ns, coords=coords, velocities=vel, humans=humans)

"""The run's task (guidance or collision) and its completion time (docs/metrics.md, "Task").

* **task kind**: the run info's ``task`` when it names one, else the run info's scenario
  (``guidance`` and ``wall_slide`` are guidance tasks, the four collision scenarios collision
  tasks), else the config's ``[task] kind``, else ``unknown``;
* **target**: a ball (centre ``target_xyz_m``, world frame, radius ``target_radius_m``) that a
  robot link (``target_link``, the end effector by default) must reach: from the config's
  ``[task]`` table, or derived from a recorded completion (the recorded link's position at the
  run info's ``summary.completed_s``), so that the counterfactual replays of the run are
  given the task the recorded run accomplished;
* **completion time** (s from the start of the run) on a trajectory: the first sample from
  which the link stays inside the ball until the end of the run and at which it is slower than
  :data:`DONE_SPEED_MPS` (the guidance scenario's own criterion: arrived, not passing
  through); a link that passes through the ball and leaves it has not completed. A simulated
  replay is done at the first sample inside the ball and slower than that, and stops 0.2 s
  later.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from dsec_replay.errors import InputError

#: Scenarios of the bundled recordings by task kind.
GUIDANCE_SCENARIOS = ("guidance", "wall_slide")
COLLISION_SCENARIOS = ("ee_hand", "elbow_body", "platform_foot", "unexpected_obstacle")
TASK_KINDS = ("guidance", "collision")
#: Default radius (m) of a target ball (the guidance scenario's done tolerance).
DEFAULT_TARGET_RADIUS_M = 0.05
#: A simulated replay is done when the link is inside the ball and slower than this (m/s).
DONE_SPEED_MPS = 0.05


@dataclass(frozen=True)
class Target:
    """A ball a robot link must reach: centre (m, world), radius (m), link, and its origin."""

    xyz_m: tuple[float, float, float]
    radius_m: float
    link: str | None
    source: str

    def as_dict(self) -> dict[str, Any]:
        return {"target_xyz_m": list(self.xyz_m), "target_radius_m": self.radius_m,
                "target_link": self.link, "target_source": self.source}  # fmt: skip


def _finite_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def recorded_completion_s(run_info: Any) -> float | None:
    """The run info's ``summary.completed_s`` (s) when it carries a finite one."""
    if isinstance(run_info, Mapping):
        summary = run_info.get("summary")
        if isinstance(summary, Mapping) and _finite_number(summary.get("completed_s")):
            return float(summary["completed_s"])
    return None


def task_kind(run_info: Any, config_kind: str | None = None) -> tuple[str, str]:
    """(kind, source): ``guidance``, ``collision`` or ``unknown``, and where it came from."""
    info = run_info if isinstance(run_info, Mapping) else {}
    task = info.get("task")
    if isinstance(task, Mapping):
        task = task.get("kind")
    if isinstance(task, str) and task in TASK_KINDS:
        return task, "run_info.task"
    scenario = info.get("scenario")
    if scenario in GUIDANCE_SCENARIOS:
        return "guidance", f"run_info.scenario ({scenario})"
    if scenario in COLLISION_SCENARIOS:
        return "collision", f"run_info.scenario ({scenario})"
    if config_kind in TASK_KINDS:
        return str(config_kind), "config [task] kind"
    return "unknown", "none (no run info task or scenario, no [task] kind in the config)"


def completion_time_s(
    times_s: npt.ArrayLike,
    link_xyz_m: npt.ArrayLike,
    center_m: Sequence[float],
    radius_m: float,
    speed_mps: npt.ArrayLike | None = None,
) -> tuple[float | None, str | None]:
    """(time, reason): the first time (s) from which the link stays inside the ball until the end
    of the run and, where ``speed_mps`` is given, moves slower than :data:`DONE_SPEED_MPS`; the
    time is None when it never does, with the reason. ``times_s`` (N,), ``link_xyz_m`` (N, 3)
    world, m; ``speed_mps`` (N,) the link's speed (m/s)."""
    t = np.asarray(times_s, dtype=float).ravel()
    p = np.asarray(link_xyz_m, dtype=float)
    if p.ndim != 2 or p.shape != (t.size, 3):
        msg = f"link positions must be (N, 3) for N = {t.size} times, got {p.shape}"
        raise InputError(msg)
    if not (math.isfinite(radius_m) and radius_m > 0.0):
        msg = f"the target radius must be a finite number > 0 m, got {radius_m!r}"
        raise InputError(msg)
    if t.size == 0:
        return None, "no samples"
    dist = np.linalg.norm(p - np.asarray(center_m, dtype=float), axis=1)
    inside = dist <= radius_m  # NaN positions count as outside
    if not inside[-1]:
        return None, (f"the link ends the run {float(dist[-1]):.3f} m from the target centre "
                      f"(radius {radius_m:.3f} m): the target is not reached")  # fmt: skip
    outside = np.flatnonzero(~inside)
    first = int(outside[-1]) + 1 if outside.size else 0
    if speed_mps is not None:
        v = np.asarray(speed_mps, dtype=float).ravel()
        if v.size != t.size:
            msg = f"link speeds must be (N,) for N = {t.size} times, got {v.shape}"
            raise InputError(msg)
        slow = np.flatnonzero(v[first:] < DONE_SPEED_MPS)
        if not slow.size:
            return None, f"the link is inside the target but never slower than {DONE_SPEED_MPS} m/s"
        first += int(slow[0])
    return float(t[first]), None


def derived_target(
    times_s: npt.ArrayLike, link_xyz_m: npt.ArrayLike, completed_s: float, link: str,
    radius_m: float = DEFAULT_TARGET_RADIUS_M,
) -> Target:  # fmt: skip
    """The target a recorded completion implies: the link's position at ``completed_s``."""
    t = np.asarray(times_s, dtype=float).ravel()
    p = np.asarray(link_xyz_m, dtype=float)
    xyz = [float(np.interp(completed_s, t, p[:, k])) for k in range(3)]
    return Target((xyz[0], xyz[1], xyz[2]), radius_m, link,
                  "derived: the recorded link's position at run_info.summary.completed_s")  # fmt: skip


def smoothed_speed(vel: np.ndarray, t_s: np.ndarray, window_s: float = 0.1) -> np.ndarray:
    """|v| (m/s) averaged over a centred ``window_s`` window (sensor noise on a recorded speed)."""
    speed = np.linalg.norm(vel, axis=1)
    if len(t_s) < 3:
        return speed
    n = max(1, round(window_s / max(float(np.median(np.diff(t_s))), 1e-9)))
    if n <= 1:
        return speed
    pad = n // 2
    padded = np.pad(np.nan_to_num(speed, nan=np.inf), (pad, n - 1 - pad), mode="edge")
    return np.convolve(padded, np.ones(n) / n, mode="valid")


def replay_completion(
    kind: str, target: Target | None, completed_s: float | None, until_s: float
) -> dict[str, Any]:
    """A replay's ``completion_time_s`` / ``_source`` / ``_note``: the simulator's ``completed_s``
    (s) on the task's target; ``until_s`` where the replay ended."""
    if kind == "collision":
        return {"completion_time_s": None, "completion_time_source": None,
                "completion_time_note": "not applicable: a collision task has no completion"}  # fmt: skip
    if target is None:
        return {"completion_time_s": None, "completion_time_source": None,
                "completion_time_note": "no target to replay: no recorded completion and no [task] target_xyz_m"}  # fmt: skip
    if completed_s is None:
        return {"completion_time_s": None, "completion_time_source": None,
                "completion_time_note": f"the replay did not reach the target by its end ({until_s:.2f} s)"}  # fmt: skip
    return {"completion_time_s": completed_s, "completion_time_source": f"simulated: target ball ({target.source})",
            "completion_time_note": None}  # fmt: skip

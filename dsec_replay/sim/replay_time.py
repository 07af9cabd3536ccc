"""How a replay reads a recording in time (:mod:`dsec_replay.sim.counterfactual`).

* :class:`TrackPath`: a body part's recorded track as a scripted path, at one instant (the
  reference engine, scenarios' callers) or on the whole control grid at once (the compiled
  simulator's :func:`~dsec_replay.sim.compiled.path_grid`);
* :class:`ProgressClock`: the operator's clock of a synchronized guidance replay.
"""

from __future__ import annotations

import bisect
import copy
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


class TrackPath:
    """A body part's scripted path from its (smoothed, held) recorded track: position linearly
    interpolated between the recording's samples ``t_s`` (s), velocity the sample's (held before
    the first; ends held, at rest). :meth:`sample` is the same on a whole time grid at once (the
    compiled simulator reads it so, instead of one call per control step)."""

    def __init__(self, t_s: FloatArray, track_m: FloatArray, vel_mps: FloatArray, t_list: list[float] | None = None) -> None:
        self.t_s, self.track_m, self.vel_mps = t_s, track_m, vel_mps
        # the per-step lookups with bisect on floats (numpy's scalar calls cost microseconds)
        self._t = t_s.tolist() if t_list is None else t_list

    def __call__(self, tt: float) -> tuple[FloatArray, FloatArray]:
        t, tr, vl = self.t_s, self.track_m, self.vel_mps
        i = bisect.bisect_left(self._t, tt)  # np.searchsorted(t, tt)
        if i <= 0:
            return tr[0].copy(), vl[0].copy()
        if i >= len(t):
            return tr[-1].copy(), np.zeros(3)
        w = (tt - t[i - 1]) / (t[i] - t[i - 1])
        return tr[i - 1] + w * (tr[i] - tr[i - 1]), vl[i - 1].copy()

    def sample(self, times_s: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Positions and velocities (len(times_s), 3) at every time: :meth:`__call__`'s numbers,
        the same operations elementwise."""
        t, tr, vl = self.t_s, self.track_m, self.vel_mps
        i = np.searchsorted(t, times_s, side="left")
        pos = np.empty((len(times_s), 3))
        vel = np.empty((len(times_s), 3))
        before, after = i <= 0, i >= len(t)
        pos[before], vel[before] = tr[0], vl[0]
        pos[after], vel[after] = tr[-1], 0.0
        mid = ~(before | after)
        j = i[mid]
        w = (times_s[mid] - t[j - 1]) / (t[j] - t[j - 1])
        pos[mid] = tr[j - 1] + w[:, None] * (tr[j] - tr[j - 1])
        vel[mid] = vl[j - 1]
        return pos, vel


class ProgressClock:
    """The operator's clock of a synchronized guidance replay: which recorded instant's push the
    operator applies now.

    The operator of a guidance task closes the loop: a controller that lets the tool move
    faster gets the next part of the push sooner, one that resists it gets it later, and the
    run ends where the recorded run ended, not wherever an open-loop push would carry the tool.
    Progress is the recorded tool's travel along its overall direction (start to end, running
    maximum); ``tau`` advances at ``1 + GAIN (tau* - tau)`` (clipped to [0, MAX_RATE]), where
    ``tau*`` is the recorded instant at which the recorded tool first was LEAD_M ahead of the
    replayed tool's progress. On a self-replay the replayed tool follows the recorded one and
    ``tau`` is the clock (ahead by LEAD_M / speed, 10 ms at 0.5 m/s)."""

    GAIN_PER_S = 5.0
    MAX_RATE = 3.0
    LEAD_M = 0.005

    def __init__(self, t_s: FloatArray, tool_m: FloatArray) -> None:
        self.t_s = np.asarray(t_s, dtype=float)
        tool = np.asarray(tool_m, dtype=float)
        self.origin = tool[0].copy()
        span = tool[-1] - tool[0]
        norm = float(np.linalg.norm(span))
        self.axis = span / norm if norm > 1e-9 else np.array([1.0, 0.0, 0.0])
        self.progress_m = np.maximum.accumulate((tool - self.origin) @ self.axis)
        self.tau_s = 0.0
        self._last_t = 0.0
        # per-step lookups on Python floats (bisect): numpy's scalar calls cost microseconds each
        self._progress = self.progress_m.tolist()
        self._t = self.t_s.tolist()
        self._origin = self.origin.tolist()
        self._axis = self.axis.tolist()

    def fresh(self) -> ProgressClock:
        """The clock at its start, sharing this one's recorded tables (one per replay)."""
        clock = copy.copy(self)
        clock.tau_s, clock._last_t = 0.0, 0.0
        return clock

    def target_s(self, tool_m: Sequence[float] | FloatArray) -> float:
        """The recorded instant the recorded tool first was LEAD_M ahead of ``tool_m``."""
        o, a = self._origin, self._axis
        s = (tool_m[0] - o[0]) * a[0] + (tool_m[1] - o[1]) * a[1] + (tool_m[2] - o[2]) * a[2] + self.LEAD_M
        i = bisect.bisect_left(self._progress, float(s))  # np.searchsorted(progress, s, side="left")
        return self._t[min(i, len(self._t) - 1)]

    def update(self, t: float, tool_m: Sequence[float] | FloatArray) -> float:
        """Advance the clock to replay time ``t`` (s) with the replayed tool at ``tool_m``."""
        dt = t - self._last_t
        if dt > 0.0:
            rate = min(max(1.0 + self.GAIN_PER_S * (self.target_s(tool_m) - self.tau_s), 0.0), self.MAX_RATE)
            self.tau_s = min(self.tau_s + rate * dt, self._t[-1])
            self._last_t = t
        return self.tau_s

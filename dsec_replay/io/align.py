"""Resampling of streams onto one time grid: linear, zero-order hold, quaternion slerp.

Rules (documented in docs/ingestion.md, "Time bases and alignment"):

* continuous signals (positions, velocities, efforts, wrench, human points): linear
  interpolation between the two samples around a grid time;
* commands (``base_cmd``): zero-order hold, the last command sent;
* orientations (base yaw, IMU, TF rotations): spherical linear interpolation (slerp) of unit
  quaternions along the shorter arc; a yaw is computed from the slerped quaternion, never
  interpolated linearly (which fails across +-pi);
* no interpolation across a gap: when the two samples around a grid time are further apart
  than ``max_gap_ns`` (default ``gap_factor`` x the stream's median period), the grid row
  gets NaN for that stream and its ``gap_<stream>`` flag is True. Grid times before the
  first sample, or after the last one (for a hold: more than ``max_gap_ns`` after it), are
  flagged the same way. A grid time equal to a sample time takes the sample itself.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from dsec_replay.errors import UsageError

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]

METHODS = ("linear", "hold")


@dataclass(frozen=True)
class Gap:
    """A span without usable samples of one stream (ns, in the run table's time base).

    Attributes:
        stream: stream name.
        start_ns: time of the last sample before the gap (or the grid start).
        end_ns: time of the first sample after the gap (or the grid end).
        kind: ``"gap"`` (between two samples), ``"before_first"`` or ``"after_last"``.
    """

    stream: str
    start_ns: int
    end_ns: int
    kind: str = "gap"

    def as_dict(self) -> dict[str, object]:
        """Plain data."""
        return {
            "stream": self.stream,
            "start_ns": self.start_ns,
            "end_ns": self.end_ns,
            "duration_s": (self.end_ns - self.start_ns) / 1e9,
            "kind": self.kind,
        }


def median_period_ns(times_ns: IntArray) -> float | None:
    """Median spacing of sorted sample times (ns); None with fewer than two samples."""
    t = np.asarray(times_ns, dtype=np.int64)
    if t.size < 2:
        return None
    return float(np.median(np.diff(t).astype(np.float64)))


def max_gap_for(times_ns: IntArray, gap_factor: float) -> float:
    """``gap_factor`` x median period (ns); infinite for a stream of fewer than 2 samples."""
    if not gap_factor > 0:
        msg = f"gap factor must be positive, got {gap_factor}"
        raise UsageError(msg)
    period = median_period_ns(times_ns)
    if period is None or period <= 0:
        return float("inf")
    return gap_factor * period


def find_gaps(times_ns: IntArray, max_gap_ns: float) -> list[tuple[int, int]]:
    """(start, end) pairs of consecutive samples further apart than ``max_gap_ns`` (ns)."""
    t = np.asarray(times_ns, dtype=np.int64)
    if t.size < 2:
        return []
    d = np.diff(t)
    idx = np.flatnonzero(d > max_gap_ns)
    return [(int(t[i]), int(t[i + 1])) for i in idx]


@dataclass(frozen=True)
class Bracket:
    """For each grid time g: the samples i0 <= g <= i1 around it and where g lies.

    Attributes:
        i0: index of the last sample at or before g (clipped to 0).
        i1: index of the next sample (clipped to the last).
        frac: (g - t[i0]) / (t[i1] - t[i0]), 0 for an exact hit.
        exact: g equals a sample time.
        before: g is before the first sample.
        after: g is after the last sample.
        wide: the two samples around g are further apart than the gap threshold.
        since_last_ns: g - t[i0] (ns).
    """

    i0: NDArray[np.intp]
    i1: NDArray[np.intp]
    frac: FloatArray
    exact: BoolArray
    before: BoolArray
    after: BoolArray
    wide: BoolArray
    since_last_ns: IntArray


def bracket(times_ns: IntArray, grid_ns: IntArray, max_gap_ns: float) -> Bracket:
    """Locate every grid time among sorted, unique sample times (ns)."""
    t = np.asarray(times_ns, dtype=np.int64)
    g = np.asarray(grid_ns, dtype=np.int64)
    n = t.size
    if n == 0:
        z = np.zeros(g.size, dtype=np.intp)
        f = np.zeros(g.size, dtype=bool)
        return Bracket(z, z, np.zeros(g.size), f, ~f, f, f, np.zeros(g.size, dtype=np.int64))
    i = np.searchsorted(t, g, side="right") - 1
    before = i < 0
    i0 = np.clip(i, 0, n - 1)
    i1 = np.clip(i + 1, 0, n - 1)
    since = g - t[i0]
    exact = (since == 0) & ~before
    after = (i >= n - 1) & ~exact & ~before
    span = t[i1] - t[i0]
    frac = np.zeros(g.size)
    ok = span > 0
    frac[ok] = since[ok].astype(np.float64) / span[ok].astype(np.float64)
    frac[exact | before | after] = 0.0
    wide = (span.astype(np.float64) > max_gap_ns) & ~exact & ~before & ~after
    return Bracket(i0, i1, frac, exact, before, after, wide, since)


def interp_linear(
    times_ns: IntArray, values: FloatArray, grid_ns: IntArray, max_gap_ns: float
) -> tuple[FloatArray, BoolArray]:
    """Linear interpolation of ``values`` ((N,) or (N, k)) onto the grid.

    Returns:
        (out, invalid): out has NaN where ``invalid`` (before/after the samples, or inside a
        gap wider than ``max_gap_ns``).
    """
    v = np.asarray(values, dtype=np.float64)
    b = bracket(times_ns, grid_ns, max_gap_ns)
    invalid = b.before | b.after | b.wide
    if v.shape[0] == 0:
        shape = (np.asarray(grid_ns).size, *v.shape[1:])
        return np.full(shape, np.nan), np.ones(shape[0], dtype=bool)
    f = b.frac.reshape((-1,) + (1,) * (v.ndim - 1))
    v0 = v[b.i0]
    v1 = v[b.i1]
    out = np.where(f == 0.0, v0, v0 + f * (v1 - v0))
    out[invalid] = np.nan
    return out, invalid


def hold(
    times_ns: IntArray, values: FloatArray, grid_ns: IntArray, max_gap_ns: float
) -> tuple[FloatArray, BoolArray]:
    """Zero-order hold of ``values`` onto the grid (the last sample at or before g).

    A value is not held across a gap wider than ``max_gap_ns`` nor more than ``max_gap_ns``
    after the last sample (a stale command is not a command).
    """
    v = np.asarray(values, dtype=np.float64)
    b = bracket(times_ns, grid_ns, max_gap_ns)
    stale = b.after & (b.since_last_ns.astype(np.float64) > max_gap_ns)
    invalid = b.before | b.wide | stale
    if v.shape[0] == 0:
        shape = (np.asarray(grid_ns).size, *v.shape[1:])
        return np.full(shape, np.nan), np.ones(shape[0], dtype=bool)
    out = v[b.i0].copy()
    out[invalid] = np.nan
    return out, invalid


def normalize_quaternions(q: FloatArray) -> FloatArray:
    """Unit quaternions (x, y, z, w) of shape (N, 4); rows of norm < 1e-12 become NaN."""
    q = np.asarray(q, dtype=np.float64)
    norm = np.linalg.norm(q, axis=-1, keepdims=True)
    bad = ~(norm > 1e-12)
    safe = np.where(bad, 1.0, norm)
    out = q / safe
    return np.where(bad, np.nan, out)


def slerp(q0: FloatArray, q1: FloatArray, frac: FloatArray) -> FloatArray:
    """Spherical linear interpolation of quaternions (x, y, z, w), shapes (N, 4), (N,).

    Takes the shorter arc (q and -q are the same rotation). The angle between the two is
    computed as ``2 atan2(|a - b|, |a + b|)`` (accurate for tiny angles, unlike ``arccos``)
    and the weights ``sin(x theta) / sin(theta)`` as ``x sinc(x theta) / sinc(theta)``,
    which stays exact as theta -> 0 (no switch to a linear blend).
    """
    a = normalize_quaternions(q0)
    b = normalize_quaternions(q1)
    f = np.asarray(frac, dtype=np.float64)[:, None]
    d = np.sum(a * b, axis=-1, keepdims=True)
    b = np.where(d < 0.0, -b, b)
    theta = 2.0 * np.arctan2(
        np.linalg.norm(a - b, axis=-1, keepdims=True), np.linalg.norm(a + b, axis=-1, keepdims=True)
    )
    # theta <= pi/2 on the shorter arc, so sinc(theta / pi) >= 2/pi: no division by ~0.
    s = np.sinc(theta / np.pi)
    w0 = (1.0 - f) * np.sinc((1.0 - f) * theta / np.pi) / s
    w1 = f * np.sinc(f * theta / np.pi) / s
    return normalize_quaternions(w0 * a + w1 * b)


def interp_slerp(
    times_ns: IntArray, quats: FloatArray, grid_ns: IntArray, max_gap_ns: float
) -> tuple[FloatArray, BoolArray]:
    """Slerp of (N, 4) quaternions (x, y, z, w) onto the grid; NaN rows where invalid."""
    q = np.asarray(quats, dtype=np.float64)
    b = bracket(times_ns, grid_ns, max_gap_ns)
    invalid = b.before | b.after | b.wide
    if q.shape[0] == 0:
        return np.full((np.asarray(grid_ns).size, 4), np.nan), np.ones(np.asarray(grid_ns).size, dtype=bool)
    q0 = q[b.i0]
    out = np.where(b.exact[:, None], normalize_quaternions(q0), slerp(q0, q[b.i1], b.frac))
    out[invalid] = np.nan
    return out, invalid


def quat_to_yaw(q: FloatArray) -> FloatArray:
    """Yaw (rad, in (-pi, pi]) of quaternions (x, y, z, w), the z-y-x Euler convention."""
    q = np.asarray(q, dtype=np.float64)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def yaw_to_quat(yaw: FloatArray | float) -> FloatArray:
    """Quaternions (x, y, z, w) of rotations by ``yaw`` (rad) about z."""
    h = 0.5 * np.asarray(yaw, dtype=np.float64)
    zero = np.zeros_like(h)
    return np.stack([zero, zero, np.sin(h), np.cos(h)], axis=-1)


@dataclass
class Aligned:
    """One stream resampled onto the grid.

    Attributes:
        columns: column name -> (M,) values on the grid (NaN where flagged).
        flag: (M,) True where the stream has no valid value (gap, before/after its samples).
        gaps: the stream's gaps (between samples, and at the grid's ends when flagged).
        max_gap_ns: the threshold used (ns).
        median_period_ns: the stream's median sample spacing (ns), None below 2 samples.
    """

    columns: dict[str, FloatArray]
    flag: BoolArray
    gaps: list[Gap] = field(default_factory=list)
    max_gap_ns: float = float("inf")
    median_period_ns: float | None = None


#: Columns resampled together by :func:`align_columns` (per block: one bracket, few temporaries).
_COLUMN_BLOCK = 16


def align_columns(
    name: str,
    times_ns: IntArray,
    columns: dict[str, FloatArray],
    grid_ns: IntArray,
    *,
    methods: dict[str, str] | None = None,
    quaternions: tuple[tuple[str, str, str, str], ...] = (),
    gap_factor: float = 5.0,
    max_gap_ns: float | None = None,
) -> Aligned:
    """Resample a stream's columns onto ``grid_ns``.

    Args:
        name: stream name (for gaps).
        times_ns: (N,) sorted unique sample times (ns).
        columns: column -> (N,) values.
        grid_ns: (M,) grid times (ns), sorted.
        methods: column -> ``"linear"`` | ``"hold"`` (default linear).
        quaternions: groups of four columns (x, y, z, w) slerped together.
        gap_factor: gap threshold as a multiple of the median period.
        max_gap_ns: explicit threshold (ns), overrides ``gap_factor``.

    Returns:
        :class:`Aligned`; the flag is the union of the columns' invalid rows.
    """
    t = np.asarray(times_ns, dtype=np.int64)
    grid = np.asarray(grid_ns, dtype=np.int64)
    if t.size > 1 and not np.all(np.diff(t) > 0):
        msg = f"stream {name}: sample times must be sorted and unique"
        raise ValueError(msg)
    thr = max_gap_ns if max_gap_ns is not None else max_gap_for(t, gap_factor)
    methods = methods or {}
    out: dict[str, FloatArray] = {}
    flag = np.zeros(grid.size, dtype=bool)
    in_quat = {c for group in quaternions for c in group}
    for group in quaternions:
        q = np.stack([np.asarray(columns[c], dtype=np.float64) for c in group], axis=-1)
        res, bad = interp_slerp(t, q, grid, thr)
        for k, c in enumerate(group):
            out[c] = res[:, k]
        flag |= bad
    by_method: dict[str, list[str]] = {"linear": [], "hold": []}
    for c in columns:
        if c in in_quat:
            continue
        m = methods.get(c, "linear")
        if m not in METHODS:
            msg = f"stream {name}: unknown interpolation {m!r} for {c}"
            raise ValueError(msg)
        by_method[m].append(c)
    for m, cols in by_method.items():
        fn = interp_linear if m == "linear" else hold
        # a few columns at a time: a wide stream (a controller's per-pair state: 333 columns) as one
        # (grid x columns) block made ~1 GB of temporaries and took 4.4 s on a 120 s recording
        for start in range(0, len(cols), _COLUMN_BLOCK):
            block = cols[start : start + _COLUMN_BLOCK]
            v = np.stack([np.asarray(columns[c], dtype=np.float64) for c in block], axis=-1)
            res, bad = fn(t, v, grid, thr)
            rows = np.ascontiguousarray(res.T)  # each column contiguous (a strided view made every later copy slow)
            for k, c in enumerate(block):
                out[c] = rows[k]
            flag |= bad
    gaps = [Gap(name, a, b) for a, b in find_gaps(t, thr)]
    if grid.size and t.size:
        lead = grid < t[0]
        if lead.any():
            gaps.insert(0, Gap(name, int(grid[0]), int(t[0]), "before_first"))
        tail = flag & (grid > t[-1])
        if tail.any():
            gaps.append(Gap(name, int(t[-1]), int(grid[-1]), "after_last"))
    elif grid.size:
        gaps.append(Gap(name, int(grid[0]), int(grid[-1]), "before_first"))
        flag[:] = True
    return Aligned(out, flag, gaps, thr, median_period_ns(t))


def uniform_grid(start_ns: int, stop_ns: int, rate_hz: float) -> IntArray:
    """Grid times ``start + k * round(1e9 / rate)`` (ns) up to and including ``stop``."""
    if not rate_hz > 0:
        msg = f"--rate must be positive (Hz), got {rate_hz}"
        raise UsageError(msg)
    period = round(1e9 / rate_hz)
    if period <= 0:
        msg = f"--rate {rate_hz} Hz is above 1 GHz"
        raise UsageError(msg)
    n = (stop_ns - start_ns) // period + 1
    return start_ns + period * np.arange(max(n, 0), dtype=np.int64)

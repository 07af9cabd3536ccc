"""Smoothness of an end-effector speed profile: SPARC and LDLJ.

Both metrics follow the reference definitions of Balasubramanian et al. (IEEE TBME 2012,
JNER 2015), whose reference implementation is ``siva82kb/SPARC:scripts/smoothness.py``
(see ``docs/metrics.md`` and ``/work/shared/research/safety_control.md`` §3.1-3.2). This
module is an independent implementation in numpy.

* :func:`sparc` -- spectral arc length of the normalised magnitude spectrum of the speed,
  dimensionless, always <= 0; **closer to 0 means smoother**.
* :func:`ldlj` -- log dimensionless jerk of the speed profile, ``-ln(T^3/v_peak^2 ∫ jerk^2 dt)``,
  dimensionless; **larger (closer to 0) means smoother**.
* :func:`ee_speed` -- the end-effector speed (m/s) on a uniform time grid from positions (m)
  sampled at arbitrary times (ns).
* :func:`ee_kinematics` -- end-effector position (m) and velocity (m/s) of a robot model from
  its coordinates and velocities (forward kinematics and point Jacobian).

Singular cases return ``None`` (never NaN): fewer than :data:`MIN_SAMPLES` samples, a
non-finite sample, or no movement (peak speed below :data:`STILL_SPEED_MPS`: the
normalisation by the spectrum's or the speed's peak would divide by zero).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from dsec_replay.errors import InputError

if TYPE_CHECKING:
    from dsec_replay.model.robot import RobotModel

#: Fewer samples than this give no metric (LDLJ needs a second difference, SPARC a spectrum).
MIN_SAMPLES = 4
#: A speed profile whose peak is below this (m/s) is "no movement": the metrics return None.
STILL_SPEED_MPS = 1e-9


def _speed_array(speed_mps: npt.ArrayLike, fs_hz: float) -> np.ndarray | None:
    if not math.isfinite(fs_hz) or fs_hz <= 0.0:
        msg = f"sampling frequency must be a positive number of Hz, got {fs_hz!r}"
        raise InputError(msg)
    v = np.asarray(speed_mps, dtype=float).ravel()
    if v.size < MIN_SAMPLES or not np.isfinite(v).all():
        return None
    if float(np.max(np.abs(v))) < STILL_SPEED_MPS:
        return None
    return v


def sparc(
    speed_mps: npt.ArrayLike,
    fs_hz: float,
    *,
    padlevel: int = 4,
    fc_hz: float = 10.0,
    amp_th: float = 0.05,
) -> float | None:
    """Spectral arc length (SPARC, dimensionless, <= 0) of a uniformly sampled speed profile.

    ``speed_mps``: speed samples (m/s), uniform at ``fs_hz`` (Hz). The magnitude spectrum is
    computed with zero padding to ``2**(ceil(log2 N) + padlevel)`` points and normalised by its
    peak; it is kept up to ``fc_hz`` (Hz), then from its first to its last bin whose normalised
    magnitude is >= ``amp_th``. SPARC is minus the length of that curve with the frequency axis
    normalised to [0, 1]. Closer to 0 is smoother. ``None`` when the profile is too short,
    contains a non-finite value, or does not move.
    """
    if padlevel < 0:
        msg = f"padlevel must be >= 0, got {padlevel}"
        raise InputError(msg)
    v = _speed_array(speed_mps, fs_hz)
    if v is None:
        return None
    n_fft = 1 << (math.ceil(math.log2(v.size)) + padlevel)
    magnitude = np.abs(np.fft.rfft(v, n_fft))
    peak = float(magnitude.max())
    if peak <= 0.0:
        return None
    magnitude = magnitude / peak
    freqs_hz = np.arange(magnitude.size) * (fs_hz / n_fft)
    below_fc = freqs_hz <= fc_hz
    freqs_hz = freqs_hz[below_fc]
    magnitude = magnitude[below_fc]
    above = np.flatnonzero(magnitude >= amp_th)
    if above.size == 0:
        return None
    lo, hi = int(above[0]), int(above[-1])
    if hi == lo:  # a single bin: the arc has no length along the normalised frequency axis
        return 0.0
    f_sel = freqs_hz[lo : hi + 1]
    m_sel = magnitude[lo : hi + 1]
    df = np.diff(f_sel) / (f_sel[-1] - f_sel[0])
    dm = np.diff(m_sel)
    return -float(np.sum(np.hypot(df, dm)))


def dimensionless_jerk(speed_mps: npt.ArrayLike, fs_hz: float) -> float | None:
    """Dimensionless jerk (<= 0) of a speed profile: ``-(T^3 / v_peak^2) ∫ (d²v/dt²)^2 dt``.

    ``T = N / fs_hz`` (s), ``v_peak`` the largest |speed| (m/s), the jerk (m/s³) from second
    finite differences, the integral by the rectangle rule. ``None`` as for :func:`sparc`.
    """
    v = _speed_array(speed_mps, fs_hz)
    if v is None:
        return None
    dt_s = 1.0 / fs_hz
    duration_s = v.size * dt_s
    v_peak_mps = float(np.max(np.abs(v)))
    jerk = np.diff(v, 2) / dt_s**2
    jerk_integral = float(np.sum(jerk**2)) * dt_s
    return -(duration_s**3 / v_peak_mps**2) * jerk_integral


def ldlj(speed_mps: npt.ArrayLike, fs_hz: float) -> float | None:
    """Log dimensionless jerk (dimensionless) of a speed profile: ``-ln |DJ|``.

    Larger (closer to 0) is smoother. ``None`` as for :func:`sparc`, and when the jerk is
    exactly zero everywhere (a constant or linear speed: ``ln 0`` is undefined).
    """
    dj = dimensionless_jerk(speed_mps, fs_hz)
    if dj is None or dj == 0.0:
        return None
    return -math.log(abs(dj))


def ee_speed(
    positions_m: npt.ArrayLike, times_ns: npt.ArrayLike, *, fs_hz: float | None = None
) -> tuple[np.ndarray, float]:
    """End-effector speed (m/s) on a uniform grid, from positions (m) at times (ns).

    ``positions_m``: shape (N, 3) (or (N, D)), world frame, m. ``times_ns``: shape (N,),
    strictly increasing, ns. The positions are interpolated linearly onto a uniform grid at
    ``fs_hz`` (Hz; default: the inverse of the median sampling period), the velocity is the
    central difference (``np.gradient``), and the speed its Euclidean norm. Returns
    ``(speed_mps, fs_hz)``. Non-finite positions are interpolated over; raises
    :class:`InputError` on fewer than two finite samples or non-increasing times.
    """
    p = np.asarray(positions_m, dtype=float)
    if p.ndim == 1:
        p = p[:, None]
    t_ns = np.asarray(times_ns, dtype=np.int64).ravel()
    if p.ndim != 2 or p.shape[0] != t_ns.size:
        msg = f"positions of shape {p.shape} do not match {t_ns.size} time stamps"
        raise InputError(msg)
    finite = np.isfinite(p).all(axis=1)
    if int(finite.sum()) < 2:
        msg = "the end-effector speed needs at least two finite positions"
        raise InputError(msg)
    t_s = (t_ns - t_ns[0]).astype(float) * 1e-9
    if np.any(np.diff(t_s) <= 0.0):
        msg = "time stamps must be strictly increasing"
        raise InputError(msg)
    t_ok = t_s[finite]
    p_ok = p[finite]
    if fs_hz is None:
        fs_hz = 1.0 / float(np.median(np.diff(t_ok)))
    if not math.isfinite(fs_hz) or fs_hz <= 0.0:
        msg = f"sampling frequency must be a positive number of Hz, got {fs_hz!r}"
        raise InputError(msg)
    n = math.floor((t_ok[-1] - t_ok[0]) * fs_hz + 1e-9) + 1
    grid_s = t_ok[0] + np.arange(n) / fs_hz
    uniform = np.column_stack([np.interp(grid_s, t_ok, p_ok[:, k]) for k in range(p_ok.shape[1])])
    if n < 2:
        return np.zeros(n), float(fs_hz)
    velocity = np.gradient(uniform, 1.0 / fs_hz, axis=0)
    return np.linalg.norm(velocity, axis=1), float(fs_hz)


def ee_kinematics(
    model: RobotModel, coords: npt.ArrayLike, velocities: npt.ArrayLike, *, link: str = "ee_link"
) -> tuple[np.ndarray, np.ndarray]:
    """World position (N, 3) in m and velocity (N, 3) in m/s of the origin of ``link``.

    ``coords``/``velocities``: (N, nv) model coordinates (rad, m) and velocities (rad/s,
    m/s), as in ``robot.parquet`` (``RobotModel.coordinate_names`` order). The position comes
    from forward kinematics, the velocity from the point Jacobian (``J_p v``), so the speed
    needs no numerical differentiation of positions.
    """
    q = np.atleast_2d(np.asarray(coords, dtype=float))
    v = np.atleast_2d(np.asarray(velocities, dtype=float))
    if q.shape != v.shape or q.shape[1] != model.nv:
        msg = f"coordinates {q.shape} and velocities {v.shape} must both be (N, {model.nv})"
        raise InputError(msg)
    if not np.isfinite(v).all():
        msg = "velocities contain NaN or infinite values"
        raise InputError(msg)
    kin = model.kinematics(q)
    _, position_m = model.link_placement(kin, link)
    jac = model.point_jacobians(kin, link, position_m)
    return position_m, np.einsum("nkv,nv->nk", jac, v)

"""SPARC / LDLJ (dsec_replay.metrics.smoothness) and the controllable force (metrics.interaction).

Reference values:
* the doctest anchors of the reference implementation quoted in the research notes §3.1
  (``siva82kb/SPARC:scripts/smoothness.py``): Gaussian speed ``exp(-5 t²)``, ``t ∈ [-1, 1)``,
  fs = 100 Hz -> SPARC = -1.41403, DJ = -335.74684, LDLJ = -5.81636;
* SPARC of the continuous form (JNER 2015) on an analytic spectrum (Gaussian) and on a
  spectrum computed by direct quadrature of the Fourier integral (minimum-jerk profile),
  independent of the FFT path;
* the closed form of the minimum-jerk profile v = (D/T)·30 τ²(1-τ)²: jerk = (D/T³)·30
  (2 - 12τ + 12τ²), ∫ jerk² dt = 720 D²/T⁵, v_peak = 1.875 D/T, so DJ = -204.8 exactly and
  LDLJ = -ln 204.8 = -5.32203 for every D and T.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from dsec_replay.errors import InputError
from dsec_replay.metrics.interaction import controllable_force_n, guidance_force
from dsec_replay.metrics.smoothness import dimensionless_jerk, ee_speed, ldlj, sparc


def _gaussian() -> np.ndarray:
    t = np.arange(-1.0, 1.0, 0.01)
    return np.exp(-5.0 * t**2)


def _min_jerk(duration_s: float, fs_hz: float, distance_m: float = 1.0) -> np.ndarray:
    tau = np.arange(0.0, 1.0 + 1e-12, 1.0 / (duration_s * fs_hz))
    return distance_m / duration_s * 30.0 * tau**2 * (1.0 - tau) ** 2


def _arc(freqs: np.ndarray, mag: np.ndarray, amp_th: float = 0.05) -> float:
    """Continuous-form SPARC on a densely sampled normalised spectrum (independent code)."""
    keep = np.flatnonzero(mag >= amp_th)
    f = freqs[keep[0] : keep[-1] + 1]
    m = mag[keep[0] : keep[-1] + 1]
    return -float(np.sum(np.sqrt((np.diff(f) / (f[-1] - f[0])) ** 2 + np.diff(m) ** 2)))


def test_reference_doctest_values() -> None:
    v = _gaussian()
    assert sparc(v, 100.0) == pytest.approx(-1.41403, abs=5e-6)
    assert dimensionless_jerk(v, 100.0) == pytest.approx(-335.74684, abs=5e-6)
    assert ldlj(v, 100.0) == pytest.approx(-5.81636, abs=5e-6)


def test_sparc_gaussian_matches_analytic_spectrum() -> None:
    # F{exp(-5 t²)}(f) ∝ exp(-π² f² / 5); it falls to 0.05 at f = sqrt(5 ln 20)/π (no fc cut)
    f_cut = math.sqrt(5.0 * math.log(20.0)) / math.pi
    f = np.linspace(0.0, f_cut, 200_001)
    expected = _arc(f, np.exp(-(math.pi**2) * f**2 / 5.0))
    assert expected == pytest.approx(-1.41646, abs=1e-4)
    # finite window (exp(-5) at the edges) and bin spacing 100/4096 Hz: a few 1e-3
    assert sparc(_gaussian(), 100.0) == pytest.approx(expected, abs=5e-3)


def test_sparc_min_jerk_matches_fourier_quadrature() -> None:
    t = np.linspace(0.0, 1.0, 2001)
    v = 30.0 * t**2 * (1.0 - t) ** 2
    w = np.full(t.size, t[1])
    w[[0, -1]] /= 2.0  # trapezoid weights
    f = np.linspace(0.0, 10.0, 10_001)
    spectrum = np.abs(np.exp(-2j * np.pi * np.outer(f, t)) @ (v * w))
    expected = _arc(f, spectrum / spectrum[0])
    assert expected == pytest.approx(-1.408, abs=2e-3)
    measured = sparc(_min_jerk(1.0, 1000.0), 1000.0)
    assert measured is not None
    assert measured == pytest.approx(expected, abs=1e-2)  # FFT bins 0.061 Hz apart


def test_ldlj_min_jerk_closed_form() -> None:
    closed = -math.log(204.8)
    for duration_s, distance_m in ((1.0, 1.0), (2.5, 0.3), (0.6, 2.0)):
        fs_hz = 2000.0
        value = ldlj(_min_jerk(duration_s, fs_hz, distance_m), fs_hz)
        assert value is not None
        # T = N/fs counts one extra sample: relative error ~ 3/N in T³
        assert value == pytest.approx(closed, abs=3.0 / (duration_s * fs_hz) + 1e-4)
        dj = dimensionless_jerk(_min_jerk(duration_s, fs_hz, distance_m), fs_hz)
        assert dj == pytest.approx(-204.8, rel=5.0 / (duration_s * fs_hz))


def test_smooth_bell_is_smoother_than_oscillating_one() -> None:
    fs_hz = 500.0
    smooth = _min_jerk(1.5, fs_hz, 0.8)
    t = np.arange(smooth.size) / fs_hz
    shaky = smooth * (1.0 + 0.15 * np.sin(2 * np.pi * 4.0 * t))
    s_smooth, s_shaky = sparc(smooth, fs_hz), sparc(shaky, fs_hz)
    l_smooth, l_shaky = ldlj(smooth, fs_hz), ldlj(shaky, fs_hz)
    assert s_smooth is not None and s_shaky is not None and l_smooth is not None and l_shaky is not None
    assert s_smooth > s_shaky + 0.1  # closer to 0 = smoother
    assert l_smooth > l_shaky + 1.0  # larger = smoother


def test_sparc_invariant_to_amplitude_and_duration() -> None:
    base = sparc(_min_jerk(1.0, 1000.0, 1.0), 1000.0)
    assert base is not None
    assert sparc(_min_jerk(1.0, 1000.0, 7.3), 1000.0) == pytest.approx(base, abs=1e-12)
    for duration_s in (0.7, 1.5, 3.0):
        assert sparc(_min_jerk(duration_s, 1000.0, 1.0), 1000.0) == pytest.approx(base, abs=1e-2)
    # LDLJ is dimensionless too: the same shape at another amplitude gives the same number
    assert ldlj(_min_jerk(1.0, 1000.0, 5.0), 1000.0) == pytest.approx(ldlj(_min_jerk(1.0, 1000.0, 1.0), 1000.0))


def test_guards() -> None:
    assert sparc(np.zeros(500), 100.0) is None  # no movement
    assert ldlj(np.zeros(500), 100.0) is None
    assert sparc([0.1, 0.2, 0.1], 100.0) is None  # too short
    assert ldlj([0.1, 0.2, 0.1], 100.0) is None
    assert ldlj(np.full(100, 0.5), 100.0) is None  # constant speed: zero jerk, ln 0
    assert sparc(np.r_[_gaussian(), np.nan], 100.0) is None
    with pytest.raises(InputError):
        sparc(_gaussian(), 0.0)
    with pytest.raises(InputError):
        ldlj(_gaussian(), -5.0)


def test_ee_speed_from_positions() -> None:
    # uniform circle of radius 0.4 m at 1.5 rad/s -> speed 0.6 m/s, jittered time stamps
    rng = np.random.default_rng(3)
    t_ns = (np.arange(400) * 10_000_000 + rng.integers(-500_000, 500_000, 400)).astype(np.int64)
    t_s = t_ns * 1e-9
    pos = np.column_stack([0.4 * np.cos(1.5 * t_s), 0.4 * np.sin(1.5 * t_s), np.full(t_s.size, 0.9)])
    speed, fs_hz = ee_speed(pos, t_ns)
    assert fs_hz == pytest.approx(100.0, rel=0.02)
    assert np.median(speed) == pytest.approx(0.6, rel=2e-3)
    # straight line at 0.25 m/s on exact 2 ms samples, resampled at 100 Hz
    t_ns = np.arange(1000, dtype=np.int64) * 2_000_000
    line = np.column_stack([0.25 * t_ns * 1e-9, np.zeros(1000), np.zeros(1000)])
    speed, fs_hz = ee_speed(line, t_ns, fs_hz=100.0)
    assert fs_hz == 100.0
    np.testing.assert_allclose(speed, 0.25, rtol=1e-9)
    with pytest.raises(InputError):
        ee_speed(line, t_ns[::-1])


# ---------------------------------------------------------------- controllable force


def _guidance_series() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """2 s at 100 Hz: moving +x at 0.2 m/s; operator pushes 12 N along x and 5 N along y.

    From 0.8 s to 1.0 s a collision (contact mask) with 90 N against the motion.
    """
    n = 200
    t_ns = np.arange(n, dtype=np.int64) * 10_000_000
    vel = np.tile([0.2, 0.0, 0.0], (n, 1))
    force = np.tile([12.0, 5.0, 0.0], (n, 1))
    contact = np.zeros(n, dtype=bool)
    contact[80:100] = True
    force[80:100] = [-90.0, 0.0, 0.0]
    return force, contact, vel, t_ns


def test_controllable_force_hand_made() -> None:
    force, contact, vel, t_ns = _guidance_series()
    # along +x: 12 N; the 5 N lateral part does no work; the collision is excluded
    assert controllable_force_n(force, contact, vel) == pytest.approx(12.0)
    stats = guidance_force(force, contact, vel, times_ns=t_ns)
    assert stats is not None
    assert stats.samples == 180
    assert stats.guiding_time_s == pytest.approx(1.8)
    assert stats.median_magnitude_n == pytest.approx(13.0)  # hypot(12, 5)
    assert stats.efficiency == pytest.approx(12.0 / 13.0)
    # without the contact mask the collision samples (20 of 200) pull the mean down
    every = guidance_force(force, np.zeros_like(contact), vel)
    assert every is not None
    assert every.mean_along_motion_n == pytest.approx((180 * 12.0 - 20 * 90.0) / 200)
    # a (N, 6) wrench uses its force part; a sensor with the opposite convention: sign=-1
    wrench = np.column_stack([-force, np.ones((200, 3))])
    assert controllable_force_n(wrench, contact, vel, sign=-1.0) == pytest.approx(12.0)


def test_controllable_force_direction_and_margin() -> None:
    force, contact, vel, t_ns = _guidance_series()
    # motion along the diagonal of x and y: projection (12 + 5)/sqrt(2)
    diag = np.tile([0.1, 0.1, 0.0], (200, 1))
    assert controllable_force_n(force, contact, diag) == pytest.approx(17.0 / math.sqrt(2.0))
    # slow samples have no direction: a 100-sample stop with 40 N does not count
    slow = vel.copy()
    slow[100:200] = [0.001, 0.0, 0.0]
    force2 = force.copy()
    force2[100:200] = [40.0, 0.0, 0.0]
    stats = guidance_force(force2, contact, slow)
    assert stats is not None and stats.samples == 80
    assert stats.controllable_force_n == pytest.approx(12.0)
    # margin 0.1 s widens the 0.8-1.0 s window by 10 samples each side
    wide = guidance_force(force, contact, vel, times_ns=t_ns, margin_s=0.1)
    assert wide is not None and wide.samples == 200 - 20 - 20
    with pytest.raises(InputError):
        guidance_force(force, contact, vel, margin_s=0.1)  # margin needs time stamps


def test_controllable_force_guards() -> None:
    force, contact, vel, _ = _guidance_series()
    assert controllable_force_n(force, np.ones(200, dtype=bool), vel) is None  # all in contact
    assert controllable_force_n(force, contact, np.zeros((200, 3))) is None  # no motion
    assert controllable_force_n(np.full((200, 3), np.nan), contact, vel) is None  # no wrench
    with pytest.raises(InputError):
        controllable_force_n(force[:, :2], contact, vel)
    with pytest.raises(InputError):
        controllable_force_n(force, contact[:50], vel)
    with pytest.raises(InputError):
        controllable_force_n(force, contact, vel, min_speed_mps=0.0)


def test_ee_kinematics_velocity_matches_differentiated_fk() -> None:
    from dsec_replay.metrics.smoothness import ee_kinematics
    from dsec_replay.model.robot import RobotModel

    model = RobotModel.default()  # planar base + 6-DOF arm: base_x, base_y, base_yaw, joints
    t_s = np.linspace(0.0, 0.2, 41)
    amp = np.array([0.3, -0.2, 0.4, 0.5, -0.3, 0.6, 0.4, 0.7, -0.5])
    omega = 2.0 * np.pi * 1.5  # rad/s
    q0 = np.array([0.5, -0.2, 0.3, 0.1, -0.8, 1.2, -0.4, 0.9, 0.2])
    q = q0 + amp * np.sin(omega * t_s)[:, None]
    v = amp * omega * np.cos(omega * t_s)[:, None]  # dq/dt
    # the planar base's velocity is its twist in the base frame (docs/model.md): rotate by -yaw
    yaw = q[:, 2]
    vx_world, vy_world = v[:, 0].copy(), v[:, 1].copy()
    v[:, 0] = np.cos(yaw) * vx_world + np.sin(yaw) * vy_world
    v[:, 1] = -np.sin(yaw) * vx_world + np.cos(yaw) * vy_world
    pos, vel = ee_kinematics(model, q, v)
    assert pos.shape == vel.shape == (41, 3)
    fd = np.gradient(pos, t_s, axis=0, edge_order=2)  # independent: differentiated FK
    np.testing.assert_allclose(vel[2:-2], fd[2:-2], atol=5e-3 * float(np.abs(vel).max()))
    with pytest.raises(InputError):
        ee_kinematics(model, q, v[:, :6])

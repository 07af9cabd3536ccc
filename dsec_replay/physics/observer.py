"""External force without a sensor at the contact: the generalized-momentum observer.

De Luca & Mattone (2003, 2005); Haddadin, De Luca & Albu-Schäffer, "Robot Collisions: A Survey
on Detection, Isolation, and Identification", IEEE T-RO 33(6), 2017. Pure numpy on arrays: the
dynamic terms come from :meth:`dsec_replay.model.robot.RobotModel.momentum_terms_batch` (or any
other source with the same conventions). See docs/observer.md.

Model. With the generalized momentum p = M(q) v and the dynamics M v_dot + C(q, v) v + g(q) =
tau + tau_ext, the property M_dot = C + C^T gives

    p_dot = tau + C^T v - g + tau_ext,

so the residual r(t) = K_O [p(t) - p(0) - int_0^t (tau + C^T v - g + r) ds] obeys
r_dot = K_O (tau_ext - r): r is tau_ext through a first-order low-pass of bandwidth K_O (1/s),
per DOF, from q, v and tau only (no acceleration).

Discretization (samples t_0 < t_1 < ... , Delta_k = t_{k+1} - t_k > 0, any spacing):

    w_k     = (p_{k+1} - p_k) / Delta_k - (tau_k + C_k^T v_k - g_k)
    r_0     = 0
    r_{k+1} = a_k r_k + (1 - a_k) w_k,      a_k = exp(-K_O Delta_k)

w_k is the mean external torque over [t_k, t_{k+1}] (to O(Delta) in the change of M over the
interval), with the known torques held over the interval at their start value (zero-order hold,
what a controller does with its command). The update is the exact solution of r_dot = K_O (w - r)
with w held over the interval, so a constant tau_ext gives r(t_k) = (1 - exp(-K_O t_k)) tau_ext
exactly, at any gain and step; for K_O Delta << 1 it reduces to the textbook forward-Euler form of
the integral above. r_k uses data up to t_k only (causal).

Units: SI per DOF, following the coordinates (N for the planar base's x, y in the base frame,
N m for yaw and revolute joints); time in s, gain in 1/s.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dsec_replay.errors import PhysicsError

FloatArray = NDArray[np.float64]

#: Scale from the median absolute deviation to the standard deviation of a normal distribution.
MAD_TO_STD = 1.4826


def _finite(name: str, arr: FloatArray) -> None:
    if not np.all(np.isfinite(arr)):
        msg = f"observer input {name} contains NaN or infinite values"
        raise PhysicsError(msg)


def _shaped(name: str, value: ArrayLike, shape: tuple[int, ...]) -> FloatArray:
    arr = np.asarray(value, dtype=float)
    if arr.shape != shape:
        msg = f"observer input {name} must have shape {shape}, got {arr.shape}"
        raise PhysicsError(msg)
    _finite(name, arr)
    return arr


def momentum_observer(
    time_s: ArrayLike,
    velocities: ArrayLike,
    mass_matrix: ArrayLike,
    coriolis: ArrayLike,
    gravity: ArrayLike,
    tau: ArrayLike,
    gain_per_s: float | ArrayLike,
    *,
    model_rule: Literal["trapezoid", "left"] = "trapezoid",
) -> FloatArray:
    """Generalized-momentum residual r (N, nv): the external joint torques through a lag 1/K_O.

    Args:
        time_s: (N,) strictly increasing sample times (s); the spacing may vary.
        velocities: (N, nv) generalized velocities v (planar base: base-frame linear velocity
            and yaw rate, as :class:`~dsec_replay.model.robot.RobotModel`).
        mass_matrix: (N, nv, nv) M(q) (symmetric, armature included).
        coriolis: (N, nv, nv) C(q, v) with M_dot = C + C^T (Pinocchio's
            ``computeCoriolisMatrix``; ``C v`` alone is NOT enough: the observer needs C^T v).
        gravity: (N, nv) g(q).
        tau: (N, nv) every known generalized force applied by the actuators (and any other
            known external force mapped by J^T, e.g. a measured intent force at the end
            effector), gravity compensation included when the controller applied it. What is
            left out (friction, unknown contacts, model errors) ends up in r.
        gain_per_s: K_O (1/s), a scalar or one value per DOF, finite and > 0.
        model_rule: quadrature of the model term C^T v - g over each interval: ``trapezoid``
            (default, O(dt^2) for a continuous plant) or ``left`` (its start value, O(dt); exact
            for a plant that, like the simulator, holds its dynamic terms over the step). ``tau``
            is always held at its start value (a command holds over the control period).

    Returns:
        (N, nv) residual r_k at each sample time (r_0 = 0), N or N m per DOF.

    Raises:
        PhysicsError: wrong shapes, NaN/inf inputs, non-increasing time, gain <= 0 or infinite.
    """
    t = np.asarray(time_s, dtype=float)
    if t.ndim != 1 or t.size < 1:
        msg = f"observer time_s must be a non-empty 1-D array, got shape {t.shape}"
        raise PhysicsError(msg)
    _finite("time_s", t)
    n = t.size
    v_arr = np.asarray(velocities, dtype=float)
    if v_arr.ndim != 2 or v_arr.shape[0] != n:
        msg = f"observer input velocities must have shape ({n}, nv), got {v_arr.shape}"
        raise PhysicsError(msg)
    nv = v_arr.shape[1]
    v = _shaped("velocities", v_arr, (n, nv))
    m = _shaped("mass_matrix", mass_matrix, (n, nv, nv))
    c = _shaped("coriolis", coriolis, (n, nv, nv))
    g = _shaped("gravity", gravity, (n, nv))
    u_tau = _shaped("tau", tau, (n, nv))
    gain = np.asarray(gain_per_s, dtype=float)
    if gain.ndim == 0:
        gain = np.full(nv, float(gain))
    if gain.shape != (nv,):
        msg = f"observer gain must be a scalar or have shape ({nv},), got {gain.shape}"
        raise PhysicsError(msg)
    if not (np.all(np.isfinite(gain)) and np.all(gain > 0.0)):
        msg = f"observer gain K_O must be finite and > 0 1/s on every DOF, got {gain.tolist()}"
        raise PhysicsError(msg)
    dt = np.diff(t)
    if np.any(dt <= 0.0):
        k = int(np.argmax(dt <= 0.0))
        msg = f"observer time_s must increase strictly: step {k} has dt = {dt[k]:.3g} s"
        raise PhysicsError(msg)
    r = np.zeros((n, nv))
    if n == 1:
        return r
    p = np.einsum("nij,nj->ni", m, v)
    if model_rule not in ("trapezoid", "left"):
        msg = f"unknown model_rule {model_rule!r}: use 'trapezoid' or 'left'"
        raise PhysicsError(msg)
    model_term = np.einsum("nji,nj->ni", c, v) - g  # C^T v - g
    mean_model = 0.5 * (model_term[:-1] + model_term[1:]) if model_rule == "trapezoid" else model_term[:-1]
    w = (p[1:] - p[:-1]) / dt[:, None] - u_tau[:-1] - mean_model  # mean tau_ext over each interval
    a = np.exp(-gain[None, :] * dt[:, None])
    b = -np.expm1(-gain[None, :] * dt[:, None])  # 1 - a, precise for small K dt
    for k in range(n - 1):
        r[k + 1] = a[k] * r[k] + b[k] * w[k]
    return r


def _jacobian(point_jacobian: ArrayLike) -> FloatArray:
    jac = np.asarray(point_jacobian, dtype=float)
    if jac.ndim != 3 or jac.shape[1] != 3:
        msg = f"point_jacobian must have shape (N, 3, nv), got {jac.shape}"
        raise PhysicsError(msg)
    _finite("point_jacobian", jac)
    return jac


def observable_rank(point_jacobian: ArrayLike, *, rcond: float = 1e-6) -> NDArray[np.int64]:
    """(N,) number of force components at the point the joints can feel (rank of J^T, 0..3).

    Singular values below ``rcond`` times the largest one count as zero (as in
    :func:`contact_force_n`).
    """
    jac = _jacobian(point_jacobian)
    sv = np.linalg.svd(jac, compute_uv=False)  # (N, 3), descending
    top = sv[:, :1]
    return np.sum((sv > rcond * top) & (top > 0.0), axis=1).astype(np.int64)


def contact_force_n(residual: ArrayLike, point_jacobian: ArrayLike, *, rcond: float = 1e-6) -> FloatArray:
    """Force on the robot at a known contact point (N, 3) (N, world frame): F = (J^T)^+ r.

    The least-squares solution of J^T F = r with the truncated pseudo-inverse: singular values
    of J below ``rcond`` times the largest are dropped. Only the components of F in the row
    space of J (the directions in which the point can move) are observable; a force along the
    null space of J^T (e.g. a vertical push on a planar base, taken by the floor; a push along
    a stretched arm's axis at a singular posture) produces r = 0 and is returned as 0. Use
    :func:`observable_rank` to see how many components are observed.

    Assumes a single contact at that point carries all of r: torques from other contacts,
    friction or model errors are projected onto the point as well.

    Args:
        residual: (N, nv) observer residual (:func:`momentum_observer`).
        point_jacobian: (N, 3, nv) translational Jacobian of the contact point (world frame).
        rcond: relative cut-off of the singular values, in (0, 1).

    Raises:
        PhysicsError: shapes, NaN/inf, ``rcond`` outside (0, 1), or a Jacobian that is zero at
            some sample (no DOF moves the point: nothing is observable there).
    """
    jac = _jacobian(point_jacobian)
    n, _, nv = jac.shape
    r = _shaped("residual", residual, (n, nv))
    if not 0.0 < rcond < 1.0:
        msg = f"rcond must be in (0, 1), got {rcond}"
        raise PhysicsError(msg)
    u, s, vt = np.linalg.svd(jac, full_matrices=False)  # J = U S V^T: u (N,3,3), s (N,3), vt (N,3,nv)
    top = s[:, 0]
    if np.any(top <= 0.0):
        k = int(np.argmax(top <= 0.0))
        msg = f"point Jacobian is zero at sample {k}: no DOF moves the contact point, its force is unobservable"
        raise PhysicsError(msg)
    keep = s > rcond * top[:, None]
    inv_s = np.where(keep, 1.0 / np.where(keep, s, 1.0), 0.0)
    # (J^T)^+ = U S^+ V^T  ->  F = U (S^+ (V^T r))
    coeff = np.einsum("nkv,nv->nk", vt, r) * inv_s
    return np.einsum("nik,nk->ni", u, coeff)


def jacobian_transpose_torque(point_jacobian: ArrayLike, force_n: ArrayLike) -> FloatArray:
    """J^T f (N, nv): the generalized force of a known force f (N, 3) at a point (e.g. an intent
    force measured at the end effector), to add to ``tau`` before :func:`momentum_observer`."""
    jac = _jacobian(point_jacobian)
    f = _shaped("force_n", force_n, (jac.shape[0], 3))
    return np.einsum("nkv,nk->nv", jac, f)


def free_motion_threshold(
    signal: ArrayLike, free: ArrayLike, *, k: float = 5.0, min_samples: int = 20
) -> FloatArray:
    """Detection threshold from the free-motion noise: median(|x|) + k * robust std, per column.

    The robust std is 1.4826 * MAD (median absolute deviation from the median) over the samples
    flagged ``free`` (no contact expected, e.g. before the first approach), so outliers and
    short unflagged contacts do not inflate it. ``median(|x|)`` carries the steady offset
    (friction, model error) the threshold must sit above.

    Args:
        signal: (N,) or (N, m) values, e.g. the force magnitude (N) or residual per DOF.
        free: (N,) bool mask of free-motion samples.
        k: multiple of the robust std (> 0); 5 keeps false alarms rare for Gaussian noise.
        min_samples: fewest free samples accepted.

    Returns:
        The threshold: a 0-d array for a 1-D signal, else (m,).

    Raises:
        PhysicsError: shapes, NaN/inf, k <= 0, fewer than ``min_samples`` free samples.
    """
    x = np.asarray(signal, dtype=float)
    mask = np.asarray(free, dtype=bool)
    if x.ndim not in (1, 2) or mask.shape != x.shape[:1]:
        msg = f"signal must be (N,) or (N, m) with a (N,) free mask, got {x.shape} and {mask.shape}"
        raise PhysicsError(msg)
    if not (np.isfinite(k) and k > 0.0):
        msg = f"threshold multiple k must be finite and > 0, got {k}"
        raise PhysicsError(msg)
    count = int(mask.sum())
    if count < max(min_samples, 1):
        msg = f"only {count} free-motion samples to measure the noise on (need {max(min_samples, 1)})"
        raise PhysicsError(msg)
    sel = x[mask]
    _finite("signal (free samples)", sel)
    med = np.median(sel, axis=0)
    sigma = MAD_TO_STD * np.median(np.abs(sel - med), axis=0)
    return np.asarray(np.median(np.abs(sel), axis=0) + k * sigma, dtype=float)


def detect_contact(force_magnitude_n: ArrayLike, on_n: float, off_n: float) -> NDArray[np.bool_]:
    """(N,) contact mask with hysteresis: on when the value reaches ``on_n``, off when it drops
    below ``off_n`` (0 <= off_n < on_n), so noise around one threshold does not chatter.

    Raises:
        PhysicsError: NaN/inf values, non-1-D input, thresholds not 0 <= off_n < on_n.
    """
    x = np.asarray(force_magnitude_n, dtype=float)
    if x.ndim != 1:
        msg = f"force_magnitude_n must be 1-D, got shape {x.shape}"
        raise PhysicsError(msg)
    _finite("force_magnitude_n", x)
    if not (np.isfinite(on_n) and np.isfinite(off_n) and 0.0 <= off_n < on_n):
        msg = f"hysteresis needs 0 <= off < on (finite), got on = {on_n}, off = {off_n}"
        raise PhysicsError(msg)
    out = np.zeros(x.size, dtype=bool)
    state = False
    for i, val in enumerate(x):
        state = val >= off_n if state else val >= on_n
        out[i] = state
    return out

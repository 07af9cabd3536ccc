"""External force without a sensor at the contact: the momentum observer on a recorded run.

Orchestration between the model (M, C, g, point Jacobians) and the pure observer of
:mod:`dsec_replay.physics.observer` (docs/observer.md): from the recorded joint positions,
velocities and efforts, the generalized-momentum residual r (the external joint torques through a
first-order lag of bandwidth :data:`OBSERVER_GAIN_PER_S`), then per critical pair the force on
the robot at the pair's robot point, F = (J^T)^+ r, and its component pushing the robot away from
the body part, ``max(0, -F . r_hj)`` (N). It needs the effort of every DOF: a planar base whose
drive forces are not recorded gets no estimate (the reason is returned).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from dsec_replay.errors import PhysicsError
from dsec_replay.metrics.blocks import pair_groups
from dsec_replay.model.robot import BASE_COORDINATES, Kinematics, RobotModel
from dsec_replay.physics.observer import contact_force_n, momentum_observer

FloatArray = NDArray[np.float64]
#: Observer bandwidth (1/s): a 5 ms lag, about 1 % of a 50-100 ms impact rise (docs/observer.md).
OBSERVER_GAIN_PER_S = 200.0


@dataclass(frozen=True)
class Estimate:
    """Per pair the estimated normal contact force (N) on the source's grid, or why there is none."""

    force_n: dict[str, FloatArray]
    reason: str | None = None
    gain_per_s: float = OBSERVER_GAIN_PER_S


@dataclass(frozen=True)
class Observed:
    """The momentum observer's residual on a run, or why there is none: the robot's alone (its
    coordinates, velocities and efforts), so every placement of the human shares it (the
    sensitivity's shifts, :mod:`dsec_replay.sensitivity`)."""

    kinematics: Kinematics | None = None
    residual: FloatArray | None = None
    reason: str | None = None


def observe(model: RobotModel, frame: pd.DataFrame, coords: FloatArray, velocities: FloatArray) -> Observed:
    """The generalized-momentum residual r of the run (joint space, per sample), or the reason
    the observer cannot run (an effort missing or never valid, a singular mass matrix)."""
    names = model.coordinate_names
    missing = [n for n in names if f"tau_{n}" not in frame]
    if missing:
        base = [n for n in missing if n in BASE_COORDINATES]
        why = ("the base's drive forces are not recorded" if base and len(base) == len(missing)
               else f"no recorded effort for {', '.join(missing[:4])}")  # fmt: skip
        return Observed(reason=f"no momentum-observer estimate: {why} (the observer needs every DOF's effort)")
    tau = np.stack([frame[f"tau_{n}"].interpolate(limit_direction="both").to_numpy(dtype=float) for n in names], axis=1)
    if not np.all(np.isfinite(tau)):
        return Observed(reason="no momentum-observer estimate: the recorded efforts have no valid sample")
    t_s = (frame.index.to_numpy() - frame.index[0]) * 1e-9
    try:
        kin, cor, grav = model.momentum_terms_batch(coords, velocities)
        residual = momentum_observer(t_s, velocities, kin.mass_matrix, cor, grav, tau, OBSERVER_GAIN_PER_S)
    except PhysicsError as err:
        return Observed(reason=f"no momentum-observer estimate: {err}")
    return Observed(kin, residual)


def estimate_contact_forces(
    model: RobotModel, frame: pd.DataFrame, coords: FloatArray, velocities: FloatArray, pairs: pd.DataFrame,
    observed: Observed | None = None,
) -> Estimate:  # fmt: skip
    """The observer's normal force per pair of one source (``pairs`` on ``frame``'s grid);
    ``observed``: :func:`observe` of the same run, computed once for several ``pairs`` tables
    (the same numbers as computing it here)."""
    obs = observed if observed is not None else observe(model, frame, coords, velocities)
    if obs.reason is not None or obs.residual is None or obs.kinematics is None:
        return Estimate({}, obs.reason)
    kin, residual = obs.kinematics, obs.residual
    out: dict[str, FloatArray] = {}
    for name, g in pair_groups(pairs).items():
        link = str(g["robot_link"].iloc[0])
        points = g[["px", "py", "pz"]].to_numpy(dtype=float)
        jac = model.point_jacobians(kin, link, points)
        if not np.any(jac):
            continue  # a link nothing moves: its contacts cannot be felt by the joints
        try:
            force = contact_force_n(residual, jac)
        except PhysicsError:
            continue
        normal = -np.einsum("nk,nk->n", force, g[["rx", "ry", "rz"]].to_numpy(dtype=float))
        out[str(name)] = np.maximum(normal, 0.0)
    return Estimate(out)

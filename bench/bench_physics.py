"""Benchmark: effective mass + directional energy for 4 critical pairs on the default model.

Prints samples per second of

* dsec-replay: ``RobotModel.kinematics`` (batched) + ``point_jacobians`` +
  ``inverse_directional_mass`` + ``directional_energy_j`` over all samples at once;
* baseline: a plain per-sample Python loop of ``pin.computeJointJacobians`` +
  ``pin.computeMinverse`` and, per pair, the point Jacobian from ``pin.getJointJacobian``
  (LOCAL_WORLD_ALIGNED, shifted to the point) and 1 / (u^T J M^-1 J^T u), 1/2 m v^2;

measured in the same run, the ratio of the two, and the largest difference between their
energies (they must agree: the baseline is an independent computation).

Usage: ``python bench/bench_physics.py [--samples N] [--repeat R]``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import pinocchio as pin

from dsec_replay.model.robot import RobotModel
from dsec_replay.physics.energy import directional_energy_j, projected_speed_mps

#: (link, point offset in the link frame (m)) of the 4 pairs.
PAIRS = [
    ("base_link", np.array([0.48, 0.0, 0.15])),
    ("arm_forearm_link", np.array([0.0, 0.0, 0.05])),
    ("arm_wrist_2_link", np.array([0.0, 0.0, 0.0])),
    ("ee_link", np.array([0.0, 0.0, 0.0])),
]


def _inputs(model: RobotModel, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    coords = rng.uniform(-1.5, 1.5, size=(n, model.nv))
    vel = rng.normal(0.0, 0.5, size=(n, model.nv))
    dirs = rng.normal(size=(n, len(PAIRS), 3))
    dirs /= np.linalg.norm(dirs, axis=-1, keepdims=True)
    return coords, vel, dirs


def ours(model: RobotModel, coords: np.ndarray, vel: np.ndarray, dirs: np.ndarray) -> np.ndarray:
    kin = model.kinematics(coords)
    out = np.empty((coords.shape[0], len(PAIRS)))
    for k, (link, offset) in enumerate(PAIRS):
        rot, trans = model.link_placement(kin, link)
        points = trans + np.einsum("nij,j->ni", rot, offset)
        jac = model.point_jacobians(kin, link, points)
        inv = RobotModel.inverse_directional_mass(kin, jac, dirs[:, k])
        v_proj = projected_speed_mps(np.einsum("nkv,nv->nk", jac, vel), dirs[:, k])
        out[:, k] = directional_energy_j(v_proj, inv, approaching_only=False)
    return out


def baseline(model: RobotModel, coords: np.ndarray, vel: np.ndarray, dirs: np.ndarray) -> np.ndarray:
    pm = model._model
    data = pm.createData()
    qs = model.to_pinocchio_q(coords)
    frames = [pm.getFrameId(link) for link, _ in PAIRS]
    out = np.empty((coords.shape[0], len(PAIRS)))
    for i in range(coords.shape[0]):
        pin.computeJointJacobians(pm, data, qs[i])
        pin.computeMinverse(pm, data, qs[i])
        minv = np.triu(data.Minv) + np.triu(data.Minv, 1).T
        for k, (fid, (_, offset)) in enumerate(zip(frames, PAIRS, strict=True)):
            frame = pm.frames[fid]
            placement = data.oMi[frame.parentJoint] * frame.placement
            point = placement.translation + placement.rotation @ offset
            jj = pin.getJointJacobian(pm, data, frame.parentJoint, pin.LOCAL_WORLD_ALIGNED)
            arm = point - data.oMi[frame.parentJoint].translation
            jp = jj[:3] - pin.skew(arm) @ jj[3:]
            u = dirs[i, k]
            ju = jp.T @ u
            m_eff = 1.0 / float(ju @ minv @ ju)
            v = float(u @ jp @ vel[i])
            out[i, k] = 0.5 * m_eff * v * v
    return out


def _time(fn, *args: object, repeat: int) -> tuple[float, np.ndarray]:  # type: ignore[no-untyped-def]
    best = np.inf
    result = None
    for _ in range(repeat):
        t0 = time.perf_counter()
        result = fn(*args)
        best = min(best, time.perf_counter() - t0)
    return best, result  # type: ignore[return-value]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=5000)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    model = RobotModel.default()
    coords, vel, dirs = _inputs(model, args.samples, np.random.default_rng(0))
    t_ours, e_ours = _time(ours, model, coords, vel, dirs, repeat=args.repeat)
    t_base, e_base = _time(baseline, model, coords, vel, dirs, repeat=args.repeat)
    diff = float(np.max(np.abs(e_ours - e_base) / np.maximum(np.abs(e_base), 1e-9)))
    print(f"model {model.name}: nv = {model.nv}, {len(PAIRS)} pairs, {args.samples} samples, best of {args.repeat}")
    print(f"dsec-replay (batched)           : {args.samples / t_ours:12.0f} samples/s")
    print(f"baseline (per-sample pin loop)  : {args.samples / t_base:12.0f} samples/s")
    print(f"ratio dsec-replay / baseline    : {t_base / t_ours:12.2f}")
    print(f"max relative energy difference  : {diff:12.2e}")


if __name__ == "__main__":
    main()

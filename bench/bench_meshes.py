"""Benchmark: closest points between a URDF's collision meshes (convex hulls, coal) and a human part.

Prints, per human shape (sphere, capsule), microseconds per query of

* dsec-replay: :func:`dsec_replay.model.meshes.closest_points_batch` (coal called in a loop
  with its objects made once, the checks and the directions on the whole batch);
* baseline: :func:`dsec_replay.model.mesh_reference.closest_points_reference`, the same query
  one sample at a time (new coal objects and numpy checks per sample: the batch before stop 17);

measured in the same run (alternating, best of ``--repeat``), their ratio, and whether the two
gave the same numbers bit for bit (they must). The robot is the Panda of example-robot-data
(``../shared/data``, 17 objects: 9 hulls, 8 boxes) at random joint angles, the human at random
places around it and inside an object at every 4th sample; without ``../shared/data`` the
one-link URDF of ``tests/data/meshes``.

Usage: ``python bench/bench_meshes.py [--samples N] [--repeat R] [--quick]``; exit 2 where the two differ.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from dsec_replay.model.mesh_reference import closest_points_reference
from dsec_replay.model.meshes import closest_points_batch, load_collision_geometry
from dsec_replay.model.robot import RobotModel

ROOT = Path(__file__).resolve().parents[1]
ROBOTS = ROOT.parent / "shared" / "data" / "robots"
PANDA = ROBOTS / "example-robot-data" / "robots" / "panda_description" / "urdf" / "panda.urdf"
TINY = ROOT / "tests" / "data" / "meshes" / "tiny_link4.urdf"
FIELDS = ("robot_point_m", "human_point_m", "distance_m", "direction", "degenerate")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=2000)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--quick", action="store_true", help="500 samples, 2 repeats")
    args = parser.parse_args(argv)
    n, repeat = (500, 2) if args.quick else (args.samples, args.repeat)
    if PANDA.is_file():
        model = RobotModel.from_urdf_file(PANDA, base="fixed")
        geometry = load_collision_geometry(model, PANDA, [ROBOTS])
        robot = f"Panda (example-robot-data), {len(geometry.objects)} objects"
    else:
        model = RobotModel.from_urdf_file(TINY, base="fixed")
        geometry = load_collision_geometry(model, TINY)
        robot = "tests/data/meshes/tiny_link4.urdf, 1 hull (../shared/data absent)"
    rng = np.random.default_rng(0)
    lo = np.asarray(model._model.lowerPositionLimit, dtype=float)
    hi = np.asarray(model._model.upperPositionLimit, dtype=float)
    kin = model.kinematics(rng.uniform(lo, hi, size=(n, model.nv)))
    humans = []
    for k in range(len(geometry.objects)):
        a = rng.uniform([-0.6, -0.6, -0.1], [0.6, 0.6, 1.1], size=(n, 3))
        a[::4] = geometry.object_placement(kin, k)[1][::4]  # inside the object: penetration
        humans.append((a, a + rng.normal(size=(n, 3)) * 0.15))
    print(f"{robot}; {n} samples per object, best of {repeat}\n")
    print("| human | dsec-replay us/query | baseline (per-sample reference) us/query | speed-up | same numbers |")
    print("|---|---|---|---|---|")
    differ = []
    for label, capsule in (("sphere r 0.04 m", False), ("capsule r 0.04 m", True)):
        best = {"batch": float("inf"), "reference": float("inf")}
        same = True
        for _ in range(repeat):
            for name, fn in (("batch", closest_points_batch), ("reference", closest_points_reference)):
                t = time.process_time()
                got = [fn(geometry, kin, k, a, b if capsule else None, 0.04) for k, (a, b) in enumerate(humans)]
                best[name] = min(best[name], time.process_time() - t)
                if name == "batch":
                    batch = got
                else:
                    same = same and all(np.array_equal(getattr(x, f), getattr(y, f))
                                        for x, y in zip(batch, got, strict=True) for f in FIELDS)  # fmt: skip
        queries = n * len(geometry.objects)
        us = {k: v / queries * 1e6 for k, v in best.items()}
        print(f"| {label} | {us['batch']:.1f} | {us['reference']:.1f} | {us['reference'] / us['batch']:.2f}x | "
              f"{'yes, bit for bit' if same else 'NO'} |")  # fmt: skip
        if not same:
            differ.append(label)
    if differ:
        print(f"\nthe batch and the reference differ ({', '.join(differ)}): a defect, exit 2")
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

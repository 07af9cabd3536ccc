"""Recorder write throughput: messages/s and MB/s per format for a 10 s run, with and without camera.

Usage: ``.venv/bin/python bench/bench_recorder.py [--seconds 10] [--repeat 2]``

One ee_hand trial under DSEC-Aware is simulated; its 1 kHz frame is repeated end to end (time
index continued) until it lasts ``--seconds``: the write cost depends on the number and size of
messages, not on their values. Timing covers :func:`dsec_replay.sim.recorder.write_run` (noise
drawing, message building, serialization, writing, the atomic rename); the best of ``--repeat``
runs is printed.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

from dsec_replay.io.readers import open_recording
from dsec_replay.sim.engine import SimResult
from dsec_replay.sim.recorder import FORMATS, write_run

NAMES = {"bag": "run.bag", "ros2": "run_ros2", "mcap": "run.mcap"}


def _tile(frame: pd.DataFrame, seconds: float) -> pd.DataFrame:
    """Repeat a 1 kHz frame end to end until it lasts ``seconds`` (s)."""
    step_ns = int(np.median(np.diff(np.asarray(frame.index, dtype=np.int64))))
    rows = round(seconds * 1e9 / step_ns)
    reps = -(-rows // len(frame))
    big = pd.concat([frame] * reps, ignore_index=True).iloc[:rows]
    big.index = pd.Index(np.arange(rows, dtype=np.int64) * step_ns, name="time_ns")
    return big


def _size(path: Path) -> int:
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file()) if path.is_dir() else path.stat().st_size


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0, help="length of the recorded run (s)")
    ap.add_argument("--repeat", type=int, default=2, help="best of this many writes")
    args = ap.parse_args()

    from dsec_replay.model.collision import default_primitives
    from dsec_replay.model.robot import RobotModel
    from dsec_replay.physics.body_model import load_body_model
    from dsec_replay.sim.runner import run_trial

    model = RobotModel.default()
    run = run_trial("ee_hand", "dsec", model, default_primitives(), load_body_model(), trial=0, seed=0)
    frame = _tile(run.result.frame, args.seconds)
    result = SimResult(frame=frame, contacts=run.result.contacts, pairs=list(run.result.pairs), completed_s=None)
    bodies = [(b.name, b.region, b.radius_m) for b in run.trial.inputs.bodies]
    urdf = (Path(__file__).resolve().parents[1] / "dsec_replay" / "model" / "data" / "ridgeback_6dof.urdf").read_text()
    info = {"scenario": "ee_hand", "controller": "dsec", "trial": 0, "seed": 0, "drawn": run.trial.drawn}
    print(f"run: {args.seconds:.1f} s simulated ({len(frame)} control steps, {len(run.result.pairs)} monitored pairs)")
    print(f"{'format':<6} {'camera':<6} {'messages':>9} {'MB':>8} {'write s':>8} {'msg/s':>9} {'MB/s':>7}")
    with tempfile.TemporaryDirectory() as tmp:
        for camera in (False, True):
            for fmt in FORMATS:
                best = float("inf")
                path = Path(tmp) / NAMES[fmt]
                for _ in range(args.repeat):
                    t0 = time.perf_counter()
                    write_run(result, path, fmt, run_info=info, urdf_text=urdf, bodies=bodies, camera=camera, force=True)
                    best = min(best, time.perf_counter() - t0)
                with open_recording(path) as rec:
                    count = sum(t.count for t in rec.topics.values())
                mb = _size(path) / 1e6
                print(f"{fmt:<6} {camera!s:<6} {count:>9} {mb:>8.2f} {best:>8.3f} {count / best:>9.0f} {mb / best:>7.1f}")


if __name__ == "__main__":
    main()

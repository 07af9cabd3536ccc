"""Large simulated recordings for the reading benchmarks (bench_extract.py, bench_memory.py).

One ee_hand trial under DSEC-Aware is simulated once; its 1 kHz frame is tiled end to end until it
lasts ``seconds`` (as bench_recorder.py does) and written with the simulator's recorder
(:func:`dsec_replay.sim.run_plan.plan_run` / :func:`dsec_replay.sim.recorder.write_plan`: every
topic of the ``ridgeback-6dof`` profile at its real rate). ``camera_kb`` > 0 adds a 15 Hz
``/camera/image/compressed`` topic of random bytes of that size, built lazily per message (the
recorder's own ``camera=True`` holds ~60 kB images in memory; here the file size is set by the
image size, so that a 2 GB file needs not be a 40-minute run).

Usage: ``.venv/bin/python bench/gen_recording.py OUT.bag|OUT.mcap --seconds 20 --camera-kb 0``
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))


def generate(path: Path, seconds: float, camera_kb: float = 0.0, fmt: str | None = None) -> Path:
    """Write the recording at ``path`` (format from the suffix: .bag ROS 1, .mcap MCAP)."""
    from bench_recorder import _tile  # type: ignore[import-not-found]

    from dsec_replay.model.collision import default_primitives
    from dsec_replay.model.robot import RobotModel
    from dsec_replay.physics.body_model import load_body_model
    from dsec_replay.sim.engine import SimResult
    from dsec_replay.sim.recorder import write_plan
    from dsec_replay.sim.run_plan import RATES_HZ, TopicPlan, plan_run, sample_times_ns
    from dsec_replay.sim.runner import run_trial

    model = RobotModel.default()
    run = run_trial("ee_hand", "dsec", model, default_primitives(), load_body_model(), trial=0, seed=0)
    frame = _tile(run.result.frame, seconds)
    result = SimResult(frame=frame, contacts=run.result.contacts, pairs=list(run.result.pairs), completed_s=None)
    bodies = [(b.name, b.region, b.radius_m) for b in run.trial.inputs.bodies]
    urdf = (Path(__file__).resolve().parents[1] / "dsec_replay" / "model" / "data" / "ridgeback_6dof.urdf").read_text()
    info = {"scenario": "ee_hand", "controller": "dsec", "trial": 0, "seed": 0, "drawn": run.trial.drawn}
    plan = plan_run(result, run_info=info, urdf_text=urdf, bodies=bodies)
    if camera_kb > 0:
        t0 = int(min(tp.times_ns[0] for tp in plan.topics if len(tp.times_ns)))
        last = int(np.asarray(frame.index)[-1] - np.asarray(frame.index)[0])
        cam = sample_times_ns(last, RATES_HZ["/camera/image/compressed"]) + t0
        size = int(camera_kb * 1000)
        noise = np.random.default_rng(15).integers(0, 256, size + 4096, dtype=np.uint8)

        def b_cam(f: Any, i: int) -> Any:
            k = (i * 97) % 4096
            return f.types["sensor_msgs/msg/CompressedImage"](
                header=f.header(int(cam[i]), "camera_optical_frame", "/camera/image/compressed"),
                format="jpeg",
                data=noise[k : k + size],
            )

        plan.topics.append(TopicPlan("/camera/image/compressed", "sensor_msgs/msg/CompressedImage", cam, b_cam))
    kind = fmt or {".bag": "bag", ".mcap": "mcap"}[path.suffix]
    return write_plan(plan, path, kind, force=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--camera-kb", type=float, default=0.0)
    args = ap.parse_args()
    p = generate(args.out, args.seconds, args.camera_kb)
    print(p, p.stat().st_size / 1e6, "MB")


if __name__ == "__main__":
    main()

"""Benchmark: simulated seconds per second of the closed-loop simulator, compiled vs reference.

For each scenario of the fixtures (``dsec_replay/sim/data/scenarios.toml``: ee_hand,
elbow_body, platform_foot, unexpected_obstacle, guidance, wall_slide) and each controller (fi,
bec, dsec), on the default model at the paper's 1 kHz control rate:

* ``reference``: trial 0 with ``SimConfig(kernel="reference")``, the plain-Python numpy engine
  (the engine before the compiled step: the baseline, measured in the same run);
* ``compiled``: trial 0 with the default compiled step (sim/kernel.py), after one warm-up run
  (numba loads or compiles the kernel once per process), best of ``--repeat`` (3);
* ``batch``: trials 0..N-1 (``--batch``) through ``Simulator.run_batch``; per-trial throughput;
* ``callbacks``: trial 0 through the compiled step with the scenario's inputs and paths as plain
  callables (``SimInputs.as_callbacks``): the Python loop around the compiled step calling them
  per step, what every scripted run did before stop 15 tabulated them, with one more Python call
  per path and step (a lambda around the path object): the baseline of the compiled loop,
  measured in the same run; the frames must be equal, checked on the way.

Then the counterfactual replays of ``analyze`` (``--replays``: the bundled guidance and ee_hand
fixtures by default), each controller replayed from the recording as ``analyze`` does (the
recorded inputs computed once, as tables): the whole control loop compiled
(``sim/kernel_loop.py``, the default) against the Python loop around the compiled step
(``compiled.FUSED = False``, its reference: the baseline, measured in the same run), best of
``--repeat``; the two must give the same frames (checked on the way).

Each figure is simulated s per wall s ("x real time") and per CPU s of the process (the machine
here is shared: CPU time is what one core delivers; wall time includes waiting for it). The
reference's deviation is checked on the way: the largest relative difference of a contact's peak
force (and of every logged column, relative to its range) between compiled and reference, which
the issue bounds at 1 %. Guidance-type runs are capped at ``--cap-s`` simulated seconds to keep the
reference short (the throughput is that of the first seconds, contacts included).

Usage: ``python bench/bench_sim.py [--batch 8] [--cap-s 4] [--scenarios ee_hand,guidance] [--replays FILES]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import gc
import os
import time

import numpy as np

from dsec_replay.model.collision import default_primitives
from dsec_replay.model.robot import RobotModel
from dsec_replay.physics.body_model import load_body_model
from dsec_replay.physics.params import LawParams
from dsec_replay.sim.engine import CONTROLLERS, SimConfig, SimInputs, SimResult, Simulator
from dsec_replay.sim.runner import region_table
from dsec_replay.sim.scenarios import build_inputs, load_scenarios


def _inputs(scenario: str, trials: range, cap_s: float) -> list[SimInputs]:
    model, body = RobotModel.default(), load_body_model()
    out = []
    for t in trials:
        inp = build_inputs(scenario, model, body, trial=t, seed=0).inputs
        out.append(dataclasses.replace(inp, duration_s=min(cap_s, inp.duration_s)))
    return out


def _timed(sim: Simulator, batch: list[SimInputs], repeat: int = 1) -> tuple[float, float, list[SimResult]]:
    """Best wall and CPU time (s) over ``repeat`` runs (a garbage collection before each: the
    reference leaves millions of objects behind), and the results."""
    best_w, best_c = np.inf, np.inf
    results: list[SimResult] = []
    for _ in range(repeat):
        gc.collect()
        wall, cpu = time.perf_counter(), time.process_time()
        results = sim.run_batch(batch)
        best_w, best_c = min(best_w, time.perf_counter() - wall), min(best_c, time.process_time() - cpu)
    return best_w, best_c, results


def _deviation(a: SimResult, b: SimResult) -> tuple[float, float]:
    """(largest relative peak-force difference over contacts, largest column error / column range)."""
    pa, pb = a.contacts["peak_force_n"].to_numpy(), b.contacts["peak_force_n"].to_numpy()
    peak = float(np.max(np.abs(pa - pb) / np.maximum(np.abs(pb), 1e-9))) if len(pa) == len(pb) and len(pa) else 0.0
    if len(pa) != len(pb):
        peak = float("inf")
    n = min(len(a.frame), len(b.frame))
    x, y = a.frame.to_numpy()[:n], b.frame.to_numpy()[:n]
    col = float(np.max(np.max(np.abs(x - y), axis=0) / np.maximum(np.max(np.abs(y), axis=0), 1e-3)))
    return peak, col


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, default=8, help="trials per batch (compiled)")
    parser.add_argument("--cap-s", type=float, default=4.0, help="cap on simulated time per run (s)")
    parser.add_argument("--repeat", type=int, default=3, help="compiled runs: best of this many")
    parser.add_argument("--scenarios", default=",".join(load_scenarios()), help="comma-separated scenarios")
    parser.add_argument("--replays", default="guidance_dsec_t000.mcap,ee_hand_dsec_t000.bag",
                        help="comma-separated recordings of fixtures/ to replay ('' for none)")  # fmt: skip
    args = parser.parse_args(argv)
    model, prims, body = RobotModel.default(), default_primitives(), load_body_model()
    law = LawParams()
    table = region_table(body, law, model.total_mass_kg)
    print(f"Simulator: simulated s per wall s and per CPU s (default model, 1 kHz control, runs capped at {args.cap_s} s; "
          f"batch = {args.batch} trials; {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f} at start)")  # fmt: skip
    print()
    print("| Scenario | Controller | sim s | reference x RT (wall / CPU) | compiled x RT (wall / CPU) | "
          "compiled / reference (CPU) | batch x RT per trial (wall / CPU) | callbacks x RT (CPU) | compiled / callbacks (CPU) | "
          "peak-force deviation | max column deviation |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    worst = 0.0
    ratios: list[float] = []
    callback_ratios: list[float] = []
    slowest = np.inf
    for scenario in args.scenarios.split(","):
        runs = _inputs(scenario, range(args.batch), args.cap_s)
        for controller in CONTROLLERS:
            compiled = Simulator(model, prims, SimConfig(controller=controller, law=law), table)
            reference = Simulator(model, prims, SimConfig(controller=controller, law=law, kernel="reference"), table)
            compiled.run(runs[0])  # warm-up: numba loads (or compiles) the kernel once per process
            w_r, c_r, [res_r] = _timed(reference, runs[:1])
            w_c, c_c, [res_c] = _timed(compiled, runs[:1], args.repeat)
            w_b, c_b, many = _timed(compiled, runs, args.repeat)
            _, c_p, [res_p] = _timed(compiled, [runs[0].as_callbacks()], args.repeat)
            if not res_p.frame.equals(res_c.frame):
                raise SystemExit(f"{scenario}/{controller}: the compiled loop's frame differs from the callbacks'")
            callback_ratios.append(c_p / c_c)
            sim_s = len(res_c.frame) * 1e-3
            sim_b = sum(len(r.frame) for r in many) * 1e-3
            peak, col = _deviation(res_c, res_r)
            worst = max(worst, peak)
            ratios.append(c_r / c_c)
            slowest = min(slowest, sim_s / c_c)
            print(f"| {scenario} | {controller} | {sim_s:.2f} | {sim_s / w_r:.2f} / {sim_s / c_r:.2f} | "
                  f"{sim_s / w_c:.1f} / {sim_s / c_c:.1f} | {c_r / c_c:.0f}x | {sim_b / w_b:.1f} / {sim_b / c_b:.1f} | "
                  f"{sim_s / c_p:.1f} | {c_p / c_c:.2f}x | {peak:.1e} | {col:.1e} |")  # fmt: skip
    print()
    print(f"Compiled vs reference (CPU): median {np.median(ratios):.0f}x, min {np.min(ratios):.0f}x; "
          f"slowest compiled case {slowest:.1f}x real time (CPU); largest peak-force deviation {worst:.1e} "
          f"({'within' if worst <= 0.01 else 'OUTSIDE'} the 1 % bound); compiled loop vs callbacks per step (CPU): "
          f"median {np.median(callback_ratios):.2f}x, min {np.min(callback_ratios):.2f}x")  # fmt: skip
    names = [n for n in args.replays.split(",") if n]
    if names:
        _replays(names, args.repeat)
    return 0


def _replays(names: list[str], repeat: int) -> None:
    """The counterfactual replays of fixture recordings: the compiled loop against the Python loop."""
    from pathlib import Path

    from dsec_replay.io.profile import load_profile
    from dsec_replay.io.readers import open_recording
    from dsec_replay.io.runtable_build import build_run_table
    from dsec_replay.metrics.completion import Target
    from dsec_replay.sim import compiled
    from dsec_replay.sim import counterfactual as cf

    fixtures = Path(__file__).resolve().parents[1] / "fixtures"
    model, prims, body = RobotModel.default(), default_primitives(), load_body_model()
    print()
    print("Counterfactual replays of recordings (as `analyze` runs them: recorded inputs as tables): simulated s per "
          "CPU s, the whole loop compiled against the Python loop around the compiled step (its reference)")  # fmt: skip
    print()
    print("| Recording | Controller | sim s | Python loop x RT (CPU) | compiled loop x RT (CPU) | compiled / Python loop | same frames |")
    print("|---|---|---|---|---|---|---|")
    for name in names:
        path = fixtures / name
        if not path.exists():
            print(f"| {name} | missing: `make fixtures` | | | | | |")
            continue
        rt = build_run_table(open_recording(path), load_profile("ridgeback-6dof"))
        guidance = name.startswith("guidance")
        rec = cf.recorded_inputs(rt, model, body, prims)
        target = None
        if guidance:
            end = rec.ee[-1]  # type: ignore[index]  # the recorded tool's end
            target = Target((float(end[0]), float(end[1]), float(end[2])), 0.05, None, "bench")
        kwargs = {"target": target, "synchronize": guidance, "sustained": guidance}
        inputs = cf.replay_inputs(rt, model, body, prims, **kwargs)  # type: ignore[arg-type]
        for controller in CONTROLLERS:
            times: dict[bool, float] = {}
            frames = {}
            for fused in (True, False):
                compiled.FUSED = fused
                cf.replay(rt, model, prims, body, [controller], recorded=inputs, **kwargs)  # type: ignore[arg-type]  # warm-up
                best = np.inf
                for _ in range(repeat):
                    gc.collect()
                    t0 = time.process_time()
                    (res,) = cf.replay(rt, model, prims, body, [controller], recorded=inputs, **kwargs)  # type: ignore[arg-type]
                    best = min(best, time.process_time() - t0)
                times[fused], frames[fused] = best, res.frame
            compiled.FUSED = True
            sim_s = (int(frames[True].index[-1]) - int(frames[True].index[0])) * 1e-9
            same = frames[True].equals(frames[False])
            print(f"| {name} | {controller} | {sim_s:.2f} | {sim_s / times[False]:.1f} | {sim_s / times[True]:.1f} | "
                  f"{times[False] / times[True]:.2f}x | {'yes' if same else 'NO'} |")  # fmt: skip


if __name__ == "__main__":
    raise SystemExit(main())

"""Benchmark: simulated seconds per wall second of the closed-loop simulator.

For each controller (fi, bec, dsec) on the default model and each scenario (ee_hand, guidance):

* single: trial 0 alone (``Simulator.run_batch`` with one run);
* batch: trials 0..N-1 (N = 16 by default) in one lockstep batch; the throughput is per trial,
  i.e. the sum of the trials' simulated seconds over the batch's wall time.

The simulated time of a run is its logged span (collision runs stop 0.3 s after the first
contact; guidance runs stop 0.2 s after completion, or are cut at ``--guidance-s`` simulated
seconds to keep the benchmark short: the throughput is that of the first seconds of the task,
which include the contact with the dummy). The settings are those of ``run_trials`` (1 kHz
control, at most 100 contact substeps, omega h <= 0.01).

As a by-product the benchmark checks that trial 0 simulated alone and inside the batch gives a
bit-identical result table (the engine's lockstep claim) and prints the verdict.

Usage: ``python bench/bench_sim.py [--batch 16] [--guidance-s 6] [--repeat 1]``. Runs in one process.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np

from dsec_replay.model.collision import default_primitives
from dsec_replay.model.robot import RobotModel
from dsec_replay.physics.iso15066 import load_body_model
from dsec_replay.physics.params import LawParams
from dsec_replay.sim.engine import CONTROLLERS, SimConfig, SimInputs, SimResult, Simulator
from dsec_replay.sim.runner import region_table
from dsec_replay.sim.scenarios import build_inputs

SCENARIOS = ("ee_hand", "guidance")


def _simulated_s(result: SimResult, dt_s: float) -> float:
    """Simulated span (s) of a run: number of logged control steps times the period."""
    return len(result.frame) * dt_s


def _inputs(scenario: str, trials: range, cap_s: float | None) -> list[SimInputs]:
    """Inputs of ``trials`` of ``scenario`` (seed 0), their duration capped at ``cap_s`` (s) if given."""
    model, body = RobotModel.default(), load_body_model()
    out: list[SimInputs] = []
    for t in trials:
        inp = build_inputs(scenario, model, body, trial=t, seed=0).inputs
        if cap_s is not None and inp.duration_s > cap_s:
            inp = dataclasses.replace(inp, duration_s=cap_s)
        out.append(inp)
    return out


def _timed(sim: Simulator, batch: list[SimInputs], repeat: int) -> tuple[float, list[SimResult]]:
    """Best wall time (s) over ``repeat`` runs of the batch, and the results of the last run."""
    best = np.inf
    results: list[SimResult] = []
    for _ in range(repeat):
        start = time.perf_counter()
        results = sim.run_batch(batch)
        best = min(best, time.perf_counter() - start)
    return float(best), results


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, default=16, help="trials in the lockstep batch")
    parser.add_argument("--guidance-s", type=float, default=6.0, help="cap on simulated guidance time (s); 0: none")
    parser.add_argument("--repeat", type=int, default=1, help="repeat each measurement, keep the best")
    args = parser.parse_args(argv)
    model, prims, body = RobotModel.default(), default_primitives(), load_body_model()
    law = LawParams()
    cap = args.guidance_s if args.guidance_s > 0 else None
    rows: list[tuple[str, str, float, float, float, float, bool]] = []
    identical_all = True
    for scenario in SCENARIOS:
        batch_inputs = _inputs(scenario, range(args.batch), cap if scenario == "guidance" else None)
        for controller in CONTROLLERS:
            config = SimConfig(controller=controller, law=law)
            sim = Simulator(model, prims, config, region_table(body, law, model.total_mass_kg))
            wall_1, single = _timed(sim, batch_inputs[:1], args.repeat)
            wall_n, many = _timed(sim, batch_inputs, args.repeat)
            sim_1 = _simulated_s(single[0], config.dt_s)
            sim_n = sum(_simulated_s(r, config.dt_s) for r in many)
            a, b = single[0].frame, many[0].frame
            identical = a.shape == b.shape and bool(np.array_equal(a.to_numpy(), b.to_numpy(), equal_nan=True))
            identical = identical and single[0].contacts.equals(many[0].contacts)
            identical_all &= identical
            rows.append((scenario, controller, sim_1, wall_1, sim_n, wall_n, identical))
    print(f"Simulated seconds per wall second (default model, 1 kHz control; batch = {args.batch} trials in lockstep, "
          f"per-trial throughput; guidance capped at {cap} s simulated)")  # fmt: skip
    print()
    print("| Scenario | Controller | Single: sim s | wall s | sim s / wall s | Batch: sim s (sum) | wall s | "
          "sim s / wall s | Batch / single | Trial 0 identical |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|---|---|")
    for scenario, controller, sim_1, wall_1, sim_n, wall_n, identical in rows:
        r1 = sim_1 / wall_1
        rn = sim_n / wall_n
        print(f"| {scenario} | {controller} | {sim_1:.2f} | {wall_1:.2f} | {r1:.3f} | {sim_n:.2f} | {wall_n:.2f} | "
              f"{rn:.3f} | {rn / r1:.2f}x | {'yes' if identical else 'NO'} |")  # fmt: skip
    print()
    print(f"Single and batched trial 0 bit-identical in every case: {'yes' if identical_all else 'NO'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

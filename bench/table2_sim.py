"""Measured counterparts of the paper's Tables II and III, with the ablation and a sensitivity sweep.

Runs, with the derived default parameters (``dsec_replay/physics/params.py``: E_min = (f F_T)^2/(2k)
with f = 0.5, E_max = 1/2 M v_top^2, lambda per region from the tracking error, E_BEC = 1/2 M v_red^2)
and seed 0:

* the 4 collision scenarios (``COLLISION_SCENARIOS``), 30 trials each, under fixed impedance
  (``fi``), BEC (``bec``), DSEC-Aware (``dsec``) and the ablation ``bec-distance`` (BEC whose
  total-energy bound is DSEC's distance-dependent bound of the most critical pair,
  ``LawParams(bec_bound="distance")``);
* the guidance task under fi, bec, bec-distance and dsec (completion time, s);
* DSEC-Aware on the ``--sens-scenarios`` (default: all 4 collision scenarios) for
  ``contact_force_fraction`` f in ``SENS_FRACTIONS`` = (0.05, 0.1, 0.15, 0.25, 0.5), f a fraction of
  the region's transient limit F_T (E_min = (f F_T)^2 / (2 k), J). The default f = 0.5 reuses the
  first ``--sens-trials`` trials of the main DSEC runs (a trial's result does not depend on its
  batch). For each scenario, the improvement (BEC - DSEC)/BEC, with the BEC mean of the main table,
  is interpolated linearly in f to give the f that reproduces the paper's 58 % (Table III, 58.04 %)
  and the paper's own Table II value of that row, or "not reached in the range".

The Markdown header lists the derived parameter values: E_max and E_BEC from
``LawParams().resolve(M)``, and ``LawParams.derivation(region)`` of every body region the
scenarios contain (read from the scenario data).

Jobs are (scenario, variant[, f]) batches spread over a ProcessPoolExecutor (``--workers``, default 2). The
result is a Markdown document printed to stdout and, with ``--out PATH``, written to PATH.

Usage: ``python bench/table2_sim.py [--trials 30] [--guidance-trials 30] [--sens-trials 10]
[--sens-scenarios ee_hand,platform_foot] [--out FILE]``.
"""

from __future__ import annotations

import argparse
import datetime as dt
import itertools
import math
import sys
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dsec_replay.model.collision import default_primitives
from dsec_replay.model.robot import RobotModel
from dsec_replay.physics.body_model import load_body_model
from dsec_replay.physics.params import DEFAULT_CONTACT_FORCE_FRACTION, LawParams
from dsec_replay.sim.evaluate import TrialSummary, summarize
from dsec_replay.sim.runner import TrialRun, run_trials
from dsec_replay.sim.scenarios import COLLISION_SCENARIOS, load_scenarios

#: variant name -> (controller, LawParams changes)
VARIANTS: dict[str, tuple[str, dict[str, object]]] = {
    "fi": ("fi", {}),
    "bec": ("bec", {}),
    "bec-distance": ("bec", {"bec_bound": "distance"}),
    "dsec": ("dsec", {}),
}
COLLISION_VARIANTS = ("fi", "bec", "bec-distance", "dsec")
GUIDANCE_VARIANTS = ("fi", "bec", "bec-distance", "dsec")
SENS_SCENARIOS = COLLISION_SCENARIOS
#: f in E_min = (f F_T)^2 / (2k), a fraction of the transient limit F_T (f = 0.5: the impact at the bound is F_QS).
SENS_FRACTIONS = (0.05, 0.1, 0.15, 0.25, 0.5)
#: The paper's overall DSEC-over-BEC improvement (%), Table III / abstract: 58.04 %.
PAPER_GAIN_PCT = 58.0

#: Paper, Table II: peak impact force (N), mean and std, FI / BEC / DSEC, and DSEC's improvement over BEC (%).
PAPER_TABLE2: dict[str, tuple[tuple[float, float], tuple[float, float], tuple[float, float], float]] = {
    "ee_hand": ((175.2, 15.3), (95.8, 8.1), (40.1, 2.5), 58.1),
    "elbow_body": ((190.4, 18.9), (105.1, 9.7), (45.3, 3.1), 56.9),
    "platform_foot": ((250.1, 25.1), (140.6, 15.2), (62.5, 5.4), 55.5),
    "unexpected_obstacle": ((165.7, 14.5), (90.3, 7.8), (38.6, 2.9), 57.3),
}
#: Paper, Table III: guidance completion time (s), BEC and DSEC, and the improvement (%).
PAPER_TABLE3 = ((15.6, 2.1), (8.2, 0.5), 47.4)


@dataclass(frozen=True)
class Job:
    """One batch: a scenario under one variant, ``trials`` trials, optional f override."""

    scenario: str
    variant: str
    trials: int
    force_fraction: float | None = None


def _progress(run: TrialRun) -> float:
    """Guidance: fraction of the task distance the dummy travelled by the end of the run (1.0 = at target)."""
    dist = run.trial.task_distance_m
    col = run.result.frame["dummy_x"].to_numpy()
    if dist is None or not dist > 0.0 or col.size == 0:
        return math.nan
    return float((col[-1] - col[0]) / dist)


def _run(job: Job) -> tuple[Job, list[TrialSummary], float, list[float]]:
    """Simulate one job; returns its summaries, the wall time (s) and the guidance progress per trial."""
    controller, changes = VARIANTS[job.variant]
    law = LawParams().with_changes(**changes)
    if job.force_fraction is not None:
        law = law.with_changes(contact_force_fraction=job.force_fraction)
    start = time.perf_counter()
    runs = run_trials(
        job.scenario,
        controller,  # type: ignore[arg-type]
        RobotModel.default(),
        default_primitives(),
        load_body_model(),
        range(job.trials),
        seed=0,
        law=law,
        batch_size=30,
    )
    wall = time.perf_counter() - start
    progress = [_progress(r) for r in runs] if job.scenario == "guidance" else []
    return job, [summarize(r.result) for r in runs], wall, progress


def _ms(values: Sequence[float | None], digits: int = 1) -> str:
    """'mean ± std' (sample std, ddof=1) of finite values, with the count if some are missing."""
    arr = np.asarray([v for v in values if v is not None and math.isfinite(v)], dtype=float)
    if arr.size == 0:
        return "n/a"
    std = float(np.std(arr, ddof=1)) if arr.size > 1 else 0.0
    text = f"{float(np.mean(arr)):.{digits}f} ± {std:.{digits}f}"
    if arr.size < len(values):
        text += f" ({arr.size}/{len(values)})"
    return text


def _mean(values: Sequence[float | None]) -> float:
    """Mean of the finite values (nan if none)."""
    arr = np.asarray([v for v in values if v is not None and math.isfinite(v)], dtype=float)
    return float(np.mean(arr)) if arr.size else math.nan


def _peaks(s: list[TrialSummary]) -> list[float | None]:
    """Peak human contact force (N) of every trial."""
    return [x.peak_impact_force_n for x in s]


def _peak_cell(s: list[TrialSummary]) -> str:
    """Mean ± std over all trials (0 N where no human contact happened), and over contact trials when some had none."""
    text = _ms(_peaks(s))
    hit = [x.peak_impact_force_n for x in s if x.first_contact_s is not None]
    if len(hit) < len(s):
        text += f" [contact in {len(hit)}/{len(s)}; over those: {_ms(hit) if hit else 'n/a'}]"
    return text


def _gain(bec: float, dsec: float) -> str:
    """(BEC - DSEC) / BEC in %."""
    if not (math.isfinite(bec) and math.isfinite(dsec)) or bec <= 0.0:
        return "n/a"
    return f"{100.0 * (bec - dsec) / bec:.1f}"


def _scenario_regions(scenarios: Sequence[str]) -> dict[str, list[str]]:
    """ISO region id -> the scenarios (of those given) with a body part in that region (scenario data order)."""
    data = load_scenarios()
    regions: dict[str, list[str]] = {}
    for sc in scenarios:
        for body in data.get(sc, {}).get("body", []):
            rid = body.get("region")
            if rid:
                regions.setdefault(str(rid), [])
                if sc not in regions[rid]:
                    regions[rid].append(sc)
    return regions


def _derived_header(scenarios: Sequence[str]) -> list[str]:
    """Markdown lines: the derived law parameters of the default model and every region the scenarios use."""
    model = RobotModel.default()
    body_model = load_body_model()
    law = LawParams().resolve(model.total_mass_kg)
    out = [
        "### Derived parameter values used (`LawParams().resolve(M)`, `LawParams.derivation(region)`)",
        "",
        (
            f"Robot total mass M = {model.total_mass_kg:.2f} kg; f = {law.contact_force_fraction} of F_T "
            f"(contact_force_fraction); v_top = {law.top_speed_mps} m/s → E_max = ½ M v_top² = {law.e_max_j:.2f} J; "
            f"v_red = {law.reduced_speed_mps} m/s → E_BEC = ½ M v_red² = {law.bec_bound_value_j:.2f} J; "
            f"tracking error δ = {law.tracking_error_m} m."
        ),
        "",
        (
            "| Region | Scenarios | F_T (N) | k (N/m) | E_T = F_T²/2k (J) | E_min = (f F_T)²/2k (J) | f F_T (N) "
            "| λ (1/m) | Ē(δ) (J) | Braking distance at v_red (m) |"
        ),
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for rid, used in _scenario_regions(scenarios).items():
        d = law.derivation(body_model.region(rid))
        brake = d["braking_distance_at_reduced_speed_m"]
        out.append(
            f"| {rid} | {', '.join(used)} | {d['f_t_n']:.0f} | {d['k_npm']:.0f} | {d['e_t_j']:.3f} | {d['e_min_j']:.3f} "
            f"| {law.contact_force_fraction * d['f_t_n']:.0f} | {d['decay_per_m']:.3f} | "
            f"{d['bound_at_tracking_error_j']:.3f} | {'n/a' if brake is None else f'{brake:.3f}'} |"
        )
    out.append("")
    return out


def _gain_pct(bec: float, dsec: float) -> float:
    """(BEC - DSEC) / BEC in % (nan if undefined)."""
    if not (math.isfinite(bec) and math.isfinite(dsec)) or bec <= 0.0:
        return math.nan
    return 100.0 * (bec - dsec) / bec


def _crossings(fs: Sequence[float], gains: Sequence[float], target: float) -> list[float]:
    """Every f where the piecewise-linear interpolation of gain(f) through the measured points equals target."""
    pts = sorted((f, g) for f, g in zip(fs, gains, strict=True) if math.isfinite(g))
    found: list[float] = []
    for (f0, g0), (f1, g1) in itertools.pairwise(pts):
        if g0 == target:
            found.append(f0)
        elif (g0 - target) * (g1 - target) < 0.0:
            found.append(f0 + (target - g0) * (f1 - f0) / (g1 - g0))
    if pts and pts[-1][1] == target:
        found.append(pts[-1][0])
    return found


def _f_text(fs: Sequence[float], gains: Sequence[float], target: float) -> str:
    """The interpolated f reproducing target % (all crossings), or 'not reached in the range'."""
    hits = _crossings(fs, gains, target)
    return ", ".join(f"{f:.3f}" for f in hits) if hits else "not reached in the range"


def render(results: dict[tuple[str, str, float | None], list[TrialSummary]], progress: dict[str, list[float]],
           args: argparse.Namespace, wall_s: float) -> str:  # fmt: skip
    """The Markdown document."""
    out: list[str] = []
    now = dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M UTC")
    out.append(f"Generated {now} by `{' '.join(['.venv/bin/python', 'bench/table2_sim.py', *sys.argv[1:]])}` "
               f"(seed 0; wall time {wall_s:.0f} s on {args.workers} workers).")  # fmt: skip
    out.append("")
    out.extend(_derived_header([*COLLISION_SCENARIOS, "guidance"]))
    out.append(f"### Peak impact force (N), {args.trials} trials per cell, mean ± std (sample std)")
    out.append("")
    out.append("A trial without human contact counts as 0 N (as in the tests); such cells also give the mean over the "
               "trials with contact. DSEC vs BEC = (BEC − DSEC)/BEC and DSEC vs FI = (FI − DSEC)/FI of the all-trial "
               "means; the paper's DSEC vs FI is computed the same way from its Table II means.")  # fmt: skip
    out.append("")
    out.append("| Scenario | FI | BEC | BEC-distance (ablation) | DSEC | DSEC vs BEC | DSEC vs FI | "
               "Paper FI | Paper BEC | Paper DSEC | Paper DSEC vs BEC | Paper DSEC vs FI |")  # fmt: skip
    out.append("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for sc in COLLISION_SCENARIOS:
        cells = {v: results[(sc, v, None)] for v in COLLISION_VARIANTS}
        pf, pb, pd_, pg = PAPER_TABLE2[sc]
        dsec = _mean(_peaks(cells["dsec"]))
        out.append(
            f"| {sc} | " + " | ".join(_peak_cell(cells[v]) for v in COLLISION_VARIANTS)
            + f" | {_gain(_mean(_peaks(cells['bec'])), dsec)} % | {_gain(_mean(_peaks(cells['fi'])), dsec)} % "
            + f"| {pf[0]} ± {pf[1]} | {pb[0]} ± {pb[1]} | {pd_[0]} ± {pd_[1]} | {pg} % | {_gain(pf[0], pd_[0])} % |"
        )  # fmt: skip
    out.append("")
    out.append("### Decomposition of the gain over BEC (mean peak force)")
    out.append("")
    out.append("| Scenario | BEC → BEC-distance (bound) | BEC-distance → DSEC (directionality) | BEC → DSEC (total) |")
    out.append("|---|---|---|---|")
    for sc in COLLISION_SCENARIOS:
        b = _mean(_peaks(results[(sc, "bec", None)]))
        bd = _mean(_peaks(results[(sc, "bec-distance", None)]))
        d = _mean(_peaks(results[(sc, "dsec", None)]))
        out.append(f"| {sc} | {b - bd:+.1f} N ({_gain(b, bd)} %) | {bd - d:+.1f} N ({_gain(bd, d)} %) | "
                   f"{b - d:+.1f} N ({_gain(b, d)} %) |")  # fmt: skip
    out.append("")
    out.append("Percentages are relative to the left-hand controller of each arrow.")
    out.append("")
    out.append("### Impact speed and energy ratio")
    out.append("")
    out.append("Impact speed: relative normal speed (m/s) at the first human contact (trials without contact excluded, "
               "count shown). Max E/Ē: the largest directional energy over its DSEC bound over all monitored pairs "
               "and all steps of a run, then the mean ± std over trials (a ratio > 1 means the run was above the "
               "DSEC bound at some step). Contact: trials with a human contact.")  # fmt: skip
    out.append("")
    out.append("| Scenario | Controller | Impact speed (m/s) | Max E/Ē | Contact | Steps over bound (DSEC check) |")
    out.append("|---|---|---|---|---|---|")
    for sc in COLLISION_SCENARIOS:
        for v in COLLISION_VARIANTS:
            s = results[(sc, v, None)]
            hits = sum(1 for x in s if x.first_contact_s is not None)
            speeds = [x.impact_speed_mps for x in s if x.impact_speed_mps is not None]
            over = sum(x.steps_over_bound for x in s)
            out.append(f"| {sc} | {v} | {_ms(speeds, 3)} | {_ms([x.max_energy_ratio for x in s], 2)} | "
                       f"{hits}/{len(s)} | {over} |")  # fmt: skip
    out.append("")
    out.append(f"### Guidance task: completion time (s), {args.guidance_trials} trials")
    out.append("")
    out.append("Completed: trials whose dummy reached the target within the scenario's 25 s; the completion time is "
               "over those. Progress: dummy travel at the end of the run over the task distance.")  # fmt: skip
    out.append("")
    out.append("| Controller | Completion time (s) | Completed | Progress | Peak force on hand/chest (N) | Max E/Ē | Paper |")
    out.append("|---|---|---|---|---|---|---|")
    paper = {"bec": f"{PAPER_TABLE3[0][0]} ± {PAPER_TABLE3[0][1]}", "dsec": f"{PAPER_TABLE3[1][0]} ± {PAPER_TABLE3[1][1]}",
             "fi": "—", "bec-distance": "—"}  # fmt: skip
    for v in GUIDANCE_VARIANTS:
        s = results[("guidance", v, None)]
        done = [x.completed_s for x in s if x.completed_s is not None]
        out.append(f"| {v} | {_ms(done, 2) if done else 'n/a'} | {len(done)}/{len(s)} | {_ms(progress.get(v, []), 3)} | "
                   f"{_ms(_peaks(s))} | "
                   f"{_ms([x.max_energy_ratio for x in s], 2)} | {paper[v]} |")  # fmt: skip
    tb = _mean([x.completed_s for x in results[("guidance", "bec", None)]])
    td = _mean([x.completed_s for x in results[("guidance", "dsec", None)]])
    out.append("")
    out.append(f"DSEC vs BEC completion time ((BEC − DSEC)/BEC over completed trials): {_gain(tb, td)} % "
               f"(paper: {PAPER_TABLE3[2]} %).")  # fmt: skip
    out.append("")
    sens = [sc for sc in args.sens_scenarios if sc in COLLISION_SCENARIOS]
    fs = list(SENS_FRACTIONS)
    out.append(f"### Sensitivity: DSEC mean peak force (N) vs contact_force_fraction f (fraction of F_T), "
               f"{args.sens_trials} trials")  # fmt: skip
    out.append("")
    out.append(f"E_min = (f F_T)²/(2k); λ is re-derived for each f (Ē(δ) = E_T). The f = {DEFAULT_CONTACT_FORCE_FRACTION} "
               f"column (the default) is the first {args.sens_trials} trials of the main DSEC runs. Below each force: "
               "the improvement (BEC − DSEC)/BEC against the BEC mean of the main table "
               f"({args.trials} trials). The last two columns interpolate that improvement linearly in f between "
               f"the measured points: the f that gives the paper's overall {PAPER_GAIN_PCT:.0f} % and the f that "
               "gives the paper's own Table II value of the row.")  # fmt: skip
    out.append("")
    out.append("| Scenario | " + " | ".join(f"f = {f}" for f in fs) + f" | f for {PAPER_GAIN_PCT:.0f} % | f for paper row |")
    out.append("|---|" + "---|" * (len(fs) + 2))
    for sc in sens:
        bec = _mean(_peaks(results[(sc, "bec", None)]))
        cells, gains = [], []
        for f in fs:
            key = (sc, "dsec", f)
            s = results[key] if key in results else results[(sc, "dsec", None)][: args.sens_trials]
            g = _gain_pct(bec, _mean(_peaks(s)))
            gains.append(g)
            cells.append(f"{_ms(_peaks(s))} ({'n/a' if not math.isfinite(g) else f'{g:.1f} %'})")
        row_target = PAPER_TABLE2[sc][3]
        out.append(f"| {sc} | " + " | ".join(cells) + f" | {_f_text(fs, gains, PAPER_GAIN_PCT)} | "
                   f"{_f_text(fs, gains, row_target)} ({row_target} %) |")  # fmt: skip
    out.append("")
    for sc in sens:
        bec = _mean(_peaks(results[(sc, "bec", None)]))
        gains = []
        for f in fs:
            key = (sc, "dsec", f)
            s = results[key] if key in results else results[(sc, "dsec", None)][: args.sens_trials]
            gains.append(_gain_pct(bec, _mean(_peaks(s))))
        out.append(f"f reproducing {PAPER_GAIN_PCT:.0f} % on {sc}: {_f_text(fs, gains, PAPER_GAIN_PCT)}.")
    out.append("")
    return "\n".join(out)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=30, help="trials per collision cell")
    parser.add_argument("--guidance-trials", type=int, default=30, help="trials per guidance cell")
    parser.add_argument("--sens-trials", type=int, default=10, help="trials per sensitivity cell")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--sens-scenarios", type=lambda t: tuple(x for x in t.split(",") if x),
                        default=SENS_SCENARIOS, help="comma-separated collision scenarios of the sensitivity sweep")
    parser.add_argument("--out", type=Path, default=None, help="write the Markdown here as well")
    args = parser.parse_args(argv)
    unknown = [sc for sc in args.sens_scenarios if sc not in COLLISION_SCENARIOS]
    if unknown:
        parser.error(f"unknown sensitivity scenario(s) {', '.join(unknown)} (use {', '.join(COLLISION_SCENARIOS)})")
    if args.sens_trials > args.trials:
        parser.error("--sens-trials must not exceed --trials (the default-f cells reuse the main DSEC runs)")
    jobs = [Job("guidance", v, args.guidance_trials) for v in ("bec-distance", "bec", "dsec", "fi")]
    # the default f's cells reuse the first sens_trials trials of the main DSEC runs
    # (a trial's result does not depend on its batch); the slowest (smallest f) first
    jobs += [Job(sc, "dsec", args.sens_trials, f) for f in SENS_FRACTIONS if f != DEFAULT_CONTACT_FORCE_FRACTION
             for sc in args.sens_scenarios]  # fmt: skip
    jobs += [Job(sc, v, args.trials) for sc in COLLISION_SCENARIOS for v in COLLISION_VARIANTS]
    start = time.perf_counter()
    results: dict[tuple[str, str, float | None], list[TrialSummary]] = {}
    progress: dict[str, list[float]] = {}
    with ProcessPoolExecutor(args.workers) as pool:
        for job, summaries, wall, prog in pool.map(_run, jobs):
            results[(job.scenario, job.variant, job.force_fraction)] = summaries
            if prog:
                progress[job.variant] = prog
            print(f"done {job.scenario} {job.variant} f={job.force_fraction} ({wall:.0f} s)", file=sys.stderr, flush=True)
    text = render(results, progress, args, time.perf_counter() - start)
    print(text)
    if args.out is not None:
        args.out.write_text(text + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""The simulator on the paper's scenarios: convergence, the DSEC guarantee, the paper's claims.

The 30-trial batches are computed once per test session (two worker processes) and shared by
the tests that need them.
"""

from __future__ import annotations

import functools
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest

from dsec_replay.model.collision import default_primitives
from dsec_replay.model.robot import RobotModel
from dsec_replay.physics.body_model import load_body_model
from dsec_replay.sim.evaluate import TrialSummary, summarize
from dsec_replay.sim.runner import run_trials
from dsec_replay.sim.scenarios import COLLISION_SCENARIOS, build_inputs

TRIALS = 30
CONTROLLERS = ("fi", "bec", "dsec")


def _batch(args: tuple[str, str, int, int]) -> list[TrialSummary]:
    scenario, controller, n_trials, refinement = args
    runs = run_trials(
        scenario, controller, RobotModel.default(), default_primitives(), load_body_model(),  # type: ignore[arg-type]
        range(n_trials), batch_size=30, integration_refinement=refinement,
    )  # fmt: skip
    return [summarize(r.result) for r in runs]


@functools.cache
def collision_batches() -> dict[tuple[str, str], list[TrialSummary]]:
    jobs = [(s, c, TRIALS, 1) for s in COLLISION_SCENARIOS for c in CONTROLLERS]
    with ProcessPoolExecutor(2) as pool:
        results = list(pool.map(_batch, jobs))
    return {(s, c): r for (s, c, _, _), r in zip(jobs, results, strict=True)}


def test_trials_are_reproducible_and_different() -> None:
    model, body = RobotModel.default(), load_body_model()
    a = build_inputs("ee_hand", model, body, trial=3, seed=7)
    b = build_inputs("ee_hand", model, body, trial=3, seed=7)
    c = build_inputs("ee_hand", model, body, trial=4, seed=7)
    assert a.drawn == b.drawn
    assert a.drawn != c.drawn


#: The body region each collision scenario's robot hits (dsec_replay/sim/data/scenarios.toml).
STRUCK_REGION = {"ee_hand": "hand", "elbow_body": "abdomen", "platform_foot": "lower_leg", "unexpected_obstacle": "hand"}


@pytest.mark.slow
@pytest.mark.parametrize("scenario", COLLISION_SCENARIOS)
def test_peak_force_fi_above_both_and_dsec_within_its_criterion(scenario: str) -> None:
    """Over 30 randomized trials with the derived defaults: fixed impedance hits hardest, and
    DSEC-Aware's mean peak stays below the struck region's F_QS, which its bound at contact
    guarantees by construction (E_min = (F_T/2)^2/(2k), docs/physics.md). Whether DSEC-Aware
    also beats BEC depends on that criterion (docs/simulation.md): it is not asserted here."""
    from dsec_replay.physics.body_model import load_body_model

    means = {}
    for controller in CONTROLLERS:
        peaks = np.array([s.peak_impact_force_n for s in collision_batches()[(scenario, controller)]])
        if controller == "fi":
            assert np.all(peaks > 0.0), "under fixed impedance every trial must end in a collision"
        means[controller] = float(np.mean(peaks))
    assert means["fi"] > means["bec"] and means["fi"] > means["dsec"], means
    assert means["dsec"] < load_body_model().region(STRUCK_REGION[scenario]).f_qs_n, means


@pytest.mark.slow
@pytest.mark.parametrize("scenario", COLLISION_SCENARIOS)
def test_dsec_keeps_energy_within_bound_fi_does_not(scenario: str) -> None:
    dsec = collision_batches()[(scenario, "dsec")]
    worst = max(s.bound_excess_j for s in dsec)
    assert worst <= 0.0, f"E_j exceeded Ē_j beyond the one-step tolerance by {worst} J"
    fi = collision_batches()[(scenario, "fi")]
    assert all(s.steps_over_bound > 0 for s in fi), "fixed impedance must violate the bound"
    assert min(s.max_energy_ratio for s in fi) > 1.05  # beyond the 1 % tolerance in every trial


@pytest.mark.slow
def test_halving_the_integration_step_changes_peak_force_by_less_than_2_percent() -> None:
    """Integration step halved (control period fixed at 1 ms): mean peak over 5 trials, each controller."""
    n = 5
    jobs = [(s, c, n, 2) for s in COLLISION_SCENARIOS for c in CONTROLLERS]
    with ProcessPoolExecutor(2) as pool:
        fine = dict(zip([(s, c) for s, c, _, _ in jobs], pool.map(_batch, jobs), strict=True))
    for key, refined in fine.items():
        coarse = collision_batches()[key][:n]
        a = np.array([s.peak_impact_force_n for s in coarse])
        b = np.array([s.peak_impact_force_n for s in refined])
        change = abs(b.mean() / a.mean() - 1.0)
        assert change < 0.02, f"{key}: mean peak {a.mean():.2f} N -> {b.mean():.2f} N ({100 * change:.2f}%)"
        if key[1] == "fi":  # the plant alone converges trial by trial
            assert np.all(np.abs(b / a - 1.0) < 0.02), key


@pytest.mark.slow
def test_guidance_dsec_completes_faster_than_bec() -> None:
    with ProcessPoolExecutor(2) as pool:
        fi, bec, dsec = pool.map(_batch, [("guidance", c, 6, 1) for c in CONTROLLERS])
    t_fi, t_bec, t_dsec = ([s.completed_s for s in runs] for runs in (fi, bec, dsec))
    assert None not in t_bec + t_dsec + t_fi, "every guidance trial must reach its target"
    assert np.mean(t_dsec) < np.mean(t_bec)  # type: ignore[arg-type]
    # directionality: guiding away from the operator is not damped, DSEC guides as fast as FI
    assert np.mean(t_dsec) == pytest.approx(np.mean(t_fi), rel=0.05)  # type: ignore[arg-type]


def test_a_batch_gives_the_same_runs_as_single_runs() -> None:
    model, prims, body = RobotModel.default(), default_primitives(), load_body_model()
    together = run_trials("platform_foot", "dsec", model, prims, body, [0, 1], batch_size=2)
    alone = [run_trials("platform_foot", "dsec", model, prims, body, [t], batch_size=1)[0] for t in (0, 1)]
    for a, b in zip(together, alone, strict=True):
        assert a.result.frame.equals(b.result.frame)
        assert a.result.contacts.equals(b.result.contacts)

"""Run scenario trials under a controller: the one entry point of the simulator."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

from dsec_replay.model.primitives import Primitive
from dsec_replay.model.robot import RobotModel
from dsec_replay.physics.body_model import BodyModel
from dsec_replay.physics.energy import BoundParams
from dsec_replay.physics.params import LawParams
from dsec_replay.sim.engine import Controller, SimConfig, SimResult, Simulator
from dsec_replay.sim.scenarios import Trial, build_inputs


@dataclass(frozen=True)
class TrialRun:
    """A drawn trial and its simulated result under one controller."""

    trial: Trial
    controller: Controller
    result: SimResult


def region_table(
    body_model: BodyModel, law: LawParams, total_mass_kg: float
) -> Callable[[str], tuple[BoundParams, float, float]]:
    """region id -> (DSEC bound, k_c (N/m), m_h (kg)) for the engine, the law resolved against
    the robot's total mass (kg)."""
    resolved = law.resolve(total_mass_kg)

    def lookup(region_id: str) -> tuple[BoundParams, float, float]:
        region = body_model.region(region_id)
        return resolved.bound_for(region), region.k_n_per_m, region.m_h_kg

    return lookup


def run_trial(
    scenario: str,
    controller: Controller,
    model: RobotModel,
    primitives: Sequence[Primitive],
    body_model: BodyModel,
    *,
    trial: int = 0,
    seed: int = 0,
    law: LawParams | None = None,
    dt_s: float = 1e-3,
    substeps: int = 100,
) -> TrialRun:
    """Simulate trial ``trial`` of ``scenario`` under ``controller``."""
    law = law or LawParams()
    drawn = build_inputs(scenario, model, body_model, trial=trial, seed=seed)
    config = SimConfig(controller=controller, dt_s=dt_s, substeps=substeps, law=law)
    sim = Simulator(model, primitives, config, region_table(body_model, law, model.total_mass_kg))
    return TrialRun(drawn, controller, sim.run(drawn.inputs))


def run_trials(
    scenario: str,
    controller: Controller,
    model: RobotModel,
    primitives: Sequence[Primitive],
    body_model: BodyModel,
    trials: Sequence[int],
    *,
    seed: int = 0,
    law: LawParams | None = None,
    dt_s: float = 1e-3,
    substeps: int = 100,
    batch_size: int = 16,
    integration_refinement: int = 1,
) -> list[TrialRun]:
    """Simulate several trials of one scenario under one controller, in lockstep batches.

    A trial's result does not depend on the batch it ran in (see ``Simulator.run_batch``).
    ``integration_refinement`` divides the integration step (not the control period) for
    convergence checks.
    """
    law = law or LawParams()
    config = SimConfig(
        controller=controller,
        dt_s=dt_s,
        substeps=substeps * integration_refinement,
        substep_resolution=0.01 / integration_refinement,
        min_substeps=integration_refinement,
        law=law,
    )
    sim = Simulator(model, primitives, config, region_table(body_model, law, model.total_mass_kg))
    drawn = [build_inputs(scenario, model, body_model, trial=t, seed=seed) for t in trials]
    out: list[TrialRun] = []
    for start in range(0, len(drawn), batch_size):
        chunk = drawn[start : start + batch_size]
        results = sim.run_batch([d.inputs for d in chunk])
        out.extend(TrialRun(d, controller, r) for d, r in zip(chunk, results, strict=True))
    return out

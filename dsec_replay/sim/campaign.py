"""Simulate scenario trials and write each as a recording: what ``dsec-replay simulate`` runs.

One campaign = one scenario x controllers x trials, written under ``out_dir`` as
``<scenario>_<controller>_t<trial>.bag`` / ``.mcap`` / ``_ros2/`` (a ROS 2 bag folder). Each
recording carries its run-info record (scenario, controller, trial, seed, the drawn parameters,
the law parameters, the body model, model and tool version) so that reports can group by it.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

from dsec_replay import __version__
from dsec_replay.errors import OutputExistsError, UsageError
from dsec_replay.model.collision import default_primitives
from dsec_replay.model.robot import RobotModel
from dsec_replay.physics.body_model import load_body_model
from dsec_replay.physics.params import LawParams
from dsec_replay.sim.engine import CONTROLLERS, Controller
from dsec_replay.sim.evaluate import TrialSummary, summarize
from dsec_replay.sim.recorder import FORMATS, write_run
from dsec_replay.sim.run_plan import body_info
from dsec_replay.sim.runner import TrialRun, run_trials
from dsec_replay.sim.scenarios import scenario_ids

_SUFFIX = {"bag": ".bag", "mcap": ".mcap", "ros2": "_ros2"}


@dataclass(frozen=True)
class WrittenTrial:
    """One simulated and recorded trial."""

    path: Path
    scenario: str
    controller: str
    trial: int
    summary: TrialSummary


def recording_path(out_dir: Path, scenario: str, controller: str, trial: int, fmt: str) -> Path:
    """Where a trial's recording goes."""
    return out_dir / f"{scenario}_{controller}_t{trial:03d}{_SUFFIX[fmt]}"


def run_info(run: TrialRun, law: LawParams, model: RobotModel) -> dict[str, object]:
    """The run-info record of one trial (JSON-able), with the simulator's own summary of it.

    ``humans`` carries the body model the trial was simulated with: body part name ->
    ``{"region": ISO/TS 15066 region id, "radius_m": contact radius (m), "capsule": False}``
    (the simulator's bodies are spheres); ``objects`` the bodies without a region (the guidance
    dummy): name -> ``{"radius_m": m}``. Ingestion takes a part's radius and region from here
    over the profile's (docs/ingestion.md).
    """
    bodies = [(b.name, b.region, b.radius_m) for b in run.trial.inputs.bodies]
    return {
        **body_info(bodies),
        "summary": asdict(summarize(run.result)),
        "scenario": run.trial.scenario,
        "controller": run.controller,
        "trial": run.trial.trial,
        "seed": run.trial.seed,
        "drawn": run.trial.drawn,
        "law": law.as_dict(),
        "model": model.name,
        "tool": "dsec-replay",
        "tool_version": __version__,
        "source": "simulation",
    }


#: More trials than this per controller is a typo (each trial is a recording of several MB).
MAX_TRIALS = 100_000


def simulate_campaign(
    scenario: str,
    controllers: Sequence[str],
    trials: int,
    seed: int,
    fmt: str,
    out_dir: Path,
    *,
    force: bool = False,
    camera: bool = False,
    law: LawParams | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> list[WrittenTrial]:
    """Simulate ``trials`` trials of ``scenario`` per controller and write each as a recording."""
    if scenario not in scenario_ids():
        msg = f"unknown scenario {scenario!r}; known: {', '.join(scenario_ids())} (see dsec-replay scenarios)"
        raise UsageError(msg)
    for c in controllers:
        if c not in CONTROLLERS:
            msg = f"unknown controller {c!r}; use fi, bec or dsec"
            raise UsageError(msg)
    if fmt not in FORMATS:
        msg = f"unknown format {fmt!r}; use bag, ros2 or mcap"
        raise UsageError(msg)
    if not 1 <= trials <= MAX_TRIALS:
        msg = f"--trials must be between 1 and {MAX_TRIALS}, got {trials}"
        raise UsageError(msg)
    if seed < 0:
        msg = f"--seed must be >= 0, got {seed}"
        raise UsageError(msg)
    targets = [recording_path(out_dir, scenario, c, t, fmt) for c in controllers for t in range(trials)]
    existing = [p for p in targets if p.exists()]
    if existing and not force:
        msg = f"{existing[0]} exists ({len(existing)} of {len(targets)} outputs); use --force to replace"
        raise OutputExistsError(msg)
    out_dir.mkdir(parents=True, exist_ok=True)
    law = law or LawParams()
    model = RobotModel.default()
    primitives = default_primitives()
    body_model = load_body_model()
    written: list[WrittenTrial] = []
    done = 0
    total = len(targets)
    for controller in controllers:
        ctrl: Controller = controller  # type: ignore[assignment]
        for start in range(0, trials, 16):
            chunk = list(range(start, min(trials, start + 16)))
            runs = run_trials(scenario, ctrl, model, primitives, body_model, chunk, seed=seed, law=law)
            for run in runs:
                bodies = [(b.name, b.region, b.radius_m) for b in run.trial.inputs.bodies]
                path = recording_path(out_dir, scenario, controller, run.trial.trial, fmt)
                write_run(
                    run.result,
                    path,
                    fmt,
                    run_info=run_info(run, law, model),
                    urdf_text=model.urdf_text,
                    bodies=bodies,
                    seed=seed * 100_003 + run.trial.trial,
                    camera=camera,
                    force=force,
                )
                written.append(WrittenTrial(path, scenario, controller, run.trial.trial, summarize(run.result)))
                done += 1
                if progress is not None:
                    progress(done, total)
    return written


def summary_rows(written: Sequence[WrittenTrial]) -> list[dict[str, object]]:
    """Plain rows for tables and JSON."""
    return [
        {"path": str(w.path), "scenario": w.scenario, "controller": w.controller, "trial": w.trial, **asdict(w.summary)}
        for w in written
    ]

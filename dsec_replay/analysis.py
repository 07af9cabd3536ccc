"""``analyze``: one recording -> run table -> physics per source -> counterfactuals -> metrics.

The pipeline of the architecture, in one place (orchestration; metrics compute in
:mod:`dsec_replay.metrics`, files are written by :mod:`dsec_replay.run_folder`, drawing is in :mod:`dsec_replay.render`; nothing here draws).
Its parts live in the modules named after them: the reading (:mod:`dsec_replay.loading`), what a
run gives every source's physics (:mod:`dsec_replay.run_inputs`), the recorded or simulated
controller state (:mod:`dsec_replay.controller_state`) and the sensitivity to the tracking error
(:mod:`dsec_replay.sensitivity`); here, the order and the overlap of the steps:

1. ingest: :func:`dsec_replay.io.readers.open_recording` and the aligned run table;
2. model: the recording's ``/robot_description`` (``--urdf`` overrides, the packaged default is
   the last fallback); when the URDF is the packaged default's, the default model with its
   reflected rotor inertia is used;
3. human model: each body part's region and radius from the recording's run info when it carries
   them, else from the profile; ``--human`` adds fixed parts (metrics.json ``human_model``);
4. physics of the recorded run: :func:`dsec_replay.recompute.recompute`, source ``recorded``;
   where the recording carries the safety controller's own state (``/dsec_controller/state``),
   its applied damping and P_damp replace the re-derivation and ``controller_state`` reports the
   residual between the two;
5. counterfactuals: :func:`dsec_replay.sim.counterfactual.replay` under each controller, each
   recomputed with the same physics at the controller's 1 kHz step and carrying what the
   simulated controller computed and applied (E_j, Ē_j, P_ext, d_c,j, P_damp, binding);
6. metrics per source (:func:`dsec_replay.metrics.summary.source_metrics`): contacts with their
   pair, time, impact speed, predicted F_imp and Danger Index at impact, peak force and its kind,
   the ISO/TS 15066 limits; the worst contact; the bound by phase; the hazard horizon; braking
   per pair; and how the recorded headline moves with a +-1 cm error of the human position.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from functools import cached_property, partial
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from dsec_replay import __version__
from dsec_replay import sensitivity as sens
from dsec_replay.compile_once import FIRST_RUN_NOTE, first_run
from dsec_replay.controller_state import RECORDED_STATE_FIELDS, recorded_state, residuals, sim_state
from dsec_replay.critical_points import HumanTrack
from dsec_replay.errors import InputError, UsageError
from dsec_replay.estimate import Estimate, estimate_contact_forces
from dsec_replay.io.runtable import RunTable
from dsec_replay.loading import (
    LoadedRun,
    ReadTable,
    input_sha256,
    load_run,
    read_run_table,
    run_warnings,
)
from dsec_replay.memory import trim_heap
from dsec_replay.metrics.blocks import pair_groups
from dsec_replay.metrics.completion import (
    DEFAULT_TARGET_RADIUS_M,
    Target,
    completion_time_s,
    derived_target,
    recorded_completion_s,
    replay_completion,
    smoothed_speed,
    task_kind,
)
from dsec_replay.metrics.contacts import Evidence, recorded_evidence, simulated_evidence
from dsec_replay.metrics.interaction import controllable_force_n
from dsec_replay.metrics.smoothness import ee_kinematics, ldlj, sparc
from dsec_replay.metrics.summary import source_metrics
from dsec_replay.model.primitives import Primitive
from dsec_replay.model.robot import BASE_COORDINATES, Kinematics, RobotModel
from dsec_replay.options import AnalyzeOptions, RunOptions, load_config
from dsec_replay.overlap import Forked, import_meanwhile
from dsec_replay.physics.body_model import BodyModel
from dsec_replay.physics.params import LawParams
from dsec_replay.progress import StepClock
from dsec_replay.recompute import (
    Recomputed,
    apply_controller_state,
    bec_damping_column,
    recompute,
)
from dsec_replay.run_inputs import (
    FIXED_PART_RADIUS_M,
    body_part_tracks,
    coordinate_table,
    coordinates,
    end_effector_link,
    period_s,
    sensed_links,
    sensor_link,
    without_guiding,
    wrench_force,
)
from dsec_replay.sim.counterfactual import is_guiding, replay, replay_inputs, simulator_settings
from dsec_replay.sim.engine import ImpedanceParams
from dsec_replay.sim.evaluate import summarize
from dsec_replay.sim.spec import float_columns

__all__ = [
    "Analysis",
    "AnalyzeOptions",
    "LoadedRun",
    "RunOptions",
    "analyze_recording",
    "input_sha256",
    "load_config",
    "load_run",
]  # fmt: skip

SCHEMA_VERSION = 2
#: Niceness increment of the sensitivity's children (docs/analyze.md, "sensitivity during the replays").
SHIFT_NICE = 5
#: A body part this close to the robot (m) is "near" for the controllable-force mask.
CONTACT_GAP_M = 0.01


@dataclass(frozen=True)
class Analysis:
    """Everything analyze computed (the files are written from it)."""

    run_table: RunTable
    model: RobotModel
    model_source: str
    #: per source (recorded first, then the replays in order), its rows of the pairs table: the
    #: pipeline reads these (one table per source, never concatenated: 1 M rows x 38 columns on
    #: a 10 s guidance run); :attr:`pairs` is the concatenation, for callers that want one table
    pair_tables: dict[str, pd.DataFrame]
    robot: pd.DataFrame
    metrics: dict[str, Any]
    primitives: list[Primitive] = field(default_factory=list)
    rerun: bool = True
    #: per pair of the recorded source, the momentum observer's normal contact force (N), where
    #: the recording has every DOF's effort (dsec_replay/estimate.py); empty otherwise
    estimated_force_n: dict[str, Any] = field(default_factory=dict)
    #: per source, the end-effector link's world position (N, 3) in m on its robot rows (the
    #: path figure draws it: renderers compute nothing)
    ee_path_m: dict[str, np.ndarray] = field(default_factory=dict)

    @cached_property
    def pairs(self) -> pd.DataFrame:
        """The pairs table of every source in one (concatenated on first use, then kept: a second
        copy of the rows; the pipeline uses :attr:`pair_tables` instead)."""
        tables = list(self.pair_tables.values())
        return pd.concat(tables, ignore_index=True) if tables else pd.DataFrame()

    def source_pairs(self, source: str) -> pd.DataFrame:
        """The pairs table rows of ``source`` (an empty table with the columns if it has none)."""
        table = self.pair_tables.get(source)
        if table is not None:
            return table
        first = next(iter(self.pair_tables.values()), None)
        return first.iloc[:0] if first is not None else pd.DataFrame()


def _human_model(rt: RunTable, options: AnalyzeOptions, body_model: BodyModel) -> list[dict[str, Any]]:
    """The human model used: part, region, radius and where each came from (metrics.json)."""
    out: list[dict[str, Any]] = []
    info = rt.header.get("humans", {})
    for name, p in rt.human_parts().items():
        h = info.get(name, {})
        out.append({
            "part": name, "region": body_model.region(p.region).id, "radius_m": p.radius_m,
            "radius_source": h.get("radius_source", "profile"), "region_source": h.get("region_source", "profile"),
            "track": h.get("source"), "capsule": bool(h.get("capsule", False)),
            "profile_radius_m": h.get("profile_radius_m"),
        })  # fmt: skip
    for name, xyz in options.humans.items():
        out.append({
            "part": name, "region": body_model.region(name).id, "radius_m": FIXED_PART_RADIUS_M,
            "radius_source": "--human (default radius)", "region_source": "part name", "track": f"fixed at {list(xyz)}",
            "capsule": False, "profile_radius_m": None,
        })  # fmt: skip
    return out


def _ee_positions(
    model: RobotModel, robot: pd.DataFrame, link: str, kin: Kinematics | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """World position (m) and velocity (m/s) of ``link`` on a robot table's rows, (N, 3) each.

    ``kin``: the kinematics of the table's coordinates when already computed (the recompute's),
    else computed here (:func:`dsec_replay.metrics.smoothness.ee_kinematics`, same arithmetic).
    """
    q = np.zeros((len(robot), model.nv))
    v = np.zeros((len(robot), model.nv))
    for i, name in enumerate(model.coordinate_names):
        qc = name if name in BASE_COORDINATES else f"q_{name}"
        q[:, i] = robot[qc].to_numpy()
        v[:, i] = robot[f"v_{name}"].to_numpy()
    if kin is None or kin.mass_matrix.shape[0] != len(robot):
        return ee_kinematics(model, q, v, link=link)
    if not np.isfinite(v).all():
        msg = "velocities contain NaN or infinite values"
        raise InputError(msg)
    _, position_m = model.link_placement(kin, link)
    jac = model.point_jacobians(kin, link, position_m)
    return position_m, np.einsum("nkv,nv->nk", jac, v)


def _ee_path(model: RobotModel, kin: Kinematics | None, link: str, n: int) -> np.ndarray:
    """World position (N, 3) in m of ``link`` from a source's kinematics (empty when absent)."""
    if kin is None or kin.mass_matrix.shape[0] != n:
        return np.zeros((0, 3))
    return model.link_placement(kin, link)[1]


def guiding_parts(
    model: RobotModel, robot: pd.DataFrame, humans: dict[str, HumanTrack], kin: Kinematics | None = None
) -> list[str]:
    """Body parts at the tool for most of the run (the hand on the guidance handle), by the
    replay's own rule (:func:`dsec_replay.sim.counterfactual.is_guiding`)."""
    if not len(robot) or not humans:
        return []
    ee, _ = _ee_positions(model, robot, end_effector_link(model), kin)
    return sorted(n for n, h in humans.items() if len(h.a_m) == len(ee) and is_guiding(h.a_m, ee))


def _motion_metrics(
    model: RobotModel, robot: pd.DataFrame, pairs: pd.DataFrame, kind: str = "unknown",
    guiding: Sequence[str] = (), kin: Kinematics | None = None,
) -> dict[str, Any]:  # fmt: skip
    """SPARC and LDLJ of the end-effector speed; for a guidance task the controllable force and
    the peak operator force at the force sensor (docs/metrics.md)."""
    guidance = kind == "guidance"
    note = None if guidance else f"not a guidance task (task kind: {kind})"
    out: dict[str, Any] = {"sparc": None, "ldlj": None, "controllable_force_n": None, "controllable_force_note": note,
                           "peak_operator_force_n": None, "peak_operator_force_note": note}  # fmt: skip
    if len(robot) < 4:
        return out
    q = np.zeros((len(robot), model.nv))
    for i, name in enumerate(model.coordinate_names):
        q[:, i] = robot[name if name in BASE_COORDINATES else f"q_{name}"].to_numpy()
    if kin is None or kin.mass_matrix.shape[0] != len(robot):
        kin = model.kinematics(q)
    _, ee_vel = _ee_positions(model, robot, end_effector_link(model), kin)
    t_ns = robot["time_ns"].to_numpy()
    fs = 1.0 / max(float(np.median(np.diff(t_ns))) * 1e-9, 1e-9)
    speed = np.linalg.norm(ee_vel, axis=1)
    out.update({"sparc": sparc(speed, fs), "ldlj": ldlj(speed, fs)})
    if not guidance:
        return out
    # the guiding hand is at the handle throughout: its nearness is the guidance, not a contact
    # (two columns, not a filtered copy of the whole table: ~0.1 s per source on the guidance fixture)
    keep = ~pairs["body_part"].isin(list(guiding)).to_numpy(dtype=bool) if len(guiding) else slice(None)
    distance = pd.Series(pairs["distance_m"].to_numpy()[keep])
    near = distance.groupby(pairs["time_ns"].to_numpy()[keep]).min() < CONTACT_GAP_M
    mask = near.reindex(t_ns, fill_value=False).to_numpy()
    wrench = robot[["wrench_fx_n", "wrench_fy_n", "wrench_fz_n"]].to_numpy(dtype=float)
    ft = sensor_link(model)
    rot, _ = model.link_placement(kin, ft) if ft is not None else (None, None)
    force = wrench if rot is None else np.einsum("nij,nj->ni", rot, wrench)
    cf = controllable_force_n(force, mask, ee_vel, times_ns=t_ns, margin_s=0.2)
    mag = np.linalg.norm(force, axis=1)
    mag = mag[np.isfinite(mag)]
    out.update({
        "controllable_force_n": cf,
        "controllable_force_note": None if cf is not None else "fewer than 3 guiding samples (no wrench, no motion, "
                                                               "or a body part other than the guiding hand near throughout)",
        "peak_operator_force_n": float(mag.max()) if mag.size else None,
        "peak_operator_force_note": None if mag.size else "no wrench recorded",
    })  # fmt: skip
    return out


def _task(
    rt: RunTable, options: AnalyzeOptions, model: RobotModel, robot: pd.DataFrame, kin: Kinematics | None = None
) -> tuple[dict[str, Any], Target | None, dict[str, Any]]:
    """The run's task (metrics.json ``task``), the target ball the replays are given, and the
    recorded source's completion (``completion_time_s``, ``_source``, ``_note``)."""
    run_info = rt.header.get("run_info")
    kind, kind_source = task_kind(run_info, options.task.get("kind"))
    info: dict[str, Any] = {"kind": kind, "source": kind_source}
    recorded = recorded_completion_s(run_info)
    target: Target | None = None
    t_s = (robot["time_ns"].to_numpy() - int(robot["time_ns"].iloc[0])) * 1e-9 if len(robot) else np.zeros(0)
    if "target_xyz_m" in options.task:
        link = str(options.task.get("target_link") or end_effector_link(model))
        if link not in model.link_names:
            msg = f"[task] target_link {link!r} is not a link of the model {model.name!r}"
            raise UsageError(msg)
        xyz = options.task["target_xyz_m"]
        target = Target((float(xyz[0]), float(xyz[1]), float(xyz[2])),
                        float(options.task.get("target_radius_m", DEFAULT_TARGET_RADIUS_M)), link, "config [task]")  # fmt: skip
    elif recorded is not None and kind == "guidance" and len(robot) > 1:
        link = end_effector_link(model)
        pos, _ = _ee_positions(model, robot, link, kin)
        target = derived_target(t_s, pos, recorded, link)
    if target is not None:
        info.update(target.as_dict())
        if len(robot) > 1:
            # the recorded run on the replays' criterion (link in the ball, slow): like with like
            pos, vel = _ee_positions(model, robot, target.link or end_effector_link(model), kin)
            value, _ = completion_time_s(t_s, pos, target.xyz_m, target.radius_m, smoothed_speed(vel, t_s))
            info["recorded_link_completion_s"] = value
    done: dict[str, Any] = {"completion_time_s": None, "completion_time_source": None, "completion_time_note": None}
    if kind == "collision":
        done["completion_time_note"] = "not applicable: a collision task has no completion"
    elif recorded is not None:
        done.update({"completion_time_s": recorded, "completion_time_source": "run_info.summary.completed_s"})
    elif target is not None and len(robot) > 1:
        pos, vel = _ee_positions(model, robot, target.link or end_effector_link(model), kin)
        value, reason = completion_time_s(t_s, pos, target.xyz_m, target.radius_m, smoothed_speed(vel, t_s))
        done.update({"completion_time_s": value, "completion_time_note": reason,
                     "completion_time_source": f"target ball ({target.source})" if value is not None else None})  # fmt: skip
    else:
        done["completion_time_note"] = ("no completion: the run info carries no summary.completed_s and the config "
                                        "gives no [task] target_xyz_m")  # fmt: skip
    return info, target, done


def _timeline_forked() -> bool:
    """Whether the timeline will be written in a forked child (then rerun is imported there only)."""
    from dsec_replay.run_folder import timeline_forked

    return timeline_forked()


def _recorded_source(
    run: LoadedRun, options: AnalyzeOptions, humans: dict[str, HumanTrack], law: LawParams,
    kin: Kinematics | None, state: dict[str, dict[str, np.ndarray]],
) -> tuple[Recomputed, dict[str, Any], Estimate]:  # fmt: skip
    """Physics of the recorded run, with the recorded controller's own state where it has one
    (``kin``: the kinematics of its coordinates when already computed; ``state``: that state,
    :func:`recorded_state`, read before the run table went on without its array columns)."""
    rt, model = run.run_table, run.model
    frame = rt.frame
    q, v = coordinates(frame, model)
    p_damp = {p: np.nan_to_num(f["p_damp_w"], nan=0.0) for p, f in state.items() if "p_damp_w" in f}
    rec = recompute(model, frame.index.to_numpy(), q, v, run.primitives, humans, run.body_model, law,
                    source="recorded", p_damp_w=p_damp or None, kin=kin)  # fmt: skip
    trim_heap()  # the geometry's and the laws' temporaries, before the controller state's columns
    estimate = estimate_contact_forces(model, frame, q, v, rec.pairs)
    info: dict[str, Any] = {"recorded": bool(state), "residual": {}}
    if state:
        info["residual"] = residuals(rec.pairs, state)
        applied = {p: {RECORDED_STATE_FIELDS[k]: v_ for k, v_ in f.items() if k in RECORDED_STATE_FIELDS}
                   for p, f in state.items()}  # fmt: skip
        rec = Recomputed(apply_controller_state(rec.pairs, applied, "recorded"), rec.robot, rec.kin)
    return rec, info, estimate


def _counterfactual_blocker(model: RobotModel, primitives: Sequence[Primitive], rt: RunTable) -> str | None:
    """Why the counterfactual replays cannot run on this model (None: they can)."""
    from dsec_replay.model.primitives import MeshHull

    meshes = sorted({p.link for p in primitives if isinstance(p.shape, MeshHull)})
    if meshes:
        return (f"the simulator needs spheres, capsules or boxes, and links {', '.join(meshes[:4])}"
                f"{' ...' if len(meshes) > 4 else ''} have only meshes: give a --primitives file")  # fmt: skip
    if not np.any(~model.base_dof_mask()):
        return "the model has no arm joints to replay"
    return None


def _robot_table(rec: Recomputed, frame: pd.DataFrame) -> pd.DataFrame:
    robot = rec.robot.copy()
    robot = robot.rename(columns={f"q_{n}": n for n in BASE_COORDINATES})
    for col in ("wrench_fx_n", "wrench_fy_n", "wrench_fz_n", "wrench_tx_nm", "wrench_ty_nm", "wrench_tz_nm"):
        robot[col] = frame[col].to_numpy() if col in frame else np.nan
    if "contact_force_n" in frame:
        robot["contact_force_n"] = frame["contact_force_n"].to_numpy()
    else:  # recorded: what the wrist sensor measures
        robot["contact_force_n"] = np.linalg.norm(robot[["wrench_fx_n", "wrench_fy_n", "wrench_fz_n"]].to_numpy(), axis=1)
    return robot


def _primitive_info(prim: Primitive) -> dict[str, Any]:
    shape = prim.shape
    info: dict[str, Any] = {"name": prim.name, "link": prim.link, "shape": type(shape).__name__.lower(),
                            "xyz_m": list(prim.xyz_m), "rpy_rad": list(prim.rpy_rad)}  # fmt: skip
    if hasattr(shape, "description"):
        info["description"] = shape.description
    for attr in ("radius_m", "length_m", "half_extents_m"):
        if hasattr(shape, attr):
            value = getattr(shape, attr)
            info[attr] = list(value) if isinstance(value, tuple) else value
    return info


def analyze_recording(path: Path | Sequence[Path], options: AnalyzeOptions, *, clock: StepClock | None = None,
                      read: ReadTable = read_run_table) -> Analysis:  # fmt: skip
    """Run the whole pipeline on one recording, or several files of one run (no files written).

    ``clock`` (optional) times the steps and reports each as it ends (progress lines); ``read``
    (optional) reads the run table (:data:`ReadTable`).
    """
    clock = clock or StepClock()
    run = load_run(path, options, read=read)
    trim_heap()  # the reading's freed chunks and payloads (dsec_replay/memory.py)
    clock.step("load", f"{len(run.run_table.frame)} samples")
    compiling = first_run(simulating=False)  # then said once, before the first kernel runs
    if compiling:
        clock.note(FIRST_RUN_NOTE)
    paths = [Path(path)] if isinstance(path, (str, Path)) else [Path(p) for p in path]
    recording, rt, model, model_source = run.recording, run.run_table, run.model, run.model_source
    primitives, prim_source, body_model = run.primitives, run.primitives_source, run.body_model
    law = options.law.resolve(model.total_mass_kg)
    # the recorded controller's state, read once; then its per-pair array columns go (nothing else
    # reads them: 40 MB of a 30 s run's 46 MB table, held to the end before; docs/reading.md#memory)
    state = recorded_state(rt)
    run = replace(run, run_table=rt.without_controller_arrays())  # the caller's table stays whole
    rt = run.run_table
    frame = rt.frame
    humans = body_part_tracks(frame, rt, options, body_model)
    if not humans:
        msg = "no body part is tracked in the recording; give one with --human PART=X,Y,Z"
        raise InputError(msg)
    t0 = int(frame.index[0])
    bec_col = bec_damping_column(law.bec_weighting)
    # the kinematics first (the recorded run's and the replays' inputs share them): with them the
    # task, then the replays and the sensitivity start in forked children while this process
    # computes the recorded run's physics (both cores busy from here on)
    q, v = coordinates(frame, model)
    kin = model.kinematics(q)
    coord_table = coordinate_table(frame, model, q, v)
    dt_s = period_s(frame)
    task, target, done = _task(rt, options, model, coord_table, kin)
    guiding = guiding_parts(model, coord_table, humans, kin) if task["kind"] == "guidance" else []
    task["guiding_parts"] = guiding
    ee_link = end_effector_link(model)
    notes: list[str] = []
    cf_reason = _counterfactual_blocker(model, primitives, rt) if options.counterfactual else None
    replaying = options.counterfactual and cf_reason is None
    if replaying and not compiling and first_run(simulating=True):
        clock.note(FIRST_RUN_NOTE)
    # the sensitivity needs the recorded source only: its six shifts in two halves, each in a forked
    # child, during the replays and the recorded run's physics (two smaller jobs end together with
    # the rest: one child with all six was the last process running on a 120 s recording, 8 s after
    # short replays); not half of them here without replays: a shift's tables on top of the
    # recorded run's were this process's peak (docs/reading.md#memory); the same headlines either way
    halves = [sens.SENSITIVITY_AXES[3:], sens.SENSITIVITY_AXES[:3]]
    # the kinematics reach the children through a box this process empties once they run (28 MB of
    # a 30 s run, held to its peak otherwise); a fallback here computes them again (the same numbers)
    kin_box: list[Kinematics | None] = [kin]

    def shift_headlines(axes: Sequence[tuple[str, tuple[int, int, int]]]) -> dict[str, Any]:
        return sens.shift_headlines(run, humans, law, guiding, kin_box[0], axes)

    # (niced: the replays are the critical path; the shifts fill the cores where they would idle)
    shift_jobs = [Forked(partial(shift_headlines, axes), nice=SHIFT_NICE) for axes in halves] if options.sensitivity else []
    forked: list[Forked[Any]] = list(shift_jobs)
    Physics = tuple[dict[str, Any], pd.DataFrame, pd.DataFrame, np.ndarray]
    replays: list[Forked[list[tuple[str, float, Physics]]]] = []
    try:
        if replaying:
            ee = ee_link
            ft = sensor_link(model, rt) or ee
            impedance = ImpedanceParams(**options.impedance)
            replay_target = None if task["kind"] == "collision" else target
            guidance = task["kind"] == "guidance"
            # the recorded inputs once, here: every child inherits them
            inputs = replay_inputs(rt, model, body_model, primitives, ee_link=ee, ft_link=ft, target=replay_target,
                                   synchronize=guidance, sustained=guidance, kinematics=(q, kin))  # fmt: skip

            def physics(cf: Any) -> Physics:
                """Metrics, pairs and robot tables and end-effector path of one replay."""
                cf_frame = cf.frame
                dt_cf = period_s(cf_frame)
                cq, cv = coordinates(cf_frame, model)
                cf_humans = body_part_tracks(cf_frame, rt, replace(options, humans=options.humans), body_model, smooth=False)
                # with what the simulated controller computed and applied, not a re-derivation
                res = recompute(model, cf_frame.index.to_numpy(), cq, cv, primitives, cf_humans, body_model, law,
                                source=cf.controller, dt_s=dt_cf, state=sim_state(cf_frame, cf.result.pairs),
                                state_kind="simulated")  # fmt: skip
                pairs_cf = res.pairs
                cf_robot = _robot_table(Recomputed(pairs_cf, res.robot), cf_frame)
                if "d_bec" in cf_frame:
                    cf_robot[bec_col] = cf_frame["d_bec"].to_numpy()
                    cf_robot["bec_bound_j"] = cf_frame["bec_bound_j"].to_numpy()
                groups = pair_groups(pairs_cf)
                frame_cols = float_columns(cf_frame)
                forces = {p: frame_cols[f"fc~{p}"] for p in groups if f"fc~{p}" in frame_cols}
                evidence: Evidence = simulated_evidence(pairs_cf, forces, groups)
                m = source_metrics(pairs_cf, cf_robot, evidence, body_model, t0_ns=t0, dt_s=dt_cf, bec_column=bec_col,
                                   groups=groups)  # fmt: skip
                m.update(_motion_metrics(model, cf_robot, pairs_cf, task["kind"], guiding, res.kin))
                summary = summarize(cf.result)
                until_s = (int(cf_frame.index[-1]) - t0) * 1e-9
                m.update(replay_completion(task["kind"], target, summary.completed_s, until_s))
                m["simulated_until_s"] = until_s
                return m, pairs_cf, cf_robot, _ee_path(model, res.kin, ee_link, len(cf_robot))

            def replayed(controller: str) -> list[tuple[str, float, Physics]]:
                """One controller's replay and its physics (each replay is independent of the others:
                the same tables as one after the other)."""
                (cf,) = replay(rt, model, primitives, body_model, [controller], law=law,  # type: ignore[list-item]
                               ee_link=ee, ft_link=ft, impedance=impedance, target=replay_target,
                               synchronize=guidance, sustained=guidance, recorded=inputs)  # fmt: skip
                return [(cf.controller, (int(cf.frame.index[-1]) - t0) * 1e-9, physics(cf))]

            # every controller's replay in its own forked child, while this process computes the
            # recorded run (one child per replay keeps both cores busy to the end)
            replays = [Forked(partial(replayed, c)) for c in options.controllers]
            forked.extend(replays)
        elif options.counterfactual:
            notes.append(f"no counterfactual replays: {cf_reason}")
        rec, ctrl_info, estimate = _recorded_source(run, options, humans, law, kin, state)
        del state
        robot = _robot_table(rec, frame)
        rec_groups = pair_groups(rec.pairs)  # the table per pair, once for the evidence and the metrics
        ev = without_guiding(
            recorded_evidence(rec.pairs, wrench_force(frame), sensed_links(model, rt), estimate.force_n, rec_groups),
            rec.pairs, guiding,
        )  # fmt: skip
        recorded = source_metrics(rec.pairs, robot, ev, body_model, t0_ns=t0, dt_s=dt_s, bec_column=bec_col,
                                  groups=rec_groups)  # fmt: skip
        sources: dict[str, Any] = {"recorded": recorded}
        sources["recorded"].update(_motion_metrics(model, robot, rec.pairs, task["kind"], guiding, rec.kin))
        sources["recorded"].update(done)
        pair_tables = {"recorded": rec.pairs}
        all_robot = [robot]
        ee_path_m = {"recorded": _ee_path(model, rec.kin, ee_link, len(robot))}
        # nothing here reads the recorded kinematics any more (the sensitivity's children have theirs)
        kin_box[0] = None
        rec = Recomputed(rec.pairs, rec.robot)
        del kin
        trim_heap()  # the recompute's temporaries
        clock.step("recompute", f"{rec.pairs['pair'].nunique()} pairs")
        # while the children compute (each file read once; a 2 GB bag: seconds)
        digests = [input_sha256(p) for p in paths]
        if estimate.reason is not None:
            notes.insert(0, estimate.reason)
        if replays:
            if options.rerun and any(job.running for job in replays) and not _timeline_forked():
                import_meanwhile("rerun")  # the timeline's 0.8 s import, while this process waits
            computed = [x for job in replays for x in job.result()]
            names = "+".join(c for c, _, _ in computed)
            ends = ", ".join(f"{c} to {u:.2f} s" for c, u, _ in computed)
            where = sorted({job.where for job in replays})
            clock.step(f"replays+physics {names}", f"{ends} (in {' and '.join(where)})")
            for controller, _, (m, pairs_cf, cf_robot, ee_xyz) in computed:
                ee_path_m[controller] = ee_xyz
                sources[controller] = m
                pair_tables[controller] = pairs_cf
                all_robot.append(cf_robot)
    except BaseException:
        for job in forked:
            job.cancel()
        raise
    sensitivity = None
    if shift_jobs:
        shifted = {label: h for job in shift_jobs for label, h in job.result().items()}
        sensitivity = sens.sensitivity(run, options, humans, law, sources["recorded"], guiding, shifts=shifted)
        where = sorted({job.where for job in shift_jobs})
        clock.step("sensitivity", f"{len(shifted)} shifts, in {' and '.join(where)}{' during the replays' if replaying else ''}")
    regions = sorted({h.part.region for h in humans.values()})
    metrics = {
        "schema_version": SCHEMA_VERSION,
        "input": {
            "path": str(paths[0]) if len(paths) == 1 else " + ".join(str(p) for p in paths),
            "sha256": digests[0] if len(paths) == 1 else hashlib.sha256("".join(digests).encode()).hexdigest(),
            "files": [{"path": str(p), "sha256": d} for p, d in zip(paths, digests, strict=True)],
            "format": recording.format,
            "duration_s": float((frame.index[-1] - frame.index[0]) * 1e-9),
            "start_ns": t0,
            "recovered": bool(recording.health.recovered),
        },
        "tool": {"name": "dsec-replay", "version": __version__},
        "model": {
            "name": model.name, "urdf_sha256": model.urdf_sha256, "source": model_source, "base": model.base,
            "total_mass_kg": model.total_mass_kg, "armature_kgm2": dict(model.armature),
            "coordinates": list(model.coordinate_names), "primitives_source": prim_source,
            "primitives": [_primitive_info(p) for p in primitives],
            "geometry": run.geometry,
            "sensed_links": sorted(sensed_links(model, rt)), "sensor_link": sensor_link(model, rt),
            "end_effector_link": end_effector_link(model),
        },
        "human_model": _human_model(rt, options, body_model),
        "body_model": {"profile": body_model.profile, "attribution": body_model.attribution},
        "config": {
            **options.run_dict(), "controllers": list(options.controllers),
            "counterfactual": options.counterfactual, "sensitivity": options.sensitivity,
            "simulator": simulator_settings(ImpedanceParams(**options.impedance)),
            "law": law.as_dict(), "law_as_given": options.law.as_dict(),
            "bounds": {r: law.derivation(body_model.region(r)) for r in regions},
            "humans": {k: list(v_) for k, v_ in options.humans.items()},
        },
        "controller_state": ctrl_info,
        "force_estimate": {"available": bool(estimate.force_n), "reason": estimate.reason,
                           "method": "generalized-momentum observer, F = (J^T)+ r at the pair's robot point",
                           "gain_per_s": estimate.gain_per_s},
        "run_info": rt.header.get("run_info"),
        "task": task,
        "warnings": run_warnings(rt, options, model),
        "notes": notes,
        "sources": sources,
        "sensitivity": sensitivity,
    }
    cf_notes = [n for n in notes if n.startswith("no counterfactual")]
    if cf_notes:
        metrics["counterfactual_note"] = cf_notes[0]
    return Analysis(rt, model, model_source, pair_tables,
                    pd.concat(all_robot, ignore_index=True), metrics, list(primitives), options.rerun,
                    estimate.force_n, ee_path_m=ee_path_m)  # fmt: skip


def sanitize(obj: Any) -> Any:
    """JSON-ready copy: numpy scalars to Python, tuples to lists, non-finite floats to None."""
    if isinstance(obj, dict):
        return {str(k): sanitize(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [sanitize(v) for v in obj]
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        v = float(obj)
        return v if math.isfinite(v) else None
    if obj is None or isinstance(obj, str):
        return obj
    return str(obj)

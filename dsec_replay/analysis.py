"""``analyze``: one recording -> run table -> physics per source -> counterfactuals -> files.

The pipeline of the architecture, in one place:

1. ingest: :func:`dsec_replay.io.readers.open_recording` and the aligned run table;
2. model: the recording's ``/robot_description`` (``--urdf`` overrides, the packaged default is
   the last fallback); when the URDF is the packaged default's, the default model with its
   reflected rotor inertia is used;
3. physics of the recorded run: :func:`dsec_replay.recompute.recompute`, source ``recorded``;
4. counterfactuals: :func:`dsec_replay.sim.counterfactual.replay` under each controller, each
   recomputed with the same physics, sources ``fi``, ``bec``, ``dsec``;
5. outputs (atomic; an existing output folder needs ``force``): ``pairs.parquet``,
   ``robot.parquet``, ``metrics.json``, ``report.md``, ``report.html`` (self-contained),
   ``figures/*.png`` and ``timeline.rrd`` (Rerun 0.41, with a blueprint; ``rerun=False`` skips it); per source the smoothness (SPARC, LDLJ) of the end-effector speed and the
   controllable force (docs/metrics.md).

``peak_impact_force_n`` of the recorded source is the largest wrist force magnitude measured
while a body part was within 1 cm of the robot, when that contact is on the links beyond the
wrist sensor (``null`` otherwise, and without a wrench topic: the sensor cannot see it); of a
counterfactual, the largest simulated contact force with a body part. Body-part tracks are
smoothed over 0.2 s before the physics (tracking noise would dominate their velocity).
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from dsec_replay import __version__
from dsec_replay.critical_points import HumanTrack
from dsec_replay.errors import InputError, OutputExistsError, UsageError
from dsec_replay.io.profile import load_profile
from dsec_replay.io.readers import open_recording
from dsec_replay.io.runtable import RunTable, build_run_table
from dsec_replay.model.collision import resolve_primitives
from dsec_replay.model.primitives import BodyPart
from dsec_replay.model.robot import BASE_COORDINATES, RobotModel
from dsec_replay.physics.iso15066 import load_body_model
from dsec_replay.physics.params import LawParams
from dsec_replay.recompute import Recomputed, recompute
from dsec_replay.model.primitives import Primitive
from dsec_replay.report.html import render_html
from dsec_replay.report.timeline import write_timeline
from dsec_replay.report.interaction import controllable_force_n
from dsec_replay.report.smoothness import ee_kinematics, ldlj, sparc
from dsec_replay.sim.counterfactual import _smooth as _smooth_track
from dsec_replay.sim.counterfactual import replay
from dsec_replay.sim.engine import CONTROLLERS
from dsec_replay.sim.evaluate import summarize

SCHEMA_VERSION = 1
CONTACT_GAP_M = 0.01
#: Body-part tracks are smoothed over this window (s) before the physics (tracking noise).
TRACK_SMOOTHING_S = 0.2


def _period_s(frame: pd.DataFrame) -> float:
    return max(float(np.median(np.diff(frame.index.to_numpy()))) * 1e-9, 1e-6)


@dataclass(frozen=True)
class AnalyzeOptions:
    """What ``dsec-replay analyze`` was asked for."""

    profile: str = "ridgeback-6dof"
    urdf: Path | None = None
    base: str = "planar"
    humans: dict[str, tuple[float, float, float]] = field(default_factory=dict)
    controllers: tuple[str, ...] = CONTROLLERS
    counterfactual: bool = True
    rerun: bool = True
    law: LawParams = field(default_factory=LawParams)


def load_config(path: Path, base: AnalyzeOptions) -> AnalyzeOptions:
    """Options from a TOML file: top-level ``profile``, ``base``, ``controllers``, ``counterfactual``,
    ``rerun``, ``[humans]`` (PART = [x, y, z]) and ``[law]`` (any :class:`LawParams` field,
    ``region_overrides`` as ``[law.region_overrides.<region>]`` with e_max_j, e_min_j, decay_per_m).
    Keys not given keep the command line's values; an unknown key is an error."""
    import tomllib
    from dataclasses import fields, replace

    from dsec_replay.physics.energy import BoundParams

    try:
        data = tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as err:
        msg = f"cannot read config {path}: {err}"
        raise InputError(msg) from err
    allowed = {"profile", "base", "controllers", "counterfactual", "rerun", "humans", "law"}
    unknown = set(data) - allowed
    if unknown:
        msg = f"config {path}: unknown keys {sorted(unknown)}; allowed: {sorted(allowed)}"
        raise UsageError(msg)
    law_data = dict(data.get("law", {}))
    law_fields = {f.name for f in fields(LawParams)}
    bad = set(law_data) - law_fields
    if bad:
        msg = f"config {path}: unknown [law] keys {sorted(bad)}; allowed: {sorted(law_fields)}"
        raise UsageError(msg)
    if "region_overrides" in law_data:
        law_data["region_overrides"] = {k: BoundParams(**v) for k, v in law_data["region_overrides"].items()}
    try:
        law = replace(base.law, **law_data)
    except TypeError as err:
        msg = f"config {path}: {err}"
        raise UsageError(msg) from err
    humans = dict(base.humans)
    for name, xyz in data.get("humans", {}).items():
        humans[name] = (float(xyz[0]), float(xyz[1]), float(xyz[2]))
    return replace(
        base,
        profile=str(data.get("profile", base.profile)),
        base=str(data.get("base", base.base)),
        controllers=tuple(data.get("controllers", base.controllers)),
        counterfactual=bool(data.get("counterfactual", base.counterfactual)),
        rerun=bool(data.get("rerun", base.rerun)),
        humans=humans,
        law=law,
    )


@dataclass(frozen=True)
class Analysis:
    """Everything analyze computed (the files are written from it)."""

    run_table: RunTable
    model: RobotModel
    model_source: str
    pairs: pd.DataFrame
    robot: pd.DataFrame
    metrics: dict[str, Any]
    primitives: list[Primitive] = field(default_factory=list)
    rerun: bool = True


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    paths = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
    for p in paths:
        with p.open("rb") as fh:
            for block in iter(lambda: fh.read(1 << 20), b""):
                digest.update(block)
    return digest.hexdigest()


def _model(rt: RunTable, options: AnalyzeOptions) -> tuple[RobotModel, str]:
    default = RobotModel.default(base=options.base)
    if options.urdf is not None:
        return RobotModel.from_urdf_file(options.urdf, base=options.base), "file"
    text = rt.urdf_text
    if text is None:
        return default, "default"
    if hashlib.sha256(text.encode()).hexdigest() == default.urdf_sha256:
        return default, "recording"  # the packaged default, with its reflected rotor inertia
    return RobotModel.from_urdf_string(text, base=options.base), "recording"


def _coordinates(frame: pd.DataFrame, model: RobotModel) -> tuple[np.ndarray, np.ndarray]:
    q = np.zeros((len(frame), model.nv))
    v = np.zeros((len(frame), model.nv))
    for i, name in enumerate(model.coordinate_names):
        qc = name if name in BASE_COORDINATES else f"q_{name}"
        if qc not in frame or f"v_{name}" not in frame:
            msg = f"the recording has no {qc!r} (joint or base pose): check the profile's roles"
            raise InputError(msg)
        q[:, i] = frame[qc].interpolate(limit_direction="both").to_numpy()
        v[:, i] = frame[f"v_{name}"].interpolate(limit_direction="both").fillna(0.0).to_numpy()
    return q, v


def _humans(frame: pd.DataFrame, rt: RunTable | None, options: AnalyzeOptions, body_model: Any) -> dict[str, HumanTrack]:
    out: dict[str, HumanTrack] = {}
    n = len(frame)
    regions = {} if rt is None else {name: (p.region, p.radius_m) for name, p in rt.human_parts().items()}
    for name, (region, radius) in regions.items():
        cols = [f"{name}_{a}" for a in "xyz"]
        if not all(c in frame for c in cols):
            continue
        pts = frame[cols].interpolate(limit_direction="both").to_numpy()
        if np.isfinite(pts).all():
            # tracking noise (30 Hz, mm) would dominate the human velocity in v_rel: smooth first
            window = max(1, int(round(TRACK_SMOOTHING_S / _period_s(frame))))
            out[name] = HumanTrack(BodyPart(name, region, radius), _smooth_track(pts, window))
    for name, xyz in options.humans.items():
        region = body_model.region(name).id
        out[name] = HumanTrack(BodyPart(name, region, 0.05), np.tile(np.asarray(xyz, dtype=float), (n, 1)))
    return out


def _motion_metrics(model: RobotModel, robot: pd.DataFrame, pairs: pd.DataFrame) -> dict[str, float | None]:
    """SPARC and LDLJ of the end-effector speed, and the controllable force (docs/metrics.md)."""
    if "ee_link" not in model.link_names or len(robot) < 4:
        return {"sparc": None, "ldlj": None, "controllable_force_n": None}
    q = np.zeros((len(robot), model.nv))
    v = np.zeros((len(robot), model.nv))
    for i, name in enumerate(model.coordinate_names):
        qc = name if name in BASE_COORDINATES else f"q_{name}"
        q[:, i] = robot[qc].to_numpy()
        v[:, i] = robot[f"v_{name}"].to_numpy()
    _, ee_vel = ee_kinematics(model, q, v)
    t_ns = robot["time_ns"].to_numpy()
    fs = 1.0 / max(float(np.median(np.diff(t_ns))) * 1e-9, 1e-9)
    speed = np.linalg.norm(ee_vel, axis=1)
    near = pairs.groupby("time_ns")["distance_m"].min() < CONTACT_GAP_M
    mask = near.reindex(t_ns, fill_value=False).to_numpy()
    wrench = robot[["wrench_fx_n", "wrench_fy_n", "wrench_fz_n"]].to_numpy()
    rot, _ = model.link_placement(model.kinematics(q), "arm_ft_link") if "arm_ft_link" in model.link_names else (None, None)
    force = wrench if rot is None else np.einsum("nij,nj->ni", rot, wrench)
    return {
        "sparc": sparc(speed, fs),
        "ldlj": ldlj(speed, fs),
        "controllable_force_n": controllable_force_n(force, mask, ee_vel, times_ns=t_ns, margin_s=0.2),
    }


def _source_metrics(pairs: pd.DataFrame, robot: pd.DataFrame, peak_force: float | None, contacts: list[dict[str, Any]],
                    dt_s: float) -> dict[str, Any]:  # fmt: skip
    ratio = (pairs["energy_j"] / pairs["energy_bound_j"]).to_numpy()
    over = pairs.assign(over=ratio > 1.0).groupby("time_ns")["over"].any()
    di = pairs["danger_index"].replace(np.inf, np.nan)
    return {
        "peak_impact_force_n": peak_force,
        "peak_danger_index": float(di.max()) if len(di) and di.notna().any() else None,
        "peak_predicted_impact_force_n": float(pairs["f_imp_n"].max()) if len(pairs) else None,
        "max_energy_ratio": float(np.nanmax(ratio)) if len(ratio) else None,
        "time_over_bound_s": float(over.sum()) * dt_s,
        "max_kinetic_energy_j": float(robot["kinetic_energy_j"].max()),
        "completion_time_s": None,
        "contacts": contacts,
    }


def _recorded_peak(
    frame: pd.DataFrame, pairs: pd.DataFrame, sensed_links: set[str]
) -> tuple[float | None, list[dict[str, Any]]]:
    cols = ["wrench_fx_n", "wrench_fy_n", "wrench_fz_n"]
    if not all(c in frame for c in cols) or not len(pairs):
        return None, []
    closest = pairs.loc[pairs.groupby("time_ns")["distance_m"].idxmin()].set_index("time_ns")
    touching = closest["distance_m"] < CONTACT_GAP_M
    if touching.any() and not closest.loc[touching, "robot_link"].isin(sensed_links).all():
        return None, [{"note": "contact away from the wrist sensor: no measured force"}]
    near = touching
    force = np.linalg.norm(frame[cols].to_numpy(), axis=1)
    in_contact = near.reindex(frame.index, fill_value=False).to_numpy()
    if not in_contact.any():
        return 0.0, []
    starts = np.where(in_contact & ~np.r_[False, in_contact[:-1]])[0]
    ends = np.where(in_contact & ~np.r_[in_contact[1:], False])[0]
    t0 = frame.index[0]
    events = [
        {"start_s": (frame.index[a] - t0) * 1e-9, "end_s": (frame.index[b] - t0) * 1e-9,
         "peak_wrist_force_n": float(np.nanmax(force[a : b + 1]))}
        for a, b in zip(starts, ends, strict=True)
    ]  # fmt: skip
    return float(np.nanmax(force[in_contact])), events


@dataclass(frozen=True)
class LoadedRun:
    """A recording read into its run table, with the robot model, primitives and body model."""

    recording: Any
    run_table: RunTable
    model: RobotModel
    model_source: str
    primitives: list[Primitive]
    primitives_source: str
    body_model: Any


def load_run(path: Path, options: AnalyzeOptions) -> LoadedRun:
    """Read a recording and resolve the robot model and collision primitives (no physics yet)."""
    for c in options.controllers:
        if c not in CONTROLLERS:
            msg = f"unknown controller {c!r}; use fi, bec or dsec"
            raise UsageError(msg)
    recording = open_recording(path)
    rt = build_run_table(recording, load_profile(options.profile), urdf_override=options.urdf)
    model, model_source = _model(rt, options)
    primitives, prim_source = resolve_primitives(model.link_names, model.urdf_text, None)
    return LoadedRun(recording, rt, model, model_source, list(primitives), prim_source, load_body_model())


def analyze_recording(path: Path, options: AnalyzeOptions) -> Analysis:
    """Run the whole pipeline on one recording (no files written)."""
    run = load_run(path, options)
    recording, rt, model, model_source = run.recording, run.run_table, run.model, run.model_source
    primitives, prim_source, body_model = run.primitives, run.primitives_source, run.body_model
    frame = rt.frame
    humans = _humans(frame, rt, options, body_model)
    if not humans:
        msg = "no body part is tracked in the recording; give one with --human PART=X,Y,Z"
        raise InputError(msg)
    q, v = _coordinates(frame, model)
    rec = recompute(model, frame.index.to_numpy(), q, v, primitives, humans, body_model, options.law, source="recorded")
    robot = _robot_table(rec, frame)
    dt_s = float(np.median(np.diff(frame.index.to_numpy()))) * 1e-9
    sensed = model.rigid_descendants("arm_ft_link") if "arm_ft_link" in model.link_names else set()
    peak, events = _recorded_peak(frame, rec.pairs, sensed)
    sources: dict[str, Any] = {"recorded": _source_metrics(rec.pairs, robot, peak, events, dt_s)}
    sources["recorded"].update(_motion_metrics(model, robot, rec.pairs))
    all_pairs = [rec.pairs]
    all_robot = [robot]
    if options.counterfactual and model.base == "planar" and model.name == "ridgeback_6dof":
        for cf in replay(rt, model, primitives, body_model, options.controllers, law=options.law):  # type: ignore[arg-type]
            cf_frame = cf.frame.iloc[::2]  # the run table's 500 Hz grid
            cq, cv = _coordinates(cf_frame, model)
            cf_humans = _humans(cf_frame, rt, AnalyzeOptions(humans=options.humans), body_model)
            res = recompute(model, cf_frame.index.to_numpy(), cq, cv, primitives, cf_humans, body_model, options.law,
                            source=cf.controller)  # fmt: skip
            cf_robot = _robot_table(res, cf_frame)
            summary = summarize(cf.result)
            contacts = cf.result.contacts.to_dict(orient="records")
            sources[cf.controller] = _source_metrics(res.pairs, cf_robot, summary.peak_impact_force_n, contacts, 2 * 1e-3)
            sources[cf.controller].update(_motion_metrics(model, cf_robot, res.pairs))
            sources[cf.controller]["completion_time_s"] = summary.completed_s
            all_pairs.append(res.pairs)
            all_robot.append(cf_robot)
    metrics = {
        "schema_version": SCHEMA_VERSION,
        "input": {
            "path": str(path),
            "sha256": _sha256(path),
            "format": recording.format,
            "duration_s": float((frame.index[-1] - frame.index[0]) * 1e-9),
            "recovered": bool(recording.health.recovered),
        },
        "tool": {"name": "dsec-replay", "version": __version__},
        "model": {"name": model.name, "urdf_sha256": model.urdf_sha256, "source": model_source,
                  "primitives": prim_source},  # fmt: skip
        "config": {"profile": options.profile, "base": options.base, "controllers": list(options.controllers),
                   "counterfactual": options.counterfactual, "law": options.law.as_dict(),
                   "humans": {k: list(v_) for k, v_ in options.humans.items()}},  # fmt: skip
        "run_info": rt.header.get("run_info"),
        "sources": sources,
    }
    if options.counterfactual and len(all_pairs) == 1:
        metrics["counterfactual_note"] = "counterfactuals need the default planar model (ridgeback_6dof)"
    return Analysis(rt, model, model_source, pd.concat(all_pairs, ignore_index=True),
                    pd.concat(all_robot, ignore_index=True), metrics, list(primitives), options.rerun)  # fmt: skip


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


def _figures(analysis: Analysis, out: Path) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = []
    fig, ax = plt.subplots(figsize=(8, 4.5))
    for source, grp in analysis.robot.groupby("source", sort=False):
        t = (grp["time_ns"].to_numpy() - analysis.robot["time_ns"].min()) * 1e-9
        ax.plot(t, grp["contact_force_n"], label=str(source))
    names.append(_finish(fig, ax, out, "force_time.png", "time (s)", "contact force (N)",
                         "Contact force per controller (recorded: wrist sensor magnitude)"))  # fmt: skip
    fig, ax = plt.subplots(figsize=(8, 4.5))
    worst = analysis.pairs.assign(ratio=analysis.pairs["energy_j"] / analysis.pairs["energy_bound_j"])
    for source, grp in worst.groupby("source", sort=False):
        series = grp.groupby("time_ns")["ratio"].max()
        t = (series.index.to_numpy() - analysis.robot["time_ns"].min()) * 1e-9
        ax.plot(t, series.to_numpy(), label=str(source))
    ax.axhline(1.0, color="k", lw=0.8, ls="--", label="E_j = Ē_j")
    names.append(_finish(fig, ax, out, "energy_ratio.png", "time (s)", "max over pairs of E_j / Ē_j (-)",
                         "Directional energy against its distance-dependent bound"))  # fmt: skip
    names.append(_figure_ee_path(analysis, out, plt))
    names.append(_figure_internal_states(analysis, out, plt))
    return names


def _finish(fig: Any, ax: Any, out: Path, name: str, xlabel: str, ylabel: str, title: str) -> str:
    """Label, legend, grid and save a one-axes figure into ``out/figures/name``; returns ``name``."""
    import matplotlib.pyplot as plt

    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out / "figures" / name, dpi=110)
    plt.close(fig)
    return name


def _figure_ee_path(analysis: Analysis, out: Path, plt: Any) -> str:
    """Fig. 9 style: the end-effector path per source, top view (m)."""
    model = analysis.model
    fig, ax = plt.subplots(figsize=(6.5, 5))
    for source, grp in analysis.robot.groupby("source", sort=False):
        q = np.zeros((len(grp), model.nv))
        for i, name in enumerate(model.coordinate_names):
            col = name if name in BASE_COORDINATES else f"q_{name}"
            q[:, i] = grp[col].to_numpy() if col in grp else 0.0
        _, ee = model.link_placement(model.kinematics(q), "ee_link" if "ee_link" in model.link_names else model.link_names[-1])
        ax.plot(ee[:, 0], ee[:, 1], label=str(source))
    for name, part in analysis.run_table.human_parts().items():
        pts = part.point_m[np.all(np.isfinite(part.point_m), axis=1)]
        if len(pts):
            ax.scatter(pts[:, 0].mean(), pts[:, 1].mean(), marker="x", color="k")
            ax.annotate(name, (pts[:, 0].mean(), pts[:, 1].mean()), textcoords="offset points", xytext=(4, 4))
    ax.axis("equal")
    return _finish(fig, ax, out, "ee_path.png", "x (m, world)", "y (m, world)",
                   "End-effector path per controller (top view; x = body parts)")  # fmt: skip


def _figure_internal_states(analysis: Analysis, out: Path, plt: Any) -> str:
    """Fig. 10 style, most critical pair: E_j and Ē_j, P_ext and P_damp, normal and tangential speed
    with the DSEC damping, Danger Index and F_imp."""
    pairs = analysis.pairs
    ratio = pairs["energy_j"] / pairs["energy_bound_j"]
    critical = str(pairs.loc[ratio.idxmax(), "pair"]) if len(pairs) else ""
    sel = pairs[pairs["pair"] == critical]
    t0 = analysis.robot["time_ns"].min()
    fig, axes = plt.subplots(4, 1, figsize=(8, 10), sharex=True)
    colors = {"recorded": "C0", "fi": "C1", "bec": "C2", "dsec": "C3"}
    for source, grp in sel.groupby("source", sort=False):
        t = (grp["time_ns"].to_numpy() - t0) * 1e-9
        c = colors.get(str(source))
        axes[0].plot(t, np.maximum(grp["energy_j"], 1e-4), color=c, label=f"E_j {source}")
        axes[0].plot(t, grp["energy_bound_j"], ls="--", color=c, label=f"Ē_j {source}")
        if source == "dsec":
            axes[1].plot(t, grp["p_ext_w"], label="P_ext (dsec)")
            axes[1].plot(t, grp["d_dsec_nspm"] * grp["v_proj_mps"] ** 2, label="P_damp = d v² (dsec)")
        axes[3].plot(t, grp["danger_index"], color=c, label=f"f_D {source}")
        if source in ("bec", "dsec"):
            axes[2].plot(t, grp["v_proj_mps"], color=c, label=f"normal v_proj {source}")
            axes[2].plot(t, grp["v_tan_mps"], ls=":", color=c, label=f"tangential {source}")
        if source == "dsec":
            axd = axes[2].twinx()
            axd.plot(t, grp["d_dsec_nspm"], color="k", lw=0.8, label="d_c,j dsec (N s/m)")
            axd.set_ylabel("DSEC damping (N s/m)")
            axd.legend(fontsize=7, loc="upper right")
    ax2 = axes[3].twinx()
    rec = sel[sel["source"] == "recorded"]
    ax2.plot((rec["time_ns"].to_numpy() - t0) * 1e-9, rec["f_imp_n"], color="gray", lw=0.8, label="F_imp recorded (N)")
    ax2.set_ylabel("predicted F_imp (N)")
    axes[0].set_yscale("log")
    axes[0].set_ylabel("energy (J, log; floor 1e-4)")
    axes[1].set_ylabel("power (W)")
    axes[2].set_ylabel("speed (m/s)")
    axes[3].set_ylabel("Danger Index (J)")
    axes[3].set_xlabel("time (s)")
    axes[0].set_title(f"Internal states of the most critical pair {critical}")
    for ax in axes:
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7, loc="upper left")
    ax2.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    fig.savefig(out / "figures" / "internal_states.png", dpi=110)
    plt.close(fig)
    return "internal_states.png"


def _report_md(analysis: Analysis, figures: Sequence[str]) -> str:
    m = analysis.metrics
    lines = [
        f"# dsec-replay analysis of `{Path(m['input']['path']).name}`",
        "",
        f"- input sha256 `{m['input']['sha256']}`, format {m['input']['format']}, "
        f"duration {m['input']['duration_s']:.2f} s",
        f"- model {m['model']['name']} ({m['model']['source']}), urdf sha256 `{m['model']['urdf_sha256'][:16]}...`",
        f"- tool dsec-replay {m['tool']['version']}",
        "",
        "| source | peak impact force (N) | peak predicted F_imp (N) | peak Danger Index (J) | max E_j/Ē_j | time over bound (s) |",
        "|---|---|---|---|---|---|",
    ]
    for source, s in m["sources"].items():
        def fmt(x: Any, spec: str = ".1f") -> str:
            return "n/a" if x is None else format(x, spec)

        lines.append(
            f"| {source} | {fmt(s['peak_impact_force_n'])} | {fmt(s['peak_predicted_impact_force_n'])} | "
            f"{fmt(s['peak_danger_index'], '.2f')} | {fmt(s['max_energy_ratio'], '.2f')} | {s['time_over_bound_s']:.3f} |"
        )
    lines += ["", *[f"![{f}](figures/{f})" for f in figures], ""]
    return "\n".join(lines)


def write_analysis(analysis: Analysis, out: Path, *, force: bool = False) -> Path:
    """Write the analysis files into ``out`` atomically (a temporary folder renamed into place)."""
    if out.exists() and not force:
        msg = f"{out} exists; use --force to replace it"
        raise OutputExistsError(msg)
    out.parent.mkdir(parents=True, exist_ok=True)
    stage = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    stage.chmod(0o755)  # mkdtemp makes it private; a report folder is an ordinary folder
    try:
        (stage / "figures").mkdir()
        analysis.pairs.to_parquet(stage / "pairs.parquet", index=False)
        analysis.robot.to_parquet(stage / "robot.parquet", index=False)
        (stage / "metrics.json").write_text(json.dumps(analysis.metrics, indent=2, default=_json_default) + "\n")
        figures = _figures(analysis, stage)
        (stage / "report.md").write_text(_report_md(analysis, figures))
        pngs = {name: (stage / "figures" / name).read_bytes() for name in figures}
        topics = sorted(analysis.run_table.header.get("time_bases", {}))
        title = f"dsec-replay analysis of {Path(str(analysis.metrics['input']['path'])).name}"
        (stage / "report.html").write_text(render_html(title, analysis.metrics, pngs, topics), encoding="utf-8")
        if analysis.rerun:
            write_timeline(analysis, stage / "timeline.rrd", analysis.primitives)
            (stage / "timeline.rrd").chmod(0o644)
        if out.exists():
            old = out.with_name(f".{out.name}.old")
            if old.exists():
                shutil.rmtree(old)
            os.replace(out, old)
            os.replace(stage, out)
            shutil.rmtree(old)
        else:
            os.replace(stage, out)
    finally:
        if stage.exists():
            shutil.rmtree(stage, ignore_errors=True)
    return out


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, float) and not np.isfinite(obj):
        return None
    return str(obj)

"""What a run gives every source's physics: its coordinates, body-part tracks, wrist wrench and sample period.

Shared by the recorded run's physics, the replays' (:mod:`dsec_replay.analysis`) and the
sensitivity's shifted copies (:mod:`dsec_replay.sensitivity`): the coordinates and velocities
of the model from the run table, the tracked body parts on the run's grid (smoothed against
tracking noise) with the ``--human`` fixed parts, the wrist force, the links the wrist sensor
measures, and the evidence without the guiding hand's pairs.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from typing import Any

import numpy as np
import pandas as pd

from dsec_replay.critical_points import HumanTrack
from dsec_replay.errors import InputError
from dsec_replay.io.runtable import RunTable
from dsec_replay.metrics.contacts import Evidence
from dsec_replay.model.primitives import BodyPart
from dsec_replay.model.robot import BASE_COORDINATES, RobotModel
from dsec_replay.options import AnalyzeOptions
from dsec_replay.physics.body_model import BodyModel
from dsec_replay.tracks import causal_linear_fit

#: Body-part tracks are smoothed over this window (s) before the physics (tracking noise).
TRACK_SMOOTHING_S = 0.2


#: Radius (m) of a body part given with --human (no recording or profile says otherwise).
FIXED_PART_RADIUS_M = 0.05


def period_s(frame: pd.DataFrame) -> float:
    return max(float(np.median(np.diff(frame.index.to_numpy()))) * 1e-9, 1e-6)


def coordinates(frame: pd.DataFrame, model: RobotModel) -> tuple[np.ndarray, np.ndarray]:
    q = np.zeros((len(frame), model.nv))
    v = np.zeros((len(frame), model.nv))
    missing = [n for n in model.coordinate_names
               if (n if n in BASE_COORDINATES else f"q_{n}") not in frame or f"v_{n}" not in frame]  # fmt: skip
    if missing:
        have = sorted(c.removeprefix("q_") for c in frame.columns if c.startswith("q_"))
        base_missing = [n for n in missing if n in BASE_COORDINATES]
        hints = []
        if base_missing and len(base_missing) == len(missing):
            hints.append("a fixed-base arm needs --base fixed")
        else:
            hints.append(f"the model {model.name!r} expects joints the recording lacks: give the robot's URDF with --urdf")
            if base_missing:
                hints.append("add --base fixed if the robot does not drive")
        msg = (f"the recording has no {', '.join(missing[:4])}{' ...' if len(missing) > 4 else ''} for model "
               f"{model.name!r} (recorded joints: {', '.join(have[:6]) or 'none'}{' ...' if len(have) > 6 else ''}): "
               + "; ".join(hints) + "; or map the joint-state topic with --map joint_states=TOPIC")
        raise InputError(msg)
    for i, name in enumerate(model.coordinate_names):
        qc = name if name in BASE_COORDINATES else f"q_{name}"
        q[:, i] = frame[qc].interpolate(limit_direction="both").to_numpy()
        v[:, i] = frame[f"v_{name}"].interpolate(limit_direction="both").fillna(0.0).to_numpy()
    return q, v


def coordinate_table(frame: pd.DataFrame, model: RobotModel, q: np.ndarray, v: np.ndarray) -> pd.DataFrame:
    """``time_ns`` and the coordinates and velocities of a run, named as in its robot table
    (:func:`_robot_table`: base coordinates by name, joints ``q_<name>``, velocities ``v_<name>``)."""
    cols: dict[str, Any] = {"time_ns": frame.index.to_numpy()}
    for i, name in enumerate(model.coordinate_names):
        cols[name if name in BASE_COORDINATES else f"q_{name}"] = q[:, i]
    for i, name in enumerate(model.coordinate_names):
        cols[f"v_{name}"] = v[:, i]
    return pd.DataFrame(cols)


def body_part_tracks(
    frame: pd.DataFrame, rt: RunTable, options: AnalyzeOptions, body_model: BodyModel, *, smooth: bool = True
) -> dict[str, HumanTrack]:
    """Body-part tracks on ``frame``'s grid: the run table's parts (a causal line fit over the
    last TRACK_SMOOTHING_S against tracking noise when ``smooth``, :mod:`dsec_replay.tracks`)
    and the ``--human`` fixed parts."""
    out: dict[str, HumanTrack] = {}
    n = len(frame)
    for name, p in rt.human_parts().items():
        cols = [f"{name}_{a}" for a in "xyz"]
        if not all(c in frame for c in cols):
            continue
        pts = frame[cols].interpolate(limit_direction="both").to_numpy()
        if not np.isfinite(pts).all():
            continue
        bcols = [f"{name}_b_{a}" for a in "xyz"]
        b = frame[bcols].interpolate(limit_direction="both").to_numpy() if all(c in frame for c in bcols) else None
        if b is not None and not np.isfinite(b).all():
            b = None
        if smooth:
            t = (frame.index.to_numpy() - frame.index[0]) * 1e-9
            pts = causal_linear_fit(pts, t, TRACK_SMOOTHING_S)
            b = None if b is None else causal_linear_fit(b, t, TRACK_SMOOTHING_S)
        out[name] = HumanTrack(BodyPart(name, p.region, p.radius_m), pts, b)
    for name, xyz in options.humans.items():
        region = body_model.region(name).id
        out[name] = HumanTrack(BodyPart(name, region, FIXED_PART_RADIUS_M), np.tile(np.asarray(xyz, dtype=float), (n, 1)))
    return out


def wrench_force(frame: pd.DataFrame) -> np.ndarray | None:
    cols = ["wrench_fx_n", "wrench_fy_n", "wrench_fz_n"]
    if not all(c in frame for c in cols):
        return None
    f = np.linalg.norm(frame[cols].to_numpy(dtype=float), axis=1)
    return f if np.isfinite(f).any() else None


def sensor_link(model: RobotModel, rt: RunTable | None = None) -> str | None:
    """The force/torque sensor's link: the run table's wrench link (``--map wrench.link=LINK`` or
    the messages' frame) when the model has it, else ``arm_ft_link`` (the default model's)."""
    info = (rt.header.get("wrench") or {}) if rt is not None else {}
    link = info.get("link") if isinstance(info, dict) else None
    if isinstance(link, str) and link in model.link_names:
        return link
    return "arm_ft_link" if "arm_ft_link" in model.link_names else None


def end_effector_link(model: RobotModel) -> str:
    """``ee_link`` when the model has one, else its deepest link (the most joints from the root)."""
    if "ee_link" in model.link_names:
        return "ee_link"
    depth = {lk: int(model.support_mask(lk).sum()) for lk in model.link_names}
    return max(model.link_names, key=lambda lk: (depth[lk], -model.link_names.index(lk)))


def sensed_links(model: RobotModel, rt: RunTable | None = None) -> set[str]:
    link = sensor_link(model, rt)
    return model.rigid_descendants(link) if link is not None else set()


def without_guiding(ev: Evidence, pairs: pd.DataFrame, guiding: Sequence[str]) -> Evidence:
    """The evidence with the guiding hand's pairs never touching: on a guidance task its force
    at the handle is the operator's input (``peak_operator_force_n``), not a contact, as in the
    replays, where the hand is attached to the tool and pushes through the intent force."""
    if not guiding:
        return ev
    drop = {str(p) for p in pairs.loc[pairs["body_part"].isin(list(guiding)), "pair"].unique()}
    touching = {p: (np.zeros_like(m) if p in drop else m) for p, m in ev.touching.items()}
    note = ev.note + f"; guiding parts ({', '.join(guiding)}): the operator's input, not contacts"
    return replace(ev, touching=touching, note=note)

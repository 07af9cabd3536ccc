"""How the recorded headline moves with the human's tracking error (metrics.json ``sensitivity``).

The recorded source recomputed with every tracked body part moved by the law's tracking error
along each world axis (:data:`SENSITIVITY_AXES`); the robot does not move, so the recorded
kinematics serve every shift. ``analyze`` computes the six shifts in two forked children during
the replays (:func:`shift_headlines`) and :func:`sensitivity` gathers them: the range of each
headline number and what changes (worst pair, within F_T, the parts touched).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from dsec_replay.critical_points import HumanTrack
from dsec_replay.estimate import estimate_contact_forces, observe
from dsec_replay.loading import LoadedRun
from dsec_replay.metrics.blocks import pair_groups
from dsec_replay.metrics.contacts import recorded_evidence
from dsec_replay.metrics.summary import source_metrics
from dsec_replay.model.robot import Kinematics
from dsec_replay.options import AnalyzeOptions
from dsec_replay.physics.params import LawParams
from dsec_replay.recompute import bec_damping_column, recompute
from dsec_replay.run_inputs import (
    coordinates,
    period_s,
    sensed_links,
    without_guiding,
    wrench_force,
)

#: Axis shifts of the human position for the sensitivity of the recorded headline.
SENSITIVITY_AXES = (("+x", (1, 0, 0)), ("-x", (-1, 0, 0)), ("+y", (0, 1, 0)), ("-y", (0, -1, 0)),
                    ("+z", (0, 0, 1)), ("-z", (0, 0, -1)))  # fmt: skip


def headline(m: dict[str, Any]) -> dict[str, Any]:
    w = m.get("worst_contact") or {}
    hz = m.get("hazard") or {}
    return {
        "worst_contact_pair": w.get("pair"),
        "worst_contact_start_s": w.get("start_s"),
        "impact_speed_mps": w.get("impact_speed_mps"),
        "predicted_impact_force_n": w.get("predicted_impact_force_n"),
        "peak_force_n": w.get("peak_force_n"),
        "within_transient_limit": w.get("within_transient_limit"),
        "contacted_parts": sorted({c["body_part"] for c in m.get("contacts", [])}),
        "max_energy_ratio_before_contact": m.get("max_energy_ratio_before_contact"),
        "hazard_peak_predicted_impact_force_n": hz.get("peak_predicted_impact_force_n"),
        "hazard_peak_danger_index": hz.get("peak_danger_index"),
    }


def shift_headlines(
    run: LoadedRun, humans: dict[str, HumanTrack], law: LawParams, guiding: Sequence[str],
    kin: Kinematics | None, axes: Sequence[tuple[str, tuple[int, int, int]]],
) -> dict[str, Any]:  # fmt: skip
    """The recorded headline per shift of ``axes`` (every tracked body part moved by the tracking
    error along the axis; the robot does not move: ``kin`` serves every shift)."""
    rt, model = run.run_table, run.model
    frame = rt.frame
    q, v = coordinates(frame, model)
    delta = law.tracking_error_m
    shifts: dict[str, Any] = {}
    wrench = wrench_force(frame)
    t0 = int(frame.index[0])
    observed = observe(model, frame, q, v)  # the robot's residual: every shift's (the robot does not move)
    for label, axis in axes:
        off = delta * np.asarray(axis, dtype=float)
        moved = {n: HumanTrack(h.part, h.a_m + off, None if h.b_m is None else h.b_m + off) for n, h in humans.items()}
        rec = recompute(model, frame.index.to_numpy(), q, v, run.primitives, moved, run.body_model, law, source="recorded",
                        kin=kin)  # fmt: skip
        est = estimate_contact_forces(model, frame, q, v, rec.pairs, observed)
        groups = pair_groups(rec.pairs)
        ev = without_guiding(recorded_evidence(rec.pairs, wrench, sensed_links(model, rt), est.force_n, groups),
                              rec.pairs, guiding)  # fmt: skip
        m = source_metrics(rec.pairs, rec.robot, ev, run.body_model, t0_ns=t0, dt_s=period_s(frame),
                           bec_column=bec_damping_column(law.bec_weighting), groups=groups)  # fmt: skip
        shifts[label] = headline(m)
        # only the headline is kept: the shift's tables go before the next shift's are built (held
        # until the name is rebound, two pairs tables were alive at once: +90 MB on a 30 s run)
        del rec, est, groups, ev, m
    return shifts


def sensitivity(
    run: LoadedRun, options: AnalyzeOptions, humans: dict[str, HumanTrack], law: LawParams, nominal: dict[str, Any],
    guiding: Sequence[str] = (), kin: Kinematics | None = None, *, shifts: dict[str, Any] | None = None,
) -> dict[str, Any]:  # fmt: skip
    """The recorded headline with every tracked body part shifted by +-delta along each world axis
    (``shifts``: the headlines of :func:`shift_headlines` when computed elsewhere, else here)."""
    delta = law.tracking_error_m
    if shifts is None:
        shifts = shift_headlines(run, humans, law, guiding, kin, SENSITIVITY_AXES)
    shifts = {label: shifts[label] for label, _ in SENSITIVITY_AXES}  # axis order, whoever computed them
    base = headline(nominal)
    ranges: dict[str, Any] = {}
    for key, value in base.items():
        vals = [s[key] for s in shifts.values()]
        if isinstance(value, (int, float)) and not isinstance(value, bool) and all(
            isinstance(x, (int, float)) and not isinstance(x, bool) for x in vals
        ):
            ranges[key] = {"nominal": value, "min": min([value, *vals]), "max": max([value, *vals])}
        else:
            ranges[key] = {"nominal": value, "changes": any(x != value for x in vals)}
    changes = [k for k in ("worst_contact_pair", "within_transient_limit", "contacted_parts")
               if any(s[k] != base[k] for s in shifts.values())]  # fmt: skip
    return {
        "human_position_error_m": delta,
        "shifts": list(shifts),
        "headline": ranges,
        "per_shift": shifts,
        "depends_on_tracking": changes,
        "note": (
            "the recorded source recomputed with every tracked body part moved by the tracking error along "
            "each world axis; 'depends_on_tracking' lists what changes (worst pair, whether it is within F_T, "
            "which parts are touched)"
        ),
    }

"""The per-source block of ``metrics.json`` (schema 2, docs/metrics.md), from one source's tables.

Every number names what it is about: contacts name their pair, body part, region, time and the
kind of force (``measured``, ``simulated``, ``estimated``, ``predicted``); the energy-bound
figures are split by phase and name the pair and time of their maximum; the far-field hazard
view is separate and names pair, time and distance of its peaks; ``peak_danger_index`` is the
largest Danger Index over the whole run (every pair, apart or touching), with its pair and time.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import pandas as pd

from dsec_replay.metrics.blocks import pair_groups, unique_times
from dsec_replay.metrics.contacts import Evidence, contact_events, contact_mask, worst_contact
from dsec_replay.metrics.hazard import hazard
from dsec_replay.metrics.phases import (
    BOUND_TOLERANCE,
    binding_pair,
    braking_by_pair,
    energy_by_phase,
)
from dsec_replay.physics.body_model import BodyModel


def peak_danger_index(pairs: pd.DataFrame, t0_ns: int) -> dict[str, Any]:
    """The largest Danger Index (J, pairs column ``danger_index_j``) over the whole run and every
    pair, with its pair and time (s from ``t0_ns``); non-finite values are skipped, and all
    three are None when no sample has a finite one."""
    out: dict[str, Any] = {"peak_danger_index": None, "peak_danger_index_pair": None, "peak_danger_index_s": None}
    if "danger_index_j" not in pairs or not len(pairs):
        return out
    di = pairs["danger_index_j"].to_numpy(dtype=float)
    finite = np.isfinite(di)
    if not finite.any():
        return out
    k = int(np.flatnonzero(finite)[np.argmax(di[finite])])
    row = pairs.iloc[k]
    out.update({"peak_danger_index": float(di[k]), "peak_danger_index_pair": str(row["pair"]),
                "peak_danger_index_s": (int(row["time_ns"]) - t0_ns) * 1e-9})  # fmt: skip
    return out


def source_metrics(
    pairs: pd.DataFrame,
    robot: pd.DataFrame,
    evidence: Evidence,
    body_model: BodyModel,
    *,
    t0_ns: int,
    dt_s: float,
    bec_column: str,
    tolerance: float = BOUND_TOLERANCE,
    groups: Mapping[str, pd.DataFrame] | None = None,
) -> dict[str, Any]:
    """Contacts, worst contact, phase-split bound, hazard horizon and braking of one source
    (``groups``: :func:`~dsec_replay.metrics.blocks.pair_groups` of ``pairs`` when the caller has it)."""
    groups = pair_groups(pairs) if groups is None else groups
    events = contact_events(pairs, evidence, body_model, t0_ns, groups)
    worst = worst_contact(events)
    times = unique_times(pairs)
    in_contact = contact_mask(times, events, t0_ns)
    first = min((e["start_ns"] for e in events), default=None)
    phases = energy_by_phase(pairs, in_contact, first, dt_s, t0_ns, tolerance=tolerance, times=times)
    braking = braking_by_pair(pairs, dt_s, {e["pair"] for e in events}, groups)
    peak = max(events, key=lambda e: e["peak_force_n"]) if events else None
    bec_on = robot[bec_column].to_numpy() > 0.0 if bec_column in robot else np.zeros(len(robot), dtype=bool)
    return {
        "contacts": events,
        "contact_evidence": evidence.note,
        "worst_contact": worst,
        "peak_impact_force_n": peak["peak_force_n"] if peak else 0.0,
        "peak_impact_force_kind": peak["force_kind"] if peak else None,
        "peak_impact_force_pair": peak["pair"] if peak else None,
        "predicted_impact_force_n": worst["predicted_impact_force_n"] if worst else None,
        "danger_index_at_impact": worst["danger_index"] if worst else None,
        "first_contact_s": (first - t0_ns) * 1e-9 if first is not None else None,
        "max_energy_ratio_before_contact": phases["before_contact"]["max_energy_ratio"],
        "time_over_bound_before_contact_s": phases["before_contact"]["time_over_bound_s"],
        "max_energy_ratio_in_contact": phases["in_contact"]["max_energy_ratio"],
        "time_over_bound_in_contact_s": phases["in_contact"]["time_over_bound_s"],
        "energy_bound": phases,
        **peak_danger_index(pairs, t0_ns),
        "hazard": hazard(pairs, t0_ns),
        "braking": braking,
        "binding_pair": binding_pair(braking),
        "bec_braking_time_s": float(bec_on.sum()) * dt_s,
        "max_kinetic_energy_j": float(robot["kinetic_energy_j"].max()) if len(robot) else None,
        "sample_period_s": dt_s,
    }

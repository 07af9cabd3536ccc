"""Per-trial summaries of simulated runs: what Table II/III and the tests compare.

``peak_impact_force_n`` is the largest contact force (N) between the robot and a human body
part during the run (objects such as the guidance dummy do not count). ``bound_excess_j`` checks
the DSEC guarantee on the run: at every control step before the first human contact where the
law was feasible, E_{j,n+1} - Ē_{j,n+1} minus the tolerance |E_{j,n+1} - E_{j,n}| +
|Ē_{j,n+1} - Ē_{j,n}| (J). The law enforces first-order predictions (eqs. 12-13) made at the
start of each step with the Jacobians, mass matrix and directions held; its prediction error is
at most the change of E and Ē over that one step, which is the tolerance. A value <= 0 means the
bound held within it at every such step. Contacts are excluded because the contact force is
not known to the controller (it acts through the robot's dynamics, not through its P_ext).
Only steps where DSEC-Aware may act on the pair count (``ctl~<pair>``: monitored, not excluded
by the law's patterns, closable by the robot); ``max_energy_ratio`` is taken over those too.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dsec_replay.sim.engine import SimResult
from dsec_replay.sim.spec import float_columns


@dataclass(frozen=True)
class TrialSummary:
    """Numbers of one simulated run (SI units)."""

    peak_impact_force_n: float
    first_contact_s: float | None
    impact_speed_mps: float | None
    completed_s: float | None
    max_energy_ratio: float
    bound_excess_j: float
    steps_over_bound: int
    max_kinetic_energy_j: float


def summarize(result: SimResult) -> TrialSummary:
    """Summarize one run (see the module docstring for the definitions)."""
    contacts = result.contacts
    human = contacts[contacts["region"].notna()] if len(contacts) else contacts
    peak = float(human["peak_force_n"].max()) if len(human) else 0.0
    first = float(human["start_s"].min()) if len(human) else None
    speed = float(human.sort_values("start_s")["impact_speed_mps"].iloc[0]) if len(human) else None
    frame = result.frame
    t_s = frame.index.to_numpy() * 1e-9
    pre = t_s < (first if first is not None else np.inf)
    worst = -np.inf
    over = 0
    ratio = 0.0
    cols = float_columns(frame)
    for pair in result.pairs:
        e = cols[f"E~{pair}"]
        b = cols[f"Ebar~{pair}"]
        feas = cols[f"feasible~{pair}"] > 0.5
        # steps where DSEC-Aware may act on the pair (monitored, not excluded, closable)
        ctl = cols[f"ctl~{pair}"] > 0.5 if f"ctl~{pair}" in cols else np.ones(e.size, dtype=bool)
        if ctl.any():
            ratio = max(ratio, float(np.max(e[ctl] / b[ctl])))
        if e.size < 2:
            continue
        tol = np.abs(np.diff(e)) + np.abs(np.diff(b))
        excess = (e[1:] - b[1:]) - tol
        use = pre[1:] & feas[:-1] & ctl[:-1]
        if use.any():
            worst = max(worst, float(np.max(excess[use])))
            over += int(np.sum(excess[use] > 0.0))
    return TrialSummary(
        peak_impact_force_n=peak,
        first_contact_s=first,
        impact_speed_mps=speed,
        completed_s=result.completed_s,
        max_energy_ratio=ratio,
        bound_excess_j=worst,
        steps_over_bound=over,
        max_kinetic_energy_j=float(frame["kinetic_energy_j"].max()),  # (pandas' max: NaN skipped)
    )

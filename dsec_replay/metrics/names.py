"""The one table of display names, units and directions used by every renderer.

Every table, figure and template labels a metric, a source or a unit from here, so that
``table.md``, ``table.tex``, ``table.csv``, ``table.json`` and the HTML pages say the same thing.
Units are written in SI with a thin space, ``N s/m`` for damping (never ``nspm`` or ``N·s/m``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

Better = Literal["lower", "higher", "closer_to_zero", "none"]


@dataclass(frozen=True)
class MetricName:
    """How a per-source metric is shown: label, unit (``""`` for dimensionless) and direction."""

    key: str
    label: str
    unit: str
    better: Better
    #: The tasks it applies to (run info ``task``/``scenario`` kind); empty = every run.
    applies_to: tuple[str, ...] = ()

    @property
    def header(self) -> str:
        """``label (unit)`` or ``label`` when dimensionless."""
        return f"{self.label} ({self.unit})" if self.unit else self.label


METRICS: dict[str, MetricName] = {
    m.key: m
    for m in (
        MetricName("peak_impact_force_n", "Peak impact force", "N", "lower", applies_to=("collision",)),
        MetricName("predicted_impact_force_n", "Predicted impact force at impact", "N", "lower"),
        MetricName("danger_index_at_impact", "Danger Index at impact", "J", "lower", applies_to=("collision",)),
        MetricName("peak_danger_index", "Peak Danger Index", "J", "lower", applies_to=("collision",)),
        MetricName("hazard_peak_predicted_impact_force_n", "Peak predicted impact force (approach)", "N", "lower"),
        MetricName("hazard_peak_danger_index", "Peak Danger Index (approach)", "J", "lower"),
        MetricName("max_energy_ratio_before_contact", "Max E/Ē before contact", "", "lower"),
        MetricName("time_over_bound_before_contact_s", "Time over bound before contact", "s", "lower"),
        MetricName("max_kinetic_energy_j", "Max kinetic energy", "J", "none"),
        MetricName("completion_time_s", "Completion time", "s", "lower", applies_to=("guidance",)),
        MetricName("sparc", "Smoothness SPARC", "", "higher"),
        MetricName("ldlj", "Smoothness LDLJ", "", "higher"),
        MetricName("controllable_force_n", "Controllable force", "N", "higher", applies_to=("guidance",)),
        MetricName("peak_operator_force_n", "Peak operator force", "N", "none", applies_to=("guidance",)),
    )
}

#: Sources in display order with a one-line explanation each (the report's legend).
SOURCES: dict[str, tuple[str, str]] = {
    "recorded": ("Recorded", "what the robot did: the physics recomputed on the recorded run"),
    "fi": ("FI", "counterfactual: the same run replayed in the simulator under fixed impedance (no energy limit)"),
    "bec": ("BEC", "counterfactual: replayed under the baseline global energy cap (mass-weighted global damping)"),
    "dsec": ("DSEC-Aware", "counterfactual: replayed under DSEC-Aware (directional damping against the distance-aware bound)"),
}

#: The two bases of the batch tables (docs/report.md): label and one-line meaning.
BASES: dict[str, tuple[str, str]] = {
    "recorded": ("Recorded", "source Recorded of the runs recorded under each controller (run info `controller`)"),
    "replayed": ("Replayed", "every run of the group replayed in the simulator under each controller (counterfactual)"),
}

#: Task kinds (which of Table II / III a run enters) with their display names.
TASKS: dict[str, str] = {"collision": "Collision", "guidance": "Guidance", "unknown": "Unknown task"}

#: Where a force value came from (``force_kind``), one line each.
FORCE_KINDS: dict[str, str] = {
    "measured": "read from the recorded force/torque sensor",
    "simulated": "contact force computed by the simulator's contact model",
    "estimated": "estimated from joint torques by the momentum observer",
    "predicted": "predicted by the impact model F_imp from effective mass and speed (no contact force available)",
}

DAMPING_UNIT = "N s/m"


def source_label(source: str) -> str:
    """Display name of a source (``dsec`` -> ``DSEC-Aware``); unknown sources unchanged."""
    return SOURCES.get(source, (source, ""))[0]


def basis_label(basis: str) -> str:
    """Display name of a table basis (``replayed`` -> ``Replayed``)."""
    return BASES.get(basis, (basis, ""))[0]


def task_label(task: str) -> str:
    """Display name of a task kind (``guidance`` -> ``Guidance``)."""
    return TASKS.get(task, task)


def metric_header(key: str) -> str:
    """``label (unit)`` of a metric; unknown keys are shown as they are."""
    m = METRICS.get(key)
    return m.header if m else key

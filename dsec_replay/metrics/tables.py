"""The paper's Table II and Table III from per-run metrics (pure computation, nothing drawn).

Input: one :class:`RunRow` per recording (its group keys, task kind, recorded controller and the
``sources`` block of its ``metrics.json``). Output: :class:`Table2Row` / :class:`Table3Row` lists
whose cells carry ``n``, mean, sample std (ddof = 1; None for n < 2) and, where a number cannot be
given, the reason (``note``). docs/report.md states the choices made here.

Two bases, never mixed in one row:

* ``recorded``: the ``recorded`` source of the runs recorded under each controller (run info
  ``controller``): what the robots did;
* ``replayed``: source ``fi`` / ``bec`` / ``dsec`` of every run of the group: the same runs
  replayed in the simulator under each controller.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from dsec_replay.metrics.names import METRICS, metric_header, source_label

CONTROLLERS: tuple[str, ...] = ("fi", "bec", "dsec")
BASES: tuple[str, ...] = ("recorded", "replayed")
TABLE2_METRIC = "peak_impact_force_n"
#: Table III: the metrics of each task kind, in row order (``unknown``: both lists).
TABLE3_METRICS: dict[str, tuple[str, ...]] = {
    "guidance": ("completion_time_s", "sparc", "ldlj", "controllable_force_n"),
    "collision": ("peak_impact_force_n", "peak_danger_index"),
}
TABLE3_METRICS["unknown"] = TABLE3_METRICS["guidance"] + TABLE3_METRICS["collision"]
#: ``peak_danger_index`` falls back to this key where a source block has no ``peak_danger_index``.
PEAK_DI_FALLBACK = "danger_index_at_impact"
#: Below this |baseline| (per unit) a relative change is not given (docs/report.md, "Improvement").
ABSOLUTE_FLOOR: dict[str, float] = {"N": 0.5, "s": 0.05, "J": 0.05, "": 0.05}
#: ... nor below this fraction of the larger of the two magnitudes (a change beyond ~ 100x).
RELATIVE_FLOOR = 0.01


@dataclass(frozen=True)
class RunRow:
    """One recording as the tables see it."""

    name: str
    group: Mapping[str, str]
    task: str
    controller: str
    sources: Mapping[str, Any]


@dataclass(frozen=True)
class Cell:
    """mean ± std over ``n`` runs with a value, out of ``runs`` considered; ``note`` says why a
    value is missing or how it was obtained (a fallback key)."""

    n: int
    mean: float | None
    std: float | None
    runs: int
    note: str | None = None


@dataclass(frozen=True)
class Change:
    """Improvement of DSEC-Aware over a baseline in % (positive: DSEC-Aware better), or the reason
    it is not given."""

    pct: float | None
    note: str | None = None


@dataclass(frozen=True)
class Limit:
    """ISO/TS 15066 transient force limit F_T (N) of a body region met by the worst contacts."""

    region: str
    f_t_n: float


@dataclass(frozen=True)
class Table2Row:
    """Table II: peak impact force (N) of one group and basis under FI, BEC and DSEC-Aware."""

    group: dict[str, str]
    task: str
    basis: str
    cells: dict[str, Cell]
    vs_bec: Change
    vs_fi: Change
    limits: tuple[Limit, ...] = ()


@dataclass(frozen=True)
class Table3Row:
    """Table III: one group, task, metric and basis, BEC against DSEC-Aware."""

    group: dict[str, str]
    task: str
    metric: str
    basis: str
    bec: Cell
    dsec: Cell
    change: Change


@dataclass
class Tables:
    """Both tables and the group keys of their rows."""

    keys2: list[str]
    keys3: list[str]
    table2: list[Table2Row] = field(default_factory=list)
    table3: list[Table3Row] = field(default_factory=list)


def describe(values: Iterable[float], runs: int, note: str | None = None) -> Cell:
    """:class:`Cell` of finite values (mean, sample std with ddof = 1 for n >= 2)."""
    xs = [float(x) for x in values if math.isfinite(float(x))]
    n = len(xs)
    if n == 0:
        return Cell(0, None, None, runs, note)
    mean = math.fsum(xs) / n
    std = math.sqrt(math.fsum((x - mean) ** 2 for x in xs) / (n - 1)) if n >= 2 else None
    return Cell(n, mean, std, runs, note)


def applicable(metric: str, task: str) -> bool:
    """Whether ``metric`` applies to runs of ``task`` (names.py ``applies_to``; empty: every task)."""
    m = METRICS.get(metric)
    return m is None or not m.applies_to or task in m.applies_to


def not_applicable(metric: str, task: str) -> str:
    """The n/a reason of a metric that does not apply to ``task``."""
    kinds = " or ".join(METRICS[metric].applies_to)
    if task == "unknown":
        return (f"not applicable: {metric_header(metric)} applies to {kinds} tasks and the task is unknown"
                " (set task=collision|guidance with --tag or a manifest column)")  # fmt: skip
    return f"not applicable to {task} tasks ({metric_header(metric)} applies to {kinds} tasks)"


def _number(v: Any) -> float | None:
    if isinstance(v, bool) or not isinstance(v, int | float):
        return None
    return float(v) if math.isfinite(v) else None


def source_value(source: Mapping[str, Any], metric: str) -> tuple[float | None, bool]:
    """A metric of one source block and whether the fallback key was used (``peak_danger_index``
    -> ``danger_index_at_impact`` where the block has no ``peak_danger_index``). ``hazard_*`` keys
    read the nested ``hazard`` section."""
    if metric == "peak_danger_index" and metric not in source:
        return _number(source.get(PEAK_DI_FALLBACK)), True
    if metric.startswith("hazard_") and metric not in source:
        hazard = source.get("hazard")
        return (_number(hazard.get(metric.removeprefix("hazard_"))) if isinstance(hazard, Mapping) else None), False
    return _number(source.get(metric)), False


def cell(runs: Sequence[RunRow], source: str, metric: str, task: str, *, what: str) -> Cell:
    """The statistics of ``metric`` in source ``source`` of ``runs``; ``what`` names the runs in a
    note (``"recorded under BEC"``, ``"replayed under BEC"``)."""
    if not applicable(metric, task):
        return Cell(0, None, None, len(runs), not_applicable(metric, task))
    blocks = [r.sources.get(source) for r in runs]
    blocks_ok = [b for b in blocks if isinstance(b, Mapping)]
    if not runs:
        return Cell(0, None, None, 0, f"no run {what}")
    if not blocks_ok:
        return Cell(0, None, None, len(runs), f"no {source_label(source)} source in the {len(runs)} run(s) {what}"
                    + (" (counterfactuals off?)" if source in CONTROLLERS else ""))  # fmt: skip
    values: list[float] = []
    fallback = 0
    for b in blocks_ok:
        v, fell = source_value(b, metric)
        fallback += fell
        if v is not None:
            values.append(v)
    notes = []
    if fallback:
        notes.append(f"{metric_header(PEAK_DI_FALLBACK)} used: no peak_danger_index in {fallback} of {len(blocks_ok)} run(s)")
    key = PEAK_DI_FALLBACK if metric == "peak_danger_index" and fallback == len(blocks_ok) else metric
    if not values:
        notes.insert(0, f"no value: sources.{source}.{key} is null in the {len(blocks_ok)} run(s) {what}")
    elif len(values) < len(blocks_ok):
        notes.append(f"sources.{source}.{key} null in {len(blocks_ok) - len(values)} of {len(blocks_ok)} run(s)")
    return describe(values, len(runs), "; ".join(notes) or None)


def floor(metric: str) -> float:
    """The absolute |baseline| floor of ``metric`` (by its unit, :data:`ABSOLUTE_FLOOR`)."""
    unit = METRICS[metric].unit if metric in METRICS else ""
    return ABSOLUTE_FLOOR.get(unit, ABSOLUTE_FLOOR[""])


def improvement(metric: str, base: Cell, dsec: Cell, base_source: str) -> Change:
    """DSEC-Aware against ``base`` in %, signed by the metric's direction (names.py ``better``):
    ``lower``: ``100 (base - dsec) / |base|``; ``higher``: ``100 (dsec - base) / |base|``.

    Not given (with the reason) when a mean is missing, the metric has no better direction, or
    the baseline is below :func:`floor` or below :data:`RELATIVE_FLOOR` of the larger magnitude.
    """
    label = source_label(base_source)
    if base.mean is None or dsec.mean is None:
        missing = label if base.mean is None else source_label("dsec")
        return Change(None, f"no {missing} value")
    better = METRICS[metric].better if metric in METRICS else "none"
    if better not in ("lower", "higher"):
        return Change(None, f"{metric_header(metric)} has no better direction")
    b, d = base.mean, dsec.mean
    unit = METRICS[metric].unit
    lim = max(floor(metric), RELATIVE_FLOOR * max(abs(b), abs(d)))
    if abs(b) < lim:
        return Change(None, f"baseline too small for a relative change: |{label}| = {abs(b):.3g} {unit}".rstrip()
                      + f" < {lim:.3g} {unit}".rstrip())  # fmt: skip
    diff = b - d if better == "lower" else d - b
    return Change(100.0 * diff / abs(b))


def _limits(runs: Sequence[RunRow]) -> tuple[Limit, ...]:
    found: set[tuple[str, float]] = set()
    for r in runs:
        for block in r.sources.values():
            wc = block.get("worst_contact") if isinstance(block, Mapping) else None
            lim = wc.get("limits") if isinstance(wc, Mapping) else None
            f_t = _number(lim.get("f_t_n")) if isinstance(lim, Mapping) else None
            if f_t is not None and isinstance(wc, Mapping):
                found.add((str(wc.get("body_region") or wc.get("body_part") or "?"), f_t))
    return tuple(Limit(region, f) for region, f in sorted(found))


def _grouped(runs: Sequence[RunRow], keys: Sequence[str], *, with_task: bool) -> list[tuple[dict[str, str], str, list[RunRow]]]:
    out: dict[tuple[str, ...], tuple[dict[str, str], str, list[RunRow]]] = {}
    for r in runs:
        key = {k: r.group.get(k, "n/a") for k in keys}
        tup = (*key.values(), r.task) if with_task else tuple(key.values())
        out.setdefault(tup, (key, r.task, []))[2].append(r)
    return [out[k] for k in sorted(out)]


def _basis_runs(runs: Sequence[RunRow], basis: str, controller: str) -> tuple[list[RunRow], str, str]:
    """The runs, source and description of one controller's cell under ``basis``."""
    if basis == "recorded":
        return [r for r in runs if r.controller == controller], "recorded", f"recorded under {source_label(controller)}"
    return list(runs), controller, f"replayed under {source_label(controller)}"


def table2(runs: Sequence[RunRow], keys: Sequence[str]) -> list[Table2Row]:
    """Table II rows: per group of ``keys`` (collision and unknown tasks) and basis, the peak
    impact force under FI, BEC and DSEC-Aware, and DSEC-Aware's improvement over BEC and FI.
    The replayed basis is left out where no run of the group has a counterfactual source."""
    rows: list[Table2Row] = []
    m = TABLE2_METRIC
    for key, task, members in _grouped([r for r in runs if r.task != "guidance"], keys, with_task=True):
        limits = _limits(members)
        replayed = any(isinstance(r.sources.get(c), Mapping) for r in members for c in CONTROLLERS)
        for basis in BASES:
            cells = {}
            for c in CONTROLLERS:
                sel, src, what = _basis_runs(members, basis, c)
                cells[c] = cell(sel, src, m, task, what=what)
            if basis == "replayed" and not replayed:
                continue
            vs_bec = improvement(m, cells["bec"], cells["dsec"], "bec")
            vs_fi = improvement(m, cells["fi"], cells["dsec"], "fi")
            if not applicable(m, task):
                vs_bec = vs_fi = Change(None, "not applicable")
            rows.append(Table2Row(dict(key), task, basis, cells, vs_bec, vs_fi, limits))
    return rows


def table3(runs: Sequence[RunRow], keys: Sequence[str]) -> list[Table3Row]:
    """Table III rows: per group of ``keys``, task kind, metric (:data:`TABLE3_METRICS`) and basis,
    BEC against DSEC-Aware with the improvement signed per metric. The replayed basis is left out
    where no run has a counterfactual source."""
    rows: list[Table3Row] = []
    for key, task, members in _grouped(runs, keys, with_task=True):
        replayed = any(isinstance(r.sources.get(c), Mapping) for r in members for c in ("bec", "dsec"))
        for metric in TABLE3_METRICS[task]:
            for basis in BASES:
                if basis == "replayed" and not replayed:
                    continue
                sel_b, src_b, what_b = _basis_runs(members, basis, "bec")
                sel_d, src_d, what_d = _basis_runs(members, basis, "dsec")
                bec = cell(sel_b, src_b, metric, task, what=what_b)
                dsec = cell(sel_d, src_d, metric, task, what=what_d)
                change = improvement(metric, bec, dsec, "bec") if applicable(metric, task) else Change(None, "not applicable")
                rows.append(Table3Row(dict(key), task, metric, basis, bec, dsec, change))
    return rows


def build_tables(runs: Sequence[RunRow], group_by: Sequence[str], controller_key: str = "controller") -> Tables:
    """Both tables. Table II rows are the groups of ``group_by`` without ``controller_key`` (the
    controller is a column); Table III rows also drop ``scenario`` (rows are task kinds)."""
    keys2 = [k for k in group_by if k != controller_key]
    keys3 = [k for k in keys2 if k != "scenario"]
    return Tables(keys2, keys3, table2(runs, keys2), table3(runs, keys3))

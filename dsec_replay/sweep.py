"""``sweep``: how the counterfactual replay of one recording moves with the law's parameters.

For every combination (cartesian product) of the swept :class:`~dsec_replay.physics.params.LawParams`
values, the recording is replayed under each requested controller
(:func:`dsec_replay.sim.counterfactual.replay`) and each run is summarized
(:func:`dsec_replay.sim.evaluate.summarize`). The recording is loaded once per process
(:func:`dsec_replay.loading.load_run`); with ``jobs > 1`` the (combination, controller) replays
are spread over a process pool whose workers each load it once, and the rows are sorted back into
combination order, so the result does not depend on ``jobs``.

Parameter names are the scalar fields of ``LawParams``; their values are parsed from the field's
type (``float``, ``int``, ``bool``, ``str``, a ``Literal`` of strings, any of them ``| None``
where ``derived``/``none`` gives None, i.e. "derived from the body region"). The definitions of
the columns are in docs/sweep.md. ``time_at_bound_s`` is the time (s) before the first human
contact during which the law was braking: DSEC any pair's added damping ``d~<pair>`` > 0, BEC its
global damping ``d_bec`` > 0, FI never; the number of such control steps times the control
period (median spacing of the simulated frame's index).

Outputs (:func:`write_sweep`, atomic through :func:`staged_output`): ``sweep.csv``,
``sweep.json``, ``sweep.md`` and ``sweep.png`` (:func:`draw_sweep`).
"""

from __future__ import annotations

import itertools
import json
import math
import time
import types
import typing
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Literal

import numpy as np
import pandas as pd

from dsec_replay import __version__
from dsec_replay.errors import PhysicsError, UsageError
from dsec_replay.loading import LoadedRun, input_sha256, load_run
from dsec_replay.options import AnalyzeOptions
from dsec_replay.outputs import staged_folder
from dsec_replay.physics.params import LawParams

#: Largest number of replays (combinations x controllers) one sweep may ask for.
MAX_RUNS = 200
#: LawParams fields that are not inputs (set from the robot model by ``LawParams.resolve``).
NOT_SWEPT = {"robot_mass_kg": "is set from the robot model"}
#: Values meaning None ("derived") for a ``... | None`` parameter.
DERIVED_WORDS = ("derived", "none")
#: The per-run columns after the swept parameters and ``controller``.
RESULT_COLUMNS = (
    "peak_impact_force_n",
    "first_contact_s",
    "impact_speed_mps",
    "completion_time_s",
    "time_at_bound_s",
    "max_energy_ratio",
    "steps_over_bound",
    "contact_part",
    "contact_region",
)
#: Units of parameter names by suffix (longest first), for messages and axis labels.
_UNIT_SUFFIXES = (
    ("_per_m", "1/m"),
    ("_nspm", "N s/m"),
    ("_mps", "m/s"),
    ("_jps", "J/s"),
    ("_j", "J"),
    ("_m", "m"),
    ("_n", "N"),
    ("_s", "s"),
)
_COLORS = {"fi": "C1", "bec": "C2", "dsec": "C3"}
_STYLES = ("-", "--", ":", "-.")
_MARKERS = ("o", "s", "^", "D", "v", "P")

Progress = Callable[[int, int, str], None]


# --------------------------------------------------------------------------- parameters


def unit_of(name: str) -> str | None:
    """The unit of a parameter from its name's suffix (``e_max_j`` -> ``J``), None if unknown."""
    for suffix, unit in _UNIT_SUFFIXES:
        if name.endswith(suffix):
            return unit
    return None


@dataclass(frozen=True)
class ParamSpec:
    """How one LawParams field is parsed from the command line.

    Attributes:
        name: the field name.
        kind: ``"float"``, ``"int"``, ``"bool"``, ``"str"`` or ``"literal"``.
        choices: the allowed strings of a ``Literal`` field.
        optional: the field accepts None (``derived``/``none`` on the command line).
    """

    name: str
    kind: str
    choices: tuple[str, ...] = ()
    optional: bool = False

    def allowed(self) -> str:
        """What a value may be, in words (for error messages)."""
        unit = unit_of(self.name)
        base = {
            "float": f"a finite number{f' ({unit})' if unit else ''}",
            "int": "an integer",
            "bool": "true or false",
            "str": "a string",
            "literal": " or ".join(self.choices),
        }[self.kind]
        return f"{base} or derived" if self.optional else base

    def parse(self, raw: object) -> object:
        """A command-line string (or an already typed value) as this field's value.

        Raises:
            UsageError: the value is not of the field's type, or not finite.
        """
        bad = UsageError(f"--param {self.name}: bad value {raw!r}; allowed: {self.allowed()}")
        if raw is None or (isinstance(raw, str) and raw.strip().lower() in DERIVED_WORDS):
            if self.optional:
                return None
            raise bad
        text = raw.strip() if isinstance(raw, str) else raw
        if self.kind == "float":
            if isinstance(text, bool):
                raise bad
            try:
                value = float(text)  # type: ignore[arg-type]
            except (TypeError, ValueError):
                raise bad from None
            if not math.isfinite(value):
                raise bad
            return value
        if self.kind == "int":
            if isinstance(text, bool) or (isinstance(text, float) and not text.is_integer()):
                raise bad
            try:
                return int(text)  # type: ignore[call-overload]
            except (TypeError, ValueError):
                raise bad from None
        if self.kind == "bool":
            if isinstance(text, bool):
                return text
            if isinstance(text, str) and text.lower() in ("true", "false", "1", "0", "yes", "no"):
                return text.lower() in ("true", "1", "yes")
            raise bad
        if not isinstance(text, str) or not text:
            raise bad
        if self.kind == "literal" and text not in self.choices:
            raise bad
        return text


def _spec_for(name: str, hint: object) -> ParamSpec | None:
    """The spec of a field from its resolved type hint; None for non-scalar fields (dicts...)."""
    optional = False
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        optional = len(args) < len(typing.get_args(hint))
        if len(args) != 1:
            return None
        hint = args[0]
        origin = typing.get_origin(hint)
    if origin is Literal:
        choices = typing.get_args(hint)
        if not all(isinstance(c, str) for c in choices):
            return None
        return ParamSpec(name, "literal", tuple(choices), optional)
    kinds = {bool: "bool", int: "int", float: "float", str: "str"}
    if hint in kinds:
        return ParamSpec(name, kinds[hint], (), optional)  # type: ignore[index]
    return None


def sweepable_params() -> dict[str, ParamSpec]:
    """Field name -> :class:`ParamSpec` for every scalar field of :class:`LawParams`."""
    hints = typing.get_type_hints(LawParams)
    out = {}
    for f in fields(LawParams):
        spec = _spec_for(f.name, hints.get(f.name))
        if spec is not None and f.name not in NOT_SWEPT:
            out[f.name] = spec
    return out


def parse_param_option(text: str) -> tuple[str, list[str]]:
    """``NAME=v1,v2,...`` -> (name, raw values), without checking them against LawParams."""
    name, sep, values = text.partition("=")
    name = name.strip()
    if not sep or not name:
        raise UsageError(f"--param wants NAME=v1,v2,... (a LawParams field), got {text!r}")
    return name, [v.strip() for v in values.split(",")] if values.strip() else []


def parse_grid(items: Sequence[str], base_law: LawParams | None = None) -> dict[str, list[object]]:
    """``--param`` options -> the typed grid (see :func:`coerce_grid`)."""
    raw: dict[str, list[object]] = {}
    for item in items:
        name, values = parse_param_option(item)
        if name in raw:
            raise UsageError(f"--param {name} is given twice; give all its values at once: {name}=v1,v2,...")
        raw[name] = list(values)
    return coerce_grid(raw, base_law)


def coerce_grid(grid: Mapping[str, Sequence[object]], base_law: LawParams | None = None) -> dict[str, list[object]]:
    """Check a grid's names and parse its values to each field's type; each value alone must be
    accepted by ``base_law.with_changes`` (default ``LawParams()``).

    Raises:
        UsageError: no parameter, an unknown or non-scalar name, an empty list, a bad value, a
            value given twice, or a value :class:`LawParams` itself rejects.
    """
    if not grid:
        raise UsageError("give at least one --param NAME=v1,v2,... (a LawParams field)")
    specs = sweepable_params()
    base = base_law if base_law is not None else LawParams()
    out: dict[str, list[object]] = {}
    for name, values in grid.items():
        if name not in specs:
            known = {f.name for f in fields(LawParams)}
            why = "cannot be swept (not a scalar parameter)" if name in known else "is not a LawParams field"
            why = f"cannot be swept ({NOT_SWEPT[name]})" if name in NOT_SWEPT else why
            raise UsageError(f"--param {name} {why}; allowed: {', '.join(sorted(specs))}")
        if isinstance(values, str) or not list(values):
            raise UsageError(f"--param {name}: empty list of values; give {name}=v1,v2,... ({specs[name].allowed()})")
        parsed = [specs[name].parse(v) for v in values]
        if len(set(map(repr, parsed))) != len(parsed):
            raise UsageError(f"--param {name}: a value is given twice in {list(values)}")
        for value, given in zip(parsed, values, strict=True):
            try:
                base.with_changes(**{name: value})
            except PhysicsError as err:
                raise UsageError(f"--param {name}: bad value {given!r}: {err}") from None
        out[name] = parsed
    return out


def combinations(grid: Mapping[str, Sequence[object]]) -> list[dict[str, object]]:
    """The cartesian product of the grid, the last parameter varying fastest."""
    names = list(grid)
    return [dict(zip(names, values, strict=True)) for values in itertools.product(*(grid[n] for n in names))]


def format_value(value: object) -> str:
    """A parameter value as shown in messages and tables (None -> ``derived``)."""
    if value is None:
        return "derived"
    return repr(value) if isinstance(value, float) else str(value)


def format_combo(combo: Mapping[str, object]) -> str:
    """``name=value name=value``."""
    return " ".join(f"{k}={format_value(v)}" for k, v in combo.items())


def build_laws(base_law: LawParams, combos: Sequence[Mapping[str, object]]) -> list[LawParams]:
    """``base_law.with_changes(**combo)`` for every combination, as usage errors when rejected."""
    laws = []
    for combo in combos:
        try:
            laws.append(base_law.with_changes(**combo))
        except PhysicsError as err:
            raise UsageError(f"--param {format_combo(combo)}: rejected: {err}") from None
    return laws


# --------------------------------------------------------------------------- results


@dataclass(frozen=True)
class SweepResult:
    """A finished sweep: one row per (combination, controller), in combination order.

    Attributes:
        path: the recording.
        sha256: SHA-256 of the recording (all files of a folder, in sorted order).
        version: the tool version.
        base_law: the law every combination starts from (``options.law``).
        grid: parameter -> values (typed, None meaning derived).
        controllers: the replayed controllers, in order.
        rows: the rows (keys: the parameters, ``combination``, ``controller``, RESULT_COLUMNS).
        limits: region id -> ``{"f_t_n", "f_qs_n"}`` (N) of every contacted region.
        wall_s: wall time of the replays (s).
    """

    path: Path
    sha256: str
    version: str
    base_law: LawParams
    grid: dict[str, list[object]]
    controllers: tuple[str, ...]
    rows: list[dict[str, Any]]
    limits: dict[str, dict[str, float]] = field(default_factory=dict)
    wall_s: float = 0.0

    @property
    def columns(self) -> list[str]:
        """The table's columns: parameters, controller, the results."""
        return [*self.grid, "controller", *RESULT_COLUMNS]

    @property
    def frame(self) -> pd.DataFrame:
        """The rows as a DataFrame (None where a run has no value), columns :attr:`columns`."""
        return pd.DataFrame([{c: r[c] for c in self.columns} for r in self.rows], columns=self.columns)

    def as_json(self) -> dict[str, Any]:
        """The content of ``sweep.json``."""
        return {
            "schema_version": 1,
            "input": {"path": str(self.path), "sha256": self.sha256},
            "tool": {"name": "dsec-replay", "version": self.version},
            "base_law": self.base_law.as_dict(),
            "grid": self.grid,
            "controllers": list(self.controllers),
            "limits": self.limits,
            "columns": self.columns,
            "rows": [{c: r[c] for c in ("combination", *self.columns)} for r in self.rows],
        }


def control_period_s(frame: pd.DataFrame) -> float:
    """Median spacing (s) of a simulated frame's int64 ns index."""
    idx = frame.index.to_numpy()
    return float(np.median(np.diff(idx))) * 1e-9 if idx.size > 1 else 0.0


def time_at_bound_s(frame: pd.DataFrame, controller: str, first_contact_s: float | None) -> float:
    """Time (s) before the first human contact during which the law was braking.

    DSEC: steps where any ``d~<pair>`` column is > 0; BEC: ``d_bec`` > 0; FI: 0. The step count
    times :func:`control_period_s`. Without a contact, the whole run counts.
    """
    if controller == "fi" or len(frame) == 0:
        return 0.0
    if controller == "dsec":
        cols = [c for c in frame.columns if str(c).startswith("d~")]
        braking = (frame[cols].to_numpy() > 0.0).any(axis=1) if cols else np.zeros(len(frame), dtype=bool)
    else:
        braking = frame["d_bec"].to_numpy() > 0.0
    t_s = frame.index.to_numpy() * 1e-9
    pre = t_s < (first_contact_s if first_contact_s is not None else np.inf)
    return int(np.sum(braking & pre)) * control_period_s(frame)


def _replay_row(run: LoadedRun, law: LawParams, controller: str, label: str = "") -> dict[str, Any]:
    """Replay one controller under one law and summarize it (the result columns of a row).

    A :class:`PhysicsError` the engine raises for the law (a value LawParams accepted but the
    derivation of a region's bound rejects) becomes a usage error naming the combination.
    """
    from dsec_replay.sim.counterfactual import replay
    from dsec_replay.sim.evaluate import summarize

    try:
        cf = replay(run.run_table, run.model, run.primitives, run.body_model, [controller], law=law)[0]  # type: ignore[list-item]
    except PhysicsError as err:
        raise UsageError(f"--param {label}: rejected by the {controller} replay: {err}") from None
    s = summarize(cf.result)
    part = region = None
    contacts = cf.result.contacts
    human = contacts[contacts["region"].notna()] if len(contacts) else contacts
    if len(human):
        first = human.sort_values("start_s", kind="stable").iloc[0]
        part = str(first["body"])
        parts = run.run_table.human_parts()
        region = run.body_model.region(parts[part].region if part in parts else str(first["region"])).id
    return {
        "peak_impact_force_n": float(s.peak_impact_force_n),
        "first_contact_s": s.first_contact_s,
        "impact_speed_mps": s.impact_speed_mps,
        "completion_time_s": s.completed_s,
        "time_at_bound_s": time_at_bound_s(cf.result.frame, controller, s.first_contact_s),
        "max_energy_ratio": float(s.max_energy_ratio),
        "steps_over_bound": int(s.steps_over_bound),
        "contact_part": part,
        "contact_region": region,
    }


_WORKER: dict[str, LoadedRun] = {}


def _init_worker(path: Path, options: AnalyzeOptions) -> None:
    """Process-pool initializer: load the run once per worker."""
    _WORKER["run"] = load_run(path, options)


def _worker_task(task: tuple[int, LawParams, str, str]) -> tuple[int, dict[str, Any], float]:
    index, law, controller, label = task
    t0 = time.perf_counter()
    row = _replay_row(_WORKER["run"], law, controller, label)
    return index, row, time.perf_counter() - t0


def run_sweep(
    path: Path,
    options: AnalyzeOptions,
    grid: Mapping[str, Sequence[object]],
    *,
    jobs: int = 1,
    progress: Progress | None = None,
) -> SweepResult:
    """Replay ``path`` under every combination of ``grid`` and every controller of ``options``.

    Args:
        path: a recording.
        options: the run options (profile, URDF, base, controllers, ``law`` = the base law).
        grid: LawParams field -> values (strings are parsed, see :func:`coerce_grid`).
        jobs: worker processes (1: in this process).
        progress: called after every finished replay with (done, total, message).

    Raises:
        UsageError: a bad grid, more than :data:`MAX_RUNS` replays, ``jobs`` < 1, or a model the
            counterfactual replay does not support.
    """
    typed = coerce_grid(grid, options.law)
    combos = combinations(typed)
    controllers = tuple(options.controllers)
    if not controllers:
        raise UsageError("--controllers is empty; use some of fi, bec, dsec")
    if len(set(controllers)) != len(controllers):
        raise UsageError(f"--controllers names a controller twice: {','.join(controllers)}")
    n_runs = len(combos) * len(controllers)
    if n_runs > MAX_RUNS:
        raise UsageError(
            f"the sweep asks for {len(combos)} combinations x {len(controllers)} controllers = {n_runs} replays; "
            f"at most {MAX_RUNS} are allowed (fewer values or controllers)"
        )
    if jobs < 1:
        raise UsageError(f"--jobs must be >= 1, got {jobs}")
    laws = build_laws(options.law, combos)
    run = load_run(path, options)
    if run.model.base != "planar" or run.model.name != "ridgeback_6dof":
        raise UsageError("sweep replays need the default planar model (ridgeback_6dof); check --urdf and --base")
    tasks = [
        (i, laws[i // len(controllers)], controllers[i % len(controllers)], format_combo(combos[i // len(controllers)]))
        for i in range(n_runs)
    ]
    results: dict[int, dict[str, Any]] = {}
    t_start = time.perf_counter()

    def finished(index: int, row: dict[str, Any], wall: float) -> None:
        results[index] = row
        if progress is not None:
            combo = combos[index // len(controllers)]
            progress(len(results), n_runs, f"{format_combo(combo)} {controllers[index % len(controllers)]} {wall:.1f} s")

    if jobs == 1 or n_runs == 1:
        for index, law, controller, label in tasks:
            t0 = time.perf_counter()
            finished(index, _replay_row(run, law, controller, label), time.perf_counter() - t0)
    else:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor, as_completed

        # spawn: a clean interpreter per worker (forking a process with Rich's refresh thread or
        # BLAS threads running is unsafe); each worker loads the run once in its initializer
        ctx = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(
            max_workers=min(jobs, n_runs), mp_context=ctx, initializer=_init_worker, initargs=(Path(path), options)
        ) as pool:
            futures = [pool.submit(_worker_task, task) for task in tasks]
            try:
                for fut in as_completed(futures):
                    finished(*fut.result())
            except BaseException:
                for fut in futures:
                    fut.cancel()
                raise
    rows = []
    for index in range(n_runs):
        combo = combos[index // len(controllers)]
        rows.append({**combo, "combination": index // len(controllers), "controller": controllers[index % len(controllers)],
                     **results[index]})  # fmt: skip
    limits = {}
    for region_id in sorted({r["contact_region"] for r in rows if r["contact_region"] is not None}):
        region = run.body_model.region(region_id)
        limits[region_id] = {"f_t_n": float(region.transient_force_limit_n()), "f_qs_n": float(region.f_qs_n)}
    return SweepResult(
        path=Path(path), sha256=input_sha256(Path(path)), version=__version__, base_law=options.law, grid=typed,
        controllers=controllers, rows=rows, limits=limits, wall_s=time.perf_counter() - t_start,
    )  # fmt: skip


# --------------------------------------------------------------------------- files


@contextmanager
def staged_output(out: Path, force: bool) -> Iterator[Path]:
    """A staging folder next to ``out``, renamed into place when the block ends without error:
    :func:`dsec_replay.outputs.staged_folder`, as every command's (its marker file, interrupts
    held back during the swap, the folder known to the wall-clock guard's last resort).

    An existing ``out`` needs ``force`` (:class:`OutputExistsError` otherwise, before anything is
    written); it is replaced only once the new folder is complete. On an error the staging
    folder is removed and ``out`` is left as it was.
    """
    with staged_folder(Path(out), force=force, kind="sweep") as stage:
        yield stage


def _csv_frame(result: SweepResult) -> pd.DataFrame:
    """The table as written to sweep.csv: a derived (None) parameter value as ``derived``."""
    frame = result.frame
    for name, values in result.grid.items():
        if any(v is None for v in values):
            frame[name] = pd.Series([format_value(r[name]) if r[name] is None else r[name] for r in result.rows],
                                    dtype=object)  # fmt: skip
    return frame


_MD_FORMATS = {
    "peak_impact_force_n": ".1f",
    "first_contact_s": ".3f",
    "impact_speed_mps": ".3f",
    "completion_time_s": ".2f",
    "time_at_bound_s": ".3f",
    "max_energy_ratio": ".2f",
    "steps_over_bound": "d",
}


def display_rows(result: SweepResult) -> tuple[list[str], list[list[str]]]:
    """Header and formatted cells of the table (``sweep.md`` and the terminal)."""
    header = [*result.grid, "controller", *RESULT_COLUMNS]
    cells = []
    for r in result.rows:
        line = [format_value(r[n]) for n in result.grid] + [r["controller"]]
        for col in RESULT_COLUMNS:
            v = r[col]
            line.append("n/a" if v is None else format(v, _MD_FORMATS[col]) if col in _MD_FORMATS else str(v))
        cells.append(line)
    return header, cells


def markdown_table(result: SweepResult) -> str:
    """The rows as a pipe table (the same bytes wherever it runs: no optional formatter)."""
    header, cells = display_rows(result)
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(c) + " |" for c in cells]
    return "\n".join(lines)


def _report_md(result: SweepResult) -> str:
    grid = ", ".join(f"`{k}` = {', '.join(format_value(v) for v in vs)}" for k, vs in result.grid.items())
    limits = "; ".join(f"{k}: F_T = {v['f_t_n']:.0f} N, F_QS = {v['f_qs_n']:.0f} N" for k, v in result.limits.items())
    lines = [
        f"# Sweep of {result.path.name}",
        "",
        (
            f"Replayed under {', '.join(result.controllers)} for {grid} "
            f"({len(result.rows)} replays; dsec-replay {result.version}; input sha256 `{result.sha256[:12]}`)."
        ),
        "",
        f"ISO/TS 15066 limits of the contacted regions: {limits or 'no human contact'}.",
        "",
        markdown_table(result),
        "",
        "Units: forces N, times s, speeds m/s, E/Ē dimensionless. Definitions: docs/sweep.md.",
        "",
        "![sweep](sweep.png)",
        "",
    ]
    return "\n".join(lines)


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    return str(obj)


def _finite(obj: Any) -> Any:
    """Non-finite floats as None (JSON has no NaN/inf)."""
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_finite(v) for v in obj]
    return obj


def write_sweep(result: SweepResult, out: Path, *, force: bool = False) -> Path:
    """Write ``sweep.csv``, ``sweep.json``, ``sweep.md`` and ``sweep.png`` into ``out`` atomically."""
    with staged_output(Path(out), force) as stage:
        _csv_frame(result).to_csv(stage / "sweep.csv", index=False)
        (stage / "sweep.json").write_text(json.dumps(_finite(result.as_json()), indent=2, default=_json_default) + "\n")
        (stage / "sweep.md").write_text(_report_md(result))
        draw_sweep(result, stage / "sweep.png")
    return Path(out)


# --------------------------------------------------------------------------- figure


def _axis_label(name: str) -> str:
    unit = unit_of(name)
    return f"{name} ({unit})" if unit else f"{name} (-)"


def draw_sweep(result: SweepResult, png: Path) -> Path:
    """The sweep figure: one column of panels per swept parameter.

    Rows: peak impact force (N) with the F_T and F_QS limits of the contacted regions,
    completion time (s) (left out when no run completed), time at bound (s). One line per
    controller, and per value of the other parameters when that makes at most 6 lines;
    otherwise the other parameters are held at their first value (said in the title).
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    frame = result.frame
    names = list(result.grid)
    metrics = [("peak_impact_force_n", "peak impact force (N)")]
    if frame["completion_time_s"].notna().any():
        metrics.append(("completion_time_s", "completion time (s)"))
    metrics.append(("time_at_bound_s", "time at bound (s)"))
    fig = Figure(figsize=(4.8 * len(names), 2.9 * len(metrics) + 0.8))
    FigureCanvasAgg(fig)
    axes = fig.subplots(len(metrics), len(names), squeeze=False, sharex="col")
    held_notes = []
    for col, name in enumerate(names):
        others = [n for n in names if n != name]
        other_combos = combinations({n: result.grid[n] for n in others})
        held = len(other_combos) * len(result.controllers) > 6
        if held:
            other_combos = other_combos[:1]
            held_notes.append(f"{name} panels: {format_combo(other_combos[0])}")
        values = result.grid[name]
        numeric = all(isinstance(v, int | float) and not isinstance(v, bool) for v in values)
        xs = [float(v) for v in values] if numeric else list(range(len(values)))  # type: ignore[arg-type]
        for row, (metric, label) in enumerate(metrics):
            ax = axes[row][col]
            for k, other in enumerate(other_combos):
                for controller in result.controllers:
                    ys = []
                    for v in values:
                        want = {**other, name: v, "controller": controller}
                        match = [r for r in result.rows if all(r[c] == x for c, x in want.items())]
                        y = match[0][metric] if match else None
                        ys.append(np.nan if y is None else float(y))
                    suffix = f" ({format_combo(other)})" if other and not held else ""
                    ax.plot(xs, ys, color=_COLORS.get(controller), ls=_STYLES[k % len(_STYLES)],
                            marker=_MARKERS[k % len(_MARKERS)], label=f"{controller}{suffix}")  # fmt: skip
            if metric == "peak_impact_force_n":
                regions = sorted({r["contact_region"] for r in result.rows if r["contact_region"] is not None})
                for region in regions:
                    lim = result.limits[region]
                    ax.axhline(lim["f_t_n"], color="k", lw=0.9, ls="--", label=f"F_T {region} {lim['f_t_n']:.0f} N")
                    ax.axhline(lim["f_qs_n"], color="0.4", lw=0.9, ls=":", label=f"F_QS {region} {lim['f_qs_n']:.0f} N")
                ax.set_ylim(bottom=0.0)
            ax.set_ylabel(label)
            ax.grid(alpha=0.3)
            if not numeric:
                ax.set_xticks(xs, [format_value(v) for v in values])
            if row == len(metrics) - 1:
                ax.set_xlabel(_axis_label(name))
            if row == 0:
                ax.legend(fontsize=7, loc="best")
    title = f"Sweep of {result.path.name}: counterfactual replays"
    if held_notes:
        title += "\n(other parameters held at their first value in the " + "; ".join(held_notes) + ")"
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(png, dpi=110)
    return Path(png)

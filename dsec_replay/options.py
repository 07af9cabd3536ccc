"""The one run-options object: how to read a recording, which model, which human, which law.

Every command that reads a recording (``analyze``, ``audit``, ``report``, ``sweep``) takes the same
:class:`AnalyzeOptions`, built by the CLI from one shared parameter set (``cli/options.py``:
``--profile``, ``--config``, ``--map``, ``--urdf``, ``--base``, ``--primitives``, ``--human``,
``--msg-path``, ``--time-base``), so the options cannot drift apart between commands; ``inspect``
takes the recording subset (profile, map, msg-path, time-base). A ``--config`` TOML file can set
any of them (:func:`load_config`). The options are recorded in metrics.json (``config``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

from dsec_replay.errors import InputError, PhysicsError, UsageError
from dsec_replay.physics.params import LawParams

#: The replayable controllers (== :data:`dsec_replay.sim.engine.CONTROLLERS`, tested; kept here so
#: that the options, which the CLI needs to build ``--help``, do not import the simulator).
CONTROLLERS: tuple[str, ...] = ("fi", "bec", "dsec")

BASES = ("planar", "fixed")
TIME_BASES = ("header", "log")


@dataclass(frozen=True)
class AnalyzeOptions:
    """How to read a run and what to compute on it.

    Attributes:
        profile: role profile, a packaged name or a TOML file.
        maps: ``--map ROLE=TOPIC[:FIELDS]`` items applied to the profile (docs/ingestion.md).
        urdf: a URDF file overriding the recording's ``/robot_description``.
        base: ``planar`` (mobile base) or ``fixed``.
        primitives: a primitives TOML sidecar overriding the URDF's collision geometry.
        humans: body parts at fixed places, PART -> (x, y, z) m, world frame.
        msg_paths: folders with extra .msg/.idl message definitions.
        time_base: ``header`` (stamps, log time where a topic has none) or ``log``.
        armature: reflected rotor inertia per joint (kg m^2) replacing the model's.
        impedance: fields of ``dsec_replay.sim.engine.ImpedanceParams`` replacing the replayed
            controller's defaults (``[impedance]`` in a config file).
        task: the run's task (``[task]`` in a config file): ``kind`` (``guidance`` or
            ``collision``, used when the run info names none), ``target_xyz_m`` (m, world),
            ``target_radius_m`` (m, default 0.05) and ``target_link`` (default the end effector)
            for the completion time (:mod:`dsec_replay.metrics.completion`).
        config: the ``--config`` file these options were read from (provenance only).
        strict: any lost data in the recording (skipped chunk, recovered or cut-short file, dropped
            samples) is an error (exit 3) instead of a warning and an INCONCLUSIVE audit.
        controllers, counterfactual, rerun, sensitivity: what to compute.
        law: the damping-law parameters.
    """

    profile: str = "ridgeback-6dof"
    urdf: Path | None = None
    base: str = "planar"
    humans: dict[str, tuple[float, float, float]] = field(default_factory=dict)
    controllers: tuple[str, ...] = CONTROLLERS
    counterfactual: bool = True
    rerun: bool = True
    sensitivity: bool = True
    law: LawParams = field(default_factory=LawParams)
    maps: tuple[str, ...] = ()
    primitives: Path | None = None
    msg_paths: tuple[Path, ...] = ()
    time_base: str = "header"
    armature: dict[str, float] = field(default_factory=dict)
    impedance: dict[str, Any] = field(default_factory=dict)
    task: dict[str, Any] = field(default_factory=dict)
    config: Path | None = None
    strict: bool = False

    def __post_init__(self) -> None:
        if self.base not in BASES:
            msg = f"base must be planar or fixed, got {self.base!r}"
            raise UsageError(msg)
        if self.time_base not in TIME_BASES:
            msg = f"time base must be header or log, got {self.time_base!r}"
            raise UsageError(msg)
        for c in self.controllers:
            if c not in CONTROLLERS:
                msg = f"unknown controller {c!r}; use fi, bec or dsec"
                raise UsageError(msg)
        for name, xyz in self.humans.items():
            if len(xyz) != 3 or not all(isinstance(v, (int, float)) and math.isfinite(v) for v in xyz):
                msg = f"human part {name!r} needs three finite coordinates (m), got {xyz!r}"
                raise UsageError(msg)
        for joint, value in self.armature.items():
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0.0):
                msg = f"armature of {joint!r} must be a finite number >= 0 kg m^2, got {value!r}"
                raise UsageError(msg)
        _check_task(self.task)

    def run_dict(self) -> dict[str, Any]:
        """The reading options as plain values (metrics.json ``config``)."""
        return {
            "profile": self.profile, "maps": list(self.maps), "urdf": None if self.urdf is None else str(self.urdf),
            "base": self.base, "primitives": None if self.primitives is None else str(self.primitives),
            "humans": {k: list(v) for k, v in self.humans.items()}, "msg_paths": [str(p) for p in self.msg_paths],
            "time_base": self.time_base, "armature_kgm2": dict(self.armature), "impedance": dict(self.impedance),
            "task": dict(self.task), "config": None if self.config is None else str(self.config), "strict": self.strict,
        }  # fmt: skip


#: Option object used by every command that reads a recording (the same class).
RunOptions = AnalyzeOptions

_TOP_KEYS = {
    "profile", "base", "controllers", "counterfactual", "rerun", "sensitivity", "humans", "law", "map", "urdf",
    "primitives", "msg_path", "time_base", "armature", "impedance", "task", "strict",
}  # fmt: skip
_TASK_KEYS = {"kind", "target_xyz_m", "target_radius_m", "target_link"}


def _check_task(task: dict[str, Any]) -> None:
    """The ``[task]`` table's keys and values (one-line errors)."""
    bad = set(task) - _TASK_KEYS
    if bad:
        msg = f"unknown [task] keys {sorted(bad)}; allowed: {sorted(_TASK_KEYS)}"
        raise UsageError(msg)
    if "kind" in task and task["kind"] not in ("guidance", "collision"):
        msg = f"[task] kind must be guidance or collision, got {task['kind']!r}"
        raise UsageError(msg)
    xyz = task.get("target_xyz_m")
    if xyz is not None and not (isinstance(xyz, (list, tuple)) and len(xyz) == 3 and all(
            isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in xyz)):
        msg = f"[task] target_xyz_m must be a list [x, y, z] of finite numbers (m), got {xyz!r}"
        raise UsageError(msg)
    r = task.get("target_radius_m")
    if r is not None and not (isinstance(r, (int, float)) and not isinstance(r, bool) and math.isfinite(r) and r > 0):
        msg = f"[task] target_radius_m must be a finite number > 0 (m), got {r!r}"
        raise UsageError(msg)
    if "target_link" in task and not isinstance(task["target_link"], str):
        msg = f"[task] target_link must be a link name, got {task['target_link']!r}"
        raise UsageError(msg)
    if ("target_radius_m" in task or "target_link" in task) and xyz is None:
        msg = "[task] target_radius_m / target_link need target_xyz_m"
        raise UsageError(msg)


def _typed(path: Path, key: str, value: Any, kind: type | tuple[type, ...], what: str) -> Any:
    if isinstance(value, bool) and kind is not bool:
        msg = f"config {path}: {key} must be {what}, got {value!r}"
        raise UsageError(msg)
    if not isinstance(value, kind):
        msg = f"config {path}: {key} must be {what}, got {value!r}"
        raise UsageError(msg)
    return value


def load_config(path: Path, base: AnalyzeOptions) -> AnalyzeOptions:
    """Options from a TOML file (docs/analyze.md): top-level ``profile``, ``base``, ``urdf``,
    ``primitives``, ``map`` (list of ROLE=TOPIC), ``msg_path`` (list), ``time_base``,
    ``controllers``, ``counterfactual``, ``rerun``, ``sensitivity``, ``[humans]`` (PART = [x, y, z]),
    ``[armature]`` (JOINT = kg m^2) and ``[law]`` (any :class:`LawParams` field;
    ``region_overrides`` as ``[law.region_overrides.<region>]`` with e_max_j, e_min_j, decay_per_m;
    ``exclude_pairs`` / ``include_pairs`` as lists of patterns). Keys not given keep the command
    line's values; an unknown key or a wrong type is a usage error naming the key."""
    import tomllib

    from dsec_replay.physics.energy import BoundParams

    try:
        data = tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as err:
        msg = f"cannot read config {path}: {err}"
        raise InputError(msg) from err
    unknown = set(data) - _TOP_KEYS
    if unknown:
        msg = f"config {path}: unknown keys {sorted(unknown)}; allowed: {sorted(_TOP_KEYS)}"
        raise UsageError(msg)
    law_data = dict(_typed(path, "[law]", data.get("law", {}), dict, "a table"))
    law_fields = {f.name for f in fields(LawParams)} - {"robot_mass_kg"}
    bad = set(law_data) - law_fields
    if bad:
        msg = f"config {path}: unknown [law] keys {sorted(bad)}; allowed: {sorted(law_fields)}"
        raise UsageError(msg)
    try:
        if "region_overrides" in law_data:
            ro = _typed(path, "[law.region_overrides]", law_data["region_overrides"], dict, "a table of regions")
            law_data["region_overrides"] = {k: BoundParams(**_typed(path, f"[law.region_overrides.{k}]", v, dict,
                                                                    "a table")) for k, v in ro.items()}  # fmt: skip
        for key in ("exclude_pairs", "include_pairs"):
            if key in law_data:
                law_data[key] = tuple(_typed(path, f"[law] {key}", law_data[key], list, "a list of patterns"))
        law = replace(base.law, **law_data)
    except (TypeError, PhysicsError, AttributeError) as err:
        msg = f"config {path}: [law]: {err}"
        raise UsageError(msg) from err
    humans = dict(base.humans)
    for name, xyz in _typed(path, "[humans]", data.get("humans", {}), dict, "a table").items():
        xyz = _typed(path, f"[humans] {name}", xyz, list, "a list [x, y, z] of numbers (m)")
        if len(xyz) != 3 or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in xyz):
            msg = f"config {path}: [humans] {name} must be a list [x, y, z] of numbers (m), got {xyz!r}"
            raise UsageError(msg)
        humans[name] = (float(xyz[0]), float(xyz[1]), float(xyz[2]))
    armature = dict(base.armature)
    for joint, value in _typed(path, "[armature]", data.get("armature", {}), dict, "a table").items():
        armature[joint] = float(_typed(path, f"[armature] {joint}", value, (int, float), "a number (kg m^2)"))
    from dsec_replay.sim.engine import ImpedanceParams

    imp = dict(base.impedance)
    allowed_imp = {f.name: f for f in fields(ImpedanceParams)}
    for key, value in _typed(path, "[impedance]", data.get("impedance", {}), dict, "a table").items():
        if key not in allowed_imp:
            msg = f"config {path}: unknown [impedance] key {key!r}; allowed: {sorted(allowed_imp)}"
            raise UsageError(msg)
        if key in ("base_gain", "base_limit"):
            vals = _typed(path, f"[impedance] {key}", value, list, "a list of three numbers")
            if len(vals) != 3 or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and v > 0 for v in vals):
                msg = f"config {path}: [impedance] {key} must be three numbers > 0, got {vals!r}"
                raise UsageError(msg)
            imp[key] = tuple(float(v) for v in vals)
        else:
            v = _typed(path, f"[impedance] {key}", value, (int, float), "a number >= 0")
            if not (math.isfinite(v) and v >= 0):
                msg = f"config {path}: [impedance] {key} must be a finite number >= 0, got {v!r}"
                raise UsageError(msg)
            imp[key] = float(v)
    task = dict(_typed(path, "[task]", data.get("task", {}), dict, "a table"))
    try:
        _check_task(task)
    except UsageError as err:
        msg = f"config {path}: {err}"
        raise UsageError(msg) from None
    if "target_xyz_m" in task:
        task["target_xyz_m"] = [float(v) for v in task["target_xyz_m"]]
    changes: dict[str, Any] = {"humans": humans, "law": law, "armature": armature, "impedance": imp,
                               "task": task, "config": Path(path)}  # fmt: skip
    for key, kind, what in (("profile", str, "a string"), ("base", str, "planar or fixed"),
                            ("time_base", str, "header or log"), ("counterfactual", bool, "true or false"),
                            ("rerun", bool, "true or false"), ("sensitivity", bool, "true or false"),
                            ("strict", bool, "true or false")):  # fmt: skip
        if key in data:
            changes[key] = _typed(path, key, data[key], kind, what)
    for key, attr in (("urdf", "urdf"), ("primitives", "primitives")):
        if key in data:
            changes[attr] = Path(_typed(path, key, data[key], str, "a file path"))
    if "controllers" in data:
        changes["controllers"] = tuple(_typed(path, "controllers", data["controllers"], list, "a list of fi/bec/dsec"))
    if "map" in data:
        changes["maps"] = tuple(base.maps) + tuple(_typed(path, "map", data["map"], list, "a list of ROLE=TOPIC"))
    if "msg_path" in data:
        changes["msg_paths"] = tuple(base.msg_paths) + tuple(
            Path(p) for p in _typed(path, "msg_path", data["msg_path"], list, "a list of folders")
        )
    return replace(base, **changes)

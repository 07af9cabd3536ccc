"""ISO/TS 15066 body model: per-region limits as data and a typed lookup.

The numbers live in TOML files next to this module (``data/iso15066.toml`` for ISO/TS 15066:2016
Annex A Tables A.2-A.4, ``data/dsec_table1.toml`` for the DSEC-Aware paper's Table I); this module
only loads and validates them and exposes them as typed regions and areas with their limits
(:class:`BodyRegion`, :class:`BodyArea`, :class:`BodyModel`, :func:`load_body_model`). See
``docs/iso15066.md`` for the provenance of every value. The transient-contact physics evaluated on
these regions (reduced mass, permissible speed, transferred energy, the contact check) is in
:mod:`dsec_replay.physics.iso15066`.

Units: forces in N, pressures in N/cm^2, contact areas in cm^2, stiffness in N/m (the TOML
stores Table A.3's K in N/mm; ``k_n_per_m = 1000 * K``), masses in kg, energies in J.
Non-physical region values raise :class:`~dsec_replay.errors.PhysicsError`; a profile file that
breaks the schema raises :class:`~dsec_replay.errors.InputError`.
"""

from __future__ import annotations

import functools
import math
import os
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from types import MappingProxyType
from typing import Any

from dsec_replay.errors import InputError, PhysicsError

#: Built-in profiles: name -> file in ``dsec_replay/physics/data``.
BUILTIN_PROFILES: Mapping[str, str] = MappingProxyType(
    {"iso15066": "iso15066.toml", "dsec-table1": "dsec_table1.toml"}
)
SCHEMA_VERSION = 1
ENERGY_SOURCE_TABLE_A4 = "ISO/TS 15066 Table A.4"
ENERGY_SOURCE_F_T = "F_T^2/(2k)"

_REGION_REQUIRED = (
    "name",
    "f_qs_n",
    "p_qs_n_per_cm2_min",
    "p_qs_n_per_cm2_max",
    "k_n_per_mm",
    "m_h_kg",
)
_REGION_OPTIONAL = (
    "f_t_n",
    "transient_applicable",
    "e_iso_j",
    "e_iso_verified",
    "e_iso_source",
    "note",
    "areas",
    "provenance",
)
_AREA_KEYS = ("number", "name", "side", "p_qs_n_per_cm2", "f_qs_n")


# --------------------------------------------------------------------------- data model


@dataclass(frozen=True)
class BodyArea:
    """One specific body area of ISO/TS 15066 Table A.2 (quasi-static limits).

    Attributes:
        number: row number in Table A.2 (``None`` if the profile gives none).
        name: the standard's wording, e.g. ``"Forefinger pad"``.
        p_qs_n_per_cm2: quasi-static pressure limit (N/cm^2); the transient limit is 2x.
        f_qs_n: quasi-static force limit (N) of the area's region.
        side: ``"dominant"`` / ``"non_dominant"`` for the hand areas Table A.2 lists twice,
            else ``None``.
    """

    number: int | None
    name: str
    p_qs_n_per_cm2: float
    f_qs_n: float
    side: str | None = None

    @property
    def key(self) -> str:
        """Lookup key: snake_case name, plus the side if any (e.g. ``palm_dominant``)."""
        base = _normalize(self.name)
        return f"{base}_{self.side}" if self.side else base


@dataclass(frozen=True)
class BodyRegion:
    """One body region with its biomechanical limits and body-model parameters.

    Attributes:
        id: snake_case region id, e.g. ``"hand"``, ``"lower_arm"``.
        name: the source's wording, e.g. ``"Hands and fingers"``.
        f_qs_n: quasi-static (clamping) force limit F_QS (N), Table A.2.
        f_t_n: transient force limit F_T (N), 2x F_QS; ``None`` where transient contact is not
            applicable (skull/forehead, face).
        p_qs_range_n_per_cm2: (min, max) quasi-static pressure limit over the region's specific
            areas (N/cm^2), Table A.2.
        k_n_per_m: effective spring constant k (N/m) = 1000 x Table A.3's K (N/mm).
        m_h_kg: effective mass of the body region m_H (kg), Table A.3.
        e_iso_j: maximum permissible transferred energy (J), Table A.4, or ``None``.
        e_iso_verified: whether ``e_iso_j`` was confirmed in a public source (see the TOML).
        transient_applicable: ``False`` where ISO/TS 15066 A.3.2 makes transient contact not
            permissible.
        source: name of the profile the region comes from (``"iso15066"``, ``"dsec-table1"``, ...).
        areas: Table A.2 specific body areas (may be empty).
        e_iso_source: where ``e_iso_j`` was read, or why it is unverified.
    """

    id: str
    name: str
    f_qs_n: float
    f_t_n: float | None
    p_qs_range_n_per_cm2: tuple[float, float]
    k_n_per_m: float
    m_h_kg: float
    e_iso_j: float | None
    e_iso_verified: bool
    transient_applicable: bool
    source: str
    areas: tuple[BodyArea, ...] = ()
    e_iso_source: str | None = None

    def __post_init__(self) -> None:
        _require_positive(self.f_qs_n, f"{self.id}: f_qs_n (N)")
        _require_positive(self.k_n_per_m, f"{self.id}: k_n_per_m (N/m)")
        _require_positive(self.m_h_kg, f"{self.id}: m_h_kg (kg)")
        p_min, p_max = self.p_qs_range_n_per_cm2
        _require_positive(p_min, f"{self.id}: p_qs_n_per_cm2_min (N/cm^2)")
        if not p_max >= p_min:
            msg = f"{self.id}: p_qs range must satisfy min <= max (N/cm^2), got {p_min}..{p_max}"
            raise PhysicsError(msg)
        if self.transient_applicable:
            if self.f_t_n is None:
                msg = f"{self.id}: transient contact is applicable but f_t_n (N) is missing"
                raise PhysicsError(msg)
            _require_positive(self.f_t_n, f"{self.id}: f_t_n (N)")
        elif self.f_t_n is not None:
            msg = f"{self.id}: f_t_n (N) given although transient contact is not applicable"
            raise PhysicsError(msg)
        if self.e_iso_j is not None:
            _require_positive(self.e_iso_j, f"{self.id}: e_iso_j (J)")

    @property
    def k_n_per_mm(self) -> float:
        """Effective spring constant in the standard's unit, K (N/mm)."""
        return self.k_n_per_m / 1000.0

    def transient_force_limit_n(self) -> float:
        """Transient force limit (N): F_T, or F_QS where transient contact is not applicable.

        Falling back to F_QS for skull/forehead and face is the conservative choice: the standard
        gives no transient value there because transient contact is not permissible at all
        (A.3.2); :func:`~dsec_replay.physics.iso15066.check_contact` reports such contacts as
        ``"not_permissible"`` anyway.
        """
        return self.f_t_n if self.f_t_n is not None else self.f_qs_n

    def force_limit_n(self, *, transient: bool = True) -> float:
        """Force limit (N) for a transient contact (F_T, see above) or a quasi-static one (F_QS)."""
        return self.transient_force_limit_n() if transient else self.f_qs_n

    def pressure_limit_n_per_cm2(self, *, transient: bool = True, area: str | None = None) -> float:
        """Pressure limit (N/cm^2).

        Without ``area`` the lowest quasi-static pressure of the region is used (the most
        conservative value when the exact spot is unknown); with ``area`` (a Table A.2 area name
        or key, e.g. ``"palm"``, ``"Back of the hand"``, ``"palm_non_dominant"``) that area's
        value, the lowest one if the name matches both hands. Transient limits are 2x the
        quasi-static ones (Table A.2 footnote c); where transient contact is not applicable the
        quasi-static value is returned (conservative).
        """
        if area is None:
            p_qs = self.p_qs_range_n_per_cm2[0]
        else:
            p_qs = min(a.p_qs_n_per_cm2 for a in self._areas_named(area))
        return 2.0 * p_qs if (transient and self.transient_applicable) else p_qs

    def area(self, name: str) -> BodyArea:
        """The Table A.2 area called ``name`` (case-insensitive, name or ``key``).

        Raises InputError, listing the valid area keys, when no area matches.
        """
        return self._areas_named(name)[0]

    def _areas_named(self, name: str) -> list[BodyArea]:
        wanted = _normalize(name)
        found = [a for a in self.areas if wanted in (a.key, _normalize(a.name))]
        if not found:
            valid = ", ".join(sorted({a.key for a in self.areas})) or "(none in this profile)"
            msg = f"unknown body area {name!r} for region {self.id!r}; valid areas: {valid}"
            raise InputError(msg)
        return sorted(found, key=lambda a: a.p_qs_n_per_cm2)

    def energy_limit_j(
        self, *, use_table_a4: bool = True, include_unverified: bool = False
    ) -> float:
        """Permissible transferred energy (J) for a transient contact.

        The Table A.4 value when ``use_table_a4`` and it is present and verified (or
        ``include_unverified``); otherwise ``F_T^2 / (2 k)`` with F_T from
        :meth:`transient_force_limit_n`. :meth:`energy_limit_source` names the choice.
        """
        if self._uses_table_a4(use_table_a4, include_unverified):
            assert self.e_iso_j is not None  # guaranteed by _uses_table_a4
            return self.e_iso_j
        f_t_n = self.transient_force_limit_n()
        return f_t_n * f_t_n / (2.0 * self.k_n_per_m)

    def energy_limit_source(
        self, *, use_table_a4: bool = True, include_unverified: bool = False
    ) -> str:
        """What :meth:`energy_limit_j` returns: ``"ISO/TS 15066 Table A.4"`` or ``"F_T^2/(2k)"``."""
        if self._uses_table_a4(use_table_a4, include_unverified):
            return ENERGY_SOURCE_TABLE_A4
        return ENERGY_SOURCE_F_T

    def _uses_table_a4(self, use_table_a4: bool, include_unverified: bool) -> bool:
        if not use_table_a4 or self.e_iso_j is None:
            return False
        return self.e_iso_verified or include_unverified


@dataclass(frozen=True)
class BodyModel:
    """A body-model profile: regions keyed by id, plus part-name aliases.

    Attributes:
        profile: profile name (``"iso15066"``, ``"dsec-table1"`` or the ``[profile].name`` of a
            custom file).
        attribution: where the values come from (cite this next to any result).
        regions: region id -> :class:`BodyRegion` (read-only mapping).
        aliases: lower-case part name -> region id (read-only mapping).
        title: a human-readable title of the profile.
        path: the TOML file the profile was loaded from (as text).
    """

    profile: str
    attribution: str
    regions: Mapping[str, BodyRegion]
    aliases: Mapping[str, str]
    title: str = ""
    path: str = ""

    @property
    def ids(self) -> tuple[str, ...]:
        """The region ids, in file order."""
        return tuple(self.regions)

    def resolve(self, name: str) -> str:
        """Region id for a region id, alias, standard name or part name (see :meth:`region`)."""
        key = _normalize(name)
        candidates = [key]
        for prefix in ("left_", "right_"):
            if key.startswith(prefix) and len(key) > len(prefix):
                candidates.append(key[len(prefix) :])
        by_name = {_normalize(r.name): r.id for r in self.regions.values()}
        for cand in candidates:
            if cand in self.regions:
                return cand
            if cand in self.aliases:
                return self.aliases[cand]
            if cand in by_name:
                return by_name[cand]
        msg = (
            f"unknown body region {name!r} in profile {self.profile!r}; "
            f"valid ids: {', '.join(self.regions)} (or an alias: {', '.join(sorted(self.aliases))})"
        )
        raise InputError(msg)

    def region(self, name: str) -> BodyRegion:
        """Look a region up by id, alias or part name, case-insensitively.

        ``"hand"``, ``"Right_Hand"``, ``"left forearm"``, ``"left_elbow"`` all resolve: spaces and
        hyphens count as underscores, and a ``left_``/``right_`` prefix is stripped when the full
        name is not known. Unknown names raise :class:`~dsec_replay.errors.InputError` with one
        line listing the valid ids.
        """
        return self.regions[self.resolve(name)]


# --------------------------------------------------------------------------- loading


def load_body_model(profile: str | os.PathLike[str] = "iso15066") -> BodyModel:
    """Load a body-model profile.

    Args:
        profile: ``"iso15066"`` (ISO/TS 15066:2016 Annex A, the default), ``"dsec-table1"``
            (the DSEC-Aware paper's Table I; ``"dsec_table1"`` also works), or a path to a TOML
            file with the same schema (see ``docs/iso15066.md``).

    Raises:
        InputError: unknown profile name, unreadable file, or a file that breaks the schema.
    """
    if not isinstance(profile, str):
        return _load_path(Path(profile))
    builtin = profile.strip().lower().replace("_", "-")
    if builtin in BUILTIN_PROFILES:
        return _load_builtin(builtin)
    path = Path(profile).expanduser()
    try:
        is_file = path.is_file()
    except OSError:  # e.g. a name too long to be a path: treat as an unknown profile name
        is_file = False
    if is_file:
        return _load_path(path)
    msg = (
        f"unknown body-model profile {profile!r}: expected "
        f"{', '.join(repr(p) for p in BUILTIN_PROFILES)} or a path to a TOML file"
    )
    raise InputError(msg)


@functools.cache
def _load_builtin(name: str) -> BodyModel:
    resource = resources.files("dsec_replay.physics").joinpath("data", BUILTIN_PROFILES[name])
    try:
        text = resource.read_text(encoding="utf-8")
    except OSError as err:
        msg = f"cannot read built-in body-model profile {name!r}: {err}"
        raise InputError(msg) from err
    return _parse_profile(text, origin=str(resource))


def _load_path(path: Path) -> BodyModel:
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as err:
        msg = f"cannot read body-model profile {str(path)!r}: {err}"
        raise InputError(msg) from err
    return _parse_profile(text, origin=str(path))


def _parse_profile(text: str, *, origin: str) -> BodyModel:
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        msg = f"{origin}: not valid TOML: {err}"
        raise InputError(msg) from err
    version = doc.get("schema_version")
    if version != SCHEMA_VERSION:
        msg = f"{origin}: schema_version must be {SCHEMA_VERSION}, got {version!r}"
        raise InputError(msg)
    unknown_top = set(doc) - {"schema_version", "profile", "regions", "aliases"}
    if unknown_top:
        msg = f"{origin}: unknown top-level key(s) {', '.join(sorted(unknown_top))}"
        raise InputError(msg)
    meta = _table(doc.get("profile"), f"{origin}: [profile]")
    name = _string(meta.get("name"), f"{origin}: [profile].name")
    attribution = _string(meta.get("attribution"), f"{origin}: [profile].attribution")
    title = str(meta.get("title", ""))

    regions_doc = _table(doc.get("regions"), f"{origin}: [regions]")
    if not regions_doc:
        msg = f"{origin}: [regions] is empty"
        raise InputError(msg)
    regions: dict[str, BodyRegion] = {}
    for rid, raw in regions_doc.items():
        if rid != _normalize(rid):
            msg = f"{origin}: region id {rid!r} must be snake_case ({_normalize(rid)!r})"
            raise InputError(msg)
        regions[rid] = _parse_region(rid, _table(raw, f"{origin}: [regions.{rid}]"), name, origin)

    aliases: dict[str, str] = {}
    for alias, target in _table(doc.get("aliases", {}), f"{origin}: [aliases]").items():
        if not isinstance(target, str) or target not in regions:
            msg = (
                f"{origin}: alias {alias!r} points to {target!r}, which is not a region id "
                f"({', '.join(regions)})"
            )
            raise InputError(msg)
        aliases[_normalize(alias)] = target

    return BodyModel(
        profile=name,
        attribution=attribution,
        regions=MappingProxyType(regions),
        aliases=MappingProxyType(aliases),
        title=title,
        path=origin,
    )


def _parse_region(rid: str, raw: Mapping[str, Any], profile: str, origin: str) -> BodyRegion:
    where = f"{origin}: [regions.{rid}]"
    missing = [k for k in _REGION_REQUIRED if k not in raw]
    if missing:
        msg = f"{where}: missing key(s) {', '.join(missing)}"
        raise InputError(msg)
    unknown = set(raw) - set(_REGION_REQUIRED) - set(_REGION_OPTIONAL)
    if unknown:
        msg = f"{where}: unknown key(s) {', '.join(sorted(unknown))}"
        raise InputError(msg)
    transient_applicable = _bool(
        raw.get("transient_applicable", True), f"{where}.transient_applicable"
    )
    e_iso = raw.get("e_iso_j")
    if e_iso is not None and "e_iso_verified" not in raw:
        msg = f"{where}: e_iso_j needs e_iso_verified = true|false"
        raise InputError(msg)
    areas = tuple(
        _parse_area(_table(a, f"{where}.areas[{i}]"), f"{where}.areas[{i}]")
        for i, a in enumerate(_array(raw.get("areas", []), f"{where}.areas"))
    )
    if "provenance" in raw:
        _table(raw["provenance"], f"{where}.provenance")
    try:
        return BodyRegion(
            id=rid,
            name=_string(raw["name"], f"{where}.name"),
            f_qs_n=_number(raw["f_qs_n"], f"{where}.f_qs_n"),
            f_t_n=_number(raw["f_t_n"], f"{where}.f_t_n") if "f_t_n" in raw else None,
            p_qs_range_n_per_cm2=(
                _number(raw["p_qs_n_per_cm2_min"], f"{where}.p_qs_n_per_cm2_min"),
                _number(raw["p_qs_n_per_cm2_max"], f"{where}.p_qs_n_per_cm2_max"),
            ),
            k_n_per_m=1000.0 * _number(raw["k_n_per_mm"], f"{where}.k_n_per_mm"),
            m_h_kg=_number(raw["m_h_kg"], f"{where}.m_h_kg"),
            e_iso_j=_number(e_iso, f"{where}.e_iso_j") if e_iso is not None else None,
            e_iso_verified=_bool(raw.get("e_iso_verified", False), f"{where}.e_iso_verified"),
            transient_applicable=transient_applicable,
            source=profile,
            areas=areas,
            e_iso_source=str(raw["e_iso_source"]) if "e_iso_source" in raw else None,
        )
    except PhysicsError as err:
        msg = f"{origin}: {err}"
        raise InputError(msg) from err


def _parse_area(raw: Mapping[str, Any], where: str) -> BodyArea:
    unknown = set(raw) - set(_AREA_KEYS)
    if unknown:
        msg = f"{where}: unknown key(s) {', '.join(sorted(unknown))}"
        raise InputError(msg)
    number = raw.get("number")
    if number is not None and (not isinstance(number, int) or isinstance(number, bool)):
        msg = f"{where}.number must be an integer, got {number!r}"
        raise InputError(msg)
    side = raw.get("side")
    if side not in (None, "dominant", "non_dominant"):
        msg = f"{where}.side must be 'dominant' or 'non_dominant', got {side!r}"
        raise InputError(msg)
    p_qs = _number(raw.get("p_qs_n_per_cm2"), f"{where}.p_qs_n_per_cm2")
    f_qs = _number(raw.get("f_qs_n"), f"{where}.f_qs_n")
    if p_qs <= 0.0 or f_qs <= 0.0:
        msg = f"{where}: p_qs_n_per_cm2 and f_qs_n must be > 0"
        raise InputError(msg)
    name = _string(raw.get("name"), f"{where}.name")
    return BodyArea(number=number, name=name, p_qs_n_per_cm2=p_qs, f_qs_n=f_qs, side=side)


def _table(value: object, where: str) -> Mapping[str, Any]:
    if not isinstance(value, dict):
        msg = f"{where} must be a table"
        raise InputError(msg)
    return value


def _array(value: object, where: str) -> list[Any]:
    if not isinstance(value, list):
        msg = f"{where} must be an array of tables"
        raise InputError(msg)
    return value


def _string(value: object, where: str) -> str:
    if not isinstance(value, str) or not value.strip():
        msg = f"{where} must be a non-empty string"
        raise InputError(msg)
    return value


def _bool(value: object, where: str) -> bool:
    if not isinstance(value, bool):
        msg = f"{where} must be true or false, got {value!r}"
        raise InputError(msg)
    return value


def _number(value: object, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        msg = f"{where} must be a finite number, got {value!r}"
        raise InputError(msg)
    return float(value)


def _normalize(name: str) -> str:
    return "_".join(name.strip().lower().replace("-", " ").replace("_", " ").split())


def _require_positive(value: float, what: str) -> None:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0.0):
        msg = f"{what} must be finite and > 0, got {value!r}"
        raise PhysicsError(msg)


__all__ = [
    "BUILTIN_PROFILES",
    "ENERGY_SOURCE_F_T",
    "ENERGY_SOURCE_TABLE_A4",
    "BodyArea",
    "BodyModel",
    "BodyRegion",
    "load_body_model",
]

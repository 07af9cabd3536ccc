"""Profiles: which topic of a recording plays which role, and how a role is found.

A profile (TOML, see ``dsec_replay/io/data/ridgeback-6dof.toml``) maps *roles* (joint states,
odometry, base command, wrench, IMU, TF, controller state, robot description, run info) to
topic names in order of preference, lists the accepted message types, and describes the
tracked human body parts (each a pose/point topic or a TF frame, with its ISO/TS 15066 body
region and a radius in m).

:func:`resolve_roles` matches a profile against an opened recording: a role is matched under
its first name (``how="name"``), a later name (``"fallback"``), by a unique message type among
the topics no other role claimed (``"type"``), or not at all (``"missing"``). Nothing is
guessed silently: every match says how it was made.

:func:`map_joint_columns` maps JointState name lists to a model's joints by *name*, never by
position.
"""

from __future__ import annotations

import tomllib
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from importlib.resources import files
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dsec_replay.errors import InputError, UsageError
from dsec_replay.io.recording import Recording
from dsec_replay.physics.iso15066 import load_body_model

FloatArray = NDArray[np.float64]

#: Body region ids of the ISO/TS 15066 body model, read from its data
#: (``dsec_replay/physics/data/iso15066.toml``) so the two cannot drift apart.
ISO_REGIONS: tuple[str, ...] = load_body_model().ids

#: Roles a profile may define (stable names, documented in docs/ingestion.md).
ROLES = (
    "joint_states",
    "odometry",
    "base_cmd",
    "wrench",
    "imu",
    "tf",
    "tf_static",
    "controller_state",
    "robot_description",
    "run_info",
)

#: Message types a human part's topic may carry.
HUMAN_TYPES = (
    "geometry_msgs/msg/PoseStamped",
    "geometry_msgs/msg/PointStamped",
    "geometry_msgs/msg/PoseWithCovarianceStamped",
    "geometry_msgs/msg/PoseArray",  # with ``index``: poses[index]
    "visualization_msgs/msg/MarkerArray",  # with ``index``: the marker whose id is index
)

#: Human topic types that need an ``index``.
INDEXED_HUMAN_TYPES = ("geometry_msgs/msg/PoseArray", "visualization_msgs/msg/MarkerArray")

#: Column prefixes of other streams: a human part name may not start with them.
_RESERVED_PREFIXES = ("q", "v", "tau", "base", "cmd", "wrench", "imu", "ctrl", "gap")

HOWS = ("name", "fallback", "type", "missing", "frame")


def normalize_msgtype(msgtype: str) -> str:
    """``pkg/Name`` or ``pkg/msg/Name`` -> ``pkg/msg/Name`` (the form the readers report)."""
    parts = msgtype.strip().split("/")
    if len(parts) == 2:
        return f"{parts[0]}/msg/{parts[1]}"
    return "/".join(parts)


@dataclass(frozen=True)
class RoleSpec:
    """One role of a profile.

    Attributes:
        role: role name (one of :data:`ROLES`).
        topics: topic names in order of preference (first = own name, rest = fallbacks).
        types: accepted message types (``pkg/msg/Name``); empty = any type.
        by_type: whether a role not found by name may be matched by a unique message type.
        overridden: set by :func:`apply_overrides` (``--map``).
    """

    role: str
    topics: tuple[str, ...]
    types: tuple[str, ...] = ()
    by_type: bool = True
    overridden: bool = False


@dataclass(frozen=True)
class HumanPart:
    """One tracked human body part.

    Attributes:
        name: part name (column prefix ``<name>_x`` ...).
        region: ISO/TS 15066 body region id (one of :data:`ISO_REGIONS`).
        topic: PoseStamped/PointStamped/PoseWithCovarianceStamped topic of the (first) point.
        frame: TF frame of the (first) point (used when ``topic`` is None).
        topic_b: topic of the capsule's second point (optional).
        index: element of a PoseArray (position in ``poses``) or MarkerArray (marker ``id``)
            topic holding the (first) point.
        index_b: the same for ``topic_b``.
        frame_b: TF frame of the capsule's second point (optional).
        radius_m: sphere/capsule radius (m), > 0.
    """

    name: str
    region: str
    topic: str | None = None
    frame: str | None = None
    topic_b: str | None = None
    frame_b: str | None = None
    radius_m: float = 0.05
    index: int | None = None
    index_b: int | None = None

    @property
    def is_capsule(self) -> bool:
        """Whether the part has a second point (a capsule rather than a sphere)."""
        return self.topic_b is not None or self.frame_b is not None


@dataclass(frozen=True)
class Profile:
    """A role profile.

    Attributes:
        name: profile name.
        description: one line.
        roles: role name -> :class:`RoleSpec`.
        humans: the tracked body parts.
        world_frame: frame of the base pose and human points (m).
        world_aliases: frames treated as ``world_frame`` when TF does not link them (reported).
        base_frame: the robot base's TF frame.
        source: where the profile was loaded from (path or ``package:<name>``).
    """

    name: str
    roles: dict[str, RoleSpec]
    humans: tuple[HumanPart, ...] = ()
    description: str = ""
    world_frame: str = "odom"
    world_aliases: tuple[str, ...] = ()
    base_frame: str = "base_link"
    source: str = ""


@dataclass(frozen=True)
class RoleMatch:
    """How a role was matched in a recording.

    Attributes:
        role: role name (``humans.<part>`` / ``humans.<part>.b`` for human parts).
        topic: the matched topic, None when missing or when the role is a TF frame.
        how: ``"name"`` | ``"fallback"`` | ``"type"`` | ``"missing"`` | ``"frame"`` (a TF frame,
            resolved when the run table is built).
        msgtype: the matched topic's message type.
        overridden: the topic came from ``--map``.
        note: why a candidate was refused (wrong type, ambiguous type match...).
        frame: the TF frame for ``how="frame"``.
    """

    role: str
    topic: str | None
    how: str
    msgtype: str | None = None
    overridden: bool = False
    note: str | None = None
    frame: str | None = None

    def as_dict(self) -> dict[str, Any]:
        """Plain data (for ``inspect --json`` and run-table headers)."""
        return {
            "topic": self.topic,
            "how": self.how,
            "msgtype": self.msgtype,
            "overridden": self.overridden,
            "note": self.note,
            "frame": self.frame,
        }


# ------------------------------------------------------------------------------- loading


def _str_tuple(value: Any, where: str) -> tuple[str, ...]:
    if value is None:
        return ()
    if isinstance(value, str):
        return (value,)
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        msg = f"profile: {where} must be a string or a list of strings"
        raise InputError(msg)
    return tuple(value)


def _opt_str(value: Any, where: str) -> str | None:
    if value is None:
        return None
    if not isinstance(value, str) or not value:
        msg = f"profile: {where} must be a non-empty string"
        raise InputError(msg)
    return value


def profile_from_dict(data: Mapping[str, Any], *, source: str = "") -> Profile:
    """Build a :class:`Profile` from parsed TOML (raises InputError on a bad document)."""
    version = data.get("schema_version", 1)
    if version != 1:
        msg = f"profile {source}: schema_version {version!r} is not supported (1 is)"
        raise InputError(msg)
    name = data.get("name")
    if not isinstance(name, str) or not name:
        msg = f"profile {source}: missing 'name'"
        raise InputError(msg)
    raw_roles = data.get("roles", {})
    if not isinstance(raw_roles, dict):
        msg = f"profile {name}: [roles] must be a table"
        raise InputError(msg)
    roles: dict[str, RoleSpec] = {}
    for role, spec in raw_roles.items():
        if role not in ROLES:
            msg = f"profile {name}: unknown role {role!r} (known: {', '.join(ROLES)})"
            raise InputError(msg)
        if not isinstance(spec, dict):
            msg = f"profile {name}: roles.{role} must be a table"
            raise InputError(msg)
        topics = _str_tuple(spec.get("topics"), f"roles.{role}.topics")
        types = tuple(normalize_msgtype(t) for t in _str_tuple(spec.get("types"), f"roles.{role}.types"))
        by_type = spec.get("by_type", True)
        if not isinstance(by_type, bool):
            msg = f"profile {name}: roles.{role}.by_type must be true or false"
            raise InputError(msg)
        roles[role] = RoleSpec(role, topics, types, by_type)
    humans: list[HumanPart] = []
    seen: set[str] = set()
    for i, raw in enumerate(data.get("humans", [])):
        if not isinstance(raw, dict):
            msg = f"profile {name}: humans[{i}] must be a table"
            raise InputError(msg)
        pname = _opt_str(raw.get("name"), f"humans[{i}].name")
        if pname is None:
            msg = f"profile {name}: humans[{i}] has no name"
            raise InputError(msg)
        if not pname.isidentifier() or pname.split("_")[0] in _RESERVED_PREFIXES:
            msg = (
                f"profile {name}: human part name {pname!r} must be an identifier not starting with "
                f"{', '.join(p + '_' for p in _RESERVED_PREFIXES)} (its columns are {pname}_x, ...)"
            )
            raise InputError(msg)
        if pname in seen:
            msg = f"profile {name}: human part {pname!r} defined twice"
            raise InputError(msg)
        seen.add(pname)
        region = raw.get("region")
        if region not in ISO_REGIONS:
            msg = f"profile {name}: human part {pname!r} has region {region!r}; use one of {', '.join(ISO_REGIONS)}"
            raise InputError(msg)
        topic = _opt_str(raw.get("topic"), f"humans.{pname}.topic")
        frame = _opt_str(raw.get("frame"), f"humans.{pname}.frame")
        if (topic is None) == (frame is None):
            msg = f"profile {name}: human part {pname!r} needs exactly one of 'topic' or 'frame'"
            raise InputError(msg)
        topic_b = _opt_str(raw.get("topic_b"), f"humans.{pname}.topic_b")
        frame_b = _opt_str(raw.get("frame_b"), f"humans.{pname}.frame_b")
        if topic_b is not None and frame_b is not None:
            msg = f"profile {name}: human part {pname!r} has both 'topic_b' and 'frame_b'"
            raise InputError(msg)
        index = raw.get("index")
        index_b = raw.get("index_b")
        for key, val in (("index", index), ("index_b", index_b)):
            if val is not None and (not isinstance(val, int) or isinstance(val, bool) or val < 0):
                msg = f"profile {name}: human part {pname!r}: {key} must be a non-negative integer"
                raise InputError(msg)
        radius = raw.get("radius_m", 0.05)
        if not isinstance(radius, (int, float)) or isinstance(radius, bool) or not 0 < radius < float("inf"):
            msg = f"profile {name}: human part {pname!r}: radius_m must be a positive finite number (m)"
            raise InputError(msg)
        humans.append(
            HumanPart(pname, str(region), topic, frame, topic_b, frame_b, float(radius), index, index_b)
        )
    world = data.get("world_frame", "odom")
    base = data.get("base_frame", "base_link")
    if not isinstance(world, str) or not isinstance(base, str):
        msg = f"profile {name}: world_frame and base_frame must be strings"
        raise InputError(msg)
    return Profile(
        name=name,
        roles=roles,
        humans=tuple(humans),
        description=str(data.get("description", "")),
        world_frame=world.lstrip("/"),
        world_aliases=tuple(a.lstrip("/") for a in _str_tuple(data.get("world_aliases"), "world_aliases")),
        base_frame=base.lstrip("/"),
        source=source,
    )


def packaged_profiles() -> list[str]:
    """Names of the profiles shipped with the package."""
    root = files("dsec_replay.io").joinpath("data")
    return sorted(p.name.removesuffix(".toml") for p in root.iterdir() if p.name.endswith(".toml"))


DEFAULT_PROFILE = "ridgeback-6dof"


def load_profile(name_or_path: str | Path = DEFAULT_PROFILE) -> Profile:
    """Load a packaged profile by name (``ridgeback-6dof``) or a TOML file by path.

    Raises:
        UsageError: neither a packaged profile name nor an existing file.
        InputError: the file cannot be read or is not a valid profile.
    """
    text: str
    source: str
    candidate = Path(name_or_path)
    if candidate.is_file():
        try:
            text = candidate.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as err:
            msg = f"cannot read profile {candidate}: {err}"
            raise InputError(msg) from err
        source = str(candidate)
    else:
        name = str(name_or_path)
        if name not in packaged_profiles():
            msg = f"unknown profile {name!r}: not a file, and not one of {', '.join(packaged_profiles())}"
            raise UsageError(msg)
        text = files("dsec_replay.io").joinpath(f"data/{name}.toml").read_text(encoding="utf-8")
        source = f"package:{name}"
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        msg = f"profile {source} is not valid TOML: {err}"
        raise InputError(msg) from err
    return profile_from_dict(data, source=source)


def apply_overrides(profile: Profile, overrides: Iterable[str]) -> Profile:
    """Apply ``--map ROLE=TOPIC`` overrides; returns a new profile.

    ``ROLE`` is a role name (``odometry=/my_odom``) or a human part (``humans.right_hand=/t``,
    ``humans.right_hand.b=/t2`` for the second point). A TOPIC that does not start with ``/``
    is taken as a TF frame for human parts (``humans.chest=frame:chest_link`` also works).

    Raises:
        UsageError: malformed item or unknown role/part.
    """
    roles = dict(profile.roles)
    humans = {h.name: h for h in profile.humans}
    for item in overrides:
        role, sep, topic = item.partition("=")
        role, topic = role.strip(), topic.strip()
        if not sep or not role or not topic:
            msg = f"--map expects ROLE=TOPIC, got {item!r}"
            raise UsageError(msg)
        if role.startswith("humans."):
            part, _, end = role.removeprefix("humans.").partition(".")
            if part not in humans or end not in ("", "b"):
                msg = f"--map {item!r}: unknown human part {part!r} (profile has: {', '.join(humans) or 'none'})"
                raise UsageError(msg)
            is_frame = topic.startswith("frame:") or not topic.startswith("/")
            value = topic.removeprefix("frame:")
            h = humans[part]
            if end == "":
                h = replace(h, topic=None if is_frame else value, frame=value if is_frame else None)
            else:
                h = replace(h, topic_b=None if is_frame else value, frame_b=value if is_frame else None)
            humans[part] = h
            continue
        if role not in ROLES:
            msg = f"--map {item!r}: unknown role {role!r} (known: {', '.join(ROLES)}, humans.<part>)"
            raise UsageError(msg)
        base = roles.get(role, RoleSpec(role, ()))
        roles[role] = replace(base, topics=(topic,), overridden=True)
    return replace(profile, roles=roles, humans=tuple(humans[h.name] for h in profile.humans))


# ------------------------------------------------------------------------------- matching


def _type_ok(spec: RoleSpec, msgtype: str) -> bool:
    return not spec.types or normalize_msgtype(msgtype) in spec.types


def resolve_roles(profile: Profile, recording: Recording) -> dict[str, RoleMatch]:
    """Match every role (and human part) of ``profile`` against ``recording``'s topics.

    Order: all roles by name/fallback first (so a by-type search never steals a topic that
    another role names), then by type among the topics not yet claimed. Human parts are
    matched by name only (``humans.<part>`` and ``humans.<part>.b``); a part given as a TF
    frame is reported with ``how="frame"``.
    """
    topics = recording.topics
    out: dict[str, RoleMatch] = {}
    claimed: set[str] = set()
    pending: list[RoleSpec] = []
    for role in ROLES:
        spec = profile.roles.get(role)
        if spec is None:
            continue
        notes: list[str] = []
        for i, name in enumerate(spec.topics):
            info = topics.get(name)
            if info is None:
                continue
            if not _type_ok(spec, info.msgtype):
                notes.append(f"{name} has type {info.msgtype}, expected {' or '.join(spec.types)}")
                continue
            how = "name" if i == 0 or spec.overridden else "fallback"
            note = "; ".join(notes) or None
            out[role] = RoleMatch(role, name, how, info.msgtype, spec.overridden, note)
            claimed.add(name)
            break
        else:
            if spec.overridden:
                wanted = spec.topics[0]
                note = notes[0] if notes else f"--map topic {wanted} is not in the recording"
                out[role] = RoleMatch(role, None, "missing", None, True, note)
            else:
                pending.append(spec)
                out[role] = RoleMatch(role, None, "missing", None, False, "; ".join(notes) or None)
    for part in profile.humans:
        for key, topic, frame, index in (
            (f"humans.{part.name}", part.topic, part.frame, part.index),
            (f"humans.{part.name}.b", part.topic_b, part.frame_b, part.index_b),
        ):
            if topic is None and frame is None:
                continue
            if frame is not None:
                out[key] = RoleMatch(key, None, "frame", "tf2_msgs/msg/TFMessage", frame=frame.lstrip("/"))
                continue
            assert topic is not None
            info = topics.get(topic)
            if info is None:
                out[key] = RoleMatch(key, None, "missing", None, note=f"{topic} is not in the recording")
            elif normalize_msgtype(info.msgtype) not in HUMAN_TYPES:
                out[key] = RoleMatch(key, None, "missing", None, note=f"{topic} has type {info.msgtype}")
            elif normalize_msgtype(info.msgtype) in INDEXED_HUMAN_TYPES and index is None:
                note = f"{topic} is a {info.msgtype}: the profile must give 'index' for this part"
                out[key] = RoleMatch(key, None, "missing", None, note=note)
            else:
                out[key] = RoleMatch(key, topic, "name", info.msgtype)
                claimed.add(topic)
    for spec in pending:
        if not spec.by_type or not spec.types:
            continue
        candidates = sorted(
            name for name, info in topics.items() if name not in claimed and _type_ok(spec, info.msgtype)
        )
        prior = out[spec.role].note
        if len(candidates) == 1:
            name = candidates[0]
            tried = ", ".join(spec.topics) or "no names"
            note = f"not found under {tried}; the only {topics[name].msgtype} topic"
            out[spec.role] = RoleMatch(spec.role, name, "type", topics[name].msgtype, note=note)
            claimed.add(name)
        elif len(candidates) > 1:
            note = f"ambiguous by type: {', '.join(candidates)} (use --map {spec.role}=TOPIC)"
            out[spec.role] = RoleMatch(spec.role, None, "missing", None, note="; ".join(filter(None, [prior, note])))
    return out


# ------------------------------------------------------------------------------- joints


@dataclass(frozen=True)
class JointColumns:
    """Per-message joint values mapped to a fixed list of joint names.

    Attributes:
        joint_names: the target names (columns, in this order).
        values: (N, len(joint_names)) float array; NaN where a message lacks a joint.
        missing: target joints found in no message at all.
        extra: names in the messages that are not among the targets.
    """

    joint_names: tuple[str, ...]
    values: FloatArray
    missing: tuple[str, ...] = field(default=())
    extra: tuple[str, ...] = field(default=())


def map_joint_columns(
    name_lists: Sequence[Sequence[str]],
    value_lists: Sequence[Sequence[float] | NDArray[Any]],
    joint_names: Sequence[str],
) -> JointColumns:
    """Map JointState arrays to ``joint_names`` by name (never by position).

    Args:
        name_lists: per message, the JointState ``name`` list.
        value_lists: per message, the matching values (``position``/``velocity``/``effort``);
            an empty array (the field is optional in JointState) gives NaN for that message.
        joint_names: the target joint names, e.g. the model's joints.

    Returns:
        :class:`JointColumns` with NaN where a message does not carry a joint.

    Raises:
        InputError: a message whose value array length differs from its name list (other
            than empty), or a message naming a joint twice.
    """
    targets = tuple(joint_names)
    col = {n: j for j, n in enumerate(targets)}
    out = np.full((len(name_lists), len(targets)), np.nan)
    seen: set[str] = set()
    extra: dict[str, None] = {}
    cache: dict[tuple[str, ...], tuple[NDArray[np.intp], NDArray[np.intp]]] = {}
    for i, (names, values) in enumerate(zip(name_lists, value_lists, strict=True)):
        key = tuple(names)
        arr = np.asarray(values, dtype=float)
        if arr.size == 0:
            continue
        if arr.shape[0] != len(key):
            msg = f"JointState message {i}: {arr.shape[0]} values for {len(key)} names"
            raise InputError(msg)
        idx = cache.get(key)
        if idx is None:
            if len(set(key)) != len(key):
                msg = f"JointState message {i} names a joint twice: {list(key)}"
                raise InputError(msg)
            src = [k for k, n in enumerate(key) if n in col]
            dst = [col[key[k]] for k in src]
            idx = (np.asarray(src, dtype=np.intp), np.asarray(dst, dtype=np.intp))
            cache[key] = idx
            seen.update(key[k] for k in src)
            for n in key:
                if n not in col:
                    extra[n] = None
        out[i, idx[1]] = arr[idx[0]]
    for key in cache:
        seen.update(n for n in key if n in col)
    missing = tuple(n for n in targets if n not in seen)
    return JointColumns(targets, out, missing, tuple(extra))

"""Profiles: which topic of a recording plays which role.

A profile (TOML, see ``dsec_replay/io/data/ridgeback-6dof.toml``) maps *roles* (joint states,
odometry, base command, wrench, IMU, TF, controller state, robot description, run info) to
topic names in order of preference, lists the accepted message types, and describes the
tracked human body parts (each a pose/point topic or a TF frame, with its ISO/TS 15066 body
region and a radius in m).

This module holds the profile itself: the roles and their message types, :class:`RoleSpec`,
:class:`HumanPart`, :class:`Profile`, parsing and loading (:func:`profile_from_dict`,
:func:`load_profile`, the packaged profiles) and ``--map`` (:func:`apply_map`). How a profile's
roles are found in a recording is :mod:`dsec_replay.io.roles`; JointState columns mapped by name
are :mod:`dsec_replay.io.joint_columns`.
"""

from __future__ import annotations

import tomllib
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, replace
from importlib.resources import files
from pathlib import Path
from typing import Any

from dsec_replay.errors import InputError, UsageError
from dsec_replay.physics.body_model import load_body_model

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
    "ee_goal",
    "robot_description",
    "run_info",
)

#: Message types each role's built-in readers understand (``--map ROLE=TOPIC`` accepts these
#: even when the profile lists fewer; ``ROLE=TOPIC:FIELDS`` accepts any type).
JOINT_TRAJECTORY_STATE = "control_msgs/msg/JointTrajectoryControllerState"
ROLE_TYPES: dict[str, tuple[str, ...]] = {
    "joint_states": ("sensor_msgs/msg/JointState", JOINT_TRAJECTORY_STATE),
    "odometry": ("nav_msgs/msg/Odometry",),
    "base_cmd": ("geometry_msgs/msg/Twist", "geometry_msgs/msg/TwistStamped"),
    "wrench": ("geometry_msgs/msg/WrenchStamped", "geometry_msgs/msg/Wrench"),
    "imu": ("sensor_msgs/msg/Imu",),
    "tf": ("tf2_msgs/msg/TFMessage",),
    "tf_static": ("tf2_msgs/msg/TFMessage",),
    "robot_description": ("std_msgs/msg/String",),
    "run_info": ("std_msgs/msg/String",),
    "ee_goal": ("geometry_msgs/msg/PoseStamped", "geometry_msgs/msg/PointStamped"),
}

#: Roles that take ``ROLE=TOPIC:FIELDS`` (a custom message read through named fields).
FIELD_ROLES = ("joint_states", "wrench")

#: The ``--map`` syntax, quoted in every error about a malformed item.
MAP_SYNTAX = (
    "ROLE=TOPIC, ROLE=TOPIC:FIELDS (joint_states=/t:POSITION[,VELOCITY[,EFFORT]], "
    "wrench=/t:FORCE,TORQUE), joint_states.names=J1,J2,..., wrench.link=LINK, "
    "humans.PART[.b]=TOPIC[#[NS/]ID] or humans.PART[.b]=FRAME"
)

#: Message types a human part's topic may carry.
HUMAN_TYPES = (
    "geometry_msgs/msg/PoseStamped",
    "geometry_msgs/msg/PointStamped",
    "geometry_msgs/msg/PoseWithCovarianceStamped",
    "geometry_msgs/msg/TransformStamped",  # transform.translation, in header.frame_id
    "geometry_msgs/msg/PoseArray",  # with ``index``: poses[index]
    "visualization_msgs/msg/MarkerArray",  # with ``index``: the marker whose id is index
)

#: Human topic types that need an ``index``.
INDEXED_HUMAN_TYPES = ("geometry_msgs/msg/PoseArray", "visualization_msgs/msg/MarkerArray")

#: Column prefixes of other streams: a human part name may not start with them.
_RESERVED_PREFIXES = ("q", "v", "tau", "base", "cmd", "wrench", "imu", "ctrl", "gap")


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
        overridden: set by :func:`apply_map` (``--map``).
        fields: field paths of a custom message (``joint_states``: position, velocity,
            effort arrays, "" = not recorded; ``wrench``: force, torque Vector3 fields or six
            scalars fx..tz); for a ``JointTrajectoryControllerState`` one entry names the point
            (``feedback``, ``actual``, ``desired``, ``reference``...). Empty = the type's own layout.
        names: joint names of a custom joint message's arrays, in array order.
        link: the link (URDF) whose frame the wrench sensor measures in (``wrench`` only).
    """

    role: str
    topics: tuple[str, ...]
    types: tuple[str, ...] = ()
    by_type: bool = True
    overridden: bool = False
    fields: tuple[str, ...] = ()
    names: tuple[str, ...] = ()
    link: str | None = None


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
        ns: MarkerArray namespace of the marker (with ``index`` = its id); None = any namespace.
        ns_b: the same for ``topic_b``.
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
    ns: str | None = None
    ns_b: str | None = None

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
        fields = _str_tuple(spec.get("fields"), f"roles.{role}.fields")
        if fields and role not in FIELD_ROLES:
            msg = f"profile {name}: roles.{role}.fields: only {', '.join(FIELD_ROLES)} read custom fields"
            raise InputError(msg)
        names = _str_tuple(spec.get("names"), f"roles.{role}.names")
        if names and role != "joint_states":
            msg = f"profile {name}: roles.{role}.names: only joint_states takes joint names"
            raise InputError(msg)
        link = _opt_str(spec.get("link"), f"roles.{role}.link")
        if link is not None and role != "wrench":
            msg = f"profile {name}: roles.{role}.link: only wrench takes a sensor link"
            raise InputError(msg)
        try:
            _check_fields(role, fields)
        except ValueError as err:
            msg = f"profile {name}: roles.{role}.fields: {err}"
            raise InputError(msg) from err
        roles[role] = RoleSpec(
            role, topics, types, by_type, fields=fields, names=names, link=link.lstrip("/") if link else None
        )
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
        ns = _opt_str(raw.get("ns"), f"humans.{pname}.ns")
        ns_b = _opt_str(raw.get("ns_b"), f"humans.{pname}.ns_b")
        humans.append(
            HumanPart(pname, str(region), topic, frame, topic_b, frame_b, float(radius), index, index_b, ns, ns_b)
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


def _check_fields(role: str, fields: Sequence[str]) -> None:
    """Raise ValueError when ``fields`` does not fit ``role`` (see :data:`MAP_SYNTAX`)."""
    if not fields:
        return
    if role == "joint_states" and not (1 <= len(fields) <= 3 and any(fields)):
        msg = "joint_states takes POSITION[,VELOCITY[,EFFORT]] (1 to 3 array fields, empty to skip one)"
        raise ValueError(msg)
    if role == "wrench" and (len(fields) not in (2, 6) or not all(fields)):
        msg = "wrench takes FORCE,TORQUE (two Vector3 fields) or FX,FY,FZ,TX,TY,TZ (six numbers)"
        raise ValueError(msg)
    for f in fields:
        if f and not all(p.isidentifier() for p in f.split(".")):
            msg = f"{f!r} is not a field path (name or dotted names)"
            raise ValueError(msg)


def _map_error(item: str, why: str) -> UsageError:
    return UsageError(f"--map {item!r}: {why}; syntax: {MAP_SYNTAX}")


def _human_target(item: str, value: str) -> tuple[str | None, str | None, int | None, str | None]:
    """(topic, frame, index, ns) of a human part's ``--map`` value."""
    if value.startswith("frame:") or not value.startswith("/"):
        frame = value.removeprefix("frame:").strip()
        if not frame:
            raise _map_error(item, "empty frame")
        return None, frame, None, None
    topic, sep, sel = value.partition("#")
    if not sep:
        return topic, None, None, None
    ns_part, slash, id_part = sel.rpartition("/")
    if not id_part.isdigit():
        raise _map_error(item, f"{sel!r} is not [NS/]ID with ID a non-negative integer")
    return topic, None, int(id_part), (ns_part if slash and ns_part else None)


def apply_map(profile: Profile, items: Sequence[str]) -> Profile:
    """Apply ``--map`` items (a pure function: returns a new profile).

    Syntax of one item (also :data:`MAP_SYNTAX`):

    * ``ROLE=TOPIC``: the role is read from TOPIC only (``overridden``; any type the role's
      readers understand, :data:`ROLE_TYPES`, is accepted).
    * ``joint_states=TOPIC:POSITION[,VELOCITY[,EFFORT]]``: a custom message's float arrays
      (e.g. ``/franka_state:q,dq,tau_J``; leave one empty to skip it: ``:q,,tau_J``); joint
      names from ``joint_states.names``, else from a string-array field ``joint_names`` /
      ``names`` / ``name`` of the message. For a ``JointTrajectoryControllerState`` topic
      ``TOPIC:POINT`` picks the point (default ``feedback``, ROS 1 ``actual``).
    * ``wrench=TOPIC:FORCE,TORQUE`` (two Vector3 fields) or ``:FX,FY,FZ,TX,TY,TZ`` (numbers).
    * ``joint_states.names=J1,J2,...``: the joint names of the custom arrays, in order.
    * ``wrench.link=LINK``: the link the wrench sensor measures at (run table header ``wrench``).
    * ``humans.PART=TOPIC`` / ``humans.PART.b=TOPIC`` (the capsule's second point);
      ``TOPIC#ID`` / ``TOPIC#NS/ID`` selects a PoseArray element (index) or a MarkerArray marker
      (id, optionally namespace); a value not starting with ``/`` (or ``frame:NAME``) is a TF frame.

    Raises:
        UsageError: a malformed item, an unknown role or part (one line naming the item and
            the syntax).
    """
    roles = dict(profile.roles)
    humans = {h.name: h for h in profile.humans}
    for item in items:
        key, sep, value = item.partition("=")
        key, value = key.strip(), value.strip()
        if not sep or not key or not value:
            raise _map_error(item, "expected KEY=VALUE")
        if key.startswith("humans."):
            part, _, end = key.removeprefix("humans.").partition(".")
            if part not in humans or end not in ("", "b"):
                raise _map_error(item, f"unknown human part {part!r} (profile has: {', '.join(humans) or 'none'})")
            topic, frame, index, ns = _human_target(item, value)
            h = humans[part]
            if end == "":
                h = replace(h, topic=topic, frame=frame, index=index, ns=ns)
            else:
                h = replace(h, topic_b=topic, frame_b=frame, index_b=index, ns_b=ns)
            humans[part] = h
            continue
        role, dot, attr = key.partition(".")
        if role not in ROLES:
            raise _map_error(item, f"unknown role {role!r} (known: {', '.join(ROLES)}, humans.<part>)")
        base = roles.get(role, RoleSpec(role, ()))
        if dot:
            if (role, attr) == ("joint_states", "names"):
                names = tuple(n.strip() for n in value.split(","))
                if not all(names):
                    raise _map_error(item, "empty joint name")
                roles[role] = replace(base, names=names)
            elif (role, attr) == ("wrench", "link"):
                roles[role] = replace(base, link=value.lstrip("/"))
            else:
                raise _map_error(item, f"unknown key {key!r}")
            continue
        topic, colon, spec = value.partition(":")
        topic = topic.strip()
        if not topic:
            raise _map_error(item, "empty topic")
        fields: tuple[str, ...] = ()
        if colon:
            if role not in FIELD_ROLES:
                raise _map_error(item, f"role {role} takes no FIELDS (only {', '.join(FIELD_ROLES)} do)")
            fields = tuple(f.strip() for f in spec.split(","))
            try:
                _check_fields(role, fields)
            except ValueError as err:
                raise _map_error(item, str(err)) from err
        roles[role] = replace(base, topics=(topic,), overridden=True, fields=fields)
    return replace(profile, roles=roles, humans=tuple(humans[h.name] for h in profile.humans))


def apply_overrides(profile: Profile, overrides: Iterable[str]) -> Profile:
    """Alias of :func:`apply_map` (kept for existing callers)."""
    return apply_map(profile, list(overrides))

"""Roles: how a profile's roles are found in an opened recording.

:func:`resolve_roles` matches a profile (:mod:`dsec_replay.io.profile`) against an opened
recording: a role is matched under its first name (``how="name"``), a later name
(``"fallback"``), by a unique message type among the topics no other role claimed (``"type"``),
or not at all (``"missing"``). Nothing is guessed silently: every match (a :class:`RoleMatch`)
says how it was made. :func:`fitting_topics` and :func:`role_hint` name the topics that could
fill a role that is not filled, and the ``--map`` option that would map them.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

from dsec_replay.io.profile import (
    HUMAN_TYPES,
    INDEXED_HUMAN_TYPES,
    ROLE_TYPES,
    ROLES,
    Profile,
    RoleSpec,
    normalize_msgtype,
)
from dsec_replay.io.recording import Recording

HOWS = ("name", "fallback", "type", "missing", "frame")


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
        fields: the role's custom field paths (:attr:`RoleSpec.fields`).
        names: joint names of a custom joint message (:attr:`RoleSpec.names`).
        ns: MarkerArray namespace of a human part's marker.
    """

    role: str
    topic: str | None
    how: str
    msgtype: str | None = None
    overridden: bool = False
    note: str | None = None
    frame: str | None = None
    fields: tuple[str, ...] = ()
    names: tuple[str, ...] = ()
    ns: str | None = None

    def as_dict(self) -> dict[str, Any]:
        """Plain data (for ``inspect --json`` and run-table headers); ``fields`` / ``names``
        only when set."""
        out: dict[str, Any] = {
            "topic": self.topic,
            "how": self.how,
            "msgtype": self.msgtype,
            "overridden": self.overridden,
            "note": self.note,
            "frame": self.frame,
        }
        if self.fields:
            out["fields"] = list(self.fields)
        if self.names:
            out["names"] = list(self.names)
        return out


# ------------------------------------------------------------------------------- matching


def _type_ok(spec: RoleSpec, msgtype: str) -> bool:
    mt = normalize_msgtype(msgtype)
    if spec.fields and spec.overridden:
        return True  # a custom message read through named fields
    if spec.overridden and mt in ROLE_TYPES.get(spec.role, ()):
        return True
    return not spec.types or mt in spec.types


def fitting_topics(role: str, recording: Recording, profile: Profile | None = None) -> list[str]:
    """Topics of ``recording`` whose type can fill ``role`` (the profile's types and the
    built-in readers' :data:`ROLE_TYPES`; human parts: :data:`HUMAN_TYPES`), sorted."""
    if role.startswith("humans."):
        types: tuple[str, ...] = HUMAN_TYPES
    else:
        spec = profile.roles.get(role) if profile is not None else None
        types = tuple(dict.fromkeys([*(spec.types if spec else ()), *ROLE_TYPES.get(role, ())]))
    if not types:
        return []
    return sorted(t for t, info in recording.topics.items() if normalize_msgtype(info.msgtype) in types)


def role_hint(role: str, recording: Recording, profile: Profile | None = None) -> str:
    """What to do when ``role`` cannot be filled: the topics of a fitting type that exist in
    the recording and the ``--map`` option that would map them (one line, no trailing dot)."""
    cands = fitting_topics(role, recording, profile)
    if not cands:
        extra = " (a custom message: --map joint_states=TOPIC:POSITION,VELOCITY,EFFORT)" if role == "joint_states" else ""
        return f"the recording has no topic of a type that fits {role}{extra}"
    shown = ", ".join(f"{t} ({normalize_msgtype(recording.topics[t].msgtype)})" for t in cands[:6])
    more = f" and {len(cands) - 6} more" if len(cands) > 6 else ""
    return f"topics of a fitting type: {shown}{more}; map one with --map {role}={cands[0]}"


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
            out[role] = RoleMatch(
                role, name, how, info.msgtype, spec.overridden, note, fields=spec.fields, names=spec.names
            )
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
        for key, topic, frame, index, ns in (
            (f"humans.{part.name}", part.topic, part.frame, part.index, part.ns),
            (f"humans.{part.name}.b", part.topic_b, part.frame_b, part.index_b, part.ns_b),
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
                out[key] = RoleMatch(key, topic, "name", info.msgtype, ns=ns)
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
    for key, m in list(out.items()):
        if m.how != "missing" or "ambiguous by type" in (m.note or ""):
            continue
        if key not in ROLE_TYPES and not key.startswith("humans."):
            continue
        if key in ("robot_description", "run_info"):
            continue
        cands = fitting_topics(key, recording, profile)
        if cands:
            hint = role_hint(key, recording, profile)
            out[key] = replace(m, note="; ".join(filter(None, [m.note, hint])))
    return out

"""Joint-state collectors of :func:`dsec_replay.io.streams.extract_streams` (base in
:mod:`dsec_replay.io.collectors`): ``sensor_msgs/JointState``, a joint trajectory controller's
state (one trajectory point) and a custom message's position / velocity / effort arrays, mapped
to ``q_/v_/tau_<joint>`` columns by joint name.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Sequence
from operator import attrgetter
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dsec_replay.errors import InputError
from dsec_replay.io.colblocks import Rows, map_joint_blocks, runs
from dsec_replay.io.collectors import (
    FloatArray,
    IntArray,
    Stream,
    _Collector,
    _floats,
    _is_string_seq,
)
from dsec_replay.io.fastdecode import Group


class _JointStates(_Collector):
    bulk = True

    def __init__(self, name: str, topic: str, msgtype: str, joint_names: Sequence[str] | None) -> None:
        super().__init__(name, topic, msgtype)
        self.joint_names = list(joint_names) if joint_names is not None else None
        self.names: list[tuple[str, ...]] = []
        self.pos = Rows()
        self.vel = Rows()
        self.eff = Rows()
        self.missing: tuple[str, ...] = ()
        self.extra: tuple[str, ...] = ()

    def take(self, msg: Any) -> None:
        self.names.append(tuple(msg.name))
        self.pos.append(msg.position)
        self.vel.append(msg.velocity)
        self.eff.append(msg.effort)

    def add_group(self, log_ns: IntArray, g: Group, first: Callable[[], Any]) -> bool:
        if type(self) is not _JointStates or "name" not in g.texts:
            return False
        vals = [g.num.get(p) for p in ("position", "velocity", "effort")]
        if any(v is None or v.ndim != 2 for v in vals):
            return False
        self._add_header(log_ns, g)
        self.names.extend(g.texts["name"])
        for rows, v in zip((self.pos, self.vel, self.eff), vals, strict=True):
            rows.extend_block(v)  # type: ignore[arg-type]
        return True

    def columns(self) -> dict[str, FloatArray]:
        if self.joint_names is None:
            order: dict[str, None] = {}
            for key, _n in runs(self.names):
                order.update(dict.fromkeys(key))
            targets = list(order)
        else:
            targets = self.joint_names
        out: dict[str, FloatArray] = {}
        for prefix, values in (("q", self.pos), ("v", self.vel), ("tau", self.eff)):
            mapped = map_joint_blocks(self.names, values, targets)
            for j, n in enumerate(targets):
                out[f"{prefix}_{n}"] = mapped.values[:, j]
            if prefix == "q":
                self.missing, self.extra = mapped.missing, mapped.extra
        return out

    def not_finite(self) -> NDArray[np.bool_]:
        """Also messages without positions or without a joint the usual messages have (a damaged
        name): their rows are NaN (issue 12 corpus)."""
        bad = self.pos.not_finite() | self.vel.not_finite() | self.eff.not_finite()
        bad |= self.pos.sizes() == 0
        if self.names:
            counted: Counter[tuple[str, ...]] = Counter()
            spans = runs(self.names)
            for key, n in spans:
                counted[key] += n  # = Counter(self.names), same first-seen order for ties
            usual = set(counted.most_common(1)[0][0])
            odd = {k: not usual <= set(k) for k in counted}
            bad |= np.repeat([odd[k] for k, _n in spans], [n for _k, n in spans]).astype(bool)
        return bad

    def finish(self, time_base: str) -> Stream:
        stream = super().finish(time_base)
        if self.missing:
            stream.notes.append(f"{self.topic}: model joints never published: {', '.join(self.missing)}")
        if self.extra:
            stream.notes.append(f"{self.topic}: joints not in the model (ignored): {', '.join(self.extra)}")
        for what, values in (("position", self.pos), ("velocity", self.vel), ("effort", self.eff)):
            empty = int((values.sizes() == 0).sum())
            if empty:
                stream.notes.append(f"{self.topic}: {empty} of {len(values)} messages have no {what} (NaN)")
        return stream


class _TrajectoryState(_JointStates):
    """``control_msgs/JointTrajectoryControllerState``: one trajectory point (``feedback``, ROS 2;
    ``actual``, ROS 1; or the point named in ``fields``) with ``joint_names``."""

    bulk = False

    def __init__(
        self, name: str, topic: str, msgtype: str, joint_names: Sequence[str] | None, point: str | None
    ) -> None:
        super().__init__(name, topic, msgtype, joint_names)
        self.point = point

    def take(self, msg: Any) -> None:
        if self.point is None:
            fb = getattr(msg, "feedback", None)
            self.point = "feedback" if fb is not None and len(fb.positions) else "actual"
        pt = getattr(msg, self.point, None)
        if pt is None:
            err = f"role joint_states: topic {self.topic} ({self.msgtype}) has no point {self.point!r}"
            raise InputError(err)
        self.names.append(tuple(msg.joint_names))
        self.pos.append(pt.positions)
        self.vel.append(pt.velocities)
        self.eff.append(pt.effort)


_NAME_FIELDS = ("joint_names", "names", "name")


class _FieldJoints(_JointStates):
    """A custom message's float arrays (position, velocity, effort fields) as joint states.

    Joint names: the role's ``names`` (profile / ``--map joint_states.names=``), else a
    string-array field ``joint_names`` / ``names`` / ``name`` of the message.
    """

    bulk = False

    def __init__(
        self,
        name: str,
        topic: str,
        msgtype: str,
        joint_names: Sequence[str] | None,
        fields: Sequence[str],
        names: Sequence[str],
    ) -> None:
        super().__init__(name, topic, msgtype, joint_names)
        padded = [*fields, "", "", ""][:3]
        self.getters: list[Callable[[Any], Any] | None] = [attrgetter(f) if f else None for f in padded]
        self.fields = tuple(fields)
        self.given = tuple(names)
        self.name_field: str | None = None

    def take(self, msg: Any) -> None:
        if not self.given and self.name_field is None:
            self.name_field = next(
                (f for f in _NAME_FIELDS if _is_string_seq(getattr(msg, f, None))), ""
            )
            if not self.name_field:
                err = (
                    f"role joint_states: {self.topic}:{','.join(self.fields)} needs joint names: give them with "
                    "--map joint_states.names=J1,J2,... or names = [...] under [roles.joint_states]"
                )
                raise InputError(err)
        names = self.given or tuple(getattr(msg, self.name_field or "name"))
        vals: list[Any] = []
        for g in self.getters:
            if g is None:
                vals.append(np.zeros(0))
                continue
            try:
                arr = _floats(g(msg))
            except AttributeError as e:
                err = f"role joint_states: topic {self.topic} ({self.msgtype}) has no field {e.name or e}"
                raise InputError(err) from e
            if arr.size and arr.size != len(names):
                err = (
                    f"role joint_states: {self.topic}: a field holds {arr.size} values for "
                    f"{len(names)} joint names ({', '.join(names)})"
                )
                raise InputError(err)
            vals.append(arr)
        self.names.append(tuple(names))
        self.pos.append(vals[0])
        self.vel.append(vals[1])
        self.eff.append(vals[2])

"""Joint columns: JointState arrays mapped to a model's joints.

:func:`map_joint_columns` maps JointState name lists to a model's joints by *name*, never by
position; :func:`joint_index` is its per-name-list step (shared with
:func:`dsec_replay.io.colblocks.map_joint_blocks`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dsec_replay.errors import InputError

FloatArray = NDArray[np.float64]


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


def joint_index(
    i: int,
    key: tuple[str, ...],
    col: dict[str, int],
    cache: dict[tuple[str, ...], tuple[NDArray[np.intp], NDArray[np.intp]]],
    seen: set[str],
    extra: dict[str, None],
) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """(positions in the message, target columns) of JointState message ``i``'s name list ``key``,
    computed once per distinct list (``cache``); names found go to ``seen``, the others to ``extra``.

    Raises:
        InputError: the message names a joint twice.
    """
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
    return idx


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
        idx = joint_index(i, key, col, cache, seen, extra)
        out[i, idx[1]] = arr[idx[0]]
    for key in cache:
        seen.update(n for n in key if n in col)
    missing = tuple(n for n in targets if n not in seen)
    return JointColumns(targets, out, missing, tuple(extra))

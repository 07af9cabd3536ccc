"""Per-message values stored as blocks, for the collectors of :mod:`dsec_replay.io.streams`.

A collector used to keep one Python tuple / numpy array per message. Messages decoded in bulk
(:mod:`dsec_replay.io.bulk`) arrive as (messages x values) arrays; :class:`Rows` keeps those as
they are and per-message values (rosbags-decoded messages) as 1-row pieces, in message order.
:func:`map_joint_blocks` is :func:`dsec_replay.io.joint_columns.map_joint_columns` over blocks: one
vectorized assignment per block of messages that share their joint names.
"""

from __future__ import annotations

from collections.abc import Sequence
from itertools import groupby
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dsec_replay.errors import InputError
from dsec_replay.io.joint_columns import JointColumns, joint_index

FloatArray = NDArray[np.float64]


class Rows:
    """Per-message 1-D value arrays, in message order: 2-D blocks (n, k) and single rows."""

    def __init__(self) -> None:
        self.blocks: list[FloatArray | list[Any]] = []
        self.n = 0

    def append(self, values: Any) -> None:
        """One message's values (any numeric sequence)."""
        last = self.blocks[-1] if self.blocks else None
        if isinstance(last, list):
            last.append(values)
        else:
            self.blocks.append([values])
        self.n += 1

    def extend_block(self, block: NDArray[Any]) -> None:
        """n messages' values as one (n, k) array."""
        # a compact copy: a bulk group's columns are views into the raw payload bytes
        self.blocks.append(np.ascontiguousarray(block, dtype=np.float64).reshape(block.shape[0], -1))
        self.n += int(block.shape[0])

    def __len__(self) -> int:
        return self.n

    def sizes(self) -> NDArray[np.int64]:
        """(n,) number of values of each message."""
        out = [np.full(b.shape[0], b.shape[1], dtype=np.int64) if isinstance(b, np.ndarray)
               else np.fromiter((len(v) for v in b), dtype=np.int64, count=len(b)) for b in self.blocks]  # fmt: skip
        return np.concatenate(out) if out else np.zeros(0, dtype=np.int64)

    def not_finite(self) -> NDArray[np.bool_]:
        """(n,) True where a message's values hold a NaN/inf."""
        out = []
        for b in self.blocks:
            if isinstance(b, np.ndarray):
                out.append(~np.isfinite(b).all(axis=1) if b.shape[1] else np.zeros(b.shape[0], dtype=bool))
            else:
                row = np.zeros(len(b), dtype=bool)
                for i, r in enumerate(b):
                    a = np.asarray(r, dtype=np.float64)
                    row[i] = a.size > 0 and not np.isfinite(a).all()
                out.append(row)
        return np.concatenate(out) if out else np.zeros(0, dtype=bool)

    def matrix(self, width: int | None = None) -> FloatArray:
        """(n, width) values, NaN-padded (width: the widest message when None)."""
        sizes = self.sizes()
        w = int(sizes.max()) if width is None and sizes.size else (width or 0)
        if self.blocks and all(isinstance(b, np.ndarray) and b.shape[1] == w for b in self.blocks):
            return np.concatenate(self.blocks)  # type: ignore[arg-type]  # no padding needed
        out = np.full((self.n, w), np.nan)
        i = 0
        for b in self.blocks:
            if isinstance(b, np.ndarray):
                out[i : i + b.shape[0], : b.shape[1]] = b
                i += b.shape[0]
            else:
                for r in b:
                    a = np.asarray(r, dtype=np.float64).reshape(-1)
                    out[i, : a.size] = a
                    i += 1
        return out


def runs(items: Sequence[Any]) -> list[tuple[Any, int]]:
    """``(item, count)`` of each run of equal consecutive items (a C-speed pass: the items of a
    bulk block are one repeated object)."""
    return [(k, len(list(g))) for k, g in groupby(items)]


def map_joint_blocks(names: Sequence[tuple[str, ...]], rows: Rows, joint_names: Sequence[str]) -> JointColumns:
    """:func:`dsec_replay.io.joint_columns.map_joint_columns` of ``rows`` (same results and errors);
    a 2-D block is mapped in one assignment when its messages share one name list."""
    targets = tuple(joint_names)
    col = {n: j for j, n in enumerate(targets)}
    out = np.full((len(names), len(targets)), np.nan)
    seen: set[str] = set()
    extra: dict[str, None] = {}
    cache: dict[tuple[str, ...], tuple[NDArray[np.intp], NDArray[np.intp]]] = {}

    def index(i: int, key: tuple[str, ...]) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
        return joint_index(i, key, col, cache, seen, extra)

    i = 0
    for b in rows.blocks:
        if isinstance(b, np.ndarray) and b.shape[0] and names[i : i + b.shape[0]].count(names[i]) == b.shape[0]:
            key = tuple(names[i])
            if b.shape[1]:
                if b.shape[1] != len(key):
                    msg = f"JointState message {i}: {b.shape[1]} values for {len(key)} names"
                    raise InputError(msg)
                src, dst = index(i, key)
                out[i : i + b.shape[0], dst] = b[:, src]
            i += b.shape[0]
            continue
        for values in b:
            key = tuple(names[i])
            arr = np.asarray(values, dtype=float)
            if arr.size:
                if arr.shape[0] != len(key):
                    msg = f"JointState message {i}: {arr.shape[0]} values for {len(key)} names"
                    raise InputError(msg)
                src, dst = index(i, key)
                out[i, dst] = arr[src]
            i += 1
    for key in cache:
        seen.update(n for n in key if n in col)
    missing = tuple(n for n in targets if n not in seen)
    return JointColumns(targets, out, missing, tuple(extra))

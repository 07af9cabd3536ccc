"""Rerun calls recorded in one process and made in another (the timeline's warm worker).

The timeline (:mod:`dsec_replay.render.timeline`) reaches Rerun only through the module object it
is given (``rr``) and the values Rerun's calls return (archetypes, columns, the recording
stream). A :class:`Tape` stands in for that module: every attribute chain and call on it, or on
what it returned, is appended to :attr:`Tape.ops` as ``(result id, target id, attribute path,
args, kwargs)`` and returns a :class:`Ref` to its future result; the arguments are the timeline's
own values (numpy arrays, strings, lists) and earlier refs. :func:`play` makes the calls, in
order, on the real ``rerun`` module in the process that has imported it, and so writes the same
file. Nothing of Rerun's is imported here; the tape is plain data (pickled to the worker with its
arrays out of band, :func:`dsec_replay.overlap.send_value`).

Own code, not a library feature: Rerun has no deferred-call API; the worker it serves saves
rerun's 0.4-0.8 s import at the end of ``analyze`` (docs/analyze.md, docs/performance.md).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

#: The target id of the ``rerun`` module itself.
ROOT = -1

Op = tuple[int, int, tuple[str, ...], tuple[Any, ...], dict[str, Any]]


class Ref:
    """A value :func:`play` will have: attribute access extends the path, a call is recorded."""

    __slots__ = ("_path", "_tape", "_target")

    def __init__(self, tape: Tape, target: int, path: tuple[str, ...] = ()) -> None:
        self._tape, self._target, self._path = tape, target, path

    def __getattr__(self, name: str) -> Ref:
        if name.startswith("__"):  # no dunder protocol is recorded (copy, pickle, iteration probes)
            raise AttributeError(name)
        return Ref(self._tape, self._target, (*self._path, name))

    def __call__(self, *args: Any, **kwargs: Any) -> Ref:
        return self._tape.record(self._target, self._path, args, kwargs)

    def __bool__(self) -> bool:
        msg = "a recorded rerun value has no truth value until it is played"
        raise TypeError(msg)


class Tape:
    """The recorded calls; :attr:`rerun` stands in for the ``rerun`` module."""

    def __init__(self) -> None:
        self.ops: list[Op] = []
        self.rerun = Ref(self, ROOT)

    def record(self, target: int, path: tuple[str, ...], args: tuple[Any, ...], kwargs: dict[str, Any]) -> Ref:
        result = len(self.ops)
        self.ops.append((result, target, path, _plain(args), _plain(kwargs)))
        return Ref(self, result)


def _plain(value: Any) -> Any:
    """``value`` with every :class:`Ref` replaced by its marker (a picklable placeholder)."""
    kind = type(value)
    if kind is Ref:  # (with a path: an attribute passed on uncalled, e.g. a constant)
        return _Marker(value._target, value._path)
    if kind is tuple or kind is list:
        if not any(type(v) in _NESTED for v in value):  # e.g. a column's labels: nothing to replace
            return value
        items = [_plain(v) for v in value]
        return items if kind is list else tuple(items)
    if kind is dict:
        return {k: _plain(v) for k, v in value.items()}
    return value


class _Marker:
    """A recorded value in the arguments of a later call: the result of op ``target`` (or the
    module), then ``path``'s attributes."""

    __slots__ = ("path", "target")

    def __init__(self, target: int, path: tuple[str, ...]) -> None:
        self.target, self.path = target, path

    def __reduce__(self) -> tuple[Any, ...]:
        return (_Marker, (self.target, self.path))


_NESTED = {Ref, tuple, list, dict}


def play(ops: list[Op], rr: Any) -> None:
    """Make the recorded calls on the module ``rr`` (the real ``rerun``), in order."""
    values: dict[int, Any] = {ROOT: rr}

    def real(value: Any) -> Any:
        if isinstance(value, _Marker):
            obj = values[value.target]
            for name in value.path:
                obj = getattr(obj, name)
            return obj
        if isinstance(value, tuple):
            return tuple(real(v) for v in value)
        if isinstance(value, list):
            return [real(v) for v in value]
        if isinstance(value, Mapping):
            return {k: real(v) for k, v in value.items()}
        return value

    for result, target, path, args, kwargs in ops:
        fn = values[target]
        for name in path:
            fn = getattr(fn, name)
        values[result] = fn(*real(args), **real(kwargs))

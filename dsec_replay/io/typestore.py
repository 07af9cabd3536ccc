"""Message definitions -> decoders.

A recording carries its own message definitions: ROS 1 connection records (``msgdef``), ROS 2
MCAP schemas (``ros2msg`` / ``ros2idl``), ROS 2 sqlite3 ``message_definitions``, ROS 1 MCAP
schemas (``ros1msg``). :class:`TypeResolver` turns one channel's (type name, encoding,
definition) into a decode function built on rosbags' typesys, with these fallbacks when the file
has no definition for a type: the ``--msg-path`` directories (``.msg`` / ``.idl`` files), then the
standard rosbags store (ROS 1 Noetic, ROS 2 Humble).

A definition that cannot be parsed or resolved raises :class:`UndecodableError` (a one-line
reason): the caller marks that topic undecodable and goes on with the others.
"""

from __future__ import annotations

import copy
import functools
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rosbags.typesys import Stores, get_types_from_idl, get_types_from_msg, get_typestore
from rosbags.typesys.base import Nodetype
from rosbags.typesys.msg import normalize_msgtype
from rosbags.typesys.store import Typestore

#: Decode function: raw serialized bytes -> message object with attribute access.
Decoder = Callable[[bytes | memoryview], Any]

#: Separator between concatenated definitions (ROS 1 msgdef, ros2msg / ros2idl schemas).
_SEP = "=" * 80 + "\n"

#: Message encodings this reader decodes.
ROS_ENCODINGS = ("ros1", "cdr")


class UndecodableError(Exception):
    """A channel's message type cannot be decoded (one-line reason)."""


@dataclass(frozen=True)
class Definition:
    """One channel's type: name, serialization and embedded definition.

    Attributes:
        msgtype: type name as stored (normalized to ``pkg/msg/Name`` by :func:`norm_type`).
        encoding: message encoding: ``ros1`` or ``cdr`` (anything else is not decodable).
        fmt: definition format: ``ros1msg``, ``ros2msg``, ``ros2idl`` or ``""`` (none embedded).
        text: the definition text (``""`` when none is embedded).
    """

    msgtype: str
    encoding: str
    fmt: str = ""
    text: str = ""


def norm_type(msgtype: str) -> str:
    """``pkg/Name`` -> ``pkg/msg/Name``; ``pkg/msg/Name``, ``pkg/srv/Name_Event`` unchanged."""
    parts = msgtype.split("/")
    if len(parts) == 2 and all(parts):
        return str(normalize_msgtype(msgtype))
    return msgtype


def parse_definition(msgtype: str, fmt: str, text: str) -> dict[str, Any]:
    """Typesdict (rosbags) of a definition text and the definitions it embeds.

    rosbags' parser takes a few ms per definition (a ROS 2 MCAP holds a dozen): a recording
    opened again (``report`` over runs of one robot, the benchmarks) reuses the parse of an
    identical text; each call returns its own copy.

    Raises:
        UndecodableError: unknown format or a text rosbags cannot parse.
    """
    return copy.deepcopy(_parse_definition(msgtype, fmt, text))


@functools.lru_cache(maxsize=512)
def _parse_definition(msgtype: str, fmt: str, text: str) -> dict[str, Any]:
    try:
        if fmt in ("ros1msg", "ros2msg", "msg"):
            return dict(get_types_from_msg(text, msgtype))
        if fmt in ("ros2idl", "omgidl", "idl"):
            types: dict[str, Any] = {}
            if text.startswith(f"{_SEP}IDL: "):
                for part in text.split(_SEP)[1:]:
                    _hdr, _, idl = part.partition("\n")
                    types.update(get_types_from_idl(idl))
            else:
                types.update(get_types_from_idl(text))
            return types
    except Exception as err:
        first = str(err).splitlines()[0] if str(err) else type(err).__name__
        raise UndecodableError(f"definition of {msgtype} cannot be parsed: {first[:120]}") from err
    raise UndecodableError(f"definition format {fmt!r} of {msgtype} is not supported")


def load_msg_paths(paths: Iterable[Path]) -> dict[str, Any]:
    """Typesdict of every ``.msg`` / ``.idl`` file under the given directories.

    A ``.msg`` file's type name comes from its path: ``<pkg>/msg/<Name>.msg`` (or
    ``<pkg>/<Name>.msg``) -> ``pkg/msg/Name``. Files that do not parse are skipped.
    """
    types: dict[str, Any] = {}
    for root in paths:
        root = Path(root)
        files = [root] if root.is_file() else sorted(root.rglob("*"))
        for f in files:
            if f.suffix not in (".msg", ".idl") or not f.is_file():
                continue
            try:
                text = f.read_text(encoding="utf-8")
                if f.suffix == ".idl":
                    types.update(get_types_from_idl(text))
                else:
                    parent = f.parent.name
                    pkg = f.parent.parent.name if parent == "msg" else parent
                    types.update(get_types_from_msg(text, f"{pkg}/msg/{f.stem}"))
            except Exception:
                continue
    return types


def missing_types(store: Typestore, msgtype: str) -> list[str]:
    """Types referenced (transitively) by ``msgtype`` that ``store`` does not know."""
    missing: list[str] = []
    seen: set[str] = set()
    todo = [msgtype]
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        seen.add(name)
        if name not in store.fielddefs:
            missing.append(name)
            continue
        for _fname, (ntype, desc) in store.fielddefs[name][1]:
            if ntype == Nodetype.NAME:
                todo.append(desc)  # type: ignore[arg-type,misc]  # rosbags field-descriptor union
            elif ntype in (Nodetype.ARRAY, Nodetype.SEQUENCE):
                (etype, edesc), _len = desc  # type: ignore[str-unpack]  # rosbags field-descriptor union
                if etype == Nodetype.NAME:
                    todo.append(edesc)  # type: ignore[arg-type,misc]  # rosbags field-descriptor union
    return missing


def _check_standard_fields(types: dict[str, Any], standard: Typestore) -> None:
    """Refuse an embedded definition of a standard type that lacks one of its standard fields or
    gives it another type (a damaged or foreign definition: the readers downstream use the
    standard fields by name). Added fields are accepted (a newer version of the type).

    Raises:
        UndecodableError: naming the type and the first differing field.
    """
    for name, tree in types.items():
        known = standard.fielddefs.get(name)
        if known is None:
            continue
        have = dict(tree[1])
        for fname, fdesc in known[1]:
            if fname not in have:
                raise UndecodableError(f"embedded definition of {name} lacks the standard field {fname!r}")
            if have[fname] != fdesc:
                raise UndecodableError(f"embedded definition of {name} gives field {fname!r} another type")


def _register_each(store: Typestore, types: dict[str, Any]) -> None:
    """Register types one by one, skipping those that conflict with the store."""
    try:
        store.register(types)
        return
    except Exception:
        pass
    for name, tree in types.items():
        try:
            store.register({name: tree})
        except Exception:
            continue


class TypeResolver:
    """Builds decoders for the channels of one recording (see the module docstring)."""

    def __init__(self, msg_paths: list[Path] | None = None) -> None:
        self._extra = load_msg_paths(msg_paths or [])
        self._embedded: dict[str, Typestore] = {}  # encoding -> store of embedded definitions
        self._fallback: dict[str, Typestore] = {}  # encoding -> extra + standard store
        self._cache: dict[Definition, Decoder] = {}
        #: One-line notes made while decoding (e.g. a fallback decoder was used); the
        #: recording moves them to ``Health.warnings``.
        self.notes: list[str] = []

    def _fallback_store(self, encoding: str) -> Typestore:
        store = self._fallback.get(encoding)
        if store is None:
            store = get_typestore(Stores.ROS1_NOETIC if encoding == "ros1" else Stores.ROS2_HUMBLE)
            if encoding == "ros1" and "tf2_msgs/msg/TFMessage" not in store.fielddefs:
                _register_each(
                    store,
                    dict(
                        get_types_from_msg(
                            "geometry_msgs/TransformStamped[] transforms\n", "tf2_msgs/msg/TFMessage"
                        )
                    ),
                )
            if self._extra:
                # --msg-path definitions win over the standard store's.
                fresh = get_typestore(Stores.EMPTY)
                _register_each(fresh, self._extra)
                _register_each(fresh, dict(store.fielddefs))
                store = fresh
            self._fallback[encoding] = store
        return store

    def _store_for(self, d: Definition, msgtype: str) -> Typestore:
        if not d.text.strip():
            fallback = self._fallback_store(d.encoding)
            if not d.fmt or msgtype in fallback.fielddefs:
                return fallback
            # A schema that is present but empty: a message without fields (std_msgs/Empty).
        types = parse_definition(msgtype, d.fmt, d.text)
        fallback = self._fallback_store(d.encoding)
        _check_standard_fields(types, fallback)
        if msgtype in types and all(fallback.fielddefs.get(k) == v for k, v in types.items()):
            # Every type of the definition is the standard store's, field for field and constant
            # for constant: that store decodes it identically, without generating and
            # registering classes again (about 3 ms a definition, measured on a ROS 2 MCAP).
            return fallback
        store = self._embedded.get(d.encoding)
        if store is None:
            store = get_typestore(Stores.EMPTY)
            self._embedded[d.encoding] = store
        try:
            store.register(types)
        except Exception:
            store = get_typestore(Stores.EMPTY)
            store.register(types)
        missing = missing_types(store, msgtype)
        if missing:
            # Complete from --msg-path / the standard store (definition texts that omit deps).
            _register_each(store, {k: v for k, v in self._fallback_store(d.encoding).fielddefs.items()
                                   if k in missing or k not in store.fielddefs})
        return store

    def decoder(self, d: Definition) -> Decoder:
        """Decode function for one channel.

        Raises:
            UndecodableError: non-ROS encoding, unparsable definition or missing types.
        """
        if d in self._cache:
            return self._cache[d]
        if d.encoding not in ROS_ENCODINGS:
            raise UndecodableError(f"message encoding {d.encoding!r} is not a ROS encoding")
        msgtype = norm_type(d.msgtype)
        store = self._store_for(d, msgtype)
        missing = missing_types(store, msgtype)
        if missing:
            raise UndecodableError(
                f"no definition for {', '.join(sorted(missing)[:3])} (add it with --msg-path DIR)"
            )
        if d.encoding == "ros1":
            def dec_ros1(data: bytes | memoryview) -> Any:
                return store.deserialize_ros1(data, msgtype)

            fn: Decoder = dec_ros1
        else:
            fn = _cdr_decoder(store, msgtype, d, self.notes)
        # For the bulk decoder (dsec_replay.io.fastdecode): where the definition lives.
        fn.store = store  # type: ignore[attr-defined]
        fn.msgtype = msgtype  # type: ignore[attr-defined]
        fn.cdr = d.encoding == "cdr"  # type: ignore[attr-defined]
        if not d.text.strip() and store is not self._fallback.get(d.encoding):
            # Built from an empty schema: a message without fields, or a definition the writer
            # left out. The recording checks one message's size before trusting it.
            fn.empty_guess = True  # type: ignore[attr-defined]
        self._cache[d] = fn
        return fn


def _cdr_decoder(store: Typestore, msgtype: str, d: Definition, notes: list[str]) -> Decoder:
    """rosbags CDR decoder; messages rosbags rejects (e.g. trailing bytes after the payload,
    "CDR message size mismatch") are decoded with mcap_ros2's decoder instead."""
    state: dict[str, Any] = {}

    def fallback(data: bytes | memoryview) -> Any:
        dec = state.get("mcap_ros2")
        if dec is None:
            from mcap.records import Schema
            from mcap_ros2.decoder import DecoderFactory

            fmt, text = d.fmt, d.text
            if not text.strip() and d.fmt:
                raise UndecodableError(f"empty definition of {msgtype} does not match the data")
            if not text.strip():
                fmt, text = "ros2msg", store.generate_msgdef(msgtype, ros_version=2)[0]
            schema = Schema(id=1, name=msgtype, encoding=fmt or "ros2msg", data=text.encode())
            dec = DecoderFactory().decoder_for("cdr", schema)
            if dec is None:
                raise UndecodableError(f"mcap_ros2 cannot decode {msgtype}")
            state["mcap_ros2"] = dec
        return dec(bytes(data))

    def dec_cdr(data: bytes | memoryview) -> Any:
        try:
            return store.deserialize_cdr(data, msgtype)
        except Exception as err:
            if "size mismatch" not in str(err):
                raise
            out = fallback(data)
            if not state.get("noted"):
                state["noted"] = True
                notes.append(
                    f"type {msgtype}: rosbags rejected a message ({err}); such messages are decoded "
                    "with mcap_ros2 instead"
                )
            return out

    dec_cdr.state = state  # type: ignore[attr-defined]
    return dec_cdr


# --------------------------------------------------------------------------- file backends


@dataclass
class SourceChannel:
    """One channel / connection of one file.

    Attributes:
        cid: channel id inside the file.
        topic: topic name.
        definition: type, encoding and embedded definition.
        count: messages of this channel in the file (index / summary / scan).
    """

    cid: int
    topic: str
    definition: Definition
    count: int


class Source:
    """One file of a recording, as the format backends (ros1, ros2, mcap_reader) expose it.

    Subclasses set ``channels``, ``start_ns``, ``end_ns``, ``health`` and ``metadata`` and
    implement :meth:`raw`. :class:`dsec_replay.io.readers.FileRecording` merges sources and
    decodes.
    """

    path: Path
    kind: str
    channels: dict[int, SourceChannel]
    start_ns: int | None
    end_ns: int | None
    health: Any  # dsec_replay.io.recording.Health
    metadata: dict[str, dict[str, str]]

    def raw(
        self, cids: set[int] | None, start_ns: int | None, stop_ns: int | None
    ) -> Iterable[tuple[int, int, bytes | memoryview]]:
        """``(log_time_ns, cid, data)`` in log-time order, ``start_ns <= t < stop_ns``."""
        raise NotImplementedError

    def close(self) -> None:
        """Release the file."""

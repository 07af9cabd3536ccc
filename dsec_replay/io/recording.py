"""The reader front's data model: what every format reader hands to the rest of the pipeline.

Readers (``dsec_replay.io.readers``) open a recording by content, list its topics and yield
decoded messages; they compute no physics. Stream extraction, time bases and alignment
(``dsec_replay.io.streams`` / ``timebase`` / ``align``) consume :class:`Message` objects and
never see a file format.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

#: Format names reported by ``inspect`` (stable, documented in docs/ingestion.md).
FORMATS = (
    "ros1-bag",          # ROS 1 .bag (also .bag.active)
    "ros2-bag",          # ROS 2 bag folder (metadata.yaml + .db3 or .mcap files)
    "ros2-db3",          # bare rosbag2 sqlite3 file
    "mcap-ros2",         # bare MCAP, ros2 profile (ros2msg / ros2idl schemas, cdr)
    "mcap-ros1",         # bare MCAP, ros1 profile (ros1msg schemas, ros1 encoding)
    "mcap-other",        # bare MCAP with another profile / encoding (json, protobuf...)
    "multi",             # several recordings read as one run (readers.open_recordings)
)


@dataclass(frozen=True)
class TopicInfo:
    """One topic of a recording (a topic over several connections is one TopicInfo).

    Attributes:
        topic: topic name.
        msgtype: ROS message type in ``pkg/msg/Name`` form.
        count: number of messages (summed over connections; for recovered files, recovered).
        connections: number of connections/channels the topic was recorded over.
        decodable: whether the reader can decode it (definition found).
        error: why it cannot be decoded, when ``decodable`` is False.
    """

    topic: str
    msgtype: str
    count: int
    connections: int = 1
    decodable: bool = True
    error: str | None = None


@dataclass
class Health:
    """What is known about the state of the file(s).

    Attributes:
        indexed: the file's index/summary was present and used.
        truncated: the file ends before its last record is complete (or has no footer).
        recovered: messages were read by a linear scan instead of the index.
        recovered_messages: how many complete messages the linear scan recovered.
        damage_offset: byte offset where the damage starts, when known.
        skipped_chunks: corrupt chunks skipped in the middle of the file.
        undecodable: topic -> reason for topics that cannot be decoded.
        metadata_mismatch: disagreements between a ROS 2 metadata.yaml and its files.
        warnings: other one-line warnings.
        lost: data known to be lost, one dict per skipped chunk: ``start_ns``/``end_ns`` (log
            time span of its messages from the index, None when unknown) and ``what``.
    """

    indexed: bool = True
    truncated: bool = False
    recovered: bool = False
    recovered_messages: int | None = None
    damage_offset: int | None = None
    skipped_chunks: int = 0
    undecodable: dict[str, str] = field(default_factory=dict)
    metadata_mismatch: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    lost: list[dict[str, Any]] = field(default_factory=list)


@dataclass(frozen=True)
class Message:
    """One decoded message.

    Attributes:
        topic: topic name.
        msgtype: ``pkg/msg/Name``.
        log_time_ns: receive/log time in int nanoseconds (bag time, MCAP log_time).
        msg: the decoded message object (attribute access, e.g. ``msg.header.stamp.sec``).
    """

    topic: str
    msgtype: str
    log_time_ns: int
    msg: Any


class Recording(Protocol):
    """An opened recording. Use as a context manager; ``close()`` releases files."""

    path: Path
    format: str
    size_bytes: int
    start_ns: int | None
    end_ns: int | None
    topics: dict[str, TopicInfo]
    @property
    def health(self) -> Health: ...
    metadata: dict[str, dict[str, str]]

    def messages(
        self,
        topics: list[str] | None = None,
        start_ns: int | None = None,
        stop_ns: int | None = None,
    ) -> Iterator[Message]:
        """Decoded messages of ``topics`` (all decodable ones when None) in log-time order,
        with ``start_ns <= log_time_ns < stop_ns``; undecodable topics are skipped."""
        ...

    def close(self) -> None: ...

    def __enter__(self) -> Recording: ...

    def __exit__(self, *exc: object) -> None: ...

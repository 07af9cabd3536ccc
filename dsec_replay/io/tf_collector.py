"""The TF collector of :func:`dsec_replay.io.streams.extract_streams`: ``/tf`` and
``/tf_static`` (TFMessage) topics gathered per transform (rosbags objects or bulk-decoded
groups) and added to a :class:`~dsec_replay.io.tf.TfBuffer` with a time choice per topic.
"""

from __future__ import annotations

from array import array
from collections.abc import Callable
from operator import attrgetter
from typing import Any

import numpy as np

from dsec_replay.io.collectors import IntArray
from dsec_replay.io.fastdecode import Group
from dsec_replay.io.recording import Message
from dsec_replay.io.tf import TfBuffer
from dsec_replay.io.timebase import TimeChoice, choose_times, clock_outliers, time_to_ns


class _Tf:
    """TFMessage topics into a TfBuffer, with per-transform time choice and skew."""

    def __init__(self, topic: str, static: bool) -> None:
        self.topic = topic
        self.static = static
        # int64 arrays (not lists of ints): bulk groups extend them without a Python int each
        self.log = array("q")
        self.hdr = array("q")
        self.items: list[tuple[str, str, tuple[float, float, float], tuple[float, float, float, float]]] = []
        self._tr = attrgetter("translation.x", "translation.y", "translation.z")
        self._rot = attrgetter("rotation.x", "rotation.y", "rotation.z", "rotation.w")

    def add(self, m: Message) -> None:
        for ts in m.msg.transforms:
            self.log.append(m.log_time_ns)
            stamp = time_to_ns(ts.header.stamp)
            self.hdr.append(-1 if stamp is None else stamp)
            self.items.append(
                (str(ts.header.frame_id), str(ts.child_frame_id), self._tr(ts.transform), self._rot(ts.transform))
            )

    def add_group(self, log_ns: IntArray, g: Group, first: Callable[[], Any]) -> bool:
        k = g.seqlen.get("transforms")
        if k is None:
            return False
        per: list[list[Any]] = []
        hdr: list[IntArray] = []
        for j in range(k):
            pre = f"transforms[{j}]."
            try:
                sec, nsec = g.num[f"{pre}header.stamp.sec"], g.num[f"{pre}header.stamp.nanosec"]
                tr = [g.num[f"{pre}transform.translation.{a}"].tolist() for a in "xyz"]
                rot = [g.num[f"{pre}transform.rotation.{a}"].tolist() for a in "xyzw"]
                parent, child = g.text[f"{pre}header.frame_id"], g.text[f"{pre}child_frame_id"]
            except KeyError:
                return False
            hdr.append(sec.astype(np.int64) * 1_000_000_000 + nsec.astype(np.int64))
            per.append(list(zip(parent, child, zip(*tr, strict=True), zip(*rot, strict=True), strict=True)))
        if k == 0:
            return True
        self.log.frombytes(np.repeat(np.asarray(log_ns, dtype=np.int64), k).tobytes())
        self.hdr.frombytes(np.ascontiguousarray(np.stack(hdr, axis=1).reshape(-1), dtype=np.int64).tobytes())
        self.items.extend(per[0] if k == 1 else [it for msg in zip(*per, strict=True) for it in msg])
        return True

    def finish(self, time_base: str, buffer: TfBuffer) -> TimeChoice:
        log = np.asarray(self.log, dtype=np.int64)
        hdr = np.asarray(self.hdr, dtype=np.int64)
        times, choice = choose_times(self.topic, log, hdr, time_base)
        bad = np.zeros(times.size, dtype=bool)
        if not self.static:
            bad, clock_note = clock_outliers(self.topic, log, times, choice.used)
            if clock_note is not None:
                buffer.warnings.append(clock_note)
        for t, b, (parent, child, tr, rot) in zip(times.tolist(), bad.tolist(), self.items, strict=True):
            if not b:
                buffer.add(parent, child, t, tr, rot, static=self.static)
        return choice

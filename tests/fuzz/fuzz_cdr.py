"""Fuzz the message decoders (CDR for ROS 2, ROS 1 serialization) the readers use.

The decoders are built by :class:`dsec_replay.io.typestore.TypeResolver` from the definitions
embedded in the small synthetic recordings (mcap-ros2: CDR, ros1-bag: ROS 1), exactly as
:class:`dsec_replay.io.readers.FileRecording` builds them. The first input byte picks the type
(and the encoding), the rest is the message payload.

Contract of a decoder (docs/fuzzing.md): it returns a message or raises an ``Exception`` --
``FileRecording.messages`` catches it, counts the message in ``decode_failures`` and warns once.
Findings are what that catch does not make harmless: ``MemoryError``, ``RecursionError``,
``SystemError``, exceptions outside ``Exception`` (a C-level abort, ``KeyboardInterrupt``), a
hang (libFuzzer ``-timeout``) and memory growth (``-rss_limit_mb``).

``python tests/fuzz/fuzz_cdr.py -atheris_runs=N [CORPUS_DIR]``.
"""

from __future__ import annotations

import functools
import sys
from pathlib import Path
from typing import Any

if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from tests.fuzz.common import guarded, run_atheris, write
from tests.fuzz.seeds import recording

#: Exceptions a decoder must never raise, even though the reader would catch them.
FINDINGS = (MemoryError, RecursionError, SystemError)


@functools.cache
def decoders() -> list[tuple[str, Any]]:
    """(``encoding msgtype``, decode function) of every channel of the seed recordings."""
    from dsec_replay.io.readers import open_recording

    out: list[tuple[str, Any]] = []
    for fmt, name in (("mcap-ros2", "seed.mcap"), ("ros1-bag", "seed.bag")):
        path = write(name, recording(fmt))
        with open_recording(path) as rec:
            for si, src in enumerate(rec._sources):
                for cid, ch in sorted(src.channels.items()):
                    dec = rec._decoders.get((si, cid))
                    if dec is not None:
                        out.append((f"{ch.definition.encoding} {ch.definition.msgtype}", dec))
    return out


@functools.cache
def payloads() -> list[tuple[int, bytes]]:
    """(decoder index, one real message payload) per decoder: the seeds."""
    from dsec_replay.io.readers import open_recording

    out: list[tuple[int, bytes]] = []
    i = 0
    for fmt, name in (("mcap-ros2", "seed.mcap"), ("ros1-bag", "seed.bag")):
        path = write(name, recording(fmt))
        with open_recording(path) as rec:
            for si, src in enumerate(rec._sources):
                for cid, _ch in sorted(src.channels.items()):
                    if rec._decoders.get((si, cid)) is None:
                        continue
                    for _t, _c, data in src.raw({cid}, None, None):
                        out.append((i, bytes(data)))
                        break
                    i += 1
    return out


def seeds() -> list[bytes]:
    return [bytes([i]) + data for i, data in payloads()]


def one_input(data: bytes) -> None:
    if not data:
        return
    decs = decoders()
    _name, dec = decs[data[0] % len(decs)]

    def run() -> None:
        try:
            dec(memoryview(data[1:]))
        except FINDINGS:
            raise
        except Exception:
            pass  # the reader's contract: counted as a decode failure, warned once

    guarded(run)  # (the allocation bound, when traced)


def _prime() -> None:
    decoders()


if __name__ == "__main__":
    run_atheris(one_input, seeds, ["dsec_replay", "rosbags", "mcap_ros2"], _prime)

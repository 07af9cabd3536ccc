"""The file-reader part of the ROS 1 / MCAP / metadata harnesses: open, iterate, build the run table."""

from __future__ import annotations

import functools
from pathlib import Path
from typing import Any

from tests.fuzz.common import guarded


@functools.cache
def _profile() -> Any:
    from dsec_replay.io.profile import load_profile

    return load_profile()


def read_all(path: Path) -> None:
    """What ``analyze`` does to a recording before physics: open it, decode every message,
    build the run table (each step under the contract: returns or raises DsecReplayError)."""
    from dsec_replay.io.readers import open_recording
    from dsec_replay.io.runtable_build import build_run_table

    def run() -> None:
        with open_recording(path) as rec:
            for _msg in rec.messages():
                pass
            build_run_table(rec, _profile())

    guarded(run)


def prime() -> None:
    """Import (under instrumentation) and warm what :func:`read_all` uses."""
    import dsec_replay.io.readers
    import dsec_replay.io.runtable_build  # noqa: F401

    _profile()

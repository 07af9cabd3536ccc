"""Fuzz the MCAP reader (summary, chunk indexes, chunks, schemas, channels, message data).

``python tests/fuzz/fuzz_mcap.py -atheris_runs=N [CORPUS_DIR]`` (docs/fuzzing.md).
"""

from __future__ import annotations

import sys
from pathlib import Path

if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from tests.fuzz.common import run_atheris, write
from tests.fuzz.recording_common import prime, read_all
from tests.fuzz.seeds import mcap_seeds

MAGIC = b"\x89MCAP0\r\n"


def one_input(data: bytes) -> None:
    """One input: the bytes of an ``.mcap`` file (the magic is added when missing, so that the
    fuzzer spends its time past the sniffing)."""
    if not data.startswith(MAGIC):
        data = MAGIC + data
    read_all(write("fuzz.mcap", data))


if __name__ == "__main__":
    run_atheris(one_input, mcap_seeds, ["dsec_replay", "rosbags", "mcap", "mcap_ros2"], prime)

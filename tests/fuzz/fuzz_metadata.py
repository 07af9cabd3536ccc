"""Fuzz a ROS 2 bag folder's ``metadata.yaml`` (next to a valid small ``.mcap`` storage file).

``python tests/fuzz/fuzz_metadata.py -atheris_runs=N [CORPUS_DIR]`` (docs/fuzzing.md).
"""

from __future__ import annotations

import sys
from pathlib import Path

if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from tests.fuzz.common import run_atheris, scratch, write
from tests.fuzz.recording_common import prime, read_all
from tests.fuzz.seeds import metadata_seeds, ros2_folder


def one_input(data: bytes) -> None:
    """One input: the bytes of ``metadata.yaml``; the folder's storage file is the seed's."""
    folder = scratch("bag_ros2")
    storage = folder / "synth_mcap_0.mcap"
    if not storage.exists():
        write("bag_ros2/synth_mcap_0.mcap", ros2_folder()[1])
    write("bag_ros2/metadata.yaml", data)
    read_all(folder)


if __name__ == "__main__":
    run_atheris(one_input, metadata_seeds, ["dsec_replay", "yaml"], prime)

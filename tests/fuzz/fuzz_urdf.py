"""Fuzz the URDF loader (``RobotModel.from_urdf_file``) and the URDF collision scan.

``python tests/fuzz/fuzz_urdf.py -atheris_runs=N [CORPUS_DIR]`` (docs/fuzzing.md).
"""

from __future__ import annotations

import sys
from pathlib import Path

if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from tests.fuzz.common import guarded, run_atheris, write
from tests.fuzz.seeds import urdf_seeds


def one_input(data: bytes) -> None:
    """One input: the bytes of a ``.urdf`` file, loaded as ``--urdf FILE`` would be (model,
    then the collision primitives from its ``<collision>`` elements)."""
    from dsec_replay.model.collision import resolve_primitives
    from dsec_replay.model.robot import RobotModel

    path = write("fuzz.urdf", data)

    def run(base: str) -> None:
        model = RobotModel.from_urdf_file(path, base=base)
        resolve_primitives(model.link_names, model.urdf_text, None)

    guarded(lambda: run("planar"))
    guarded(lambda: run("fixed"))


def _prime() -> None:
    import dsec_replay.model.collision
    import dsec_replay.model.robot  # noqa: F401


if __name__ == "__main__":
    run_atheris(one_input, urdf_seeds, ["dsec_replay"], _prime)

"""Fuzz the TOML loaders: ``load_config`` (``--config``), ``load_profile`` (``--profile FILE``)
and ``load_primitives_toml`` (``--primitives FILE``), each fed the same bytes.

``python tests/fuzz/fuzz_toml.py -atheris_runs=N [CORPUS_DIR]`` (docs/fuzzing.md).
"""

from __future__ import annotations

import sys
from pathlib import Path

if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from tests.fuzz.common import guarded, run_atheris, write
from tests.fuzz.seeds import CONFIG_SEED, toml_seeds


def one_input(data: bytes) -> None:
    """One input: the bytes of a ``.toml`` file."""
    from dsec_replay.io.profile import load_profile
    from dsec_replay.model.collision import load_primitives_toml
    from dsec_replay.options import AnalyzeOptions, load_config

    path = write("fuzz.toml", data)
    guarded(lambda: load_config(path, AnalyzeOptions()))
    guarded(lambda: load_profile(path))
    guarded(lambda: load_primitives_toml(path))


def seeds() -> list[bytes]:
    return [CONFIG_SEED, *toml_seeds()]


def _prime() -> None:
    import dsec_replay.io.profile
    import dsec_replay.model.collision
    import dsec_replay.options  # noqa: F401


if __name__ == "__main__":
    run_atheris(one_input, seeds, ["dsec_replay", "tomllib"], _prime)

"""Small seed inputs for the harnesses: synthetic recordings (tests/synth_recordings.py) in every
format, the ROS 2 fixtures' metadata.yaml, the packaged URDF/TOML files (all < 64 kB)."""

from __future__ import annotations

import functools
import tempfile
from pathlib import Path

from tests.fuzz.common import MAX_INPUT_BYTES, ROOT

# A short recording with a few of each kind of topic: seeds stay well under 64 kB.
_TOPICS = ("/joint_states", "/wrist_ft", "/odometry/filtered", "/tf", "/tf_static", "/controller_state",
           "/robot_description", "/human/right_hand")  # fmt: skip


def _spec(duration_s: float = 0.02):  # type: ignore[no-untyped-def]
    from tests import synth_recordings as synth

    return synth.SynthSpec(duration_s=duration_s).only(*_TOPICS)


@functools.cache
def recording(fmt: str, compression: str = "none", chunk_size: int | None = 4096) -> bytes:
    """Bytes of one small synthetic recording file (``ros1-bag``, ``mcap-ros2``, ``mcap-ros1``)."""
    from tests import synth_recordings as synth

    with tempfile.TemporaryDirectory() as tmp:
        path = synth.write_recording(Path(tmp), fmt, _spec(), chunk_size=chunk_size, compression=compression)
        data = path.read_bytes()
    return data[:MAX_INPUT_BYTES]


@functools.cache
def ros2_folder() -> tuple[bytes, bytes]:
    """(metadata.yaml, storage .mcap) of a small synthetic ROS 2 bag folder."""
    from tests import synth_recordings as synth

    with tempfile.TemporaryDirectory() as tmp:
        folder = synth.write_recording(Path(tmp), "ros2-mcap", _spec())
        meta = (folder / "metadata.yaml").read_bytes()
        storage = next(folder.glob("*.mcap")).read_bytes()
    return meta, storage


def ros1_seeds() -> list[bytes]:
    return [recording("ros1-bag"), recording("ros1-bag", "bz2"), recording("ros1-bag", "lz4"),
            recording("ros1-bag", chunk_size=None)]  # fmt: skip


def mcap_seeds() -> list[bytes]:
    return [recording("mcap-ros2"), recording("mcap-ros1"), recording("mcap-ros2", "zstd"),
            recording("mcap-ros2", "lz4"), recording("mcap-ros1", chunk_size=None)]  # fmt: skip


def metadata_seeds() -> list[bytes]:
    out = [ros2_folder()[0]]
    out += [p.read_bytes() for p in sorted((ROOT / "fixtures").glob("*_ros2/metadata.yaml"))]
    return out


def urdf_seeds() -> list[bytes]:
    from tests import synth_recordings as synth

    data = ROOT / "dsec_replay" / "model" / "data"
    out = [p.read_bytes()[:MAX_INPUT_BYTES] for p in sorted(data.glob("*.urdf"))]
    out.append(synth.SynthSpec().robot_description.encode())
    return out


def toml_seeds() -> list[bytes]:
    out = [p.read_bytes() for p in sorted((ROOT / "dsec_replay").rglob("data/*.toml"))]
    out += [p.read_bytes() for p in sorted((ROOT / "docs").rglob("*.toml"))]
    out += [p.read_bytes() for p in sorted((ROOT / "tests" / "data").rglob("*.toml"))]
    return [b[:MAX_INPUT_BYTES] for b in out]


#: A config using every section of ``load_config`` (docs/analyze.md).
CONFIG_SEED = b"""profile = "ridgeback-6dof"
base = "planar"
time_base = "header"
controllers = ["fi", "bec", "dsec"]
counterfactual = true
rerun = false
sensitivity = false
strict = false
map = ["joint_states=/joint_states"]
msg_path = ["msgs"]
urdf = "robot.urdf"
primitives = "robot.primitives.toml"

[humans]
right_hand = [1.0, 0.5, 1.1]

[armature]
shoulder_pan_joint = 0.5

[impedance]
base_gain = [1.0, 2.0, 3.0]

[task]
kind = "collision"

[law]
exclude_pairs = ["base_*"]

[law.region_overrides.hand]
e_max_j = 1.0
"""

"""Reading a URDF into a Pinocchio model: the checks, the base joint, the default armature.

:class:`~dsec_replay.model.robot.RobotModel` wraps the ``pin.Model`` that :func:`build_model`
returns. The document is checked first (a DOCTYPE or ENTITY declaration is refused), then
loaded by Pinocchio (urdfdom) with the base the caller asks for; urdfdom explains a failure on
the C++ stderr (file descriptor 2), which is captured and turned into a one-line
:class:`~dsec_replay.errors.ModelError`, and a model with nothing to move is refused.

Bases
-----
``base="planar"`` (the default for mobile manipulators) adds a planar x, y, yaw root joint
(``base_planar``) in front of the URDF root link, which must be the mobile base. ``base="fixed"``
attaches the URDF root link to the world. Pinocchio then folds the root link (and links fixed
to it) into the world and drops their mass, which is right for an arm bolted to a table and
wrong for a mobile base: give a mobile robot a planar base.

Armature
--------
URDF has no field for a geared joint's reflected rotor inertia: :data:`DEFAULT_ARMATURE_KGM2`
is the packaged default model's (``RobotModel.default`` applies it, ``RobotModel.set_armature``
takes any other).
"""

from __future__ import annotations

import contextlib
import os
import re
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path

import pinocchio as pin

from dsec_replay.errors import ModelError

#: Reflected rotor inertia (kg m^2) of the default model's UR5e-class joints: harmonic drives with
#: ratio ~100 put I_rotor N^2 on each joint, about 0.3 kg m^2 on the size-3 (shoulder, elbow)
#: joints and 0.04 kg m^2 on the size-1 wrists (order-of-magnitude values, see docs/model.md).
DEFAULT_ARMATURE_KGM2 = {
    "arm_shoulder_pan_joint": 0.3,
    "arm_shoulder_lift_joint": 0.3,
    "arm_elbow_joint": 0.3,
    "arm_wrist_1_joint": 0.04,
    "arm_wrist_2_joint": 0.04,
    "arm_wrist_3_joint": 0.04,
}

_UNSAFE_XML = re.compile(r"<!\s*(DOCTYPE|ENTITY)", re.IGNORECASE)


class _NativeStderr:
    text: str = ""


@contextlib.contextmanager
def _captured_native_stderr() -> Iterator[_NativeStderr]:
    """Capture what native code (urdfdom) writes to file descriptor 2."""
    holder = _NativeStderr()
    sys.stderr.flush()
    saved = os.dup(2)
    with tempfile.TemporaryFile(mode="w+b") as tmp:
        os.dup2(tmp.fileno(), 2)
        try:
            yield holder
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            tmp.seek(0)
            holder.text = tmp.read().decode("utf-8", "replace")


def build_model(urdf_text: str, base: str) -> pin.Model:
    """The Pinocchio model of a URDF document with a ``"planar"`` or ``"fixed"`` base.

    What :meth:`~dsec_replay.model.robot.RobotModel.from_urdf_string` wraps (its arguments).

    Raises:
        ModelError: the document is not a loadable URDF, has no movable DOF, or ``base`` is
            unknown.
    """
    if base not in ("planar", "fixed"):
        msg = f"unknown base type {base!r}: use 'planar' or 'fixed'"
        raise ModelError(msg)
    if _UNSAFE_XML.search(urdf_text):
        msg = "URDF refused: it declares a DOCTYPE or ENTITY (not allowed in URDF)"
        raise ModelError(msg)
    try:
        with _captured_native_stderr() as native:
            if base == "planar":
                model = pin.buildModelFromXML(urdf_text, pin.JointModelPlanar(), "base_planar")
            else:
                model = pin.buildModelFromXML(urdf_text)
    except (RuntimeError, ValueError) as err:
        # urdfdom explains itself on the C++ stderr; its first line is the useful one.
        detail = [ln.strip() for ln in native.text.splitlines() if ln.strip().startswith("Error:")]
        first = detail[0].removeprefix("Error:").strip() if detail else str(err).strip().splitlines()[0]
        msg = f"cannot load URDF: {first}"
        raise ModelError(msg) from err
    if model.nv == 0:
        msg = "URDF has no movable joint (and the base is fixed): nothing to analyse"
        raise ModelError(msg)
    return model


def read_urdf_file(path: Path) -> str:
    """The text of a URDF file, for :meth:`~dsec_replay.model.robot.RobotModel.from_urdf_file`.

    Raises:
        ModelError: the file cannot be read or is not UTF-8.
    """
    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as err:
        msg = f"cannot read URDF {path}: {err}"
        raise ModelError(msg) from err
    return text

"""The aligned run table: every stream of a recording on one int64-ns time grid.

:class:`RunTable` holds the columns and, in :attr:`RunTable.header`, what produced them (its
schema version: :data:`SCHEMA_VERSION`); it reads columns back by name in the model's order,
the human parts as :class:`HumanPartTrack`, the controller state's per-pair arrays (kept in
blocks of their own: :func:`consolidated`), and saves/loads itself as Parquet. A recorded run
and a counterfactual run share this form. It is built from a recording by
:func:`dsec_replay.io.runtable_build.build_run_table`.

Columns (all float64 unless said): ``q_<joint>`` (rad | m), ``v_<joint>`` (rad/s | m/s),
``tau_<joint>`` (N m | N), ``base_x, base_y`` (m, world), ``base_yaw`` (rad), ``v_base_x,
v_base_y`` (m/s, base frame), ``v_base_yaw`` (rad/s), ``cmd_vx_mps, cmd_vy_mps, cmd_wz_radps``,
``wrench_*``, ``imu_*``, ``<part>_x, _y, _z`` (m, world; ``<part>_b_*`` for a capsule's second
point), ``ctrl_*``, and one bool ``gap_<stream>`` per stream (True where that stream has no
valid value; its columns are NaN there).
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from importlib.resources import files
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from dsec_replay.errors import InputError, ModelError

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

SCHEMA_VERSION = 1
BASE_COORDINATES = ("base_x", "base_y", "base_yaw")
BASE_VELOCITIES = ("v_base_x", "v_base_y", "v_base_yaw")
#: How the run table's warnings about human parts without data, a missing base pose and a base
#: pose taken from TF begin (``loading.run_warnings`` drops what the run's options make moot).
ABSENT_PARTS = "human parts without data (topic/frame not in the recording):"
NO_BASE_POSE = "no odometry topic and no TF"
BASE_FROM_TF = "base pose from TF"


def part_warning_prefix(name: str) -> str:
    """How every warning about one human part's recorded track begins."""
    return f"human part {name}: "


def part_warning(name: str, what: str) -> str:
    """A warning about one human part's recorded track (moot where ``--human`` places the part)."""
    return f"{part_warning_prefix(name)}{what}"


def absent_parts_warning(names: list[str]) -> str:
    """The warning naming the profile's human parts the recording has no data for."""
    return f"{ABSENT_PARTS} {', '.join(names)}"


@dataclass(frozen=True)
class HumanPartTrack:
    """One human body part on the run table's grid.

    Attributes:
        name: part name.
        region: ISO/TS 15066 body region id.
        radius_m: sphere/capsule radius (m).
        point_m: (N, 3) world position of the (first) point (m); NaN where unknown.
        point_b_m: (N, 3) second capsule point (m), None for a sphere.
        valid: (N,) True where every point of the part is known.
    """

    name: str
    region: str
    radius_m: float
    point_m: FloatArray
    point_b_m: FloatArray | None
    valid: NDArray[np.bool_]



def gap_column(stream: str) -> str:
    """Name of a stream's gap flag column: ``gap_joint_states``, ``gap_right_hand``..."""
    return "gap_" + stream.removeprefix("humans.").replace(".", "_")


@dataclass
class RunTable:
    """The aligned run table.

    Attributes:
        frame: DataFrame with an int64 index ``time_ns`` (ns, in the header's time base).
        header: what produced it (source digest, format, time base, profile, roles, model,
            gaps, health...); plain JSON-able data.
        urdf_text: the URDF of the model to use (None when the packaged default is meant and
            not bundled); load it with ``RobotModel.from_urdf_string``.
    """

    frame: pd.DataFrame
    header: dict[str, Any]
    urdf_text: str | None = None

    @property
    def times_ns(self) -> IntArray:
        """(N,) grid times (ns)."""
        return np.asarray(self.frame.index, dtype=np.int64)

    @property
    def times_s(self) -> FloatArray:
        """(N,) grid times relative to the first row (s)."""
        t = self.times_ns
        return (t - t[0]).astype(np.float64) / 1e9 if t.size else np.zeros(0)

    def _columns(self, names: list[str], what: str) -> FloatArray:
        missing = [n for n in names if n not in self.frame.columns]
        if missing:
            hint = (self.header.get("role_hints") or {}).get("joint_states")
            why = f"joint_states is missing: {hint}" if hint else "joint names map by name; check the profile/model"
            msg = f"run table has no {what} for: {', '.join(missing)} ({why})"
            raise ModelError(msg)
        if not names:
            return np.zeros((len(self.frame), 0))
        out: FloatArray = self.frame[names].to_numpy(dtype=np.float64, copy=True)
        return out

    def joint_positions(self, coordinate_names: list[str]) -> FloatArray:
        """(N, len(names)) coordinates in the model's order (``RobotModel.coordinate_names``).

        ``base_x, base_y, base_yaw`` come from the base pose columns, joint names from
        ``q_<joint>``. Mapping is by name: the JointState order never matters.

        Raises:
            ModelError: a coordinate has no column (lists them all).
        """
        cols = [n if n in BASE_COORDINATES else f"q_{n}" for n in coordinate_names]
        return self._columns(cols, "position column")

    def velocities(self, coordinate_names: list[str]) -> FloatArray:
        """(N, len(names)) velocities in the model's order: base ``v_base_x, v_base_y`` (m/s,
        base frame, Pinocchio's planar convention), ``v_base_yaw`` (rad/s), joints ``v_<joint>``."""
        cols = [f"v_{n}" for n in coordinate_names]
        return self._columns(cols, "velocity column")

    def efforts(self, joint_names: list[str]) -> FloatArray:
        """(N, len(names)) joint efforts ``tau_<joint>`` (N m | N)."""
        return self._columns([f"tau_{n}" for n in joint_names], "effort column")

    def valid_rows(self, streams: list[str]) -> NDArray[np.bool_]:
        """(N,) True where none of ``streams`` is flagged as a gap."""
        ok = np.ones(len(self.frame), dtype=bool)
        for s in streams:
            col = gap_column(s)
            if col in self.frame.columns:
                ok &= ~self.frame[col].to_numpy(dtype=bool)
        return ok

    def human_parts(self) -> dict[str, HumanPartTrack]:
        """Part name -> :class:`HumanPartTrack` for every part with a point column."""
        out: dict[str, HumanPartTrack] = {}
        for name, info in self.header.get("humans", {}).items():
            cols = [f"{name}_{a}" for a in "xyz"]
            if not all(c in self.frame.columns for c in cols):
                continue
            a = self.frame[cols].to_numpy(dtype=np.float64, copy=True)
            bcols = [f"{name}_b_{a_}" for a_ in "xyz"]
            b = self.frame[bcols].to_numpy(dtype=np.float64, copy=True) if all(c in self.frame.columns for c in bcols) else None
            valid = np.all(np.isfinite(a), axis=1)
            if b is not None:
                valid &= np.all(np.isfinite(b), axis=1)
            out[name] = HumanPartTrack(name, str(info["region"]), float(info["radius_m"]), a, b, valid)
        return out

    def controller_state(self, field: str) -> dict[str, FloatArray]:
        """Pair name -> (N,) aligned values of the recorded controller state's per-pair array
        ``field`` (column ``ctrl_<field>_<i>``), e.g. ``controller_state("damping_nspm")``.

        Index ``i`` maps to ``header["controller_labels"]["pairs"][i]`` (or ``pair_names``;
        without such a label the keys are ``"0"``, ``"1"``...). Values are NaN where the
        controller state has a gap, for pairs beyond the recorded width, where the recording
        lacks the field (a field of the packaged ``ControllerState`` message that an older
        recording does not carry), and for fields the recorder wrote as placeholder zeros
        (listed in the run info's ``recorder.zero_filled``). Empty when the recording has no
        controller state.

        Raises:
            KeyError: ``field`` is a scalar field (read ``frame["ctrl_<field>"]``), or neither
                an array of this recording's controller state nor of the packaged message.
        """
        has_state = "controller_state" in self.header.get("streams", {}) or gap_column("controller_state") in self.frame.columns
        if not has_state:
            return {}
        if self.header.get("controller_arrays_released"):
            msg = (f"controller state field {field!r}: the per-pair arrays were released after the analysis "
                   "read them (RunTable.without_controller_arrays); read the run table again (read_run_table)")  # fmt: skip
            raise KeyError(msg)
        if f"ctrl_{field}" in self.frame.columns:
            msg = f"controller state field {field!r} is a scalar: read frame['ctrl_{field}']"
            raise KeyError(msg)
        prefix = f"ctrl_{field}_"
        width = 0
        for c in self.frame.columns:
            if isinstance(c, str) and c.startswith(prefix) and c[len(prefix):].isdigit():
                width = max(width, int(c[len(prefix):]) + 1)
        if width == 0 and field not in _packaged_controller_arrays():
            known = sorted(_recorded_controller_arrays(self.frame.columns) | set(_packaged_controller_arrays()))
            msg = f"controller state has no array field {field!r}; known: {', '.join(known)}"
            raise KeyError(msg)
        labels = self.header.get("controller_labels") or {}
        names = labels.get("pairs") or labels.get("pair_names")
        keys = [str(x) for x in names] if isinstance(names, list) and names else [str(i) for i in range(width)]
        n = len(self.frame)
        info = self.header.get("run_info")
        recorder = info.get("recorder") if isinstance(info, dict) else None
        zero_filled = recorder.get("zero_filled") if isinstance(recorder, dict) else None
        placeholder = isinstance(zero_filled, list) and field in zero_filled
        out: dict[str, FloatArray] = {}
        for i, key in enumerate(keys):
            col = f"{prefix}{i}"
            if placeholder or col not in self.frame.columns:
                out[key] = np.full(n, np.nan)
            else:
                out[key] = self.frame[col].to_numpy(dtype=np.float64, copy=True)
        return out

    def without_controller_arrays(self) -> RunTable:
        """This table without the controller state's per-pair array columns (``ctrl_<field>_<i>``),
        for a reader that has taken what it needs of them (this table is left as it is).

        ``analyze`` reads five of a recorded controller's array fields (:meth:`controller_state`)
        and nothing else of them: the columns were 40 MB of a 30 s run's 46 MB table, held to the
        end of the analysis (its peak: docs/reading.md#memory). They sit in blocks of their own
        (:func:`consolidated`), so once nothing holds this table they are freed whole. On the
        table returned, :meth:`controller_state` raises KeyError naming this; the scalar
        ``ctrl_<field>`` columns and the gap column stay.
        """
        cols = [c for c in self.frame.columns if isinstance(c, str) and _ARRAY_COLUMN.fullmatch(c)]
        frame = self.frame.drop(columns=cols) if cols else self.frame.copy(deep=False)
        return RunTable(frame, {**self.header, "controller_arrays_released": True}, self.urdf_text)

    @property
    def gaps(self) -> list[dict[str, Any]]:
        """The gaps listed in the header."""
        return list(self.header.get("gaps", []))

    # ------------------------------------------------------------------ storage
    def save(self, path: Path) -> Path:
        """Write as Parquet with the header (and URDF) in the file's metadata."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        table = pa.Table.from_pandas(self.frame, preserve_index=True)
        meta = dict(table.schema.metadata or {})
        meta[b"dsec_replay.header"] = json.dumps(self.header).encode()
        if self.urdf_text is not None:
            meta[b"dsec_replay.urdf"] = self.urdf_text.encode()
        pq.write_table(table.replace_schema_metadata(meta), str(path))
        return Path(path)

    @classmethod
    def load(cls, path: Path) -> RunTable:
        """Read a run table written by :meth:`save`."""
        import pyarrow.parquet as pq

        try:
            table = pq.read_table(str(path))
        except (OSError, ValueError) as err:
            msg = f"cannot read run table {path}: {err}"
            raise InputError(msg) from err
        meta = table.schema.metadata or {}
        if b"dsec_replay.header" not in meta:
            msg = f"{path} is not a dsec-replay run table (no header metadata)"
            raise InputError(msg)
        header = json.loads(meta[b"dsec_replay.header"])
        urdf = meta.get(b"dsec_replay.urdf")
        frame = table.to_pandas()
        frame.index = pd.Index(np.asarray(frame.index, dtype=np.int64), name="time_ns")
        return cls(frame, header, urdf.decode() if urdf is not None else None)


def _packaged_controller_arrays() -> tuple[str, ...]:
    """The ``float64[]`` fields of the packaged ``dsec_replay_msgs/ControllerState`` message."""
    global _PACKAGED_ARRAYS
    if _PACKAGED_ARRAYS is None:
        try:
            text = files("dsec_replay.sim").joinpath("data/ControllerState.msg").read_text(encoding="utf-8")
        except (FileNotFoundError, OSError):
            text = ""
        _PACKAGED_ARRAYS = tuple(re.findall(r"^\s*float64\[\]\s+(\w+)", text, flags=re.MULTILINE))
    return _PACKAGED_ARRAYS


_PACKAGED_ARRAYS: tuple[str, ...] | None = None


_ARRAY_COLUMN = re.compile(r"ctrl_(\w+?)_(\d+)")


def consolidated(frame: pd.DataFrame) -> pd.DataFrame:
    """``frame.copy()`` (one block per dtype), with the controller state's per-pair array columns
    in blocks of their own: :meth:`RunTable.without_controller_arrays` then lets them go whole.
    (In the one float block they shared with every other column, the views the analysis takes of
    its columns kept all of it alive.) The column order is ``frame``'s."""
    apart = [c for c in frame.columns if isinstance(c, str) and _ARRAY_COLUMN.fullmatch(c)]
    if not apart:
        return frame.copy()
    rest = frame.drop(columns=apart).copy()
    arrays = frame[apart].copy()
    both = pd.concat([rest, arrays], axis=1)
    return both if list(both.columns) == list(frame.columns) else both[list(frame.columns)]


def _recorded_controller_arrays(columns: Any) -> set[str]:
    """Array field names present as ``ctrl_<field>_<i>`` columns."""
    out = set()
    for c in columns:
        m = re.fullmatch(r"ctrl_(\w+?)_(\d+)", str(c))
        if m:
            out.add(m.group(1))
    return out

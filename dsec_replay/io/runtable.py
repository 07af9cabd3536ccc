"""The aligned run table: every stream of a recording on one int64-ns time grid.

:func:`build_run_table` reads the topics the profile's roles match (one pass), picks the time
base, resamples every stream onto the grid (the joint-state times, or a uniform ``rate_hz``
grid) with :mod:`dsec_replay.io.align`, resolves TF for the base pose (when there is no
odometry topic) and for human parts given as frames or in frames other than the world, and
records what it did in :attr:`RunTable.header`. A recorded run and a counterfactual run share
this form.

Columns (all float64 unless said): ``q_<joint>`` (rad | m), ``v_<joint>`` (rad/s | m/s),
``tau_<joint>`` (N m | N), ``base_x, base_y`` (m, world), ``base_yaw`` (rad), ``v_base_x,
v_base_y`` (m/s, base frame), ``v_base_yaw`` (rad/s), ``cmd_vx_mps, cmd_vy_mps, cmd_wz_radps``,
``wrench_*``, ``imu_*``, ``<part>_x, _y, _z`` (m, world; ``<part>_b_*`` for a capsule's second
point), ``ctrl_*``, and one bool ``gap_<stream>`` per stream (True where that stream has no
valid value; its columns are NaN there).
"""

from __future__ import annotations

import hashlib
import json
import math
import re
from dataclasses import dataclass
from importlib.resources import files
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from dsec_replay.errors import InputError, ModelError, RecordingError
from dsec_replay.io.align import Aligned, Gap, align_columns, quat_to_yaw, uniform_grid
from dsec_replay.io.profile import (
    ISO_REGIONS,
    HumanPart,
    Profile,
)
from dsec_replay.io.recording import Recording
from dsec_replay.io.roles import RoleMatch, resolve_roles, role_hint
from dsec_replay.io.streams import Stream, StreamSet, extract_streams, frame_id_counts
from dsec_replay.io.tf import TfBuffer, quat_conjugate, quat_rotate
from dsec_replay.io.timebase import check_time_base

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

SCHEMA_VERSION = 1
BASE_COORDINATES = ("base_x", "base_y", "base_yaw")
BASE_VELOCITIES = ("v_base_x", "v_base_y", "v_base_yaw")
#: How the run table's warnings about human parts without data and a missing base pose begin
#: (``loading.run_warnings`` drops what the run's options make moot).
ABSENT_PARTS = "human parts without data (topic/frame not in the recording):"
NO_BASE_POSE = "no odometry topic and no TF"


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


# ------------------------------------------------------------------------------ building


def sha256_of_path(path: Path) -> str:
    """SHA-256 of a file, or of a directory's files (relative names and contents, sorted)."""
    h = hashlib.sha256()
    p = Path(path)
    paths = [p] if p.is_file() else sorted(q for q in p.rglob("*") if q.is_file())
    for q in paths:
        if p.is_dir():
            h.update(str(q.relative_to(p)).encode() + b"\0")
        with q.open("rb") as fh:
            while chunk := fh.read(1 << 20):
                h.update(chunk)
    return h.hexdigest()


def source_info(recording: Recording, source_sha256: str | None = None) -> dict[str, Any]:
    """The run table header's ``source``: ``{path, sha256, format, size_bytes}``; for a
    multi-file run (format ``multi``) also ``parts`` = the same per file, in order, and
    ``sha256`` = SHA-256 of the parts' digests (hex, one per line, in order)."""
    parts = getattr(recording, "parts", None)
    if not parts:
        return {
            "path": str(recording.path),
            "sha256": source_sha256 or sha256_of_path(recording.path),
            "format": recording.format,
            "size_bytes": recording.size_bytes,
        }
    files = [
        {"path": str(p.path), "sha256": sha256_of_path(p.path), "format": p.format, "size_bytes": p.size_bytes}
        for p in parts
    ]
    digest = hashlib.sha256("".join(f"{f['sha256']}\n" for f in files).encode()).hexdigest()
    return {
        "path": str(recording.path),
        "sha256": source_sha256 or digest,
        "format": recording.format,
        "size_bytes": recording.size_bytes,
        "parts": files,
    }


def _default_urdf_text() -> str | None:
    try:
        return files("dsec_replay.model").joinpath("data/ridgeback_6dof.urdf").read_text(encoding="utf-8")
    except (FileNotFoundError, OSError):
        return None


def _choose_model(urdf_override: Path | None, texts: dict[str, str]) -> tuple[str | None, dict[str, Any]]:
    text: str | None
    if urdf_override is not None:
        try:
            text = Path(urdf_override).read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as err:
            msg = f"cannot read URDF {urdf_override}: {err}"
            raise ModelError(msg) from err
        source, where = "file", str(urdf_override)
    elif texts.get("robot_description", "").strip():
        text, source, where = texts["robot_description"], "recording", "/robot_description"
    else:
        text, source, where = _default_urdf_text(), "default", "package:ridgeback_6dof"
    digest = hashlib.sha256(text.encode()).hexdigest() if text is not None else None
    return text, {"source": source, "where": where, "urdf_sha256": digest}


def _grid(
    streams: StreamSet, rate_hz: float | None, profile: Profile, hint: str | None = None
) -> tuple[IntArray, dict[str, Any]]:
    js = streams.streams.get("joint_states")
    if js is not None and len(js):
        if rate_hz is None:
            return js.times_ns.copy(), {"source": "joint_states", "rate_hz": None}
        return uniform_grid(int(js.times_ns[0]), int(js.times_ns[-1]), rate_hz), {"source": "rate", "rate_hz": rate_hz}
    spans = [s for s in streams.streams.values() if len(s) > 1]
    if not spans:
        tf_times = (
            streams.tf.sample_times(profile.world_frame, profile.base_frame)
            if streams.tf.can_transform(profile.world_frame, profile.base_frame)
            else np.zeros(0, dtype=np.int64)
        )
        if tf_times.size > 1:
            label = f"tf {profile.world_frame} -> {profile.base_frame} (no joint states)"
            if rate_hz is None:
                return tf_times, {"source": label, "rate_hz": None}
            return uniform_grid(int(tf_times[0]), int(tf_times[-1]), rate_hz), {"source": label, "rate_hz": rate_hz}
        msg = "recording has no joint states and no other stream to build a run table from"
        if hint:
            msg += f" (joint_states: {hint})"
        raise RecordingError(msg)
    if rate_hz is None:
        fastest = min(spans, key=lambda s: float(np.median(np.diff(s.times_ns))))
        return fastest.times_ns.copy(), {"source": f"{fastest.name} (no joint states)", "rate_hz": None}
    start = min(int(s.times_ns[0]) for s in spans)
    stop = max(int(s.times_ns[-1]) for s in spans)
    return uniform_grid(start, stop, rate_hz), {"source": "rate (no joint states)", "rate_hz": rate_hz}


def _to_world(
    stream: Stream, part: str, prefix: str, profile: Profile, tf: TfBuffer, warnings: list[str]
) -> None:
    """Transform a human point stream's samples into the world frame, in place."""
    cols = [f"{prefix}_{a}" for a in "xyz"]
    pts = np.stack([stream.columns[c] for c in cols], axis=-1)
    frames = np.asarray(stream.frame_ids or [profile.world_frame] * len(stream), dtype=object)
    world = profile.world_frame
    for fr in sorted(set(frames.tolist())):
        sel = frames == fr
        if fr in ("", world):
            if fr == "":
                warnings.append(f"human part {part}: empty frame_id taken as the world frame {world}")
            continue
        if tf.can_transform(world, fr):
            tr = tf.lookup(world, fr, stream.times_ns[sel])
            pts[sel] = tr.apply(pts[sel])
            bad = int((~tr.valid).sum())
            if bad:
                warnings.append(f"human part {part}: {bad} samples in {fr} without a TF to {world} at their time (NaN)")
        elif fr in profile.world_aliases:
            warnings.append(f"human part {part}: frame {fr} taken as the world frame {world} (no TF between them)")
        else:
            pts[sel] = np.nan
            warnings.append(f"human part {part}: frame {fr} has no TF to {world}; its samples are NaN")
    for k, c in enumerate(cols):
        stream.columns[c] = pts[:, k]


#: Header and log clocks further apart than this (ns) are different clocks (e.g. sim time).
CLOCK_OFFSET_LIMIT_NS = 1_000_000_000


def _align_log_fallbacks(ss: StreamSet, time_base: str, warnings: list[str]) -> int | None:
    """Put log-time streams on the header clock when the two clocks differ by > 1 s.

    With the header time base, a topic without header stamps (Twist, String) falls back to
    log time. When the header stamps run on another clock (simulated time, an unsynchronized
    robot PC) the median header-minus-log skew of the header-stamped topics is far from 0, and
    the fallback streams would not overlap the others at all: they are shifted by that median
    skew (ns) and a warning says so. Returns the shift applied, or None.
    """
    if time_base != "header":
        return None
    skews = [ch.skew.median_ns for ch in ss.time_choices.values() if ch.used == "header" and ch.skew is not None]
    if not skews:
        return None
    offset = int(np.median(np.asarray(skews, dtype=np.float64)))
    if abs(offset) <= CLOCK_OFFSET_LIMIT_NS:
        return None
    shifted = [s for s in ss.streams.values() if s.time is not None and s.time.used == "log"]
    for s in shifted:
        s.times_ns = s.times_ns + offset
    if shifted:
        topics = ", ".join(sorted(str(s.topic) for s in shifted))
        warnings.append(
            f"header stamps and log times differ by {offset / 1e9:.3f} s (another clock, e.g. sim time): "
            f"log-time topics {topics} shifted by that median skew onto the header clock"
        )
    return offset if shifted else None


def build_run_table(
    recording: Recording,
    profile: Profile,
    *,
    time_base: str = "header",
    rate_hz: float | None = None,
    gap_factor: float = 5.0,
    urdf_override: Path | None = None,
    matches: dict[str, RoleMatch] | None = None,
    source_sha256: str | None = None,
) -> RunTable:
    """Build the aligned run table of an opened recording.

    Args:
        recording: an opened :class:`~dsec_replay.io.recording.Recording`.
        profile: the role profile (after ``apply_overrides``).
        time_base: ``header`` (default) or ``log``.
        rate_hz: uniform grid rate (Hz); None = the joint-state times.
        gap_factor: no interpolation across gaps longer than this many median periods.
        urdf_override: a URDF file that wins over ``/robot_description`` and the default.
        matches: precomputed role matches (default: :func:`resolve_roles`).
        source_sha256: the source's digest when already known (default: computed).

    Raises:
        RecordingError: nothing to build a table from.
        ModelError: ``urdf_override`` cannot be read.
    """
    check_time_base(time_base)
    matches = matches if matches is not None else resolve_roles(profile, recording)
    indices: dict[str, int] = {}
    for part in profile.humans:
        if part.index is not None:
            indices[f"humans.{part.name}"] = part.index
        if part.index_b is not None:
            indices[f"humans.{part.name}.b"] = part.index_b
    ss = extract_streams(recording, matches, time_base=time_base, tf_gap_factor=gap_factor, indices=indices)
    urdf_text, model_info = _choose_model(urdf_override, ss.texts)
    warnings: list[str] = list(ss.notes)
    clock_offset = _align_log_fallbacks(ss, time_base, warnings)
    role_hints: dict[str, str] = {}
    for role in ("joint_states", "odometry", "wrench"):
        m = matches.get(role)
        if role in profile.roles and (m is None or m.how == "missing" or role not in ss.streams):
            role_hints[role] = role_hint(role, recording, profile)
    if "joint_states" in role_hints:
        warnings.append(f"role joint_states cannot be filled: {role_hints['joint_states']}")
    # Recorded data the run cannot use is lost data (the audit cannot PASS over it), said once:
    # a role's own topic declaring another type (issue 12 corpus: a wrench topic declared as
    # JointState used to drop the wrench silently), and messages holding NaN/inf values.
    data_lost: list[dict[str, Any]] = list(ss.lost)
    for role, m in matches.items():
        if m.how == "missing" and m.note and " has type " in m.note:
            data_lost.append({"start_ns": None, "end_ns": None, "what": f"role {role} not filled: {m.note}"})
            if role != "joint_states":
                warnings.append(f"role {role} not filled: {m.note}")
    for s in ss.streams.values():
        if s.bad_values is not None:
            count, lo, hi = s.bad_values
            data_lost.append({"start_ns": lo, "end_ns": hi, "what": f"{s.topic}: {count} messages with NaN/inf or missing values"})
    grid, grid_info = _grid(ss, rate_hz, profile, role_hints.get("joint_states"))
    n = grid.size
    data: dict[str, Any] = {}
    flags: dict[str, NDArray[np.bool_]] = {}
    gaps: list[Gap] = []
    stream_info: dict[str, dict[str, Any]] = {}

    for part in profile.humans:
        for key, prefix in ((f"humans.{part.name}", part.name), (f"humans.{part.name}.b", f"{part.name}_b")):
            if key in ss.streams:
                _to_world(ss.streams[key], part.name, prefix, profile, ss.tf, warnings)

    order = ["joint_states", "odometry", "base_cmd", "wrench", "imu"]
    names = [s for s in order if s in ss.streams]
    names += [s for s in ss.streams if s.startswith("humans.")]
    names += [s for s in ss.streams if s not in names]
    for name in names:
        s = ss.streams[name]
        al: Aligned = align_columns(
            name, s.times_ns, s.columns, grid, methods=s.methods, quaternions=s.quaternions, gap_factor=gap_factor
        )
        for ycol, group in s.yaw_from.items():
            q = np.stack([al.columns[c] for c in group], axis=-1)
            al.columns[ycol] = quat_to_yaw(q)
        for c in s.columns:
            if c not in s.internal:
                data[c] = al.columns[c]
        flags[gap_column(name)] = al.flag
        gaps.extend(al.gaps)
        stream_info[name] = {
            "topic": s.topic,
            "msgtype": s.msgtype,
            "samples": len(s),
            "median_period_ns": al.median_period_ns,
            "max_gap_ns": None if not np.isfinite(al.max_gap_ns) else al.max_gap_ns,
            "time_base": s.time.used if s.time else None,
            "flagged_rows": int(al.flag.sum()),
        }

    base_source = "odometry" if "odometry" in ss.streams else "none"
    if base_source == "none" and ss.tf.can_transform(profile.world_frame, profile.base_frame):
        base_source = "tf"
        tr = ss.tf.lookup(profile.world_frame, profile.base_frame, grid)
        yaw = quat_to_yaw(tr.rotation)
        pos = tr.translation_m
        data["base_x"], data["base_y"], data["base_yaw"] = pos[:, 0], pos[:, 1], yaw
        # Base-frame velocities by central differences of the pose (m/s, rad/s).
        t_s = (grid - grid[0]).astype(np.float64) / 1e9
        if n >= 2:
            v_world = np.stack([np.gradient(pos[:, 0], t_s), np.gradient(pos[:, 1], t_s), np.zeros(n)], axis=-1)
            v_base = quat_rotate(quat_conjugate(tr.rotation), v_world)
            wz = np.gradient(np.unwrap(np.where(np.isfinite(yaw), yaw, 0.0)), t_s)
        else:
            v_base = np.full((n, 3), np.nan)
            wz = np.full(n, np.nan)
        data["v_base_x"], data["v_base_y"], data["v_base_yaw"] = v_base[:, 0], v_base[:, 1], wz
        bad = ~tr.valid
        # A difference quotient needs both neighbours (one-sided at the ends): rows next to an
        # invalid one have no velocity either, and are flagged rather than left silently NaN.
        vbad = bad.copy()
        if n >= 2:
            vbad[1:] |= bad[:-1]
            vbad[:-1] |= bad[1:]
        for c in BASE_COORDINATES:
            data[c] = np.where(bad, np.nan, data[c])
        for c in BASE_VELOCITIES:
            data[c] = np.where(vbad, np.nan, data[c])
        flags[gap_column("odometry")] = vbad
        warnings.append(
            f"base pose from TF {profile.world_frame} -> {profile.base_frame}; base velocities by finite differences"
        )
    elif base_source == "none":
        warnings.append(f"{NO_BASE_POSE} {profile.world_frame} -> {profile.base_frame}: no base pose")

    humans_info: dict[str, dict[str, Any]] = {}
    for part in profile.humans:
        humans_info[part.name] = _human_from_tf(part, profile, ss, grid, data, flags, warnings)

    absent = [name for name, info in humans_info.items() if not info["present"]]
    if absent:
        warnings.append(absent_parts_warning(absent))

    index = pd.Index(grid, dtype="int64", name="time_ns")
    frame = pd.DataFrame(data, index=index)
    for c, f in flags.items():
        frame[c] = f
    frame = consolidated(frame)

    health = recording.health
    part_health = getattr(recording, "part_health", None)
    index_span = _index_span_problem(recording, grid)
    if index_span is not None:
        warnings.append(index_span)
    run_info: Any = None
    if "run_info" in ss.texts:
        try:
            run_info = json.loads(ss.texts["run_info"])
        except json.JSONDecodeError:
            warnings.append("run_info is not valid JSON; kept as text")
            run_info = ss.texts["run_info"]
    _apply_run_info_humans(humans_info, profile, run_info, warnings)
    ctrl = ss.streams.get("controller_state")
    header: dict[str, Any] = {
        "schema_version": SCHEMA_VERSION,
        "source": source_info(recording, source_sha256),
        "time_base": time_base,
        "time_bases": {topic: ch.as_dict() for topic, ch in sorted(ss.time_choices.items())},
        "profile": {"name": profile.name, "source": profile.source},
        "roles": {k: m.as_dict() for k, m in matches.items()},
        "model": model_info,
        "grid": {**grid_info, "rows": int(n), "start_ns": int(grid[0]) if n else None, "end_ns": int(grid[-1]) if n else None},
        "gap_factor": gap_factor,
        "clock_offset_ns": clock_offset,
        "gaps": [g.as_dict() for g in gaps],
        "streams": stream_info,
        "base_source": base_source,
        "joints": {
            "names": [c.removeprefix("q_") for c in data if c.startswith("q_")],
            "extra": list(ss.joint_extra),
        },
        "humans": humans_info,
        "controller_labels": ctrl.labels if ctrl is not None else {},
        "wrench": _wrench_info(profile, ss),
        "role_hints": role_hints,
        "run_info": run_info,
        "recovered": bool(health.recovered),
        "health": {
            "indexed": health.indexed,
            "truncated": health.truncated,
            "recovered": health.recovered,
            "recovered_messages": health.recovered_messages,
            "damage_offset": health.damage_offset,
            "skipped_chunks": health.skipped_chunks,
            "lost": [*(dict(x) for x in health.lost), *data_lost],
            "reader_warnings": list(health.warnings),
            **({"files": part_health()} if callable(part_health) else {}),
        },
        "clock": {"problems": [w for w in warnings if w.startswith("clock: ")]},
        "warnings": [*(f"recording: {w}" for w in health.warnings), *warnings],
    }
    return RunTable(frame, header, urdf_text)


def _index_span_problem(recording: Recording, grid: IntArray) -> str | None:
    """A ``clock:`` warning when the run table lasts longer than the file's own index says its
    messages do (log times; beyond max(1 s, 10 %)): stamps the clock check could not place."""
    start, end = getattr(recording, "start_ns", None), getattr(recording, "end_ns", None)
    if grid.size < 2 or not isinstance(start, int) or not isinstance(end, int) or end <= start:
        return None
    table_s = float(grid[-1] - grid[0]) * 1e-9
    index_s = float(end - start) * 1e-9
    if table_s > index_s + max(1.0, 0.1 * index_s):
        return (f"clock: the run table spans {table_s:.3f} s but the file's index holds {index_s:.3f} s of "
                "messages: some stamps are wrong")  # fmt: skip
    return None


def _wrench_info(profile: Profile, ss: StreamSet) -> dict[str, Any] | None:
    """The header's ``wrench``: ``{topic, msgtype, link, link_source, frame_id}``, None without a
    wrench stream. ``link`` is the sensor link: the profile's ``roles.wrench.link`` (``--map
    wrench.link=LINK``, ``link_source = "profile"``), else the messages' header frame
    (``"frame_id"``), else None (``"none"``); ``frame_id`` is the most common header frame."""
    s = ss.streams.get("wrench")
    if s is None:
        return None
    counts = frame_id_counts(s)
    frame_id = counts.most_common(1)[0][0] if counts else None
    spec = profile.roles.get("wrench")
    link = spec.link if spec is not None else None
    if link:
        source = "profile"
    elif frame_id:
        link, source = frame_id, "frame_id"
    else:
        link, source = None, "none"
    return {"topic": s.topic, "msgtype": s.msgtype, "link": link, "link_source": source, "frame_id": frame_id or None}


#: Radii closer than this (m) agree.
RADIUS_TOLERANCE_M = 1e-9


def _valid_radius(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value) and value > 0


def _apply_run_info_humans(
    humans_info: dict[str, dict[str, Any]], profile: Profile, run_info: Any, warnings: list[str]
) -> None:
    """Take each profile part's radius and region from the recording's run info when it has them.

    The run info's ``humans`` (``{name: {"region", "radius_m", "capsule"}}``, written by the
    simulator's recorder) describes the body model the recording was made with; it wins over
    the profile's, with one warning per part where the two disagree (the profile's values are
    kept as ``profile_radius_m`` / ``profile_region``). Every part records ``radius_source`` and
    ``region_source`` (``"run_info"`` or ``"profile"``). Malformed entries give a warning and
    the profile's values, never an exception. The geometry (sphere or capsule) always comes
    from the profile: it is what the topics describe.
    """
    for part in profile.humans:
        info = humans_info[part.name]
        info.update(
            profile_radius_m=part.radius_m,
            profile_region=part.region,
            radius_source="profile",
            region_source="profile",
        )
    if not isinstance(run_info, dict) or "humans" not in run_info:
        return
    rec_humans = run_info["humans"]
    if not isinstance(rec_humans, dict):
        warnings.append(
            f"the recording's run info 'humans' is {type(rec_humans).__name__}, not an object: "
            "the profile's radii and regions are used"
        )
        return
    for part in profile.humans:
        if part.name not in rec_humans:
            continue
        msg = _take_run_info_part(part, rec_humans[part.name], humans_info[part.name])
        if msg:
            warnings.append(f"human part {part.name}: {msg}")
    untracked = sorted(str(k) for k in rec_humans if k not in humans_info)
    if untracked:
        warnings.append(
            f"the recording's run info lists human parts the profile does not track (not analysed): {', '.join(untracked)}"
        )


def _take_run_info_part(part: HumanPart, entry: Any, info: dict[str, Any]) -> str | None:
    """Apply one run-info human entry to a part's header entry; the warning text, if any."""
    if not isinstance(entry, dict):
        return (
            f"the recording's run info entry is {type(entry).__name__}, not an object: using the profile's "
            f"radius {part.radius_m:.10g} m (region {part.region})"
        )
    clauses: list[str] = []
    radius_differs = region_differs = False
    radius, region = part.radius_m, part.region
    if "radius_m" in entry:
        raw = entry["radius_m"]
        if _valid_radius(raw):
            radius = float(raw)
            info.update(radius_m=radius, radius_source="run_info")
            radius_differs = abs(radius - part.radius_m) > RADIUS_TOLERANCE_M
        else:
            clauses.append(
                f"the recording's run info radius_m {raw!r} is not a positive finite number (m): "
                f"using the profile's {part.radius_m:.10g} m"
            )
    if "region" in entry:
        raw = entry["region"]
        if isinstance(raw, str) and raw in ISO_REGIONS:
            region = raw
            info.update(region=region, region_source="run_info")
            region_differs = region != part.region
        else:
            clauses.append(
                f"the recording's run info region {raw!r} is not an ISO/TS 15066 region id: using the profile's {part.region}"
            )
    if radius_differs or region_differs:
        if radius_differs and region_differs:
            what = f"radius {radius:.10g} m and region {region}, the profile {part.radius_m:.10g} m and region {part.region}"
        elif radius_differs:
            what = f"radius {radius:.10g} m (region {region}), the profile {part.radius_m:.10g} m"
        else:
            what = f"region {region} (radius {radius:.10g} m), the profile {part.region}"
        clauses.insert(0, f"the recording's run info gives {what}: using the recording's")
    if "capsule" in entry:
        raw = entry["capsule"]
        if not isinstance(raw, bool):
            clauses.append(f"the recording's run info capsule {raw!r} is not true/false (ignored)")
        elif raw != part.is_capsule:
            shape = ("a capsule", "a sphere") if raw else ("a sphere", "a capsule")
            clauses.append(f"the recording's run info describes {shape[0]}, the profile {shape[1]}: the profile's geometry is kept")
    return "; ".join(clauses) or None


def _human_from_tf(
    part: HumanPart,
    profile: Profile,
    ss: StreamSet,
    grid: IntArray,
    data: dict[str, Any],
    flags: dict[str, NDArray[np.bool_]],
    warnings: list[str],
) -> dict[str, Any]:
    """Fill a human part's columns from TF frames (when given as frames); describe the part."""
    sources: dict[str, str | None] = {"a": part.topic, "b": part.topic_b}
    for end, frame, prefix in (("a", part.frame, part.name), ("b", part.frame_b, f"{part.name}_b")):
        if frame is None:
            continue
        fr = frame.lstrip("/")
        sources[end] = f"tf:{fr}"
        cols = [f"{prefix}_{a}" for a in "xyz"]
        key = gap_column(part.name if end == "a" else f"{part.name}.b")
        if ss.tf.can_transform(profile.world_frame, fr):
            tr = ss.tf.lookup(profile.world_frame, fr, grid)
            pts = tr.translation_m.copy()
            pts[~tr.valid] = np.nan
            flags[key] = ~tr.valid
        else:
            warnings.append(f"human part {part.name}: no TF from frame {fr} to {profile.world_frame}: NaN")
            pts = np.full((grid.size, 3), np.nan)
            flags[key] = np.ones(grid.size, dtype=bool)
        for k, c in enumerate(cols):
            data[c] = pts[:, k]
    has_a = f"{part.name}_x" in data
    return {
        "region": part.region,
        "radius_m": part.radius_m,
        "capsule": part.is_capsule,
        "source": sources["a"],
        "source_b": sources["b"],
        "present": has_a,
    }

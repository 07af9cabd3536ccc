"""The run table's human body parts while it is built: their points and their header entries.

Human points stamped in frames other than the world are transformed into it through TF at
their time (:func:`_to_world`); parts given as TF frames are looked up on the grid, and each
part's header entry (``humans[<part>]``: region, radius, geometry, sources, presence) is made
(:func:`_human_from_tf`); each part's radius and region are then taken from the recording's run
info when it has them, the profile's kept for comparison (:func:`_apply_run_info_humans`).
:func:`dsec_replay.io.runtable_build.build_run_table` calls these; the table gives the parts
back as :class:`dsec_replay.io.runtable.HumanPartTrack` (``RunTable.human_parts``).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dsec_replay.io.profile import ISO_REGIONS, HumanPart, Profile
from dsec_replay.io.runtable import gap_column, part_warning
from dsec_replay.io.streams import Stream, StreamSet
from dsec_replay.io.tf import TfBuffer

IntArray = NDArray[np.int64]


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
                warnings.append(part_warning(part, f"empty frame_id taken as the world frame {world}"))
            continue
        if tf.can_transform(world, fr):
            tr = tf.lookup(world, fr, stream.times_ns[sel])
            pts[sel] = tr.apply(pts[sel])
            bad = int((~tr.valid).sum())
            if bad:
                warnings.append(part_warning(part, f"{bad} samples in {fr} without a TF to {world} at their time (NaN)"))
        elif fr in profile.world_aliases:
            warnings.append(part_warning(part, f"frame {fr} taken as the world frame {world} (no TF between them)"))
        else:
            pts[sel] = np.nan
            warnings.append(part_warning(part, f"frame {fr} has no TF to {world}; its samples are NaN"))
    for k, c in enumerate(cols):
        stream.columns[c] = pts[:, k]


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
            warnings.append(part_warning(part.name, msg))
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
            warnings.append(part_warning(part.name, f"no TF from frame {fr} to {profile.world_frame}: NaN"))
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

"""Write a simulated run as a real recording: ROS 1 ``.bag``, ROS 2 bag (mcap storage), plain MCAP.

:func:`write_run` lays a :class:`~dsec_replay.sim.engine.SimResult` out as a run plan
(:func:`~dsec_replay.sim.run_plan.plan_run`: the topics of the ``ridgeback-6dof`` profile at
realistic rates, sensor noise, tracking dropouts) and writes it (:func:`write_plan`) in one of
:data:`FORMATS`, with the messages of :mod:`dsec_replay.sim.recorder_messages`.

The same seed gives the same noise in every format, so the three files read back to the same run
table. Outputs are atomic: written beside the target under a hidden temporary name and renamed
into place at the end (see docs/recorder.md).
"""

from __future__ import annotations

import json
import os
import shutil
import uuid
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dsec_replay.errors import DsecReplayError, OutputExistsError, UsageError
from dsec_replay.sim.engine import SimResult
from dsec_replay.sim.recorder_messages import _Factory, _json_default, metadata_strings
from dsec_replay.sim.run_plan import DEFAULT_START_NS, RunPlan, plan_run

IntArray = NDArray[np.int64]

#: Output formats of :func:`write_run`.
FORMATS = ("bag", "ros2", "mcap")

_CALLERID = "/dsec_replay_recorder"


# ----------------------------------------------------------------------------- writing


def _order(plan: RunPlan) -> tuple[IntArray, IntArray, IntArray]:
    """(times, topic index, sample index) of every message, by log time then topic order."""
    t = np.concatenate([tp.times_ns for tp in plan.topics]) if plan.topics else np.zeros(0, np.int64)
    k = np.concatenate([np.full(len(tp.times_ns), n, dtype=np.int64) for n, tp in enumerate(plan.topics)])
    i = np.concatenate([np.arange(len(tp.times_ns), dtype=np.int64) for tp in plan.topics])
    o = np.lexsort((i, k, t))
    return t[o], k[o], i[o]


def _messages(plan: RunPlan, f: _Factory) -> Iterator[tuple[int, int, bytes]]:
    """(topic index, log time (ns), serialized message) in write order."""
    times, ks, idx = _order(plan)
    for t, k, i in zip(times.tolist(), ks.tolist(), idx.tolist(), strict=True):
        tp = plan.topics[k]
        yield k, t, f.serialize(tp.build(f, i), tp.msgtype)


def _qos(latched: bool) -> Any:
    from rosbags.interfaces import (
        Qos,
        QosDurability,
        QosHistory,
        QosLiveliness,
        QosReliability,
        QosTime,
    )

    zero = QosTime(0, 0)
    return Qos(
        history=QosHistory.KEEP_LAST,
        depth=1 if latched else 10,
        reliability=QosReliability.RELIABLE,
        durability=QosDurability.TRANSIENT_LOCAL if latched else QosDurability.VOLATILE,
        deadline=zero,
        lifespan=zero,
        liveliness=QosLiveliness.AUTOMATIC,
        liveliness_lease_duration=zero,
        avoid_ros_namespace_conventions=False,
    )


def _write_bag(plan: RunPlan, dst: Path) -> None:
    from rosbags.rosbag1 import Writer

    f = _Factory(1)
    with Writer(dst) as writer:
        conns = []
        for tp in plan.topics:
            msgdef, md5 = f.store.generate_msgdef(tp.msgtype)
            conns.append(
                writer.add_connection(
                    tp.topic, tp.msgtype, msgdef=msgdef, md5sum=md5, callerid=_CALLERID, latching=1 if tp.latched else None
                )
            )
        for k, t, data in _messages(plan, f):
            writer.write(conns[k], t, data)


def _write_ros2(plan: RunPlan, dst: Path) -> None:
    from rosbags.rosbag2 import StoragePlugin, Writer

    f = _Factory(2)
    info_json = json.dumps(plan.run_info, sort_keys=True, default=_json_default)
    with Writer(dst, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        writer.set_custom_data("run_info", info_json)
        conns = []
        for tp in plan.topics:
            msgdef, _ = f.store.generate_msgdef(tp.msgtype, ros_version=2)
            conns.append(
                writer.add_connection(
                    tp.topic, tp.msgtype, msgdef=msgdef, rihs01=f.store.hash_rihs01(tp.msgtype), offered_qos_profiles=[_qos(tp.latched)]
                )
            )
        for k, t, data in _messages(plan, f):
            writer.write(conns[k], t, data)
    # rosbags' mcap storage writes only its own "rosbag2" metadata record: copy the file record by
    # record (raw message bytes) with the mcap library, adding the "run_info" metadata record.
    _add_mcap_metadata(dst / f"{dst.name}.mcap", "run_info", metadata_strings(plan.run_info))


def _add_mcap_metadata(path: Path, name: str, data: dict[str, str]) -> None:
    from mcap.records import Channel, Header, Message, Metadata, Schema
    from mcap.stream_reader import StreamReader
    from mcap.writer import CompressionType, Writer

    tmp = path.with_name(path.name + ".meta")
    with open(path, "rb") as src, open(tmp, "wb") as out:
        writer = Writer(out, compression=CompressionType.NONE)
        schemas: dict[int, int] = {}
        channels: dict[int, int] = {}
        for rec in StreamReader(src).records:
            if isinstance(rec, Header):
                writer.start(profile=rec.profile, library=rec.library)
            elif isinstance(rec, Schema) and rec.id not in schemas:
                schemas[rec.id] = writer.register_schema(rec.name, rec.encoding, rec.data)
            elif isinstance(rec, Channel) and rec.id not in channels:
                channels[rec.id] = writer.register_channel(rec.topic, rec.message_encoding, schemas.get(rec.schema_id, 0), dict(rec.metadata))
            elif isinstance(rec, Message):
                writer.add_message(channels[rec.channel_id], rec.log_time, rec.data, rec.publish_time, rec.sequence)
            elif isinstance(rec, Metadata):
                writer.add_metadata(rec.name, dict(rec.metadata))
        writer.add_metadata(name, data)
        writer.finish()
    os.replace(tmp, path)


def _write_mcap(plan: RunPlan, dst: Path) -> None:
    import yaml
    from mcap.writer import CompressionType, Writer
    from rosbags.rosbag2.metadata import dump_qos_v9

    from dsec_replay import __version__

    f = _Factory(2)
    with open(dst, "wb") as fh:
        writer = Writer(fh, compression=CompressionType.ZSTD)
        writer.start(profile="ros2", library=f"dsec-replay {__version__}")
        schema_ids: dict[str, int] = {}
        chans = []
        for tp in plan.topics:
            if tp.msgtype not in schema_ids:
                msgdef, _ = f.store.generate_msgdef(tp.msgtype, ros_version=2)
                schema_ids[tp.msgtype] = writer.register_schema(tp.msgtype, "ros2msg", msgdef.encode())
            qos = yaml.safe_dump(dump_qos_v9([_qos(tp.latched)]), sort_keys=False)
            chans.append(writer.register_channel(tp.topic, "cdr", schema_ids[tp.msgtype], {"offered_qos_profiles": qos}))
        seq = [0] * len(plan.topics)
        for k, t, data in _messages(plan, f):
            seq[k] += 1
            writer.add_message(chans[k], log_time=t, data=data, publish_time=t, sequence=seq[k])
        writer.add_metadata("run_info", metadata_strings(plan.run_info))
        writer.finish()


_WRITERS: dict[str, Callable[[RunPlan, Path], None]] = {"bag": _write_bag, "ros2": _write_ros2, "mcap": _write_mcap}


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    elif path.exists() or path.is_symlink():
        path.unlink(missing_ok=True)


def write_plan(plan: RunPlan, path: Path, fmt: str, *, force: bool = False) -> Path:
    """Write a :class:`RunPlan` atomically as ``fmt`` at ``path`` (see :func:`write_run`)."""
    if fmt not in _WRITERS:
        msg = f"unknown recording format {fmt!r}; expected one of {', '.join(FORMATS)}"
        raise UsageError(msg)
    target = Path(path)
    if (target.exists() or target.is_symlink()) and not force:
        msg = f"{target} exists (use force to replace it)"
        raise OutputExistsError(msg)
    if not target.parent.is_dir():
        msg = f"output folder {target.parent} does not exist"
        raise UsageError(msg)
    tag = uuid.uuid4().hex[:12]
    stage = target.parent / f".{target.name}.tmp-{tag}"
    stage.mkdir()
    built = stage / target.name  # the final name inside the stage: a ROS 2 bag names its file after it
    try:
        _WRITERS[fmt](plan, built)
        if target.exists() or target.is_symlink():
            if built.is_dir() or target.is_dir():
                # Directories cannot be swapped in one rename: move the old one aside first.
                old = target.parent / f".{target.name}.old-{tag}"
                os.replace(target, old)
                os.replace(built, target)
                _remove(old)
            else:
                os.replace(built, target)
        else:
            os.replace(built, target)
    except DsecReplayError:
        raise
    except OSError as err:
        msg = f"cannot write {target}: {err}"
        raise UsageError(msg) from err
    finally:
        _remove(stage)
    return target


def write_run(
    result: SimResult,
    path: Path,
    fmt: str,
    *,
    run_info: dict[str, Any],
    urdf_text: str,
    bodies: Sequence[tuple[str, str | None, float]],
    start_ns: int = DEFAULT_START_NS,
    seed: int = 0,
    camera: bool = False,
    force: bool = False,
) -> Path:
    """Write a simulated run as a real recording and return its path.

    Args:
        result: the simulated run (1 kHz frame, int64 ``time_ns`` index from 0).
        path: the recording to create: a ``.bag`` / ``.mcap`` file, or a ROS 2 bag folder.
        fmt: ``bag`` (ROS 1 Noetic), ``ros2`` (ROS 2 bag folder, mcap storage, version 9) or
            ``mcap`` (plain MCAP, ros2 profile, cdr).
        run_info: JSON-able facts about the run (scenario, controller, trial, seed, drawn
            parameters, model); ``tool_version``, a ``recorder`` entry and the body model
            (``humans``, ``objects``: :func:`~dsec_replay.sim.run_plan.body_info` of
            ``bodies``) are added when absent.
        urdf_text: the model's URDF (``/robot_description``; its fixed joints give ``/tf_static``).
        bodies: (name, ISO region id or None, radius (m)) of every tracked body: human parts
            (region set) go to ``/human/<name>``, objects (region None) to ``/objects/<name>``.
        start_ns: wall-clock time of the first control step (ns since the epoch).
        seed: seed of the sensor noise and of the tracking dropouts.
        camera: add a 15 Hz ``/camera/image/compressed`` topic of ~60 kB random "JPEG" bytes.
        force: replace an existing ``path``.

    Raises:
        UsageError: unknown ``fmt``, missing frame column, unwritable output.
        OutputExistsError: ``path`` exists and ``force`` is False.
    """
    if fmt not in _WRITERS:
        msg = f"unknown recording format {fmt!r}; expected one of {', '.join(FORMATS)}"
        raise UsageError(msg)
    target = Path(path)
    if (target.exists() or target.is_symlink()) and not force:
        msg = f"{target} exists (use force to replace it)"
        raise OutputExistsError(msg)
    plan = plan_run(result, run_info=run_info, urdf_text=urdf_text, bodies=bodies, start_ns=start_ns, seed=seed, camera=camera)
    return write_plan(plan, target, fmt, force=force)

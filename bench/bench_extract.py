"""Extraction benchmark: the physics topics of a large simulated recording into numpy columns.

Generates (``bench/gen_recording.py``: the simulator's recorder, every ``ridgeback-6dof`` topic
at its real rate, plus a 15 Hz camera topic of ``--camera-kb`` kB) a ROS 1 bag and a ROS 2 MCAP
of ``--seconds`` s in a temporary folder, then reads the role topics (joint states, wrench,
odometry, IMU, TF, twist, poses, controller state) with, per format:

* ``anyreader``: rosbags ``AnyReader`` + ``deserialize`` of every message (the baseline);
* ``dataframe``: ``rosbags-dataframe`` ``get_dataframe`` per topic (its numeric keys);
* ``rerun``: rerun-sdk 0.41 ``rerun.chunk.McapReader(...).stream().to_chunks()`` (MCAP only);
* ``ours-columns``: :func:`dsec_replay.io.bulk.read_bulk` (decoded numpy columns);
* ``ours-streams``: :func:`dsec_replay.io.streams.extract_streams` end to end (columns, time
  base, sorting, TF buffer: what ``analyze`` waits for);
* ``ours-nobulk``: the same with ``bulk=False``: every message through rosbags (the path
  before issue 11, and the reference the bulk path is tested against).

Readers alternate, ``--repeat`` rounds, best time kept; msg/s and the ratio to ``anyreader``
measured in the same run are printed, on process CPU time (``time.process_time``: on a machine
shared with other jobs, wall time swings 2-3x between rounds; CPU time much less; rerun's
reader decodes on Rust threads, which CPU time counts too) and on wall time. Usage::

    .venv/bin/python bench/bench_extract.py --seconds 180 --camera-kb 60 --repeat 3
"""

from __future__ import annotations

import argparse
import importlib.util
import sys
import tempfile
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

DF_KEYS = {
    "sensor_msgs/msg/JointState": ["position", "velocity", "effort"],
    "geometry_msgs/msg/WrenchStamped": [f"wrench.{f}.{a}" for f in ("force", "torque") for a in "xyz"],
    "nav_msgs/msg/Odometry": ["pose.pose.position.x", "pose.pose.position.y", "pose.pose.orientation.z",
                              "pose.pose.orientation.w", "twist.twist.linear.x", "twist.twist.angular.z"],
    "sensor_msgs/msg/Imu": [f"{f}.{a}" for f in ("angular_velocity", "linear_acceleration") for a in "xyz"],
    "geometry_msgs/msg/PoseStamped": [f"pose.position.{a}" for a in "xyz"],
    "geometry_msgs/msg/Twist": ["linear.x", "linear.y", "angular.z"],
    "tf2_msgs/msg/TFMessage": ["transforms"],
}  # fmt: skip


def _roles(path: Path) -> tuple[list[str], int, dict[str, str]]:
    from dsec_replay.io.profile import load_profile
    from dsec_replay.io.readers import open_recording
    from dsec_replay.io.roles import resolve_roles

    with open_recording(path) as rec:
        matches = resolve_roles(load_profile(), rec)
        topics = sorted({m.topic for m in matches.values() if m.topic and m.how != "missing"}
                        - {"/robot_description", "/run_info"})  # fmt: skip
        return topics, sum(rec.topics[t].count for t in topics), {t: rec.topics[t].msgtype for t in topics}


def run_anyreader(path: Path, topics: list[str]) -> None:
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    with AnyReader([path], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as r:
        conns = [c for c in r.connections if c.topic in topics]
        for c, _t, raw in r.messages(connections=conns):
            r.deserialize(raw, c.msgtype)


def run_dataframe(path: Path, topics: list[str], types: dict[str, str]) -> None:
    from rosbags.dataframe import get_dataframe
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    with AnyReader([path], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as r:
        for t in topics:
            keys = DF_KEYS.get(types[t])
            if keys is None:  # controller state: its scalar fields
                msgdef = r.typestore.fielddefs[types[t]][1]
                keys = [n for n, d in msgdef if d[0] == 1 and d[1][0] != "string"]
            get_dataframe(r, t, keys)


def run_rerun(path: Path, topics: list[str]) -> None:
    import rerun as rr

    reader = rr.chunk.McapReader(path, include_topic_regex=[f"^{t}$" for t in topics], decoders=["ros2msg"])
    reader.stream().to_chunks()


def run_columns(path: Path, topics: list[str]) -> None:
    from dsec_replay.io.bulk import read_bulk
    from dsec_replay.io.readers import open_recording

    kept: list[Any] = []

    def keep(_topic: str, piece: Any) -> bool:
        kept.append(piece)
        return True

    with open_recording(path) as rec:
        left = read_bulk(rec, set(topics), keep)
        for m in rec.messages(sorted(left)):
            kept.append(m)


def run_streams(path: Path, topics: list[str], bulk: bool = True) -> None:
    from dsec_replay.io.profile import load_profile
    from dsec_replay.io.readers import open_recording
    from dsec_replay.io.roles import resolve_roles
    from dsec_replay.io.streams import extract_streams

    with open_recording(path) as rec:
        extract_streams(rec, resolve_roles(load_profile(), rec), bulk=bulk)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=180.0)
    ap.add_argument("--camera-kb", type=float, default=60.0)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--keep", type=Path, default=None, help="folder to write (and keep) the recordings in")
    ap.add_argument("--readers", default=None, help="comma-separated readers to run (default: all; anyreader always)")
    ap.add_argument("--formats", default="bag,mcap", help="comma-separated formats: bag, mcap")
    args = ap.parse_args()
    from gen_recording import generate  # type: ignore[import-not-found]

    with tempfile.TemporaryDirectory(dir="/tmp") as tmp:
        folder = args.keep or Path(tmp)
        folder.mkdir(parents=True, exist_ok=True)
        for name in [f"run.{f}" for f in args.formats.split(",")]:
            path = folder / name
            if not path.exists():
                generate(path, args.seconds, args.camera_kb)
            topics, n, types = _roles(path)
            readers: dict[str, Callable[[], None]] = {
                "anyreader": partial(run_anyreader, path, topics),
                "dataframe": partial(run_dataframe, path, topics, types),
                "ours-columns": partial(run_columns, path, topics),
                "ours-streams": partial(run_streams, path, topics),
                "ours-nobulk": partial(run_streams, path, topics, False),
            }
            if name.endswith(".mcap"):
                readers["rerun"] = partial(run_rerun, path, topics)
            if importlib.util.find_spec("rosbags.dataframe") is None:
                print("rosbags-dataframe is not installed (the bench extra): its reader is skipped")
                del readers["dataframe"]
            if args.readers:
                chosen = {"anyreader", *args.readers.split(",")}
                readers = {k: v for k, v in readers.items() if k in chosen}
            best = dict.fromkeys(readers, float("inf"))
            wall = dict.fromkeys(readers, float("inf"))
            for _ in range(args.repeat):
                for key, fn in readers.items():
                    c0, t0 = time.process_time(), time.perf_counter()
                    fn()
                    best[key] = min(best[key], time.process_time() - c0)
                    wall[key] = min(wall[key], time.perf_counter() - t0)
            size_mb = path.stat().st_size / 1e6
            print(f"{name}: {size_mb:.0f} MB, {n} messages on {len(topics)} physics topics (best of {args.repeat})")
            print(f"  {'reader':<13} {'cpu s':>7} {'msg/cpu-s':>10} {'ratio':>7}   {'wall s':>7} {'ratio':>7}")
            for key in readers:
                c, w = best[key], wall[key]
                print(f"  {key:<13} {c:7.2f} {n / c:>10.0f} {best['anyreader'] / c:6.2f}x   {w:7.2f} {wall['anyreader'] / w:6.2f}x")


if __name__ == "__main__":
    main()

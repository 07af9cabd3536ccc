"""Ingestion benchmark: extract the physics columns from a large ROS 1 bag.

Generates (in a temporary directory, deleted afterwards unless ``--keep``) a ROS 1 bag of
about ``--size-mb`` MB: ``/joint_states`` (sensor_msgs/JointState, 9 joints, 500 Hz),
``/wrist_ft`` (geometry_msgs/WrenchStamped, 1 kHz), ``/odometry/filtered`` (nav_msgs/Odometry,
50 Hz) and a filler ``/camera/image/compressed`` (sensor_msgs/CompressedImage of random bytes,
30 Hz) sized to reach the target. Then, each in a fresh subprocess (so peak RSS is per reader,
page cache warmed first), it extracts joint positions/velocities/efforts (rad, rad/s, N·m),
the wrench (N, N·m) and the odometry pose/twist (m, rad, m/s, rad/s) into numpy arrays with

* ``ours``: ``dsec_replay.io.readers.open_recording(...).messages(topics)``;
* ``rosbags``: ``rosbags.highlevel.AnyReader`` + ``typestore.deserialize_ros1`` of the same
  topics (``reader.messages(connections=...)``).

Each reader runs ``--repeat`` times, alternating; the best time is kept. Prints messages/s for both, the ratio, and peak RSS (``VmHWM`` of each worker, ``resource.getrusage`` as a fallback).

Usage::

    .venv/bin/python bench/bench_ingest.py --size-mb 300
    .venv/bin/python bench/bench_ingest.py --size-mb 5     # smoke run
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
from procstat import status_mb  # bench/: this script's folder

TOPICS = ["/joint_states", "/wrist_ft", "/odometry/filtered"]
JOINTS = [f"arm_joint_{i}" for i in range(1, 7)] + ["front_rocker", "finger_left", "finger_right"]
START_NS = 1_700_000_000_000_000_000


def generate(path: Path, size_mb: float) -> dict[str, int]:
    """Write the benchmark bag; returns topic -> message count."""
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC)
    T = store.types
    Header, Time = T["std_msgs/msg/Header"], T["builtin_interfaces/msg/Time"]
    Vec, Quat = T["geometry_msgs/msg/Vector3"], T["geometry_msgs/msg/Quaternion"]
    duration_s = max(1.0, size_mb / 5.0)  # ~5 MB/s, mostly the filler images
    physics_bps = 500 * 420 + 1000 * 110 + 50 * 730  # approx. serialized bytes per second
    image_bytes = max(1000, int((size_mb * 1e6 / duration_s - physics_bps) / 30))
    rng = np.random.default_rng(7)
    noise = rng.integers(0, 256, size=image_bytes + (1 << 16), dtype=np.uint8)

    def header(ns: int, frame: str) -> Any:
        return Header(seq=0, stamp=Time(sec=ns // 10**9, nanosec=ns % 10**9), frame_id=frame)

    events: list[tuple[int, int, str]] = []
    for topic, rate in (("/joint_states", 500), ("/wrist_ft", 1000), ("/odometry/filtered", 50),
                        ("/camera/image/compressed", 30)):
        n = int(duration_s * rate)
        period = 10**9 // rate
        events.extend((START_NS + i * period, i, topic) for i in range(n))
    events.sort()
    counts: dict[str, int] = {}
    types = {
        "/joint_states": "sensor_msgs/msg/JointState",
        "/wrist_ft": "geometry_msgs/msg/WrenchStamped",
        "/odometry/filtered": "nav_msgs/msg/Odometry",
        "/camera/image/compressed": "sensor_msgs/msg/CompressedImage",
    }
    with Writer(path) as w:
        conns = {t: w.add_connection(t, m, typestore=store) for t, m in types.items()}
        for ns, i, topic in events:
            t = (ns - START_NS) / 1e9
            if topic == "/joint_states":
                q = np.array([math.sin(t + k) for k in range(9)])
                msg = T["sensor_msgs/msg/JointState"](
                    header=header(ns, "base_link"), name=JOINTS, position=q, velocity=np.cos(q), effort=2 * q
                )
            elif topic == "/wrist_ft":
                msg = T["geometry_msgs/msg/WrenchStamped"](
                    header=header(ns, "ft"),
                    wrench=T["geometry_msgs/msg/Wrench"](force=Vec(x=t, y=1.0, z=-9.81), torque=Vec(x=0.1, y=0.0, z=t)),
                )
            elif topic == "/odometry/filtered":
                pose = T["geometry_msgs/msg/Pose"](
                    position=T["geometry_msgs/msg/Point"](x=0.2 * t, y=0.0, z=0.0),
                    orientation=Quat(x=0.0, y=0.0, z=math.sin(0.05 * t), w=math.cos(0.05 * t)),
                )
                msg = T["nav_msgs/msg/Odometry"](
                    header=header(ns, "odom"),
                    child_frame_id="base_link",
                    pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=np.zeros(36)),
                    twist=T["geometry_msgs/msg/TwistWithCovariance"](
                        twist=T["geometry_msgs/msg/Twist"](linear=Vec(x=0.2, y=0.0, z=0.0), angular=Vec(x=0.0, y=0.0, z=0.1)),
                        covariance=np.zeros(36),
                    ),
                )
            else:
                off = (i * 7919) % (1 << 16)
                msg = T["sensor_msgs/msg/CompressedImage"](
                    header=header(ns, "camera"), format="jpeg", data=noise[off : off + image_bytes]
                )
            w.write(conns[topic], ns, store.serialize_ros1(msg, types[topic]))
            counts[topic] = counts.get(topic, 0) + 1
    return counts


class Columns:
    """Accumulates the physics columns (lists, then numpy arrays)."""

    def __init__(self) -> None:
        self.js_t: list[int] = []
        self.q: list[Any] = []
        self.dq: list[Any] = []
        self.tau: list[Any] = []
        self.w_t: list[int] = []
        self.wrench: list[tuple[float, ...]] = []
        self.o_t: list[int] = []
        self.odom: list[tuple[float, ...]] = []

    def add(self, topic: str, t: int, msg: Any) -> None:
        if topic == "/joint_states":
            self.js_t.append(t)
            self.q.append(msg.position)
            self.dq.append(msg.velocity)
            self.tau.append(msg.effort)
        elif topic == "/wrist_ft":
            f, m = msg.wrench.force, msg.wrench.torque
            self.w_t.append(t)
            self.wrench.append((f.x, f.y, f.z, m.x, m.y, m.z))
        else:
            p, o = msg.pose.pose.position, msg.pose.pose.orientation
            v, w = msg.twist.twist.linear, msg.twist.twist.angular
            self.o_t.append(t)
            self.odom.append((p.x, p.y, p.z, o.x, o.y, o.z, o.w, v.x, v.y, w.z))

    def finish(self) -> dict[str, Any]:
        return {
            "q": np.asarray(self.q, dtype=float),
            "dq": np.asarray(self.dq, dtype=float),
            "tau": np.asarray(self.tau, dtype=float),
            "wrench": np.asarray(self.wrench, dtype=float),
            "odom": np.asarray(self.odom, dtype=float),
            "n": len(self.js_t) + len(self.w_t) + len(self.o_t),
        }


def run_ours(bag: Path) -> dict[str, Any]:
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from dsec_replay.io.readers import open_recording

    cols = Columns()
    t0 = time.perf_counter()
    with open_recording(bag) as rec:
        for m in rec.messages(TOPICS):
            cols.add(m.topic, m.log_time_ns, m.msg)
    out = cols.finish()
    return {"seconds": time.perf_counter() - t0, **_summary(out)}


def run_rosbags(bag: Path) -> dict[str, Any]:
    from rosbags.highlevel import AnyReader

    cols = Columns()
    t0 = time.perf_counter()
    with AnyReader([bag]) as reader:
        conns = [c for c in reader.connections if c.topic in TOPICS]
        store = reader.typestore
        for conn, t, raw in reader.messages(connections=conns):
            cols.add(conn.topic, t, store.deserialize_ros1(raw, conn.msgtype))
    out = cols.finish()
    return {"seconds": time.perf_counter() - t0, **_summary(out)}


def _summary(out: dict[str, Any]) -> dict[str, Any]:
    return {
        "messages": out["n"],
        "checksum": float(out["q"].sum() + out["wrench"].sum() + out["odom"].sum() + out["tau"].sum()),
        "peak_rss_mb": _peak_rss_mb(),
    }


def _peak_rss_mb() -> float:
    """This process's peak resident set, MB (VmHWM: unlike ru_maxrss, not inherited from the
    parent across fork/exec); ru_maxrss where /proc is absent."""
    peak = status_mb().get("VmHWM")
    return peak if peak is not None else resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size-mb", type=float, default=300.0, help="approximate bag size, MB")
    ap.add_argument("--repeat", type=int, default=3, help="runs per reader (alternating); best time kept")
    ap.add_argument("--keep", type=Path, default=None, help="write the bag here and keep it")
    ap.add_argument("--worker", choices=["ours", "rosbags"], help=argparse.SUPPRESS)
    ap.add_argument("--bag", type=Path, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        res = run_ours(args.bag) if args.worker == "ours" else run_rosbags(args.bag)
        print(json.dumps(res))
        return
    with tempfile.TemporaryDirectory(prefix="dsec_bench_") as tmp:
        bag = args.keep or Path(tmp) / "bench.bag"
        t0 = time.perf_counter()
        counts = generate(bag, args.size_mb)
        size = bag.stat().st_size
        print(f"generated {bag.name}: {size / 1e6:.1f} MB in {time.perf_counter() - t0:.1f} s; {counts}")
        with open(bag, "rb") as fh:  # warm the page cache for both readers alike
            while fh.read(1 << 24):
                pass
        results: dict[str, dict[str, Any]] = {}
        for _ in range(max(1, args.repeat)):
            for who in ("rosbags", "ours"):
                proc = subprocess.run(
                    [sys.executable, __file__, "--worker", who, "--bag", str(bag)],
                    capture_output=True, text=True, check=True, env={**os.environ, "PYTHONHASHSEED": "0"},
                )
                res = json.loads(proc.stdout.strip().splitlines()[-1])
                if who not in results or res["seconds"] < results[who]["seconds"]:
                    results[who] = res
        for who, r in results.items():
            rate = r["messages"] / r["seconds"]
            print(f"{who:8s}: {r['messages']} physics messages in {r['seconds']:.2f} s = {rate / 1e3:.1f} k msg/s, "
                  f"peak RSS {r['peak_rss_mb']:.0f} MB")
        a, b = results["ours"], results["rosbags"]
        assert a["messages"] == b["messages"], "the readers disagree on the message count"
        assert abs(a["checksum"] - b["checksum"]) <= 1e-6 * max(1.0, abs(b["checksum"])), "values differ"
        print(f"ratio ours/rosbags (msg/s): {(a['messages'] / a['seconds']) / (b['messages'] / b['seconds']):.2f}; "
              "same messages and values")


if __name__ == "__main__":
    main()

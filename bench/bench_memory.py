"""Peak RSS of ``analyze`` against file size: three recordings of the same duration whose
camera topic (15 Hz) carries images of different sizes, so that only the file size changes.

The recordings are generated with ``bench/gen_recording.py`` (the simulator's recorder) in a
temporary folder under /tmp (deleted afterwards; mind ``df -h /tmp``: the largest is ~2 GB).
Each ``analyze`` runs in a fresh process under ``/usr/bin/time -v`` (maximum resident set size);
``inspect`` of the largest file is measured too. Sampled every 10 ms, the largest process's
resident set at its peak is split into anonymous memory (what the run allocated, which the
file size must not move) and file-backed pages (the shared libraries: how much of them is
resident depends on the kernel, see :class:`Peak`). Usage::

    .venv/bin/python bench/bench_memory.py --seconds 30 --sizes-mb 100,500,2000
    .venv/bin/python bench/bench_memory.py --counterfactual      # with the re-simulations
    .venv/bin/python bench/bench_memory.py --counterfactual --timeline   # analyze's defaults
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from procstat import status_mb  # bench/: this script's folder

ROOT = Path(__file__).resolve().parents[1]


def _descendants(pid: int) -> list[int]:
    try:
        with open(f"/proc/{pid}/task/{pid}/children") as fh:
            kids = [int(k) for k in fh.read().split()]
    except OSError:
        return []
    return kids + [d for k in kids for d in _descendants(k)]


@dataclass
class Peak:
    """Peak RSS of a command's largest process (``/usr/bin/time``: exact) and, sampled every
    10 ms, how that process's resident set splits at its largest sample: anonymous memory (what
    it allocated) and file-backed pages (its shared libraries' code and data, counted as far as
    the kernel has mapped them: that depends on the kernel and the disk's readahead, not on the
    run. On a machine with Linux 6.18, large folios and an 8 MB readahead, ``import numba`` alone
    leaves 77 MB of libllvmlite.so's 82 MB of code resident)."""

    rss_mb: float
    wall_s: float
    code: int
    anon_mb: float = float("nan")
    file_mb: float = float("nan")


def _peak_mb(cmd: list[str], tree: Path = ROOT) -> Peak:
    """Peak RSS of one command under /usr/bin/time -v, importing the project from ``tree``."""
    env = dict(os.environ, PYTHONPATH=str(tree))
    t0 = time.perf_counter()
    # in the tree: ``python -m`` puts the working folder first on sys.path (PYTHONPATH alone would
    # leave the caller's checkout imported when the benchmark is started from it)
    with tempfile.TemporaryFile("w+") as err:
        proc = subprocess.Popen(["/usr/bin/time", "-v", *cmd], stdout=subprocess.DEVNULL, stderr=err, text=True,
                                env=env, cwd=tree)  # fmt: skip
        best: dict[str, float] = {}
        while proc.poll() is None:
            for pid in _descendants(proc.pid):
                now = status_mb(pid)
                if now.get("VmRSS", 0.0) > best.get("VmRSS", 0.0):
                    best = now
            time.sleep(0.01)
        wall = time.perf_counter() - t0
        err.seek(0)
        text = err.read()
    m = re.search(r"Maximum resident set size \(kbytes\): (\d+)", text)
    return Peak(int(m.group(1)) / 1024 if m else float("nan"), wall, proc.returncode,
                best.get("RssAnon", float("nan")), best.get("RssFile", float("nan")))  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=30.0, help="duration of every recording (s)")
    ap.add_argument("--sizes-mb", default="100,500,2000", help="target file sizes (MB)")
    ap.add_argument("--counterfactual", action="store_true", help="analyze with the re-simulations")
    ap.add_argument("--timeline", action="store_true", help="analyze with the Rerun timeline (the default of analyze)")
    ap.add_argument("--format", default="bag", choices=("bag", "mcap"))
    ap.add_argument("--baseline", type=Path, default=None,
                    help="another checkout (e.g. the main tree) measured on the same files, side by side")
    args = ap.parse_args()
    from gen_recording import generate  # type: ignore[import-not-found]

    py = sys.executable
    frames = args.seconds * 15
    rows = []
    with tempfile.TemporaryDirectory(dir="/tmp", prefix="bench_memory_") as tmp:
        for target in [float(s) for s in args.sizes_mb.split(",")]:
            physics_mb = 0.8 * args.seconds  # ~0.8 MB/s of physics topics (measured: 49 MB per 60 s)
            kb = max(1.0, (target - physics_mb) * 1000 / frames)
            path = Path(tmp) / f"run_{int(target)}.{args.format}"
            generate(path, args.seconds, kb)
            size = path.stat().st_size / 1e6
            cmd = [py, "-m", "dsec_replay_cli", "analyze", str(path), "--force", "--out", str(Path(tmp) / "out")]
            if not args.timeline:
                cmd.append("--no-rerun")
            if not args.counterfactual:
                cmd.append("--no-counterfactual")
            peak = _peak_mb(cmd)
            ins = _peak_mb([py, "-m", "dsec_replay_cli", "inspect", str(path)])
            base = _peak_mb(cmd, args.baseline) if args.baseline else None
            rows.append((size, peak, ins, base))
            path.unlink()
    what = "analyze" + ("" if args.counterfactual else " --no-counterfactual") + ("" if args.timeline else " --no-rerun")
    print(f"{what}, {args.seconds:.0f} s recordings ({args.format}), peak RSS against file size")
    print("(anon / mapped: the largest process's resident set at its largest 10 ms sample, anonymous and "
          "file-backed: the shared libraries)")  # fmt: skip
    print(f"{'file MB':>8} {'analyze MB':>11} {'anon MB':>8} {'mapped MB':>10} {'wall s':>7} {'exit':>5} {'inspect MB':>11} "
          f"{'baseline MB':>12} {'anon MB':>8} {'mapped MB':>10}")  # fmt: skip
    nan = float("nan")
    for size, peak, ins, base in rows:
        b = base or Peak(nan, nan, 0)
        print(f"{size:>8.0f} {peak.rss_mb:>11.0f} {peak.anon_mb:>8.0f} {peak.file_mb:>10.0f} {peak.wall_s:>7.1f} "
              f"{peak.code:>5} {ins.rss_mb:>11.0f} {b.rss_mb:>12.0f} {b.anon_mb:>8.0f} {b.file_mb:>10.0f}")  # fmt: skip
    if len(rows) > 1:
        print(f"growth: {rows[-1][1].rss_mb / rows[0][1].rss_mb:.2f}x peak RSS "
              f"({rows[-1][1].anon_mb / rows[0][1].anon_mb:.2f}x anonymous) for {rows[-1][0] / rows[0][0]:.1f}x file size")  # fmt: skip


if __name__ == "__main__":
    main()

"""``inspect`` benchmark: counts and rates from the index against the decoding path (``--stamps``).

Both run in this process on the same recording (default: the largest bundled fixture), each
``--repeat`` times, alternating, after one warm-up of each (page cache, type definitions); the
best time of each is kept. Prints both times and the ratio, and checks that both report the same
counts. Also prints the wall time of ``dsec-replay --help`` (median of 5 fresh subprocesses).

Usage::

    .venv/bin/python bench/bench_inspect.py
    .venv/bin/python bench/bench_inspect.py fixtures/ee_hand_dsec_t000.bag --repeat 10
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _largest() -> Path:
    fixtures = ROOT / "fixtures"
    candidates = [p for p in fixtures.iterdir() if p.suffix in (".bag", ".mcap") or p.is_dir()]

    def size(p: Path) -> int:
        return sum(f.stat().st_size for f in p.rglob("*") if f.is_file()) if p.is_dir() else p.stat().st_size

    return max(candidates, key=size)


def _help_wall_s(runs: int = 5) -> float:
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "dsec_replay_cli", "--help"], cwd=ROOT, check=True,
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("path", nargs="?", type=Path, help="recording (default: the largest fixture)")
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    from dsec_replay.io.inspect import inspect_paths

    path = args.path or _largest()
    best = {False: float("inf"), True: float("inf")}
    counts = {}
    for i in range(args.repeat + 1):
        for stamps in (False, True):
            t0 = time.perf_counter()
            rep = inspect_paths([path], stamps=stamps).document["files"][0]
            dt = time.perf_counter() - t0
            if rep.get("error"):
                raise SystemExit(f"{path}: {rep['error']}")
            counts[stamps] = [(t["topic"], t["count"], t["decoded"]) for t in rep["topics"]]
            if i:  # the first round warms up
                best[stamps] = min(best[stamps], dt)
    if counts[False] != counts[True]:
        raise SystemExit("the index path and the decoding path report different counts")
    n = sum(c for _t, c, _d in counts[False])
    print(f"inspect {path.name}: {n} messages")
    print(f"  index (default):  {best[False] * 1e3:8.1f} ms")
    print(f"  --stamps (decode): {best[True] * 1e3:7.1f} ms")
    print(f"  ratio --stamps / index: {best[True] / best[False]:.1f}x")
    print(f"dsec-replay --help: {_help_wall_s():.3f} s wall (median of 5 subprocesses)")


if __name__ == "__main__":
    main()

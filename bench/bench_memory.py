"""Peak RSS of ``analyze`` against file size: three recordings of the same duration whose
camera topic (15 Hz) carries images of different sizes, so that only the file size changes.

The recordings are generated with ``bench/gen_recording.py`` (the simulator's recorder) in a
temporary folder under /tmp (deleted afterwards; mind ``df -h /tmp``: the largest is ~2 GB).
Each ``analyze`` runs in a fresh process under ``/usr/bin/time -v`` (maximum resident set size);
``inspect`` of the largest file is measured too. Usage::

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
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
ROOT = Path(__file__).resolve().parents[1]


def _peak_mb(cmd: list[str], tree: Path = ROOT) -> tuple[float, float, int]:
    """(peak RSS MB, wall s, exit code) of one command under /usr/bin/time -v, importing the
    project from ``tree``."""
    env = dict(os.environ, PYTHONPATH=str(tree))
    t0 = time.perf_counter()
    # in the tree: ``python -m`` puts the working folder first on sys.path (PYTHONPATH alone would
    # leave the caller's checkout imported when the benchmark is started from it)
    res = subprocess.run(["/usr/bin/time", "-v", *cmd], capture_output=True, text=True, env=env, check=False, cwd=tree)
    wall = time.perf_counter() - t0
    m = re.search(r"Maximum resident set size \(kbytes\): (\d+)", res.stderr)
    return (int(m.group(1)) / 1024 if m else float("nan")), wall, res.returncode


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
            peak, wall, rc = _peak_mb(cmd)
            ins, _w, _rc = _peak_mb([py, "-m", "dsec_replay_cli", "inspect", str(path)])
            base = _peak_mb(cmd, args.baseline)[0] if args.baseline else float("nan")
            rows.append((size, peak, wall, rc, ins, base))
            path.unlink()
    what = "analyze" + ("" if args.counterfactual else " --no-counterfactual") + ("" if args.timeline else " --no-rerun")
    print(f"{what}, {args.seconds:.0f} s recordings ({args.format}), peak RSS against file size")
    print(f"{'file MB':>8} {'analyze MB':>11} {'wall s':>7} {'exit':>5} {'inspect MB':>11} {'baseline MB':>12}")
    for size, peak, wall, rc, ins, base in rows:
        print(f"{size:>8.0f} {peak:>11.0f} {wall:>7.1f} {rc:>5} {ins:>11.0f} {base:>12.0f}")
    if len(rows) > 1:
        print(f"growth: {rows[-1][1] / rows[0][1]:.2f}x peak RSS for {rows[-1][0] / rows[0][0]:.1f}x file size")


if __name__ == "__main__":
    main()

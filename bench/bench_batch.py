"""Benchmark: ``report``'s batch over a few fixtures with 1, 2, N jobs, on a Dask LocalCluster,
and with its caches (issue 11 goal 5).

Every row is the command line itself (``dsec-replay report FILES --out DIR --jobs J`` in a
fresh process: start-up, worker imports and the tables included, as users wait for it), and
every figure is a ratio against ``--jobs 1`` measured in the same run (this machine is shared:
absolute times move with the load; the load average is printed before and after):

* ``jobs J``: into a fresh folder with a local process pool of J workers (the per-run and the
  column cache both empty); speed-up = wall(jobs 1) / wall(jobs J), efficiency
  = speed-up / min(J, runs, cores);
* ``jobs 2 uncapped``: the same without the per-worker thread cap (numpy's OpenBLAS keeps one
  thread per core in every worker), to show what the cap buys;
* ``dask N``: a ``dask.distributed.LocalCluster`` on loopback (N worker processes, one thread
  each; its start-up is printed apart and not in the wall time);
* ``per-run cache``: the same batch again (every ``metrics.json`` reused);
* ``other law, columns cached`` / ``other law, no column cache``: the batch with another energy
  bound (``e_max_j``), every run recomputed, with the run tables from the column cache or read
  from the recordings again.

Also printed: every run's own seconds (their sum is the work a perfect pool divides) and the
time between the last run's end and the command's exit (the parent's serial tables and figure).

Usage: ``python bench/bench_batch.py [--files F ...] [--jobs 1,2,4] [--no-counterfactual]
[--no-dask]``; the default files are four short fixtures (``fixtures/``, ``make fixtures``).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_FILES = ("platform_foot_bec_t000.mcap", "platform_foot_dsec_t000.mcap", "elbow_body_bec_t000_ros2",
                 "elbow_body_dsec_t000_ros2")  # fmt: skip
#: ``python -c`` prefix of the uncapped row: every worker keeps one BLAS thread per core.
UNCAPPED = "import os, dsec_replay.batch.runner as r; r.worker_threads = lambda w: len(os.sched_getaffinity(0)); "


def _cores() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def report(paths: Sequence[Path], out: Path, extra: Sequence[str] = (), prefix: str = "") -> dict[str, float]:
    """Run ``dsec-replay report`` in a fresh process; its wall time (s), cache and column hits,
    the runs' own seconds and the seconds after the last run (tables and figure)."""
    code = prefix + "import sys; from dsec_replay_cli.entry import main; sys.argv[0] = 'dsec-replay'; main()"
    cmd = [sys.executable, "-c", code, "report", *map(str, paths), "--out", str(out), "--force", *extra]
    start = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False, cwd=ROOT)
    wall = time.perf_counter() - start
    if proc.returncode != 0:
        raise SystemExit(f"bench_batch: {' '.join(cmd[3:])} failed:\n{proc.stderr[-2000:]}")
    doc = json.loads((out / "table.json").read_text())
    runs = doc["meta"]["runs"] if "meta" in doc else doc["runs"]
    return {"wall": wall, "cached": sum(bool(r["cached"]) for r in runs),
            "columns": len(re.findall(r"columns from cache", proc.stderr)),
            "work": sum(float(r["seconds"]) for r in runs if not r["cached"]),
            "batch": float(doc.get("wall_s", doc.get("meta", {}).get("wall_s", 0.0)))}  # fmt: skip


def _row(label: str, r: dict[str, float], base_s: float, workers: int, runs: int) -> str:
    speed = base_s / r["wall"]
    eff = speed / max(1, min(workers, runs, _cores()))
    return (f"| {label:<30} | {r['wall']:8.1f} | {speed:7.2f}x | {eff:5.2f} | {r['work']:8.1f} | {r['batch']:9.1f} |"
            f" {int(r['cached']):6d} | {int(r['columns']):11d} |")  # fmt: skip


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--files", nargs="*", default=[str(ROOT / "fixtures" / f) for f in DEFAULT_FILES])
    parser.add_argument("--jobs", default=f"1,2,{max(2, _cores())}", help="comma separated job counts")
    parser.add_argument("--no-counterfactual", action="store_true", help="skip the re-simulations (quick)")
    parser.add_argument("--no-dask", action="store_true", help="skip the LocalCluster row")
    parser.add_argument("--no-uncapped", action="store_true", help="skip the row without the thread cap")
    args = parser.parse_args(argv)
    paths = [Path(f).resolve() for f in args.files]
    missing = [str(p) for p in paths if not p.exists()]
    if missing:
        raise SystemExit(f"bench_batch: missing {', '.join(missing)} (run `make fixtures`)")
    job_counts = [1, *(j for j in dict.fromkeys(int(x) for x in args.jobs.split(",")) if j != 1)]
    work = Path(tempfile.mkdtemp(prefix="bench_batch."))
    base = ["--no-counterfactual"] if args.no_counterfactual else []
    law = work / "other_law.toml"
    law.write_text("[law]\ne_max_j = 2.0\n")
    print(f"# bench_batch: {len(paths)} recording(s), {_cores()} core(s) available, "
          f"counterfactual={not args.no_counterfactual}, load average {os.getloadavg()}")  # fmt: skip
    print(f"# files: {', '.join(p.name for p in paths)}")
    print("| configuration                  | wall (s) | speed-up | eff.  | runs (s) | batch (s) | cached | columns hit |")
    print("|--------------------------------|----------|----------|-------|----------|-----------|--------|-------------|")
    base_s = 0.0
    for jobs in job_counts:
        r = report(paths, work / f"jobs{jobs}", [*base, "--jobs", str(jobs)])
        base_s = base_s or r["wall"]
        print(_row(f"jobs {jobs}", r, base_s, jobs, len(paths)), flush=True)
    if not args.no_uncapped:
        r = report(paths, work / "uncapped", [*base, "--jobs", "2"], prefix=UNCAPPED)
        print(_row("jobs 2, threads uncapped", r, base_s, 2, len(paths)), flush=True)
    if not args.no_dask:
        from distributed import LocalCluster

        n = max(job_counts)
        t0 = time.perf_counter()
        with LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                          dashboard_address=None) as cluster:  # fmt: skip
            startup = time.perf_counter() - t0
            r = report(paths, work / "dask", [*base, "--executor", "dask", "--scheduler", cluster.scheduler_address])
        print(_row(f"dask LocalCluster, {n} workers", r, base_s, n, len(paths)), flush=True)
        print(f"# LocalCluster start-up {startup:.1f} s (not in its wall time)")
    r = report(paths, work / "jobs1", [*base, "--jobs", "1"])
    print(_row("again: per-run cache", r, base_s, 1, len(paths)), flush=True)
    r = report(paths, work / "jobs1", [*base, "--jobs", "1", "--config", str(law)])
    print(_row("other law: columns cached", r, base_s, 1, len(paths)), flush=True)
    r = report(paths, work / "nocolumns", [*base, "--jobs", "1", "--config", str(law), "--no-column-cache"])
    print(_row("other law: no column cache", r, base_s, 1, len(paths)), flush=True)
    print(f"# load average after: {os.getloadavg()}; scratch folder {work}")


if __name__ == "__main__":
    main()

"""Benchmark: ``report``'s batch over a few fixtures with 1, 2, N jobs, on a Dask LocalCluster,
and with its caches (issue 11 goal 5).

Every row is the command line itself (``dsec-replay report FILES --out DIR --jobs J`` in a
fresh process: start-up, worker imports and the tables included, as users wait for it), and
every figure is a ratio against ``--jobs 1`` measured in the same run (this machine is shared:
absolute times move with the load; the load average is printed before and after). With
``--repeat R`` the configurations interleave in each of R rounds and the fastest round of each
counts (a load that comes and goes then hits every configuration alike). ``CPU (s)`` is what the
command's processes (its pool workers included) used: CPU(jobs J) / CPU(jobs 1) is the work the
pool adds (imports per worker, contention), CPU / wall the cores it actually got.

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
  from the recordings again;
* last, per file, the run table read from the recording against from the column cache (in the
  benchmark's process; ``--columns-only`` prints only this).

Also printed: every run's own seconds (``runs``: their sum is the work a perfect pool divides)
and the command's serial part (``serial``: the wall time outside the analysis step, i.e. start-up,
discovery, the tables and the figure).

Usage: ``python bench/bench_batch.py [--files F ...] [--jobs 1,2,4] [--repeat R]
[--no-counterfactual] [--no-dask] [--no-uncapped]``; the default files are four short fixtures (``fixtures/``, ``make fixtures``).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import re
import resource
import shutil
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
    """Run ``dsec-replay report`` in a fresh process (``out`` emptied first): its wall time (s),
    the CPU seconds of the processes it waited for (its pool workers included; not a Dask
    cluster's), cache and column hits, and the runs' own seconds."""
    code = prefix + "import sys; from dsec_replay_cli.entry import main; sys.argv[0] = 'dsec-replay'; main()"
    cmd = [sys.executable, "-c", code, "report", *map(str, paths), "--out", str(out), "--force", *extra]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False, cwd=ROOT)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        raise SystemExit(f"bench_batch: {' '.join(cmd[3:])} failed:\n{proc.stderr[-2000:]}")
    doc = json.loads((out / "table.json").read_text())
    runs = doc["runs"]
    return {"wall": wall, "cpu": (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime),
            "cached": sum(bool(r["cached"]) for r in runs),
            "columns": len(re.findall(r"columns from cache", proc.stderr)),
            "work": sum(float(r["seconds"]) for r in runs if not r["cached"]),
            "serial": wall - float(doc["wall_s"])}  # fmt: skip


def _row(label: str, tries: list[dict[str, float]], base_s: float, workers: int, runs: int) -> str:
    best = min(tries, key=lambda r: r["wall"])
    speed = base_s / best["wall"]
    eff = speed / max(1, min(workers, runs, _cores()))
    walls = "/".join(f"{r['wall']:.1f}" for r in tries)
    cpu = f"{best['cpu']:8.1f}" if best["cpu"] > 1.0 else "     n/a"
    return (f"| {label:<30} | {walls:>15} | {speed:7.2f}x | {eff:5.2f} | {cpu} | {best['cpu'] / best['wall']:6.2f} |"
            f" {best['work']:8.1f} | {best['serial']:10.1f} | {int(best['cached']):6d} | {int(best['columns']):7d} |")  # fmt: skip


def columns(paths: Sequence[Path], work: Path, rounds: int = 3) -> None:
    """Reading a run table from the recording against from the column cache, in this process
    (fastest of ``rounds``; the first read of each file also imports the readers)."""
    from dsec_replay.batch.columns import ColumnCache
    from dsec_replay.loading import read_run_table
    from dsec_replay.options import AnalyzeOptions

    options = AnalyzeOptions()
    print("| run table of          | MB   | rows  | read (s) | from cache (s) | ratio  |")
    print("|-----------------------|------|-------|----------|----------------|--------|")
    for path in paths:
        cache = ColumnCache(work / "columns" / path.name)
        cache.read([path], options)  # stored
        read_s, hit_s = [], []
        for _ in range(rounds):
            t0 = time.perf_counter()
            _, rt = read_run_table([path], options)
            read_s.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            cache.read([path], options)
            hit_s.append(time.perf_counter() - t0)
            assert cache.last == "hit"
        size = sum(f.stat().st_size for f in path.rglob("*")) if path.is_dir() else path.stat().st_size
        print(f"| {path.name[:21]:<21} | {size / 1e6:4.1f} | {len(rt.frame):5d} | {min(read_s):8.3f} | "
              f"{min(hit_s):14.3f} | {min(read_s) / min(hit_s):5.1f}x |")  # fmt: skip


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--files", nargs="*", default=[str(ROOT / "fixtures" / f) for f in DEFAULT_FILES])
    parser.add_argument("--jobs", default=f"1,2,{max(2, _cores())}", help="comma separated job counts")
    parser.add_argument("--repeat", type=int, default=1, help="rounds; the configurations interleave in each")
    parser.add_argument("--no-counterfactual", action="store_true", help="skip the re-simulations (quick)")
    parser.add_argument("--no-dask", action="store_true", help="skip the LocalCluster row")
    parser.add_argument("--no-uncapped", action="store_true", help="skip the row without the thread cap")
    parser.add_argument("--columns-only", action="store_true", help="only the run-table read against the column cache")
    args = parser.parse_args(argv)
    paths = [Path(f).resolve() for f in args.files]
    missing = [str(p) for p in paths if not p.exists()]
    if missing:
        raise SystemExit(f"bench_batch: missing {', '.join(missing)} (run `make fixtures`)")
    job_counts = [1, *(j for j in dict.fromkeys(int(x) for x in args.jobs.split(",")) if j != 1)]
    work = Path(tempfile.mkdtemp(prefix="bench_batch."))
    base = ["--no-counterfactual"] if args.no_counterfactual else []
    if args.columns_only:
        columns(paths, work)
        return
    law = work / "other_law.toml"
    law.write_text("[law]\ne_max_j = 2.0\n")
    print(f"# bench_batch: {len(paths)} recording(s), {_cores()} core(s) available, {args.repeat} round(s), "
          f"counterfactual={not args.no_counterfactual}, load average {os.getloadavg()}")  # fmt: skip
    print(f"# files: {', '.join(p.name for p in paths)}")
    configs: dict[str, tuple[int, list[str], str]] = {f"jobs {j}": (j, [*base, "--jobs", str(j)], "") for j in job_counts}
    if not args.no_uncapped:
        configs["jobs 2, threads uncapped"] = (2, [*base, "--jobs", "2"], UNCAPPED)
    tries: dict[str, list[dict[str, float]]] = {name: [] for name in configs}
    with contextlib.ExitStack() as stack:
        if not args.no_dask:
            from distributed import LocalCluster

            n = max(job_counts)
            t0 = time.perf_counter()
            cluster = stack.enter_context(LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                                       host="127.0.0.1", dashboard_address=None))  # fmt: skip
            print(f"# LocalCluster of {n} workers started in {time.perf_counter() - t0:.1f} s (not in its wall time)")
            dask = f"dask LocalCluster, {n} workers"
            configs[dask] = (n, [*base, "--executor", "dask", "--scheduler", cluster.scheduler_address], "")
            tries[dask] = []
        for _ in range(args.repeat):
            for name, (_, extra, prefix) in configs.items():
                out = work / name.replace(" ", "_").replace(",", "")
                shutil.rmtree(out, ignore_errors=True)
                tries[name].append(report(paths, out, extra, prefix))
    print("| configuration                  | wall (s), each round | speed-up | eff.  | CPU (s)  | CPU/wall | runs (s) | serial (s) "
          "| cached | columns |")
    print("|--------------------------------|-----------------|----------|-------|----------|--------|----------|------------|--------|"
          "---------|")
    base_s = min(r["wall"] for r in tries["jobs 1"])
    for name, (workers, _, _) in configs.items():
        print(_row(name, tries[name], base_s, workers, len(paths)))
    first = work / "jobs_1"
    print(_row("again: per-run cache", [report(paths, first, [*base, "--jobs", "1"])], base_s, 1, len(paths)))
    print(_row("other law: columns cached", [report(paths, first, [*base, "--jobs", "1", "--config", str(law)])],
               base_s, 1, len(paths)))  # fmt: skip
    print(_row("other law: no column cache", [report(paths, work / "nocolumns", [*base, "--jobs", "1", "--config", str(law),
                                                                                  "--no-column-cache"])], base_s, 1, len(paths)))  # fmt: skip
    columns(paths, work)
    print(f"# load average after: {os.getloadavg()}; scratch folder {work}")


if __name__ == "__main__":
    main()

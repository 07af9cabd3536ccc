"""The benchmark entry point of issue 11: every figure against its baseline, measured in one run.

One command; each section runs in its own subprocess (a crash or a leak of one does not touch
the others, and peak RSS is per process) and prints a markdown section; all of them go to
stdout and, with ``--out``, to a file headed by the machine description (cores, CPU model, RAM,
Python, numpy, pinocchio versions, date, load):

* ``sim``: simulated s per wall s per controller, single and batch (``bench/bench_sim.py``, the
  simulator's own benchmark: its reference engine measured in the same run; options picked
  from its ``--help``);
* ``analyze``: ``dsec-replay analyze`` x real time (recording duration / wall time, the process
  from start to exit) on the quick start (``fixtures/ee_hand_dsec_t000.bag``), the ~10 s guidance
  fixture and a long recording generated here with the simulator's recorder (an ee_hand trial's
  1 kHz frame tiled end to end, camera topic on, MCAP); the counterfactual replays (the
  simulator) are split from the rest by the command's own step budget, and ``--compare-with
  TREE`` runs the same commands with another checkout's code (e.g. the main tree) in the same
  run, side by side;
* ``first-run``: the first ``analyze`` after an install (an empty ``NUMBA_CACHE_DIR``: every
  kernel compiled) on the quick start, twice per tree, alternating with the ``--compare-with``
  tree where given; wall and CPU s, and whether the command said it was compiling;
* ``meshes``: ``bench/bench_meshes.py``: closest points between the Panda's collision meshes
  (convex hulls, coal) and a human sphere or capsule, microseconds per query against the
  per-sample reference in the same run (bit-for-bit equality checked);
* ``extract`` / ``memory`` / ``batch``: ``bench/bench_extract.py`` (msg/s vs AnyReader,
  rosbags-dataframe, rerun's reader per format), ``bench/bench_memory.py`` (peak RSS against
  file size) and ``bench/bench_batch.py`` (``report --jobs 1, 2, N`` and ``--executor dask`` on
  a LocalCluster) when present (other helpers write them), else a note that they were skipped.

``--quick``: small sizes (a few minutes: batch of 2 trials, runs capped at 1 s in the
simulator benchmark, a 20 s long recording); the default is the full run (hours on a 2-core
machine: 16-trial batches, a 10-minute recording). Ratios, not absolute times: the machine may
be shared (the load average is printed with each section).

Usage::

    .venv/bin/python bench/run.py --quick --out bench/RESULTS.md
    .venv/bin/python bench/run.py --sections analyze --quick --compare-with ../main
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import platform
import re
import shlex
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path

from procstat import status_mb  # bench/: this script's folder

ROOT = Path(__file__).resolve().parents[1]
BENCH = ROOT / "bench"
SECTIONS = ("sim", "analyze", "first-run", "meshes", "extract", "memory", "batch")
#: Optional benchmark scripts of other sections: section -> (file, what it measures).
EXTERNAL = {
    "extract": ("bench_extract.py", "extraction msg/s vs AnyReader, rosbags-dataframe and rerun's reader per format"),
    "memory": ("bench_memory.py", "peak RSS of analyze against file size"),
    "batch": ("bench_batch.py", "report --jobs 1, 2, N and --executor dask on a LocalCluster"),
    "meshes": ("bench_meshes.py", "closest points between collision meshes and a human part, against the per-sample reference"),
}
QUICK_START = ROOT / "fixtures" / "ee_hand_dsec_t000.bag"
GUIDANCE = ROOT / "fixtures" / "guidance_dsec_t000.mcap"
#: ``time: load 0.8 s, recompute 1.2 s, ... total 9.9 s`` (the analyze command's budget line).
BUDGET = re.compile(r"time: (.*)$", re.MULTILINE)


# --------------------------------------------------------------------------- machine


def _version(*names: str) -> str:
    for name in names:
        try:
            return metadata.version(name)
        except metadata.PackageNotFoundError:
            continue
    return "not installed"


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _ram_gb() -> str:
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal:"):
                return f"{int(line.split()[1]) / 1024**2:.1f} GB"
    except OSError:
        pass
    return "unknown"


def _load() -> str:
    try:
        return " ".join(Path("/proc/loadavg").read_text().split()[:3])
    except OSError:
        return "unknown"


def _commit() -> str:
    if os.environ.get("DSEC_BENCH_COMMIT"):  # a snapshot of a commit (git archive) run outside its checkout
        return os.environ["DSEC_BENCH_COMMIT"]
    try:
        out = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                             check=False, timeout=10)  # fmt: skip
        return out.stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def machine_description(quick: bool) -> str:
    """Markdown header: what the numbers were measured on."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return "\n".join([
        f"# Benchmarks of issue 11 ({'quick: small sizes, `bench/run.py --quick`' if quick else 'full: `bench/run.py`'})",
        "",
        f"- date: {dt.datetime.now(dt.UTC).strftime('%Y-%m-%d %H:%M UTC')}; commit {_commit()}",
        f"- machine: {cores} cores available ({os.cpu_count()} online), {_cpu_model()}, {_ram_gb()} RAM, "
        f"load average at start {_load()}",
        f"- software: Python {platform.python_version()}, numpy {_version('numpy')}, "
        f"pinocchio {_version('pin', 'pinocchio')}, pandas {_version('pandas')}, matplotlib {_version('matplotlib')}, "
        f"rerun-sdk {_version('rerun-sdk')}",
        "- every figure is a ratio against a baseline measured in the same run (the machine may be shared)",
        "",
    ])  # fmt: skip


# --------------------------------------------------------------------------- subprocesses


@dataclass(frozen=True)
class Proc:
    """A finished child: wall time (s), CPU time (s: user + system of the child and of the
    descendants it waited for, e.g. analyze's forked children and figure worker), peak RSS (MB,
    the largest of them), exit code, output."""

    wall_s: float
    cpu_s: float
    rss_mb: float
    code: int
    stdout: str
    stderr: str


def run(cmd: list[str], *, env: dict[str, str] | None = None, timeout_s: float | None = None,
        cwd: Path | None = None) -> Proc:
    """Run ``cmd`` to its end (in ``cwd``, default this tree); its wall time and its own peak RSS (``wait4``).

    ``python -m``/``-c`` put the working directory first on ``sys.path``: a child meant to run
    another tree's code must run in that tree.
    """
    start = time.perf_counter()
    with tempfile.TemporaryFile("w+") as out, tempfile.TemporaryFile("w+") as err:
        child = subprocess.Popen(cmd, stdout=out, stderr=err, env=env, cwd=cwd or ROOT, text=True)
        deadline = None if timeout_s is None else start + timeout_s
        while True:
            pid, status, usage = os.wait4(child.pid, os.WNOHANG)
            if pid:
                break
            if deadline is not None and time.perf_counter() > deadline:
                child.kill()
                pid, status, usage = os.wait4(child.pid, 0)
                break
            time.sleep(0.05)
        child.returncode = os.waitstatus_to_exitcode(status)
        wall = time.perf_counter() - start
        out.seek(0)
        err.seek(0)
        cpu = usage.ru_utime + usage.ru_stime
        return Proc(wall, cpu, usage.ru_maxrss / 1024, child.returncode, out.read(), err.read())


def _env(tree: Path | None = None) -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(tree or ROOT)
    env.setdefault("DSEC_REPLAY_MAX_SECONDS", "0")  # the command's own wall-clock guard off: we time it
    return env


def _section(name: str, args: argparse.Namespace, tmp: Path) -> str:
    """Run one section in a subprocess; its markdown (or a note on how it failed)."""
    cmd = [sys.executable, str(Path(__file__).resolve()), "--section", name, "--tmp", str(tmp), "--long-s",
           str(args.long_s)] + (["--quick"] if args.quick else [])  # fmt: skip
    if args.compare_with:
        cmd += ["--compare-with", str(args.compare_with)]
    proc = run(cmd, env=_env())
    text = proc.stdout.rstrip() + "\n"
    if proc.code != 0:
        tail = "\n".join(proc.stderr.strip().splitlines()[-5:])
        text += f"\n**section {name} failed (exit {proc.code}):**\n\n```\n{tail}\n```\n"
    return text + f"\n_(section {name}: {proc.wall_s:.0f} s wall, load average after {_load()})_\n"


# --------------------------------------------------------------------------- sections


def section_sim(args: argparse.Namespace) -> None:
    """``bench/bench_sim.py`` with small or full sizes, by the options its ``--help`` offers (the
    simulator's benchmark is the lead's: its options follow the simulator)."""
    script = BENCH / "bench_sim.py"
    offered = run([sys.executable, str(script), "--help"], env=_env()).stdout
    quick = {"--batch": "2", "--cap-s": "1", "--guidance-s": "1", "--scenarios": "ee_hand,guidance"}
    full = {"--batch": "16", "--cap-s": "6", "--guidance-s": "6"}
    chosen = {k: v for k, v in (quick if args.quick else full).items() if k in offered}
    cmd = [sys.executable, str(script), *[x for kv in chosen.items() for x in kv]]
    print(f"## Simulator x real time per controller (baseline measured in the same run by the script), "
          f"`bench/bench_sim.py {' '.join(cmd[2:])}`\n")  # fmt: skip
    proc = run(cmd, env=_env())
    print(proc.stdout.strip())
    if proc.code != 0:
        print(f"\nbench_sim.py failed (exit {proc.code}): {proc.stderr.strip().splitlines()[-1:]}")


def _long_recording(tmp: Path, seconds: float) -> Path:
    """An ee_hand DSEC-Aware trial (seed 0) simulated once, its 1 kHz frame tiled end to end to
    ``seconds`` (time index continued) and written by the recorder with the camera topic (MCAP).
    The replays of a collision task stop 0.3 s after the first contact: this recording measures
    how the rest of analyze scales with the recording's length."""
    import numpy as np
    import pandas as pd

    from dsec_replay.model.collision import default_primitives
    from dsec_replay.model.robot import RobotModel
    from dsec_replay.physics.body_model import load_body_model
    from dsec_replay.sim.engine import SimResult
    from dsec_replay.sim.recorder import write_run
    from dsec_replay.sim.runner import run_trial

    path = tmp / f"long_{seconds:g}s.mcap"
    if path.exists():
        return path
    model = RobotModel.default()
    trial = run_trial("ee_hand", "dsec", model, default_primitives(), load_body_model(), trial=0, seed=0)
    frame = trial.result.frame
    step_ns = int(np.median(np.diff(np.asarray(frame.index, dtype=np.int64))))
    rows = round(seconds * 1e9 / step_ns)
    big = pd.concat([frame] * (-(-rows // len(frame))), ignore_index=True).iloc[:rows]
    big.index = pd.Index(np.arange(rows, dtype=np.int64) * step_ns, name="time_ns")
    result = SimResult(frame=big, contacts=trial.result.contacts, pairs=list(trial.result.pairs), completed_s=None)
    bodies = [(b.name, b.region, b.radius_m) for b in trial.trial.inputs.bodies]
    info = {"scenario": "ee_hand", "controller": "dsec", "trial": 0, "seed": 0, "drawn": trial.trial.drawn,
            "note": f"bench/run.py: the trial's frame tiled to {seconds:g} s"}  # fmt: skip
    write_run(result, path, "mcap", run_info=info, urdf_text=model.urdf_text, bodies=bodies, camera=True)
    return path


def _duration_s(path: Path) -> float:
    from dsec_replay.io.readers import open_recording

    with open_recording(path) as rec:
        return float((rec.end_ns or 0) - (rec.start_ns or 0)) * 1e-9


def _budget(stderr: str) -> dict[str, float]:
    """The analyze command's step times (s) from its ``time:`` line."""
    m = BUDGET.findall(stderr)
    if not m:
        return {}
    out: dict[str, float] = {}
    for part in m[-1].split(", "):
        name, _, value = part.rpartition(" ")
        if value == "s":
            name, _, value = name.rpartition(" ")
        try:
            out[name.strip()] = float(value)
        except ValueError:
            continue
    return out


def _analyze(path: Path, out: Path, tree: Path | None, extra: list[str]) -> tuple[Proc, dict[str, float]]:
    cmd = [sys.executable, "-m", "dsec_replay_cli", "analyze", str(path), "--out", str(out), "--force", *extra]
    proc = run(cmd, env=_env(tree), cwd=tree)
    return proc, _budget(proc.stderr)


def _long_recording_in_child(tmp: Path, seconds: float) -> Path:
    """:func:`_long_recording` in a process of its own. A child's peak RSS (``wait4``) counts the
    memory its parent held when it was started (Linux carries the parent's resident set over
    fork and exec into the child's ``ru_maxrss``): made in this process, the 600 s recording
    (~3.5 GB while it is built) became every analyze row's "peak RSS"."""
    path = tmp / f"long_{seconds:g}s.mcap"
    if not path.exists():
        proc = run([sys.executable, str(Path(__file__).resolve()), "--make-long", str(path), "--long-s", str(seconds)],
                   env=_env())  # fmt: skip
        if proc.code != 0 or not path.exists():
            raise SystemExit(f"the long recording could not be made (exit {proc.code}): {proc.stderr.strip()[-500:]}")
    return path


def section_analyze(args: argparse.Namespace, tmp: Path) -> None:
    long_path = _long_recording_in_child(tmp, args.long_s)
    cases = [("quick start", QUICK_START), ("guidance (10 s fixture)", GUIDANCE),
             (f"long ({args.long_s:g} s, camera)", long_path)]  # fmt: skip
    trees: list[tuple[str, Path | None]] = [("this tree", None)]
    if args.compare_with:
        trees.insert(0, (f"baseline {Path(args.compare_with).name}", Path(args.compare_with).resolve()))
    print("## analyze x real time (baseline: the recording's duration; higher is faster)\n")
    print("End to end: the process from start to exit (imports, counterfactual replays, figures, timeline); "
          "CPU s: the process and the children it waited for (the load of a shared machine moves wall time, "
          "less so CPU time). "
          "`replays` is the simulator (the counterfactuals, its own benchmark above; with the replays side by side: the first one and the wait for the others and their physics); `rest` is everything "
          "else, from the command's step budget. Goal: >= 2x on guidance, >= 5x on a 10-minute recording.\n")  # fmt: skip
    print("Code under test (the package each child imported):\n")
    for tree_label, tree in trees:  # each row says whose code it ran
        where = run([sys.executable, "-c", WHICH_SNIPPET], env=_env(tree), cwd=tree).stdout.strip()
        print(f"- {tree_label}: `{where}`")
    for tree_label, tree in trees:  # the simulator's compiled kernel is cached per tree: fill the cache first
        warm, _ = _analyze(QUICK_START, tmp / "warm", tree, [])
        print(f"- warm-up of {tree_label} (quick start, not in the table: fills the JIT caches): {warm.wall_s:.1f} s, "
              f"exit {warm.code}")  # fmt: skip
    print(f"- peak RSS: the child's own (`wait4`), which Linux never reports below what the benchmark's process holds "
          f"when it starts the child ({status_mb().get('VmRSS', float('nan')):.0f} MB here)")  # fmt: skip
    print()
    print("| recording | duration s | code | wall s | x real time | CPU s | x real time per CPU s | replays s | rest s | "
          "rest x real time | peak RSS MB | steps (s) |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for label, path in cases:
        duration = _duration_s(path)
        for tree_label, tree in trees:
            proc, steps = _analyze(path, tmp / "out", tree, [])
            if proc.code != 0:
                print(f"| {label} | {duration:.2f} | {tree_label} | failed (exit {proc.code}) | | | | | | | | "
                      f"{shlex.quote(proc.stderr.strip().splitlines()[-1] if proc.stderr.strip() else '')} |")  # fmt: skip
                continue
            # the replays' wall time: the first controller's, then the wait for the others' (and their
            # physics) from a forked child, when the code under test runs them side by side
            replays = sum(v for k, v in steps.items() if k == "replays" or k.startswith("replays+"))
            rest = proc.wall_s - replays
            detail = ", ".join(f"{k} {v:.1f}" for k, v in steps.items() if k != "total")
            print(f"| {label} | {duration:.2f} | {tree_label} | {proc.wall_s:.1f} | {duration / proc.wall_s:.2f}x | "
                  f"{proc.cpu_s:.1f} | {duration / max(proc.cpu_s, 1e-9):.2f}x | {replays:.1f} | {rest:.1f} | {duration / max(rest, 1e-9):.2f}x | {proc.rss_mb:.0f} | {detail} |")  # fmt: skip
            sys.stdout.flush()
    section_recompute(args, trees, cases)


def section_first_run(args: argparse.Namespace, tmp: Path) -> None:
    """The first ``analyze`` after an install: the kernels compiled into an empty numba cache."""
    trees: list[tuple[str, Path | None]] = [("this tree", None)]
    if args.compare_with:
        trees.insert(0, (f"baseline {Path(args.compare_with).name}", Path(args.compare_with).resolve()))
    print("## The first run after an install (quick start, an empty numba cache)\n")
    print("Every kernel compiled (`NUMBA_CACHE_DIR` a new empty folder per run), then the run itself; "
          "the trees alternate. Lower is faster; the ratio is the baseline's median over this tree's.\n")
    print("| code | run | wall s | CPU s | said it compiles |")
    print("|---|---|---|---|---|")
    walls: dict[str, list[float]] = {label: [] for label, _ in trees}
    for trial in range(1 if args.quick else 2):
        for label, tree in trees:
            cache = Path(tempfile.mkdtemp(prefix="numba-", dir=tmp))
            env = {**_env(tree), "NUMBA_CACHE_DIR": str(cache)}
            cmd = [sys.executable, "-m", "dsec_replay_cli", "analyze", str(QUICK_START), "--out", str(tmp / "first"),
                   "--force"]  # fmt: skip
            proc = run(cmd, env=env, cwd=tree)
            said = "first run after an install" in proc.stderr
            walls[label].append(proc.wall_s)
            print(f"| {label} | {trial + 1} | {proc.wall_s:.1f} | {proc.cpu_s:.1f} | {'yes' if said else 'no'} |"
                  + ("" if proc.code == 0 else f" exit {proc.code} |"))  # fmt: skip
            sys.stdout.flush()
    if len(trees) == 2:
        (base, base_w), (this, this_w) = ((k, statistics.median(v)) for k, v in walls.items())
        print(f"\n{base} / {this}, wall: {base_w / this_w:.2f}x")


#: The recompute alone (the per-sample physics of the recorded run), in a child of the given tree.
RECOMPUTE_SNIPPET = """
import sys, time
from pathlib import Path
from dsec_replay import analysis as A
from dsec_replay.recompute import recompute
try:
    from dsec_replay.loading import load_run
    from dsec_replay.run_inputs import body_part_tracks, coordinates
except ImportError:  # a tree from before analysis.py was split (stop 13): --compare-with an older checkout
    load_run, body_part_tracks, coordinates = A.load_run, A._humans, A._coordinates
path = Path(sys.argv[1])
options = A.AnalyzeOptions(counterfactual=False, rerun=False)
run = load_run(path, options)
frame = run.run_table.frame
law = options.law.resolve(run.model.total_mass_kg)
humans = body_part_tracks(frame, run.run_table, options, run.body_model)
q, v = coordinates(frame, run.model)
best = float("inf")
for _ in range(3):
    t0 = time.perf_counter()
    recompute(run.model, frame.index.to_numpy(), q, v, run.primitives, humans, run.body_model, law)
    best = min(best, time.perf_counter() - t0)
span = (int(frame.index[-1]) - int(frame.index[0])) * 1e-9
print(len(frame), span, best)
"""
#: Which tree's code a child ran (printed by the snippet's caller check).
WHICH_SNIPPET = "import dsec_replay, os; print(os.path.dirname(os.path.dirname(dsec_replay.__file__)))"


def section_recompute(args: argparse.Namespace, trees: list[tuple[str, Path | None]], cases: list[tuple[str, Path]]) -> None:
    print("\n### The recompute alone (the recorded run's per-sample physics, best of 3; goal >= 200x real time)\n")
    print("| recording | code | samples | duration s | recompute s | x real time |")
    print("|---|---|---|---|---|---|")
    for label, path in cases:
        for tree_label, tree in trees:
            proc = run([sys.executable, "-c", RECOMPUTE_SNIPPET, str(path)], env=_env(tree), cwd=tree)
            if proc.code != 0:
                print(f"| {label} | {tree_label} | failed (exit {proc.code}) | | | |")
                continue
            n, span, best = proc.stdout.split()[-3:]
            print(f"| {label} | {tree_label} | {n} | {float(span):.2f} | {float(best):.3f} | "
                  f"{float(span) / float(best):.1f}x |")  # fmt: skip
            sys.stdout.flush()


def section_external(name: str, args: argparse.Namespace) -> None:
    script, what = EXTERNAL[name]
    print(f"## {name}: {what}\n")
    path = BENCH / script
    if not path.exists():
        print(f"skipped: `bench/{script}` is not in this tree (written by another helper); rerun when it is.")
        return
    help_text = run([sys.executable, str(path), "--help"], env=_env()).stdout
    cmd = [sys.executable, str(path)] + (["--quick"] if args.quick and "--quick" in help_text else [])
    proc = run(cmd, env=_env())
    print(f"`{' '.join(['python', f'bench/{script}', *cmd[2:]])}`: exit {proc.code}, {proc.wall_s:.0f} s, "
          f"peak RSS {proc.rss_mb:.0f} MB\n")  # fmt: skip
    print(proc.stdout.strip())
    if proc.code != 0:
        print(f"\nfailed: {proc.stderr.strip().splitlines()[-1:] }")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="small sizes (a few minutes)")
    parser.add_argument("--out", type=Path, help="also write the markdown here (e.g. bench/RESULTS.md)")
    parser.add_argument("--sections", default=",".join(SECTIONS), help=f"comma separated, of {', '.join(SECTIONS)}")
    parser.add_argument("--long-s", type=float, default=None, help="length (s) of the long recording "
                        "(default 600, 20 with --quick)")  # fmt: skip
    parser.add_argument("--compare-with", type=Path, help="another checkout (e.g. the main tree): analyze runs "
                        "with its code too, side by side")  # fmt: skip
    parser.add_argument("--section", help=argparse.SUPPRESS)  # one section, in this (child) process
    parser.add_argument("--tmp", type=Path, help=argparse.SUPPRESS)
    parser.add_argument("--make-long", type=Path, help=argparse.SUPPRESS)  # write the long recording here, exit
    args = parser.parse_args(argv)
    if args.long_s is None:
        args.long_s = 20.0 if args.quick else 600.0
    if args.make_long:
        _long_recording(args.make_long.parent, args.long_s)
        return 0
    if args.section:
        if args.section == "sim":
            section_sim(args)
        elif args.section == "analyze":
            section_analyze(args, args.tmp)
        elif args.section == "first-run":
            section_first_run(args, args.tmp)
        else:
            section_external(args.section, args)
        return 0
    sections = [s.strip() for s in args.sections.split(",") if s.strip()]
    unknown = [s for s in sections if s not in SECTIONS]
    if unknown:
        parser.error(f"unknown section {unknown[0]!r}; expected some of {', '.join(SECTIONS)}")
    parts = [machine_description(args.quick)]
    print(parts[0], flush=True)
    with tempfile.TemporaryDirectory(prefix="dsec-bench-") as tmp:
        for name in sections:
            text = _section(name, args, Path(tmp))
            print(text, flush=True)
            parts.append(text)
    if args.out:
        args.out.write_text("\n".join(parts))
        print(f"written: {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

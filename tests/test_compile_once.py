"""A cold numba cache is compiled by one process; the others wait and load it
(dsec_replay/compile_once.py). Each test compiles a one-line kernel of its own, in ``tmp_path``."""

from __future__ import annotations

import fcntl
import importlib
import json
import os
import subprocess
import sys
import time
import uuid
from pathlib import Path
from types import ModuleType

import numba
from numba import njit

from dsec_replay import compile_once

ROOT = Path(__file__).resolve().parents[1]
SOURCE = "from numba import njit\n\n\n@njit(cache=True)\ndef twice(x):\n    return 2.0 * x\n"

# a second process: import the kernel's file, say so, then compile it through the lock and call it
WAITER = """
import importlib, json, sys
sys.path.insert(0, sys.argv[1])
mod = importlib.import_module(sys.argv[2])
from dsec_replay import compile_once
print("ready", flush=True)
compile_once.ensure_compiled(mod.twice, (1.5,))
value = mod.twice(1.5)
stats = mod.twice.stats
print(json.dumps({"value": value, "hits": sum(stats.cache_hits.values()), "misses": sum(stats.cache_misses.values())}))
"""


def _kernel(folder: Path) -> ModuleType:
    """The kernel's module, importable by its name (numba's cache records it) in any process."""
    name = f"cold_kernel_{uuid.uuid4().hex}"
    (folder / f"{name}.py").write_text(SOURCE)
    sys.path.insert(0, str(folder))
    try:
        return importlib.import_module(name)
    finally:
        sys.path.remove(str(folder))


def _waiter_args(folder: Path, mod: ModuleType) -> list[str]:
    return [sys.executable, "-c", WAITER, str(folder), mod.__name__]


def _env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}


def test_a_cold_kernel_is_compiled_under_the_lock_then_warm(tmp_path: Path) -> None:
    mod = _kernel(tmp_path)
    assert compile_once.cache_cold(mod.twice)
    compile_once.ensure_compiled(mod.twice, (1.5,))
    assert mod.twice.signatures == [(numba.float64,)]  # compiled for the call's types, before the call
    assert not compile_once.cache_cold(mod.twice)
    assert mod.twice(1.5) == 3.0
    assert (Path(mod.twice._cache.cache_path) / compile_once.LOCK_NAME).is_file()
    # another process finds the cache written: warm there, loaded, nothing compiled
    proc = subprocess.run(_waiter_args(tmp_path, mod), env=_env(),
                          capture_output=True, text=True, timeout=300, check=True)  # fmt: skip
    result = json.loads(proc.stdout.splitlines()[-1])
    assert result == {"value": 3.0, "hits": 1, "misses": 0}


def test_a_process_waiting_for_the_lock_loads_what_the_holder_compiled(tmp_path: Path) -> None:
    mod = _kernel(tmp_path)
    lock = Path(mod.twice._cache.cache_path) / compile_once.LOCK_NAME
    lock.parent.mkdir(parents=True, exist_ok=True)
    with open(lock, "a") as held:
        fcntl.flock(held, fcntl.LOCK_EX)  # this test is the process compiling
        waiter = subprocess.Popen(_waiter_args(tmp_path, mod), env=_env(),
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip
        try:
            assert waiter.stdout is not None
            assert waiter.stdout.readline().strip() == "ready"
            time.sleep(0.5)
            assert waiter.poll() is None, "the second process did not wait for the lock"
            mod.twice(1.5)  # compiled here and written to the cache, the waiter blocked
        finally:
            fcntl.flock(held, fcntl.LOCK_UN)
        out, err = waiter.communicate(timeout=300)
    assert waiter.returncode == 0, err[-2000:]
    # without the lock it would have compiled too (a miss): it loaded this process's machine code
    assert json.loads(out.splitlines()[-1]) == {"value": 3.0, "hits": 1, "misses": 0}


def test_what_has_no_cache_is_left_to_numba(tmp_path: Path) -> None:
    uncached = njit(lambda x: x + 1.0)
    assert not compile_once.cache_cold(uncached)  # numba compiles it at each process's call
    compile_once.ensure_compiled(uncached, (1.0,))
    assert uncached.signatures == []  # nothing compiled ahead, nothing locked
    assert not compile_once.cache_cold(len)  # not a dispatcher at all
    compile_once.ensure_compiled(len, ([],))
    # a cache folder that cannot be written: compiled without the lock
    mod = _kernel(tmp_path)
    mod.twice._cache._cache_path = str(Path(mod.__file__) / "not_a_folder")
    compile_once.ensure_compiled(mod.twice, (2.0,))
    assert mod.twice(2.0) == 4.0

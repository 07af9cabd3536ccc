"""A cold numba cache is compiled by one process; the others wait and load it
(dsec_replay/compile_once.py). Each test compiles a one-line kernel of its own, in ``tmp_path``."""

from __future__ import annotations

import errno
import fcntl
import importlib
import json
import os
import select
import subprocess
import sys
import time
import uuid
from pathlib import Path
from types import ModuleType
from typing import Any

import numba
import pytest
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
import time
print("ready", flush=True)
t0 = time.monotonic()
compile_once.ensure_compiled(mod.twice, (1.5,))
waited = time.monotonic() - t0
value = mod.twice(1.5)
stats = mod.twice.stats
print(json.dumps({"value": value, "hits": sum(stats.cache_hits.values()), "misses": sum(stats.cache_misses.values()),
                  "waited_s": waited}))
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
    assert (result["value"], result["hits"], result["misses"]) == (3.0, 1, 0)


def test_a_process_waiting_for_the_lock_loads_what_the_holder_compiled(tmp_path: Path) -> None:
    mod = _kernel(tmp_path)
    lock = Path(mod.twice._cache.cache_path) / compile_once.LOCK_NAME
    lock.parent.mkdir(parents=True, exist_ok=True)
    waiter = None
    try:
        with open(lock, "a") as held:
            fcntl.flock(held, fcntl.LOCK_EX)  # this test is the process compiling
            waiter = subprocess.Popen(_waiter_args(tmp_path, mod), env=_env(), stdout=subprocess.PIPE,
                                      stderr=subprocess.PIPE, text=True)  # fmt: skip
            assert waiter.stdout is not None
            readable, _, _ = select.select([waiter.stdout], [], [], 300)
            assert readable and waiter.stdout.readline().strip() == "ready"
            time.sleep(0.5)
            assert waiter.poll() is None, "the second process did not wait for the lock"
            mod.twice(1.5)  # compiled here and written to the cache, the waiter blocked
            fcntl.flock(held, fcntl.LOCK_UN)
        out, err = waiter.communicate(timeout=300)
    finally:
        if waiter is not None and waiter.poll() is None:
            waiter.kill()
            waiter.wait()
    assert waiter.returncode == 0, err[-2000:]
    result = json.loads(out.splitlines()[-1])
    # it waited for the lock, then loaded this process's machine code (without the lock: a miss)
    assert (result["value"], result["hits"], result["misses"]) == (3.0, 1, 0)
    assert result["waited_s"] >= 0.4


def test_a_lock_held_too_long_or_not_to_be_had_is_not_waited_for(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    mod = _kernel(tmp_path)
    lock = Path(mod.twice._cache.cache_path) / compile_once.LOCK_NAME
    lock.parent.mkdir(parents=True, exist_ok=True)
    monkeypatch.setattr(compile_once, "WAIT_S", 0.3)
    with open(lock, "a") as held:
        fcntl.flock(held, fcntl.LOCK_EX)  # a holder that never finishes (another open file: it blocks here too)
        t0 = time.monotonic()
        compile_once.ensure_compiled(mod.twice, (1.5,))
        assert time.monotonic() - t0 >= 0.3  # waited its bound, then compiled on its own
        assert mod.twice.signatures == [(numba.float64,)]
    # a file system without flock: compiled without it, no error
    other = _kernel(tmp_path)

    def no_flock(fd: int, op: int) -> None:
        raise OSError(errno.ENOLCK, "No locks available")

    monkeypatch.setattr(fcntl, "flock", no_flock)
    compile_once.ensure_compiled(other.twice, (1.5,))
    assert other.twice.signatures == [(numba.float64,)]


def test_a_nested_call_does_not_wait_for_its_own_lock(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    mod = _kernel(tmp_path)
    folder = mod.twice._cache.cache_path
    monkeypatch.setattr(compile_once, "WAIT_S", 30.0)
    t0 = time.monotonic()
    with compile_once._locked(folder), compile_once._locked(folder):
        compile_once.ensure_compiled(mod.twice, (1.5,))
    assert time.monotonic() - t0 < 10.0  # not the 30 s bound: the lock is this process's own
    assert mod.twice(1.5) == 3.0


def test_the_replay_loop_is_compiled_for_the_types_it_is_called_with(monkeypatch: pytest.MonkeyPatch) -> None:
    """What run_one compiles ahead is what the call then uses (no second compile at the call)."""
    from dsec_replay.sim import compiled, kernel_loop
    from tests.test_kernel_loop import _replays

    seen: list[tuple[Any, tuple[Any, ...]]] = []

    def spy(dispatcher: Any, args: Any) -> None:
        seen.append((dispatcher, tuple(args)))
        compile_once.ensure_compiled(dispatcher, args)

    monkeypatch.setattr(compiled, "ensure_compiled", spy)
    _replays("ee_hand_dsec_t000.bag", ["dsec"])
    [(dispatcher, args)] = seen
    assert dispatcher is kernel_loop.run_steps
    signature = tuple(dispatcher.typeof_pyval(a) for a in args)
    assert signature in dispatcher.signatures and len(dispatcher.signatures) == 1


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

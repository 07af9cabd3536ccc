"""One process compiles a kernel whose numba cache is cold; the others wait for it, then load it.

numba compiles a ``cache=True`` function at its first call in a process unless its on-disk cache
(next to the source, or in ``NUMBA_CACHE_DIR``) already holds it, and it does not coordinate
processes: after an install, ``analyze``'s three replay children each compiled the simulator's
loop (``sim.kernel_loop.run_steps``, ~40 CPU s) at the same time on the same cores, 105 s before
the first result on the guidance fixture (stop 16, docs/performance.md). :func:`ensure_compiled`
makes that once: where the cache holds nothing for the function, it takes an exclusive lock
(``flock`` on a file in the cache's folder) and compiles for the call's argument types there; a
process that waited for the lock then finds the cache written and loads it (~0.3 s). Where the
cache is warm, or the function already compiled in this process, nothing is locked.

Own code because numba has no such coordination. It reads one private numba attribute (the
cache's index, ``Dispatcher._cache._cache_file._load_index``); where that is not there (another
numba) or anything fails, it does nothing, and each process compiles on its own, as numba alone
does. The numbers are the same either way: the lock decides who compiles, not what.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator, Sequence
from typing import Any

#: The lock's file, in the folder of the kernel's numba cache (an empty file, left there).
LOCK_NAME = "dsec_replay.compile.lock"


def cache_cold(dispatcher: Any) -> bool:
    """Whether numba would compile ``dispatcher`` at its next call: nothing compiled in this
    process, and its on-disk cache has no entry for its source as it is (missing, stale or of
    another numba). False where that cannot be told."""
    if getattr(dispatcher, "overloads", None):
        return False
    try:
        return not dispatcher._cache._cache_file._load_index()  # (private: see the module docstring)
    except Exception:  # no cache, another numba: as numba alone
        return False


@contextlib.contextmanager
def _locked(folder: str) -> Iterator[None]:
    try:
        import fcntl

        os.makedirs(folder, exist_ok=True)
        fd = os.open(os.path.join(folder, LOCK_NAME), os.O_RDWR | os.O_CREAT, 0o644)
    except (ImportError, OSError):  # no flock (Windows), a read-only cache: as numba alone
        yield
        return
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)  # released when closed (or when the holder dies)
        yield
    finally:
        os.close(fd)


def ensure_compiled(dispatcher: Any, args: Sequence[Any]) -> None:
    """Compile (or load) ``dispatcher`` for the types of ``args`` before it is called with them,
    one process at a time where its cache is cold (see the module docstring)."""
    if not cache_cold(dispatcher):
        return
    try:
        folder = dispatcher._cache.cache_path
        signature = tuple(dispatcher.typeof_pyval(a) for a in args)
    except Exception:  # as numba alone: compiled at the call
        return
    with _locked(folder):
        dispatcher.compile(signature)  # here the cache written while this process waited is loaded


#: What ``analyze`` says before a run that compiles (where :func:`first_run`).
FIRST_RUN_NOTE = ("the first run after an install compiles the kernels (numba, about a minute here, "
                  "once: cached for later runs)")  # fmt: skip


def first_run(*, simulating: bool) -> bool:
    """Whether this process's run compiles the physics kernels (the kinematics', the closest
    points') or, ``simulating``, the simulator's loop (``sim.kernel_loop``): the first run after
    an install or an upgrade, or with an empty ``NUMBA_CACHE_DIR``."""
    from dsec_replay import critical_points_kernel
    from dsec_replay.model import kinematics_kernel

    kernels: list[Any] = [kinematics_kernel.placements_batch, critical_points_kernel.pair_geometry]
    if simulating:
        from dsec_replay.sim import kernel_loop

        kernels.append(kernel_loop.run_steps)
    return any(cache_cold(k) for k in kernels)

"""One process compiles a kernel whose numba cache is cold; the others wait for it, then load it.

numba compiles a ``cache=True`` function at its first call in a process unless its on-disk cache
(next to the source, or in ``NUMBA_CACHE_DIR``) already holds it, and it does not coordinate
processes: after an install, ``analyze``'s three replay children each compiled the simulator's
loop (``sim.kernel_loop.run_steps``, ~40 CPU s) at the same time on the same cores, 105 s before
the first result on the guidance fixture (stop 16, docs/performance.md). :func:`ensure_compiled`
makes that once: where the cache holds nothing for the function, it takes an exclusive lock
(``flock`` on a file in the cache's folder) and compiles for the call's argument types there; a
process that waited for the lock then finds the cache written and loads it (~0.3 s). Where the
cache is warm, or the function already compiled in this process, nothing is locked; a lock that
cannot be had (no ``flock`` on the file system, a holder stuck past :data:`WAIT_S`) is not
waited for; a nested call, or a child forked while its parent holds the lock, does not wait
for it.

Own code because numba has no such coordination. It reads one private numba attribute (the
cache's index, ``Dispatcher._cache._cache_file._load_index``); where that is not there (another
numba) or anything fails, it does nothing, and each process compiles on its own, as numba alone
does. The numbers are the same either way: the lock decides who compiles, not what.
"""

from __future__ import annotations

import contextlib
import os
import time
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


#: The longest wait (s) for another process's compile (a stopped or stuck holder): past it this
#: process compiles on its own, as numba alone does. The loop takes ~42 s here.
WAIT_S = 600.0
_POLL_S = 0.05
#: This process holds the lock: a nested call, or a child forked meanwhile (which inherits the
#: flag), compiles without waiting for a lock it would be waiting for itself.
_holding = False
#: The held lock's descriptor: a forked child closes its copy, so that the lock goes with the
#: holder, not with the longest-lived of its children.
_held_fd: int | None = None


def _close_inherited() -> None:
    global _held_fd
    if _held_fd is not None:
        with contextlib.suppress(OSError):
            os.close(_held_fd)
        _held_fd = None


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_close_inherited)


def _open_lock(folder: str) -> int | None:
    """The lock file's descriptor, or None where there can be none (a read-only cache folder)."""
    try:
        os.makedirs(folder, exist_ok=True)
    except OSError:
        return None
    path = os.path.join(folder, LOCK_NAME)
    for flags in (os.O_RDWR | os.O_CREAT, os.O_RDONLY):  # another user's lock: flock needs no write access
        try:
            return os.open(path, flags, 0o644)
        except OSError:
            continue
    return None


def _acquire(fd: int) -> bool:
    """Wait (up to :data:`WAIT_S`) for the exclusive lock on ``fd``; False where it was not had."""
    import fcntl

    deadline = time.monotonic() + WAIT_S
    while True:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)  # released when closed (or the holder dies)
            return True
        except BlockingIOError:
            if time.monotonic() > deadline:
                return False
            time.sleep(_POLL_S)
        except OSError:  # a file system without flock (ENOLCK, ENOSYS): as numba alone
            return False


@contextlib.contextmanager
def _locked(folder: str) -> Iterator[None]:
    """Hold the compile lock of ``folder`` for the block, where one can be had (else none)."""
    global _holding, _held_fd
    try:
        import fcntl  # noqa: F401 (POSIX only: Windows has none, and runs as numba alone)
    except ImportError:
        fd = None
    else:
        fd = None if _holding else _open_lock(folder)
    if fd is None:
        yield
        return
    _held_fd = fd
    try:
        _holding = _acquire(fd)
        yield
    finally:
        owned = _held_fd == fd  # (a child forked in the block had its copy closed at the fork)
        _holding, _held_fd = False, None
        if owned:
            os.close(fd)


def ensure_compiled(dispatcher: Any, args: Sequence[Any]) -> None:
    """Compile (or load) ``dispatcher`` for the types of ``args`` before it is called with them,
    one process at a time where its cache is cold (see the module docstring). A compile that
    fails here is left to the call, which raises numba's own error."""
    if not cache_cold(dispatcher):
        return
    try:
        folder = dispatcher._cache.cache_path
        signature = tuple(dispatcher.typeof_pyval(a) for a in args)
    except Exception:  # as numba alone: compiled at the call
        return
    with _locked(folder):
        try:
            dispatcher.compile(signature)  # loads the cache written while this process waited
        except Exception:  # a typing error: the call compiles again and reports it as numba does
            return


#: What ``analyze`` says before a run that compiles (where :func:`first_run`).
FIRST_RUN_NOTE = ("the first run after an install compiles the kernels (numba, once: cached for later "
                  "runs; about a minute here with the counterfactual replays)")  # fmt: skip


def first_run(*, simulating: bool) -> bool:
    """Whether this process's run compiles the physics kernels (the kinematics', the closest
    points') or, ``simulating``, the simulator's loop (``sim.kernel_loop``): the first run after
    an install or an upgrade, or with an empty ``NUMBA_CACHE_DIR``."""
    from dsec_replay import critical_points_kernel
    from dsec_replay.model import kinematics_kernel
    from dsec_replay.physics import laws_kernel

    kernels: list[Any] = [kinematics_kernel.placements_batch, kinematics_kernel.mass_matrices,
                          critical_points_kernel.pair_geometry, critical_points_kernel.pair_motion,
                          laws_kernel.pair_laws]  # fmt: skip
    if simulating:
        from dsec_replay.sim import kernel_loop

        kernels.append(kernel_loop.run_steps)
    return any(cache_cold(k) for k in kernels)

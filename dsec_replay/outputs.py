"""Writing outputs: inputs are sacred, outputs appear atomically and exclusively.

* :func:`claim_output` runs before any work: ``--out`` equal to, inside or containing an input
  is refused (exit 2); an existing ``--out`` is replaced only with ``force`` and only when this
  tool wrote it (its marker file :data:`MARKER` is there); an existing file or an impossible path
  is refused; a lock file next to ``--out`` (exclusive create, holding the writer's pid) refuses a
  second concurrent writer (exit 2) and is taken over when its writer is gone.
* :func:`staged_folder` fills a staging folder next to ``--out`` (same file system) and renames
  it into place at the end with interrupts held back during the swap (SIGINT, SIGTERM, the
  guard's SIGALRM: :mod:`dsec_replay.interrupts`), so an interrupt at any moment leaves the
  previous result intact and removes the staging folder.
* :func:`atomic_write`: one file through a temporary name renamed into place.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import shutil
import signal
import tempfile
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

from dsec_replay import __version__, interrupts
from dsec_replay.errors import OutputExistsError, UsageError

#: The file that marks a folder as written by dsec-replay (JSON: tool, version, kind).
MARKER = ".dsec-replay-output"


def atomic_write(path: Path, data: str | bytes, *, mode: int = 0o644) -> None:
    """Write ``data`` (text as UTF-8) to ``path`` through a temporary file renamed into place."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data.encode("utf-8") if isinstance(data, str) else data)
        os.chmod(tmp, mode)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


#: staging folders and lock files this process holds now (removed by :func:`remove_live` when the
#: wall-clock guard stops a command that did not unwind: :func:`dsec_replay.guard.stop_now`)
_live: set[Path] = set()


#: (out, old) while :func:`staged_folder` swaps them: :func:`remove_live` puts ``old`` back
_swap: tuple[Path, Path] | None = None


def _put_back(out: Path, old: Path) -> None:
    """A swap cut between its two renames: the previous result back under its name."""
    if not out.exists() and old.exists():
        os.replace(old, out)
        _live.discard(old)


def remove_live() -> None:
    """Remove this process's staging folders and lock files (last resort; see :data:`_live`); a
    swap cut between its two renames gets the previous result back under its name."""
    swap = _swap
    if swap is not None:
        with contextlib.suppress(OSError):
            _put_back(*swap)
    for path in list(_live):
        if path.is_dir():
            shutil.rmtree(path, ignore_errors=True)
        else:
            path.unlink(missing_ok=True)
    _live.clear()


def _real(path: Path) -> Path:
    return Path(os.path.realpath(path))


def check_output(out: Path, inputs: Sequence[Path], *, force: bool = False, kind: str = "folder") -> None:
    """Refuse (UsageError / OutputExistsError, exit 2) an output that would touch an input or
    replace something this tool did not write; see the module docstring."""
    target = _real(out)
    for given in inputs:
        src = _real(Path(given))
        if target == src or target.is_relative_to(src) or src.is_relative_to(target):
            how = "is" if target == src else "is inside" if target.is_relative_to(src) else "contains"
            msg = f"--out {out} {how} the input {given}; choose an output folder apart from the recordings"
            raise UsageError(msg)
    parent = target.parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        msg = f"--out {out}: {parent} is a file, not a folder; choose another --out"
        raise UsageError(msg)
    if not os.access(parent, os.W_OK):
        msg = f"--out {out}: {parent} is not writable; choose another --out"
        raise UsageError(msg)
    if target.exists() or target.is_symlink():
        if not target.is_dir():
            msg = f"--out {out} is an existing file; choose a folder name that does not exist"
            raise UsageError(msg)
        if kind == "folder":
            if not force:
                msg = f"{out} exists; use --force to replace it"
                raise OutputExistsError(msg)
            if not (target / MARKER).is_file():
                msg = (f"{out} exists and was not written by dsec-replay (no {MARKER} in it): --force only replaces "
                       "dsec-replay's own output folders; choose another --out or remove it yourself")  # fmt: skip
                raise UsageError(msg)


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


@contextmanager
def output_lock(out: Path) -> Iterator[None]:
    """Hold ``.<name>.lock`` next to ``out`` (exclusive create); a live holder -> exit 2."""
    target = _real(out)
    target.parent.mkdir(parents=True, exist_ok=True)
    lock = target.with_name(f".{target.name}.lock")
    try:
        with interrupts.deferred():  # taken and registered whole, so that the finally removes it
            _take_lock(lock, out)
        yield
    finally:
        with interrupts.deferred():
            if lock in _live:
                lock.unlink(missing_ok=True)
                _live.discard(lock)


def _take_lock(lock: Path, out: Path) -> None:
    for _ in range(2):
        try:
            fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            try:
                pid = int(lock.read_text().strip() or "0")
            except (OSError, ValueError):
                pid = 0
            if pid and pid != os.getpid() and _pid_alive(pid):
                msg = f"another dsec-replay (pid {pid}) is writing {out}; wait for it or choose another --out"
                raise UsageError(msg) from None
            lock.unlink(missing_ok=True)  # its writer is gone: a stale lock
            continue
        _live.add(lock)
        with os.fdopen(fd, "w") as fh:
            fh.write(f"{os.getpid()}\n")
        return
    msg = f"could not lock {out}; retry"  # pragma: no cover - lost the race twice
    raise UsageError(msg)


@contextmanager
def claim_output(out: Path, inputs: Sequence[Path], *, force: bool = False, kind: str = "folder") -> Iterator[None]:
    """:func:`check_output`, then hold :func:`output_lock` for the whole command."""
    check_output(out, inputs, force=force, kind=kind)
    try:
        with output_lock(out):
            yield
    except OSError as err:
        if err.errno in (errno.EACCES, errno.EROFS, errno.ENOSPC, errno.ENOTDIR):
            msg = f"--out {out}: {err.strerror}; choose another --out"
            raise UsageError(msg) from err
        raise


def write_marker(folder: Path, kind: str) -> None:
    """Mark ``folder`` as a dsec-replay output (``force`` may replace it later)."""
    (folder / MARKER).write_text(json.dumps({"tool": "dsec-replay", "version": __version__, "kind": kind}) + "\n")


_SIGNALS = {signal.SIGINT, signal.SIGTERM, signal.SIGALRM}


@contextmanager
def staged_folder(out: Path, *, force: bool = False, kind: str = "analysis") -> Iterator[Path]:
    """Yield an empty staging folder next to ``out``; on success it replaces ``out``.

    Raises :class:`OutputExistsError` (exit 2) when ``out`` exists and ``force`` is false. On an
    exception the staging folder is removed and ``out`` is left as it was.
    """
    if out.exists() and not force:
        msg = f"{out} exists; use --force to replace it"
        raise OutputExistsError(msg)
    out.parent.mkdir(parents=True, exist_ok=True)
    with interrupts.deferred():
        stage = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
        _live.add(stage)
    stage.chmod(0o755)  # mkdtemp makes it private; a report folder is an ordinary folder
    try:
        yield stage
        write_marker(stage, kind)
        old = out.with_name(f".{out.name}.old")
        # the swap and the clean-up are not interruptible: the mask for this thread, the deferral for
        # the handlers Python runs here when another thread received the signal (an interrupt that
        # arrives meanwhile is raised once the previous result is gone: dsec_replay/interrupts.py)
        with interrupts.deferred():
            global _swap
            previous = signal.pthread_sigmask(signal.SIG_BLOCK, _SIGNALS)
            try:
                if out.exists():
                    if not force:  # appeared while we worked (another writer without the lock)
                        msg = f"{out} appeared while this run worked; use --force to replace it"
                        raise OutputExistsError(msg)
                    if old.exists():
                        shutil.rmtree(old)
                    _swap = (out, old)
                    os.replace(out, old)
                    _live.add(old)
                    os.replace(stage, out)
                else:
                    os.replace(stage, out)
            except BaseException:  # the second rename failed
                _put_back(out, old)
                raise
            finally:
                _swap = None
                signal.pthread_sigmask(signal.SIG_SETMASK, previous)
            if old.exists():
                shutil.rmtree(old, ignore_errors=True)
            _live.discard(old)
    finally:
        with interrupts.deferred():  # a staging folder is removed whole
            if stage.exists():
                shutil.rmtree(stage, ignore_errors=True)
            _live.discard(stage)

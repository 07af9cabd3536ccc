"""Writing outputs: every file and folder appears atomically, nothing is replaced without ``force``.

A single file is written to a temporary name in its own folder and renamed into place
(:func:`atomic_write`); a whole output folder is filled in a staging folder next to it and
renamed at the end (:func:`staged_folder`), so a crash or an interrupt leaves the previous
result intact.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from dsec_replay.errors import OutputExistsError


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


@contextmanager
def staged_folder(out: Path, *, force: bool = False) -> Iterator[Path]:
    """Yield an empty staging folder next to ``out``; on success it replaces ``out``.

    Raises :class:`OutputExistsError` (exit 2) when ``out`` exists and ``force`` is false. On an
    exception the staging folder is removed and ``out`` is left as it was.
    """
    if out.exists() and not force:
        msg = f"{out} exists; use --force to replace it"
        raise OutputExistsError(msg)
    out.parent.mkdir(parents=True, exist_ok=True)
    stage = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    stage.chmod(0o755)  # mkdtemp makes it private; a report folder is an ordinary folder
    try:
        yield stage
        if out.exists():
            old = out.with_name(f".{out.name}.old")
            if old.exists():
                shutil.rmtree(old)
            os.replace(out, old)
            os.replace(stage, out)
            shutil.rmtree(old)
        else:
            os.replace(stage, out)
    finally:
        if stage.exists():
            shutil.rmtree(stage, ignore_errors=True)

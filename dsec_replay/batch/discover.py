"""Which paths are recordings: files, folders walked recursively, globs (recognized by content)."""

from __future__ import annotations

import glob
import os
from collections.abc import Sequence
from pathlib import Path

from dsec_replay.errors import InputError
from dsec_replay.io.readers import sniff


def _is_bag_folder(path: Path) -> bool:
    return (path / "metadata.yaml").is_file()


def _sniff_file(path: Path) -> str | None:
    try:
        if path.stat().st_size == 0:
            return None
        return sniff(path)
    except OSError:
        return None


def _walk(folder: Path) -> list[Path]:
    found: list[Path] = []
    for root, dirs, files in os.walk(folder):
        here = Path(root)
        dirs.sort()
        keep = []
        for d in dirs:
            if d.startswith("."):
                continue
            if _is_bag_folder(here / d):
                found.append(here / d)
            else:
                keep.append(d)
        dirs[:] = keep
        for name in files:
            if name.startswith(".") or name in ("metrics.json", "cache_key.json"):
                continue
            if _sniff_file(here / name) is not None:
                found.append(here / name)
    return sorted(found)


def discover(paths: Sequence[str | Path]) -> list[Path]:
    """The recordings named by ``paths`` (files, folders, globs), deduplicated, in given order.

    A folder with ``metadata.yaml`` is one ROS 2 bag; any other folder is walked recursively
    and every recording inside (``.bag``, ``.mcap``, ``.db3`` by content, ROS 2 bag folders) is
    taken; files that are not recordings are skipped there. A file named explicitly must be a
    recording.

    Raises:
        InputError: a path does not exist, a glob matches nothing, an explicit file is not a
            recording, or nothing at all was found (exit code 3).
    """
    out: list[Path] = []
    for item in paths:
        text = str(item)
        candidates: list[Path]
        if Path(text).exists():
            candidates = [Path(text)]
        elif any(ch in text for ch in "*?["):
            candidates = [Path(p) for p in sorted(glob.glob(text, recursive=True))]
            if not candidates:
                msg = f"{text}: the pattern matches no file"
                raise InputError(msg)
        else:
            msg = f"{text}: no such file or directory"
            raise InputError(msg)
        for cand in candidates:
            if cand.is_dir():
                if _is_bag_folder(cand):
                    out.append(cand)
                else:
                    out.extend(_walk(cand))
            elif _sniff_file(cand) is not None:
                out.append(cand)
            elif str(cand) == text:
                msg = f"{cand}: not a ROS 1 bag, MCAP or rosbag2 sqlite3 file"
                raise InputError(msg)
    seen: set[Path] = set()
    unique = []
    for p in out:
        key = p.resolve()
        if key not in seen:
            seen.add(key)
            unique.append(p)
    if not unique:
        msg = f"no recording found in {', '.join(str(p) for p in paths)}"
        raise InputError(msg)
    return unique

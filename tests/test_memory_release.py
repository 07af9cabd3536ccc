"""What the process gives back (dsec_replay/memory.py): LLVM's read-only pages and glibc's free
heap; the compiled kernels keep working after their compiler's pages are dropped."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from dsec_replay import memory

SMAPS = """\
7f0000000000-7f0000365000 r--p 00000000 fe:00 53 /venv/llvmlite/binding/libllvmlite.so
Rss:                3476 kB
Anonymous:             0 kB
7f0000365000-7f0005394000 r-xp 00365000 fe:00 53 /venv/llvmlite/binding/libllvmlite.so
Rss:               75500 kB
Anonymous:             0 kB
7f0009677000-7f000983c000 r--p 09677000 fe:00 53 /venv/llvmlite/binding/libllvmlite.so
Rss:                1792 kB
Anonymous:          1792 kB
7f000983c000-7f0009865000 rw-p 0983c000 fe:00 53 /venv/llvmlite/binding/libllvmlite.so
Rss:                 156 kB
Anonymous:           156 kB
7f0010000000-7f0010100000 r-xp 00000000 fe:00 54 /venv/numpy/_core/_multiarray_umath.so
Rss:                1024 kB
Anonymous:             0 kB
7f0020000000-7f0020100000 rw-p 00000000 00:00 0
Rss:                1024 kB
Anonymous:          1024 kB
7f0030000000-7f0030001000 r--p 00000000 fe:00 55 /venv/other/libllvmlite.so.bak
Anonymous:             0 kB
"""


def test_only_read_only_never_written_segments_of_the_library() -> None:
    got = memory._read_only_segments(SMAPS, ("libllvmlite.so",))
    # the relocated RELRO segment (private written pages) and the data segment are kept
    assert got == [(0x7F0000000000, 0x7F0000365000), (0x7F0000365000, 0x7F0005394000)]
    assert memory._read_only_segments("", ("libllvmlite.so",)) == []


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="Linux /proc and glibc only")
def test_kernels_run_after_their_compiler_pages_are_dropped() -> None:
    from dsec_replay.critical_points_kernel import _clip01

    assert _clip01(1.5) == 1.0  # loaded: LLVM mapped and used
    released = memory.release_compiler_pages()
    assert released > 0
    assert memory.release_compiler_pages() == released  # the same segments (found once)
    assert _clip01(-0.5) == 0.0 and _clip01(0.25) == 0.25  # the compiled code is not LLVM's pages
    memory.trim_heap()
    x = np.arange(1 << 18, dtype=float)
    assert float(x.sum()) == float((1 << 18) * ((1 << 18) - 1) / 2)

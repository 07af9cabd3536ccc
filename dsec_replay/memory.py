"""What the process gives back once it no longer needs it (docs/reading.md#memory).

:func:`trim_heap`: glibc keeps freed memory of its heap for reuse (arrays below the dynamic mmap
threshold, up to 32 MB, are allocated there): ``malloc_trim(0)`` returns the free pages after a
step that freed its temporaries (measured on a 30 s recording, ``bench/bench_memory.py``; Linux
and glibc only, elsewhere it does nothing).

Measured and not kept: dropping this process's resident pages of LLVM's library
(``madvise(MADV_DONTNEED)`` on ``libllvmlite.so``'s read-only segments once numba's kernels are
loaded) took ~95 MB off the peak RSS, but those are clean pages of a file that stay in the page
cache and that the kernel reclaims itself under memory pressure: the counted number goes down,
the memory the machine needs does not, and a later kernel load faults them back in.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import sys
from functools import cache


@cache
def _libc() -> ctypes.CDLL | None:
    if not sys.platform.startswith("linux"):
        return None
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
    except OSError:
        return None
    if not hasattr(libc, "malloc_trim"):  # musl: no malloc_trim
        return None
    libc.malloc_trim.argtypes = [ctypes.c_size_t]
    libc.malloc_trim.restype = ctypes.c_int
    return libc


def trim_heap() -> None:
    """Give glibc's free heap pages back to the system (``malloc_trim(0)``; a no-op elsewhere)."""
    libc = _libc()
    if libc is not None:
        libc.malloc_trim(0)

"""What the process gives back once it no longer needs it (docs/reading.md#memory).

Two kinds of resident memory that a long ``analyze`` keeps without using it, both measured on a
30 s recording (``bench/bench_memory.py``; Linux and glibc only, elsewhere these do nothing):

* :func:`release_compiler_pages`: LLVM (llvmlite's ``libllvmlite.so``, 170 MB of machine code
  and tables) is mapped when numba loads its first compiled kernel, and the loader's static
  initializers plus numba's code generator setup touch nearly all of it: ~95 MB of resident
  *file* pages in RSS for the rest of the run. Once the kernels are loaded, LLVM runs again only
  to load another kernel. The pages are clean copies of the file (the page cache keeps them):
  dropping this process's mapping of them (``madvise(MADV_DONTNEED)`` on the library's
  read-only segments, never on a segment with a private written page) is what the kernel does
  itself under memory pressure; a later use maps back the pages it touches.
* :func:`trim_heap`: glibc keeps freed memory of its heap for reuse (arrays below the dynamic
  mmap threshold, up to 32 MB, are allocated there): ``malloc_trim(0)`` returns the free pages
  after a step that freed its temporaries.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import sys
from functools import cache

#: The shared libraries whose read-only pages :func:`release_compiler_pages` drops.
COMPILER_LIBRARIES = ("libllvmlite.so",)
_MADV_DONTNEED = 4
#: The read-only segments of :data:`COMPILER_LIBRARIES` in this process (after the first release).
_segments: list[tuple[int, int]] = []


@cache
def _libc() -> ctypes.CDLL | None:
    if not sys.platform.startswith("linux"):
        return None
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
    except OSError:
        return None
    if not hasattr(libc, "madvise") or not hasattr(libc, "malloc_trim"):  # musl: no malloc_trim
        return None
    libc.madvise.argtypes = [ctypes.c_void_p, ctypes.c_size_t, ctypes.c_int]
    libc.madvise.restype = ctypes.c_int
    libc.malloc_trim.argtypes = [ctypes.c_size_t]
    libc.malloc_trim.restype = ctypes.c_int
    return libc


def _read_only_segments(smaps: str, libraries: tuple[str, ...]) -> list[tuple[int, int]]:
    """(start, end) of the mappings of ``libraries`` in a ``/proc/PID/smaps`` text that can be
    dropped without losing anything: mapped read-only from the file (``r--p`` / ``r-xp``) with no
    private written page (``Anonymous: 0 kB``; the loader's relocated RELRO segment has some)."""
    out: list[tuple[int, int]] = []
    head: list[str] | None = None
    anonymous = 0
    for line in [*smaps.splitlines(), "0-0 ---p 0 0:0 0"]:  # a sentinel mapping ends the last one
        fields = line.split()
        if not fields:
            continue
        if "-" in fields[0] and not fields[0].endswith(":"):  # a mapping's first line
            if head is not None and anonymous == 0:
                perms, path = head[1], head[5] if len(head) > 5 else ""
                if perms in ("r--p", "r-xp") and any(path.endswith("/" + lib) for lib in libraries):
                    start, end = (int(x, 16) for x in head[0].split("-"))
                    out.append((start, end))
            head, anonymous = fields, 0
        elif fields[0] == "Anonymous:":
            anonymous = int(fields[1])
    return out


def release_compiler_pages() -> int:
    """Drop this process's resident read-only pages of LLVM (see the module's doc); returns how
    many bytes of mappings were released (0 before numba is used, or not on Linux)."""
    libc = _libc()
    if libc is None or "llvmlite" not in sys.modules:
        return 0
    if not _segments:  # found once: a loaded library's mappings stay where they are
        try:
            with open("/proc/self/smaps", encoding="ascii", errors="replace") as fh:
                _segments.extend(_read_only_segments(fh.read(), COMPILER_LIBRARIES))
        except OSError:
            return 0
    released = 0
    for start, end in _segments:
        if libc.madvise(start, end - start, _MADV_DONTNEED) == 0:
            released += end - start
    return released


def trim_heap() -> None:
    """Give glibc's free heap pages back to the system (``malloc_trim(0)``; a no-op elsewhere)."""
    libc = _libc()
    if libc is not None:
        libc.malloc_trim(0)

"""glibc's free heap given back (dsec_replay/memory.py ``trim_heap``)."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from dsec_replay import memory


def _rss_anon_kb() -> int:
    with open("/proc/self/status", encoding="ascii") as fh:
        for line in fh:
            if line.startswith("RssAnon:"):
                return int(line.split()[1])
    return 0


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="Linux /proc and glibc only")
def test_trim_heap_returns_freed_heap_pages() -> None:
    """160 MB of 100 kB arrays (below glibc's mmap threshold: on its heap) freed behind a live
    one stay resident until the heap is trimmed; trimmed, most of them go back."""
    blocks = [np.ones(100_000 // 8) for _ in range(1600)]
    sentinel = np.ones(100_000 // 8)  # after them on the heap: the top cannot shrink by itself
    held = _rss_anon_kb()
    del blocks
    freed = _rss_anon_kb()
    memory.trim_heap()
    trimmed = _rss_anon_kb()
    assert freed - trimmed > 100_000, (held, freed, trimmed)  # > 100 of the 160 MB given back by the trim
    assert float(sentinel.sum()) == 12_500.0

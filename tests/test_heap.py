"""The daemon gives the C heap's freed pages back after each demonstration (issue 15, the soak's RSS step)."""

from __future__ import annotations

from pathlib import Path

import pytest

from smartweldd.adapters.heap import _malloc_trim, release_free_memory


def _rss_mb() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    raise AssertionError("no VmRSS")


def test_freed_heap_pages_below_a_live_block_go_back_to_the_os() -> None:
    if _malloc_trim() is None or not Path("/proc/self/status").exists():
        pytest.skip("needs glibc's malloc_trim and /proc")
    # 40 MB in 4 kB blocks: malloc's heap (not mmap, not pymalloc), then one block above them, which keeps
    # the heap's top in place once they are freed - what the recording's transients left behind
    blocks = [bytearray(4000) for _ in range(10_000)]
    top = bytearray(4000)
    del blocks
    freed = _rss_mb()
    assert release_free_memory() is True
    assert freed - _rss_mb() > 20.0, "malloc_trim gave back less than half of the 40 MB freed below the top"
    assert len(top) == 4000

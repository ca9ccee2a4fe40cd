"""Give the C heap's free memory back to the OS after each demonstration (glibc ``malloc_trim``).

Why (issue 15, the soak): the daemon's RSS stepped up by about 11 MB in the second weld cycle and crept on by
about 0.5 MB a cycle after it, while the Python objects and the bytes malloc had in use stayed flat
(``mallinfo2``: 35.6 MB in use after cycles 1 to 4; the free bytes held in its arenas 8.6 -> 14.5 -> 15.5 MB).
The recording's arrays, the pickles to the pipeline worker and the MCAP writer's chunks of one demonstration
are freed when it is done, but glibc keeps freed chunks below the top of an arena, and an arena another thread
used, resident until something asks for them back. ``malloc_trim(0)`` does, in every arena, with
``madvise(MADV_DONTNEED)`` on the free pages. It is not a leak fix: nothing here was leaking; it makes the
daemon's footprint after a cycle what it needs, the same every cycle.

A no-op where the C library has no ``malloc_trim`` (musl, macOS).
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import functools
from collections.abc import Callable

__all__ = ["release_free_memory"]


@functools.cache
def _malloc_trim() -> Callable[[int], int] | None:
    with contextlib.suppress(OSError, AttributeError):
        libc = ctypes.CDLL(ctypes.util.find_library("c") or None)
        fn = libc.malloc_trim
        fn.argtypes = [ctypes.c_size_t]
        fn.restype = ctypes.c_int
        return fn
    return None


def release_free_memory() -> bool:
    """Return the C heap's free pages to the OS; True if any were. Blocking for a few ms: call it off the
    event loop (the allocator's locks are taken arena by arena, so other threads only wait for one arena)."""
    trim = _malloc_trim()
    return bool(trim(0)) if trim is not None else False

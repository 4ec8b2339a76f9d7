"""Giving freed memory back to the system between the phases of a large study.

glibc's allocator keeps what numpy frees: each thread that allocated gets its own arena, and once
a large block has been freed the size above which blocks are mapped (and unmapped on free) grows to
32 MB, so the Monte Carlo's tiles and chunks stay in the heap after the study. At a million
vertices that is about 400 MB, which Blender's own allocations (the shape keys) cannot reuse.
``malloc_trim(0)`` returns those free pages; it frees nothing in use and changes no result.
"""

from __future__ import annotations

import ctypes
import functools


@functools.lru_cache(maxsize=None)
def _malloc_trim():
    """glibc's ``malloc_trim``, or None (musl, macOS, Windows: their allocators return memory themselves
    or offer no such call)."""
    try:
        libc = ctypes.CDLL(None)
    except (OSError, TypeError):             # Windows: no handle for the running program
        return None
    trim = getattr(libc, "malloc_trim", None)
    if trim is None:
        return None
    trim.argtypes, trim.restype = [ctypes.c_size_t], ctypes.c_int
    return trim


def release_free_memory() -> bool:
    """Return the allocator's free pages to the system (glibc); a no-op elsewhere.

    Returns
    -------
    bool
        Whether the call is available here (not whether any memory was returned).
    """
    trim = _malloc_trim()
    if trim is None:
        return False
    trim(0)
    return True

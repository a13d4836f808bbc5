"""Keep glibc from returning large buffers to the kernel after every frame (opt-in, process-wide).

A wire frame of 640x480 depth + colour is about 1.5 MB.  glibc ``malloc`` serves blocks that
large with a fresh ``mmap`` and unmaps them on ``free``, so every frame pays ~370 page faults:
measured here, encoding one such frame takes ~2-6 ms instead of ~0.1 ms.  Raising
``M_MMAP_THRESHOLD`` (and ``M_TRIM_THRESHOLD`` with it) lets the heap reuse the memory.  The
same effect: ``MALLOC_MMAP_THRESHOLD_=16777216 MALLOC_TRIM_THRESHOLD_=67108864`` in the
environment.  ``fcm-people send`` calls :func:`keep_large_buffers`; a robot embedding the
library may call it once at start-up.  It changes the whole process's allocator: a no-op off
glibc.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import sys

__all__ = ["keep_large_buffers"]

_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3


def keep_large_buffers(
    mmap_threshold: int = 16 * 1024 * 1024, trim_threshold: int = 64 * 1024 * 1024
) -> bool:
    """Set glibc's ``M_MMAP_THRESHOLD`` and ``M_TRIM_THRESHOLD``; True if it was applied."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    return bool(mallopt(_M_TRIM_THRESHOLD, trim_threshold)) and bool(
        mallopt(_M_MMAP_THRESHOLD, mmap_threshold)
    )

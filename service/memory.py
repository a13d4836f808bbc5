"""How the service process keeps its memory between frames: two settings made at start-up.

1. ``keep_freed_heap``: keep the freed heap, so that a frame does not page-fault its arrays
   back in.
2. ``freeze_startup_objects``: keep the objects of start-up out of the garbage collector's
   full collections.

Freed heap
----------

One detection allocates tens of megabytes of short-lived numpy arrays (a 640x480 float32 array
is 1.2 MB).  When they are freed, glibc's malloc gives the free top of the heap back to the
kernel (once it exceeds ``M_TRIM_THRESHOLD``), and the next frame faults the same pages in
again: 2350-2770 minor page faults per office1 frame in the service (the faults figure of
``bench/bench_zenoh.py``, which reads them from ``/proc``).

``M_TOP_PAD`` keeps that much free memory at the top of each heap instead.  Measured with
``python bench/bench_zenoh.py --seconds 10 --throughput-seconds 5 [--no-heap-pad]``, three
runs each way, alternating, with the 32 MiB pad and without (a shared 2-core machine):

* minor page faults per result: 53 against 2350,
* frame -> result p50: 15.8 / 20.1 / 20.7 ms against 19.4 / 20.8 / 23.7 ms,
* sustained results/s (4 robots): 72.9 / 63.2 / 54.8 against 64.0 / 51.0 / 56.0,
* service RSS at the end: 202-204 MB against 183-191 MB.

16 MiB left 1500 faults per result and 8 MiB 3560; 64 MiB was no faster than 32 MiB.
Back-to-back calls (``bench/bench_core.py``) do not change: the cost is paid after idling.
glibc only; elsewhere (musl, macOS, Windows) this does nothing.  An operator's own
``MALLOC_TOP_PAD_`` (or ``GLIBC_TUNABLES=glibc.malloc.top_pad=...``) wins.

Start-up objects
----------------
A loaded service holds some 54k objects the collector tracks (modules, FastAPI and pydantic
schemas, zenoh, the models), and each detection makes enough small objects (domains,
contours as lists) to run a full collection every 30 frames or so, which walks all of them:
the 5 % of frames that took 20-30 ms longer.  ``gc.freeze`` moves what is alive after
start-up to a permanent generation that collections skip; later objects are collected as
before.  Measured with ``bench/bench_zenoh.py``'s latency run (office1, 30 fps, 15 s), twice
each way: frame -> result p99 41.3 / 35.8 ms without, 23.8 / 24.6 ms with; latency minus the
detector's own time at p99 26.9 / 23.1 ms against 6.0 / 5.5 ms; p50 unchanged (16-17 ms).
"""

from __future__ import annotations

import ctypes
import gc
import os

__all__ = ["HEAP_TOP_PAD_BYTES", "freeze_startup_objects", "keep_freed_heap"]

HEAP_TOP_PAD_BYTES = 32 * 1024 * 1024
_M_TOP_PAD = -2  # glibc <malloc.h>


def keep_freed_heap(pad_bytes: int = HEAP_TOP_PAD_BYTES) -> bool:
    """Ask glibc's malloc to keep ``pad_bytes`` free at the top of each heap (``mallopt
    M_TOP_PAD``).  True when set; False without glibc (``CDLL(None)`` is a TypeError on
    Windows) or when the operator set the pad (``MALLOC_TOP_PAD_``, or ``GLIBC_TUNABLES``'s
    ``glibc.malloc.top_pad``)."""
    if "MALLOC_TOP_PAD_" in os.environ or "glibc.malloc.top_pad" in os.environ.get("GLIBC_TUNABLES", ""):
        return False
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (AttributeError, OSError, TypeError):
        return False
    mallopt.argtypes = (ctypes.c_int, ctypes.c_int)
    mallopt.restype = ctypes.c_int
    return bool(mallopt(_M_TOP_PAD, int(pad_bytes)))


def freeze_startup_objects() -> None:
    """Collect once, then move every object alive now to the collector's permanent generation
    (``gc.freeze``): call it when start-up is done, before the first frame."""
    gc.collect()
    gc.freeze()

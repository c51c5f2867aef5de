"""The command line's memory policy: freed memory kept for reuse, no transparent huge pages.

An hour-long 1 kHz log makes and drops hundreds of 29 MB arrays (one float per sample).
By default glibc returns each one's pages to the OS when it is freed (an allocation that
large is its own mapping) and numpy asks for transparent huge pages for it, so the next
array faults every page in afresh, and the kernel zeroes each 2 MB huge page: on the
benchmark VM that was a quarter of an hour log's CPU (`bench/bench_e2e.py`, README "Speed").
With glibc keeping freed memory (allocations up to 32 MiB come from its heap, which is
trimmed only past 2 GiB free) and plain pages, a new array mostly reuses pages already
faulted in.

Process-wide settings, so only the command line sets them (`keep_freed_memory`, called by
`slipcli estimate` before it reads the log), never `import slipcli`.
"""

from __future__ import annotations

import ctypes
import sys

# glibc's mallopt parameters (malloc.h) and the largest mmap threshold it accepts
# (HEAP_MAX_SIZE / 2 on 64-bit systems): allocations up to this size come from the heap.
_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3
MMAP_THRESHOLD_BYTES = 32 * 1024 * 1024
TRIM_THRESHOLD_BYTES = 2**31 - 1  # mallopt takes an int


def keep_freed_memory() -> bool:
    """Set this process's memory policy (see the module's text); True if glibc took it.

    Elsewhere than glibc on Linux only numpy's huge-page request is turned off.
    """
    _no_huge_pages()
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL("libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):  # musl and other C libraries: left as they are
        return False
    mallopt.argtypes, mallopt.restype = (ctypes.c_int, ctypes.c_int), ctypes.c_int
    taken = mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES)
    return bool(taken and mallopt(_M_TRIM_THRESHOLD, TRIM_THRESHOLD_BYTES))


def _no_huge_pages() -> None:
    """numpy's `NUMPY_MADVISE_HUGEPAGE=0`, set after numpy's import (its private switch, if
    this numpy has it)."""
    try:
        from numpy._core import multiarray
    except ImportError:  # numpy 1.x
        from numpy.core import multiarray
    switch = getattr(multiarray, "_set_madvise_hugepage", None)
    if switch is not None:
        switch(False)

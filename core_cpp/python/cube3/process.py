"""Process-wide settings for processes that stream large messages (the server, the scanner).

glibc's malloc hands memory of freed blocks back to the kernel (munmap of blocks above the
mmap threshold, madvise/unmapping of thread-arena heaps), so the next message of a few MiB
faults in and zeroes fresh pages: for gRPC that was a page fault per 4 KiB received (perf
of a bare grpc.aio stream of 4 MiB messages: page faults and page clearing ~25% of the
server's CPU, 0.8-1.0 s/GB; with the settings below 0.42-0.51 s/GB). keep_freed_memory()
keeps freed blocks for reuse: blocks up to 32 MiB come from the heap rather than mmap, the
heap is trimmed only above 256 MiB free, and threads share the main arena (whose heap is
governed by those limits; thread arenas delete whole sub-heaps regardless). Memory held
stays bounded by the peak in use. Call it before the threads that allocate start (before
the gRPC server or channel is created); a no-op where glibc's mallopt is not available.
"""
from __future__ import annotations

import ctypes
import ctypes.util

M_TRIM_THRESHOLD = -1
M_MMAP_THRESHOLD = -3
M_ARENA_MAX = -8

_done = False


def keep_freed_memory() -> bool:
    """True when the settings were applied (glibc), False elsewhere."""
    global _done
    if _done:
        return True
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    ok = all(mallopt(param, value) == 1 for param, value in (
        (M_MMAP_THRESHOLD, 32 << 20),   # glibc's upper limit for this setting on 64-bit
        (M_TRIM_THRESHOLD, 256 << 20),
        (M_ARENA_MAX, 1)))
    _done = ok
    return ok

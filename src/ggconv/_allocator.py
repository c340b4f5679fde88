"""Keep freed memory in the process heap instead of returning it to the system (glibc only).

glibc serves every allocation above 32 MB from a fresh ``mmap`` and unmaps it on free, so each
large temporary is paid again in page faults: an n_v x 30 float64 array on a 556k-vertex mesh
(133 MB) copied in 90 ms instead of 15 ms, and the training epoch's elementwise work ran at about
1.5 GB/s (benchmarks/bench_scale.py). :func:`retain_freed_memory` turns ``mmap``
off for the heap and the trimming of its top off, so freed blocks are reused. The peak memory is
unchanged (what is freed is reused, not kept twice); the resident size does not shrink after the
peak. The command line calls it; a library user may (or set ``MALLOC_MMAP_MAX_=0`` and
``MALLOC_TRIM_THRESHOLD_`` in the environment).
"""
from __future__ import annotations

import ctypes
import ctypes.util

_M_TRIM_THRESHOLD = -1
_M_MMAP_MAX = -4


def retain_freed_memory() -> bool:
    """Set glibc's ``M_MMAP_MAX`` to 0 and ``M_TRIM_THRESHOLD`` to its maximum; True if done
    (False where the C library is not glibc)."""
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes, mallopt.restype = (ctypes.c_int, ctypes.c_int), ctypes.c_int
    return bool(mallopt(_M_MMAP_MAX, 0)) and bool(mallopt(_M_TRIM_THRESHOLD, 2**31 - 1))

"""Large temporaries without a page fault per 4 KB: glibc's malloc on transparent huge pages.

glibc serves every allocation above 32 MB from a fresh ``mmap`` and unmaps it on free, so each
large temporary is paid again in page faults: an n_v x 30 float64 array on a 556k-vertex mesh
(133 MB) copied in 90 ms instead of 15 ms, and three epochs of ``eigen``'s training took 96 s
instead of 56 s (one-off measurements, not a script here; benchmarks/bench_scale.py
records the end-to-end timings). glibc (2.35 and later) backs those blocks with
transparent huge pages — 512 times fewer faults — when the tunable ``glibc.malloc.hugetlb=1`` is
set, which it reads only at start-up: so the ``ggconv`` command starts itself again once with it
(:func:`exec_with_huge_pages`). Freed blocks still go back to the system: keeping them in the heap
instead (``M_MMAP_MAX = 0``) was as fast but fragmented the heap, 5.2 GB against 2.9 GB for
the same training. Elsewhere (another C library, huge pages off) nothing changes. A library user
gets the same by starting Python with ``GLIBC_TUNABLES=glibc.malloc.hugetlb=1``.
"""
from __future__ import annotations

import os
import sys

HUGE_PAGES = "glibc.malloc.hugetlb=1"


def huge_page_environment(environ: dict[str, str]) -> dict[str, str] | None:
    """``environ`` with :data:`HUGE_PAGES` added to ``GLIBC_TUNABLES``, or None where it is
    already there or the system is not Linux."""
    if not sys.platform.startswith("linux"):
        return None
    tunables = environ.get("GLIBC_TUNABLES", "")
    if "glibc.malloc.hugetlb" in tunables:
        return None
    return {**environ, "GLIBC_TUNABLES": f"{tunables}:{HUGE_PAGES}" if tunables else HUGE_PAGES}


def exec_with_huge_pages(argv: list[str]) -> None:
    """Replace this process by ``python -m ggconv ARGV`` with the tunable set (before anything
    large is imported); returns only where that is not needed or not possible."""
    environ = huge_page_environment(dict(os.environ))
    if environ is None:
        return
    try:
        os.execve(sys.executable, [sys.executable, "-m", "ggconv", *argv], environ)
    except OSError:
        return

"""How the ``ggconv`` command starts itself: glibc's malloc on transparent huge pages, and OpenMP
threads that sleep while they wait for work.

Both are settings a C library reads only when the process starts, so the command starts itself
again once with them (:func:`exec_as_command`); a library user gets the same by starting Python
with the environment of :func:`command_environment`. A setting the user has made is kept.

**Huge pages.** glibc serves every allocation above 32 MB from a fresh ``mmap`` and unmaps it on
free, so each large temporary is paid again in page faults: an n_v x 30 float64 array on a
556k-vertex mesh (133 MB) copied in 90 ms instead of 15 ms, and three epochs of ``eigen``'s
training took 96 s instead of 56 s (one-off measurements, not a script here;
benchmarks/speed/bench_scale.py records the end-to-end timings). glibc (2.35 and later) backs those
blocks with transparent huge pages — 512 times fewer faults — when the tunable
``glibc.malloc.hugetlb=1`` is set. Freed blocks still go back to the system: keeping them in the
heap instead (``M_MMAP_MAX = 0``) was as fast but fragmented the heap, 5.2 GB against 2.9 GB for
the same training. Elsewhere (another C library, huge pages off) nothing changes.

**A passive wait.** torch's and MKL's OpenMP threads spin for a while after each parallel region,
waiting for the next. Alone on a machine that is a little faster, but two training commands on
one machine then spend their cores spinning against each other; with ``OMP_WAIT_POLICY=PASSIVE``
they sleep instead (benchmarks/results/load.md measures both).
"""

from __future__ import annotations

import os
import sys

HUGE_PAGES = "glibc.malloc.hugetlb=1"
#: OpenMP's wait policy for the command (the user's ``OMP_WAIT_POLICY`` wins)
WAIT_POLICY = "PASSIVE"


def command_environment(environ: dict[str, str]) -> dict[str, str] | None:
    """``environ`` with :data:`HUGE_PAGES` added to ``GLIBC_TUNABLES`` (Linux) and
    ``OMP_WAIT_POLICY`` set to :data:`WAIT_POLICY` where unset, or None where both are there.

    Args:
        environ: an environment (not changed).

    Returns:
        The command's environment, or None where ``environ`` is it already.
    """
    changed = dict(environ)
    tunables = environ.get("GLIBC_TUNABLES", "")
    if sys.platform.startswith("linux") and "glibc.malloc.hugetlb" not in tunables:
        changed["GLIBC_TUNABLES"] = f"{tunables}:{HUGE_PAGES}" if tunables else HUGE_PAGES
    changed.setdefault("OMP_WAIT_POLICY", WAIT_POLICY)
    return None if changed == environ else changed


def exec_as_command(argv: list[str]) -> None:
    """Replace this process by ``python -m ggconv ARGV`` in :func:`command_environment` (before
    anything large is imported); returns only where that is not needed or not possible."""
    environ = command_environment(dict(os.environ))
    if environ is None:
        return
    try:
        os.execve(sys.executable, [sys.executable, "-m", "ggconv", *argv], environ)
    except OSError:
        return

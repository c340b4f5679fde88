"""Memory stated up front: estimate what a stage will need and refuse, in words, before allocating.

A mesh too large for the machine should end in ``error: ...: about 9.1 GiB needed (estimated), more
than the 6.2 GiB available`` rather than in the kernel's OOM killer after minutes of work. The
estimates are linear in the size of the input (the sparse factorization's grows a little faster),
their factors rounded up from peaks on bench_scale's
556k-vertex bunny: `eigen --ne 15` 2.9 GB (RESULTS.md, section scale), and one-off ``/usr/bin/time``
measurements that no repository command repeats (loading its binary PLY 0.75 GB, its 60 MB OBJ
1.3 GB, the operators 2.2 GB). They are meant to catch a machine several times too small, not to
be exact. The limit is the memory the system
reports available (``MemAvailable``, or the cgroup's limit where lower), or ``--max-memory``
(``GGCONV_MAX_MEMORY``) where given.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

from .errors import GGConvError

#: peak bytes per byte of the file while parsing it (OBJ text 60 MB -> 1.3 GB; binary PLY 21 MB -> 0.75 GB)
LOAD_BYTES_PER_FILE_BYTE = {"text": 25, "binary": 40}
#: peak bytes per vertex of the operator build (robust weights, L, mass, ||L|| bound; 3.5 KB measured)
OPERATOR_BYTES_PER_VERTEX = 4_000
#: peak bytes per vertex and per feature column of a spectral G-GNN's training, on top of the
#: operators (float64; eigen's 2.9 GB at Ne 15, width 30, 556k vertices, less the operators' 2.2 GB:
#: about 42 measured)
TRAINING_BYTES_PER_VERTEX_COLUMN = 100
#: SuperLU's factors of ``L - σB`` for the Lanczos baseline: nonzeros per vertex grow with the size
#: (125, 152, 198, 269 on the bunny subdivided 0-3 times, bench_scale.py's ``lu_per_vertex``; 133 on
#: a 10k-vertex icosphere), below 135 (n / 34,834)^0.2; 12 bytes per nonzero, its value and row
#: index (in a one-off count, the 2.2M-vertex factorization's 599 million took 6.4 GB above the
#: operators' peak, so the fill bound's 15% margin covers SuperLU's work space: 8.1 GiB estimated)
LU_ENTRIES_PER_VERTEX, LU_REFERENCE_VERTICES, LU_GROWTH = 135, 34_834, 0.2
LU_BYTES_PER_ENTRY = 12
#: what the process holds before any of it (Python, numpy, scipy, torch)
BASE_BYTES = 400 * 2**20

_UNITS = {
    "": 1,
    "B": 1,
    "K": 2**10,
    "KB": 2**10,
    "KIB": 2**10,
    "M": 2**20,
    "MB": 2**20,
    "MIB": 2**20,
    "G": 2**30,
    "GB": 2**30,
    "GIB": 2**30,
    "T": 2**40,
    "TB": 2**40,
    "TIB": 2**40,
}


def parse_size(text: str) -> int:
    """``"8G"``, ``"512MiB"``, ``"1.5 GB"`` or a number of bytes (units of 1024)."""
    match = re.fullmatch(r"\s*([0-9]*\.?[0-9]+)\s*([A-Za-z]*)\s*", str(text))
    if not match or match.group(2).upper() not in _UNITS or not float(match.group(1)) > 0:
        raise GGConvError(f"--max-memory must be a size such as 8G or 512M, got {text!r}")
    return int(float(match.group(1)) * _UNITS[match.group(2).upper()])


def available_bytes() -> int | None:
    """``--max-memory`` / ``GGCONV_MAX_MEMORY`` where set, else the system's available memory
    (the lower of ``MemAvailable`` and the cgroup's limit), or None where neither can be read."""
    limit = os.environ.get("GGCONV_MAX_MEMORY")
    if limit:
        return parse_size(limit)
    found = []
    try:
        meminfo = Path("/proc/meminfo").read_text()
        available = re.search(r"^MemAvailable:\s+(\d+) kB", meminfo, re.M)
        if available:
            found.append(int(available.group(1)) * 1024)
    except OSError:
        pass
    try:
        cgroup = Path("/sys/fs/cgroup/memory.max").read_text().strip()
        if cgroup.isdigit():
            found.append(int(cgroup))
    except OSError:
        pass
    return min(found) if found else None


def _size(nbytes: float) -> str:
    return f"{nbytes / 2**30:.1f} GiB" if nbytes >= 2**30 else f"{nbytes / 2**20:.0f} MiB"


def require(estimate: float, what: str) -> None:
    """Refuse, before allocating, a stage whose estimated peak exceeds :func:`available_bytes`."""
    limit = available_bytes()
    if limit is not None and estimate > limit:
        raise GGConvError(
            f"{what}: about {_size(estimate)} needed (estimated), more than the {_size(limit)} "
            "available; use a machine with more memory, a coarser mesh, or --max-memory to set the limit"
        )


def load_estimate(suffix: str, size: int) -> float:
    """Parsing a file of ``size`` bytes with the extension ``suffix`` (binary formats hold more per byte)."""
    kind = "text" if suffix.lower() in (".obj", ".off") else "binary"
    return BASE_BYTES + LOAD_BYTES_PER_FILE_BYTE[kind] * size


def operator_estimate(n_vertices: int) -> float:
    return BASE_BYTES + OPERATOR_BYTES_PER_VERTEX * n_vertices


def training_estimate(n_vertices: int, columns: int, value_bytes: int = 8) -> float:
    """A spectral G-GNN on ``n_vertices`` with ``columns`` feature columns (n_f), operators included,
    training in values of ``value_bytes`` (8: float64, 4: float32, half the training's share)."""
    return (
        operator_estimate(n_vertices)
        + TRAINING_BYTES_PER_VERTEX_COLUMN * value_bytes / 8 * n_vertices * columns
    )


def factorization_estimate(n_vertices: int) -> float:
    """The sparse LU factors of a mesh Laplacian (the Lanczos baseline's shift-invert): their fill
    grows faster than the vertices (about n^1.2), so at 2.2 million vertices it outweighs the rest."""
    entries = LU_ENTRIES_PER_VERTEX * n_vertices * max(n_vertices / LU_REFERENCE_VERTICES, 1.0) ** LU_GROWTH
    return BASE_BYTES + LU_BYTES_PER_ENTRY * entries

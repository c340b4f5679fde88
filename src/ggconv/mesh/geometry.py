"""Triangle areas, face normals and vertex normals: the one implementation every module uses.

Plain numpy over arrays (float64 positions, (n_t, 3) integer triangles), measured by the cross
product ``(v1 - v0) x (v2 - v0)``, whose length is twice the area (stable for needle triangles,
where Heron's formula loses digits).
"""
from __future__ import annotations

import numpy as np


def face_normals(vertices, triangles, unit: bool = True) -> np.ndarray:
    """Per-triangle normals (float64): ``(v1 - v0) x (v2 - v0)``, unit length where ``unit``
    (a zero-area face keeps a zero normal); otherwise their length is twice the area, so that
    summing them weights by area."""
    v = np.asarray(vertices, dtype=np.float64)
    t = np.asarray(triangles, dtype=np.int64)
    n = np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]])
    if unit:
        norm = np.linalg.norm(n, axis=1, keepdims=True)
        n = np.divide(n, norm, out=np.zeros_like(n), where=norm > 0)
    return n


def face_areas(vertices, triangles) -> np.ndarray:
    """Per-triangle areas: half the length of :func:`face_normals` (``unit=False``)."""
    return 0.5 * np.linalg.norm(face_normals(vertices, triangles, unit=False), axis=1)

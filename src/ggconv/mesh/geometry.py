"""Triangle areas, face normals and vertex normals: the one implementation every module uses.

Plain numpy over arrays (float64 positions, (n_t, 3) integer triangles), so the mesh model, the
operators (the lumped mass (16), docs/paper.md#mass), the metrics, the renderer and the denoisers
all measure a triangle the same way: by the cross product ``(v1 - v0) x (v2 - v0)``, whose length
is twice the area (stable for needle triangles, where Heron's formula loses digits).
"""

from __future__ import annotations

import numpy as np


def face_normals(vertices, triangles, unit: bool = True) -> np.ndarray:
    """Per-triangle normals (float64) from the cross products ``(v1 - v0) x (v2 - v0)``.

    Args:
        vertices (np.ndarray): (n_v, 3) positions (converted to float64).
        triangles (np.ndarray): (n_t, 3) vertex indices of the triangles (converted to int64).
        unit: scale each normal to unit length (a zero-area face keeps a zero normal); ``False``
            keeps the raw cross products, whose length is twice the area, so that summing them
            weights by area.

    Returns:
        The (n_t, 3) float64 normals, unit or area-weighted as ``unit`` says.
    """
    v = np.asarray(vertices, dtype=np.float64)
    t = np.asarray(triangles, dtype=np.int64)
    n = cross3(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]])
    if unit:
        norm = np.linalg.norm(n, axis=1, keepdims=True)
        n = np.divide(n, norm, out=np.zeros_like(n), where=norm > 0)
    return n


def cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross products of two (n, 3) arrays: ``np.cross``'s values bit for bit.

    6x faster than ``np.cross`` on a million rows (``np.cross`` moves axes and allocates per
    component).

    Args:
        a: (n, 3) array of first factors.
        b: (n, 3) array of second factors (broadcast against ``a``).

    Returns:
        The (n, 3) float64 array of the rows' cross products ``a x b``.
    """
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    np.subtract(a[:, 1] * b[:, 2], a[:, 2] * b[:, 1], out=out[:, 0])
    np.subtract(a[:, 2] * b[:, 0], a[:, 0] * b[:, 2], out=out[:, 1])
    np.subtract(a[:, 0] * b[:, 1], a[:, 1] * b[:, 0], out=out[:, 2])
    return out


def face_areas(vertices, triangles) -> np.ndarray:
    """Per-triangle areas: half the length of :func:`face_normals` (``unit=False``).

    Args:
        vertices (np.ndarray): (n_v, 3) positions.
        triangles (np.ndarray): (n_t, 3) vertex indices of the triangles.

    Returns:
        The (n_t,) float64 areas.
    """
    return 0.5 * np.linalg.norm(face_normals(vertices, triangles, unit=False), axis=1)


def vertex_normals(vertices, triangles, unit: bool = True) -> np.ndarray:
    """Area-weighted vertex normals: the sum of the incident faces' cross products.

    The sums run over the corners in order (every triangle's first corner, then the second, the
    third), one ``bincount`` per axis.

    Args:
        vertices (np.ndarray): (n_v, 3) positions.
        triangles (np.ndarray): (n_t, 3) vertex indices of the triangles (converted to int64).
        unit: scale each sum to unit length (zero where the faces' normals cancel); ``False``
            keeps the raw sums (the renderer interpolates those and normalizes per pixel).

    Returns:
        The (n_v, 3) float64 vertex normals; a vertex no triangle references gets a zero row.
    """
    t = np.asarray(triangles, dtype=np.int64)
    raw = face_normals(vertices, t, unit=False)
    n_v = np.shape(vertices)[0]
    corners = t.T.reshape(-1)
    n = np.stack(
        [np.bincount(corners, weights=np.tile(raw[:, axis], 3), minlength=n_v) for axis in range(3)], axis=1
    )
    if unit:
        norm = np.linalg.norm(n, axis=1, keepdims=True)
        n = np.divide(n, norm, out=np.zeros_like(n), where=norm > 0)
    return n


def face_normals_torch(x, triangles):
    """The differentiable twin of :func:`face_normals` (``unit=False``) for a torch tensor of positions.

    A training loss on the network's output (the bilateral-normal consistency term,
    docs/paper.md#normal-filtering) needs the gradient through the normals, which numpy cannot give.

    Args:
        x (torch.Tensor): (n_v, 3) positions, e.g. the network's output.
        triangles (torch.Tensor): (n_t, 3) integer vertex indices of the triangles.

    Returns:
        (torch.Tensor): The (n_t, 3) cross products ``(v1 - v0) x (v2 - v0)`` (length twice the area),
            differentiable with respect to ``x``.
    """
    # the tensor's own method (torch.linalg.cross along the last axis): this module needs no torch
    return (x[triangles[:, 1]] - x[triangles[:, 0]]).cross(x[triangles[:, 2]] - x[triangles[:, 0]], dim=-1)

"""Classical mesh denoisers for Task E: Taubin λ|μ smoothing and bilateral normal filtering.

* :func:`taubin` — Taubin (1995) λ|μ smoothing, trimesh's implementation
  (``trimesh.smoothing.filter_taubin``; its ``nu`` is the positive μ). Published defaults
  ``λ = 0.5``, ``μ = 0.53``, 50 iterations (see ../shared/notes/BASELINES.md).
* :func:`bilateral` — bilateral normal filtering (Zheng, Fu, Au, Tai 2011, local scheme):
  neighbours of face i are the faces sharing a vertex with it;
  ``n_i <- normalize(Σ_j A_j exp(-|c_i - c_j|²/2σ_c²) exp(-|n_i - n_j|²/2σ_s²) n_j)`` with the
  centroids fixed, ``σ_c`` = mean distance between centroids of edge-adjacent faces,
  ``σ_s = 0.35``, 20 iterations; then the iterative vertex update of Sun et al. (2007):
  ``p_v <- p_v + (1/|F(v)|) Σ_{f∋v} n_f <n_f, c_f - p_v>``, 20 iterations.

Both work on (n_v, 3) float64 positions and (n_t, 3) triangles, keep the vertex order and the
faces, and are vectorized with sparse matrices.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from ..errors import GGConvError
from ..mesh.geometry import face_areas, face_normals
from ..operators import edge_adjacent_faces

TAUBIN_DEFAULTS = {"lamb": 0.5, "nu": 0.53, "iterations": 50}
BILATERAL_DEFAULTS = {"sigma_s": 0.35, "normal_iterations": 20, "vertex_iterations": 20}


def taubin(
    vertices: np.ndarray, triangles: np.ndarray, lamb: float = 0.5, nu: float = 0.53, iterations: int = 50
) -> np.ndarray:
    """Taubin λ|μ smoothing (trimesh's ``filter_taubin``, umbrella weights); returns new positions.

    Published defaults ``λ = 0.5``, ``μ = 0.53``, 50 iterations (:data:`TAUBIN_DEFAULTS`); the
    E-GGC normal filter's finish uses the same λ|μ (docs/paper.md#normal-filtering).

    Args:
        vertices: (n_v, 3) vertex positions (copied; not changed).
        triangles: (n_t, 3) vertex indices of the triangles.
        lamb: the smoothing factor λ, 0 < λ < 1 (default 0.5).
        nu: the positive μ of the inflating step, 0 < μ < 1 (default 0.53).
        iterations: the λ|μ iterations, >= 0 (default 50).

    Returns:
        The (n_v, 3) float64 smoothed positions, in the same vertex order.

    Raises:
        GGConvError: ``lamb`` or ``nu`` is not in (0, 1), or ``iterations`` is negative.
    """
    import trimesh  # lazy: a ~1 s import; the command line's parser imports this module (via ggconv.denoise)
    import trimesh.smoothing

    if not 0 < lamb < 1 or not 0 < nu < 1:
        raise GGConvError(f"Taubin needs 0 < lambda, nu < 1, got lambda={lamb}, nu={nu}")
    if iterations < 0:
        raise GGConvError(f"Taubin iterations must be >= 0, got {iterations}")
    mesh = trimesh.Trimesh(
        vertices=np.array(vertices, dtype=np.float64), faces=np.asarray(triangles), process=False
    )
    trimesh.smoothing.filter_taubin(mesh, lamb=lamb, nu=nu, iterations=int(iterations))
    return np.asarray(mesh.vertices, dtype=np.float64)


def _vertex_face_incidence(triangles: np.ndarray, n_vertices: int) -> sp.csr_matrix:
    """``F`` (n_t x n_v), 1 where the face holds the vertex."""
    n_t = triangles.shape[0]
    rows = np.repeat(np.arange(n_t), 3)
    return sp.csr_matrix((np.ones(3 * n_t), (rows, triangles.ravel())), shape=(n_t, n_vertices))


def vertex_update(
    vertices: np.ndarray, triangles: np.ndarray, normals: np.ndarray, iterations: int = 20
) -> np.ndarray:
    """Sun et al. (2007): move vertices so that faces become orthogonal to the target ``normals``.

    ``p_v <- p_v + (1/|F(v)|) Σ_{f∋v} n_f <n_f, c_f - p_v>``, with the centroids ``c_f``
    recomputed every iteration (docs/paper.md#normal-filtering). A vertex in no face stays where it is.

    Args:
        vertices: (n_v, 3) starting vertex positions (copied; not changed).
        triangles: (n_t, 3) vertex indices of the triangles.
        normals: the (n_t, 3) target unit face normals.
        iterations: the update's iterations (default 20).

    Returns:
        The (n_v, 3) float64 moved positions.
    """
    x = np.array(vertices, dtype=np.float64)
    normals = np.asarray(normals, dtype=np.float64)
    incidence = _vertex_face_incidence(triangles, x.shape[0])  # F (n_t x n_v)
    gather = (incidence / 3.0).tocsr()  # centroids c = F x / 3
    scatter = incidence.T.tocsr()  # sums over the faces of each vertex
    count = np.maximum(np.asarray(incidence.sum(axis=0)).ravel(), 1.0)
    # Σ_{f∋v} n_f <n_f, c_f - p_v> = Fᵀ(<n_f, c_f> n_f) - M_v p_v with M_v = Σ_{f∋v} n_f n_fᵀ:
    # sparse products instead of gathers per (face, vertex) pair (4x faster on 139k vertices)
    outer = scatter @ (normals[:, :, None] * normals[:, None, :]).reshape(-1, 9)
    outer = outer.reshape(-1, 3, 3)
    for _ in range(iterations):
        along = np.einsum("ij,ij->i", normals, gather @ x)
        move = scatter @ (along[:, None] * normals) - np.einsum("vij,vj->vi", outer, x)
        x = x + move / count[:, None]
    return x


def bilateral(
    vertices: np.ndarray,
    triangles: np.ndarray,
    sigma_s: float = 0.35,
    normal_iterations: int = 20,
    vertex_iterations: int = 20,
    sigma_c: float | None = None,
) -> np.ndarray:
    """Bilateral normal filtering (Zheng et al. 2011) + vertex update (Sun et al. 2007).

    The local scheme: the neighbours of face i are the faces sharing a vertex with it (i included),
    ``n_i <- normalize(Σ_j A_j exp(-|c_i - c_j|²/2σ_c²) exp(-|n_i - n_j|²/2σ_s²) n_j)`` with the
    centroids fixed, then :func:`vertex_update` to the filtered normals.

    Args:
        vertices: (n_v, 3) vertex positions.
        triangles: (n_t, 3) vertex indices of the triangles.
        sigma_s: the range width σ_s > 0 of the normals (default 0.35).
        normal_iterations: the normal filtering iterations, >= 0 (default 20).
        vertex_iterations: the vertex update's iterations, >= 0 (default 20).
        sigma_c: the spatial width σ_c > 0 (default None: the mean distance between centroids of
            edge-adjacent faces, 1.0 where no faces are adjacent).

    Returns:
        The (n_v, 3) float64 denoised positions, in the same vertex order.

    Raises:
        GGConvError: ``sigma_s`` or ``sigma_c`` is not positive, or an iteration count is negative.
    """
    if not sigma_s > 0:
        raise GGConvError(f"bilateral sigma_s must be positive, got {sigma_s}")
    if normal_iterations < 0 or vertex_iterations < 0:
        raise GGConvError("bilateral iteration counts must be >= 0")
    v = np.asarray(vertices, dtype=np.float64)
    t = np.asarray(triangles, dtype=np.int64)
    area = face_areas(v, t)
    normals = face_normals(v, t)
    centroids = v[t].mean(axis=1)
    if sigma_c is None:
        pairs = edge_adjacent_faces(t)
        sigma_c = (
            float(np.linalg.norm(centroids[pairs[:, 0]] - centroids[pairs[:, 1]], axis=1).mean())
            if len(pairs)
            else 1.0
        )
    if not sigma_c > 0:
        raise GGConvError(f"bilateral sigma_c must be positive, got {sigma_c}")
    incidence = _vertex_face_incidence(t, v.shape[0])
    share = (incidence @ incidence.T).tocoo()  # faces sharing a vertex (self included)
    fi, fj = share.row, share.col
    spatial = area[fj] * np.exp(-np.sum((centroids[fi] - centroids[fj]) ** 2, axis=1) / (2 * sigma_c**2))
    n_t = t.shape[0]
    for _ in range(normal_iterations):
        weight = spatial * np.exp(-np.sum((normals[fi] - normals[fj]) ** 2, axis=1) / (2 * sigma_s**2))
        filtered = sp.csr_matrix((weight, (fi, fj)), shape=(n_t, n_t)) @ normals
        norm = np.linalg.norm(filtered, axis=1, keepdims=True)
        normals = np.divide(filtered, norm, out=normals.copy(), where=norm > 0)
    return vertex_update(v, t, normals, vertex_iterations)

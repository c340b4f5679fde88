"""The degradation model (58) and the noise level estimated from a noisy mesh alone.

* :func:`add_noise` — ``Ṽ = V + ν n`` with ``n`` the unit vertex normals and ``ν ~ N(0, σ²)`` one
  scalar per vertex, ``σ = level × mean edge length`` (docs/paper.md#noise).
* :func:`estimate_noise_level` — σ̂ from the noisy mesh (docs/paper.md#stopping).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from ..errors import GGConvError
from ..mesh.geometry import vertex_normals

NOISE_KINDS = ("gaussian", "impulsive")
#: the share of the vertices impulsive noise moves
IMPULSIVE_SHARE = 0.1


def mean_edge_length(vertices: np.ndarray, edges: np.ndarray) -> float:
    """The mean length of ``edges``, the ``h`` of the noise model (docs/paper.md#noise).

    Args:
        vertices: (n_v, 3) vertex positions.
        edges: (E, 2) vertex index pairs of the edges.

    Returns:
        The mean edge length; 0.0 where there is no edge.
    """
    if len(edges) == 0:
        return 0.0
    return float(np.linalg.norm(vertices[edges[:, 0]] - vertices[edges[:, 1]], axis=1).mean())


def add_noise(
    vertices: np.ndarray,
    triangles: np.ndarray,
    edges: np.ndarray,
    level: float,
    rng: np.random.Generator | int | None = 0,
    kind: str = "gaussian",
) -> np.ndarray:
    """The degradation model (58): ``Ṽ = V + ν n``, ``ν_i ~ N(0, (level × mean edge)²)``.

    One Gaussian scalar per vertex along its unit (area-weighted) normal, as in the denoising
    literature (BASELINES.md); ``σ = level × h`` with ``h`` the mean length of ``edges``
    (docs/paper.md#noise). ``kind="impulsive"``: only a random 10% of the vertices move, with
    ``σ / sqrt(0.1)`` (the same power). Same vertex order; the faces are untouched.

    Args:
        vertices: (n_v, 3) clean vertex positions (normalized frame).
        triangles: (n_t, 3) vertex indices of the triangles (for the vertex normals).
        edges: (E, 2) vertex index pairs of the edges (for ``h``).
        level: the noise level G >= 0.
        rng: a generator, used as it is, or the seed of a new one (default 0).
        kind: "gaussian" (the default) or "impulsive".

    Returns:
        The (n_v, 3) float64 noisy positions ``Ṽ``.

    Raises:
        GGConvError: ``level`` is negative (or NaN), or ``kind`` is unknown.
    """
    if not level >= 0:
        raise GGConvError(f"the noise level must be >= 0, got {level}")
    if kind not in NOISE_KINDS:
        raise GGConvError(f"unknown noise kind {kind!r}; choose one of {', '.join(NOISE_KINDS)}")
    rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    v = np.asarray(vertices, dtype=np.float64)
    sigma = level * mean_edge_length(v, edges)
    scale = np.asarray(rng.standard_normal(v.shape[0]))[:, None] * sigma
    if kind == "impulsive":
        hit = np.asarray(rng.random(v.shape[0]))[:, None] < IMPULSIVE_SHARE
        scale = np.where(hit, scale / np.sqrt(IMPULSIVE_SHARE), 0.0)
    return v + scale * vertex_normals(v, triangles)


def noise_mesh(mesh, level: float, seed: int | np.random.Generator = 0) -> np.ndarray:
    """Noisy positions of a loaded mesh, in its normalized frame (σ relative to its edges).

    Args:
        mesh (ggconv.mesh.Mesh): the clean mesh, with faces.
        level: the noise level G >= 0 (:func:`add_noise`).
        seed: the seed of the noise (default 0); a ``numpy.random.Generator`` is used as it is.

    Returns:
        The (n_v, 3) float64 noisy positions, in ``mesh``'s normalized frame (docs/paper.md#frame).

    Raises:
        GGConvError: ``mesh`` is a point cloud, or ``level`` is negative.
    """
    if mesh.is_point_cloud:
        raise GGConvError("noise along normals needs a mesh with faces, not a point cloud")
    return add_noise(mesh.vertices, mesh.triangles, mesh.edges, level, seed)


def noisy_copy(mesh, level: float, seed=0):
    """A noisy copy (58) of ``mesh`` as a user would load it from a file.

    Same faces, normalized in its own frame (so its operators, built by :func:`apply_model`, are
    the noisy mesh's; docs/paper.md#frame).

    Args:
        mesh (ggconv.mesh.Mesh): the clean mesh, with faces.
        level: the noise level G >= 0 (:func:`add_noise`).
        seed (int | numpy.random.Generator): the seed of the noise, or a generator used as it is
            (default 0).

    Returns:
        (ggconv.mesh.Mesh): The noisy mesh.

    Raises:
        GGConvError: ``mesh`` is a point cloud, or ``level`` is negative.
    """
    return mesh.with_positions(mesh.to_input_frame(noise_mesh(mesh, level, seed)))


def estimate_noise_level(
    vertices: np.ndarray, triangles: np.ndarray, edges: np.ndarray, seed: int = 0
) -> dict:
    """The noise of (58) estimated from the noisy mesh alone (no clean mesh).

    ``σ`` and the level ``σ / h`` (h the clean mean edge length): the scaled median absolute
    deviation of the umbrella vectors' normal components' second difference, over that of unit
    white noise on the same graph, with the edge lengthening by noise undone (the derivation and
    its accuracy: docs/paper.md#stopping).

    Args:
        vertices: (n_v, 3) noisy vertex positions.
        triangles: (n_t, 3) vertex indices of the triangles (for the vertex normals).
        edges: (E, 2) vertex index pairs of the edges, the graph of the means.
        seed: the seed of the unit white noise (default 0).

    Returns:
        ``{"sigma": σ, "level": σ / h, "mean_edge_clean": h}``; the level is ``inf`` where ``h`` is 0.
    """
    v = np.asarray(vertices, dtype=np.float64)
    n = v.shape[0]
    i = np.concatenate([edges[:, 0], edges[:, 1]])
    j = np.concatenate([edges[:, 1], edges[:, 0]])
    adjacency = sp.csr_matrix((np.ones(i.size), (i, j)), shape=(n, n))
    count = np.maximum(np.asarray(adjacency.sum(axis=1)).ravel(), 1.0)

    def second_difference(r):
        r = r - (adjacency @ r) / count
        return r - (adjacency @ r) / count

    def mad(x):
        return 1.4826 * float(np.median(np.abs(x - np.median(x))))

    r = np.einsum("ij,ij->i", vertex_normals(v, triangles), v - (adjacency @ v) / count[:, None])
    r = r - (adjacency @ r) / count
    white = np.random.default_rng(seed).standard_normal(n)
    sigma = mad(r) / mad(second_difference(white))
    lengths_sq = np.sum((v[edges[:, 0]] - v[edges[:, 1]]) ** 2, axis=1)
    lengths = np.sqrt(lengths_sq)
    h = np.sqrt(max(lengths_sq.mean() - 2 * sigma**2, 0.0)) * lengths.mean() / np.sqrt(lengths_sq.mean())
    return {"sigma": sigma, "level": sigma / h if h > 0 else float("inf"), "mean_edge_clean": h}

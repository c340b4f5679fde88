"""Graph operators on the computational mesh: weights, Laplacians, mass, cache (and, from
:mod:`ggconv.torch_operators`, imported on first use, the torch operators).

The normalized Laplacian is ``L = I - D^-1/2 W D^-1/2`` ((7), (15)) with the *symmetric*
normalization (docs/paper.md#normalization): it is symmetric positive semidefinite with spectrum in
[0, 2] and ``D^1/2 1`` in its null space. Edge weights are non-negative by construction
(docs/paper.md#normalization):

* ``robust`` (default): intrinsic-Delaunay cotangent weights (Sharp & Crane 2020, the
  ``robust-laplacian`` package); also the only choice for point clouds;
* ``cotan``: the cotangent formula (6) as it is, signed: the FEM stiffness ``D - W`` with the
  lumped mass gives LaPy's eigenvalues (tests/test_operators.py). Its degrees are positive all the
  same (a triangle adds ``(cot β + cot γ)/2 = sin α / (2 sin β sin γ) > 0`` to the degree of its
  vertex at α), so ``D^-1/2`` exists; E-GGC refuses it (its weights enter powers);
* ``cotan-clamped``: the same with negative weights clamped to 0 (and counted);
* ``uniform``: 1 on every edge of the polygon graph (quads keep their four edges,
  docs/paper.md#computational-mesh).

Operators are built once per mesh and cached on disk (``$GGCONV_CACHE_DIR`` or
``~/.cache/ggconv``), keyed by a hash of the computational mesh and the options.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass

import numpy as np
import robust_laplacian
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.sparse.csgraph import reverse_cuthill_mckee

from . import _cache
from ._choices import WEIGHT_KINDS
from ._files import array_fingerprint
from ._memory import operator_estimate, require
from .errors import GGConvError
from .mesh.geometry import face_areas

_CACHE_VERSION = "2"  # 2: "cotan" became signed
_DENSE_NORM_LIMIT = 1000  # below this many vertices ||L||_2 comes from a dense eigensolver
_LANCZOS_NORM_LIMIT = 100_000  # above, the analytic bound 2
_NORM_LANCZOS_MAXITER = 200  # ARPACK restarts for ||L||_2 (meshes need 5-10); past them the analytic bound 2


# ----------------------------------------------------------------------------- weights
def cotangent_weights(
    vertices: np.ndarray, triangles: np.ndarray, clamp: bool = False
) -> tuple[sp.csr_matrix, int]:
    """Cotangent weights (6), ``w_ij = (cot a_ij + cot b_ij) / 2``, signed or clamped to 0.

    The weight of an edge is negative where the two angles opposite it sum to more than π
    (docs/paper.md#normalization); ``clamp=True`` sets those to 0. Each cotangent comes from its
    corner's own edges, ``e1·e2 / |e1 x e2|``; a degenerate corner (zero cross product) adds 0.

    Args:
        vertices: (n_v, 3) vertex positions (taken as float64).
        triangles: (n_t, 3) vertex indices of the triangles.
        clamp: set the negative weights to 0 (the ``cotan-clamped`` weights); by default (False)
            they are kept, signed (the ``cotan`` weights).

    Returns:
        ``(W, n_negative)``: the symmetric (n_v, n_v) CSR weight matrix (zero diagonal, explicit
            zeros dropped) and the number of edges whose weight is negative, counted before clamping.
    """
    v = np.asarray(vertices, dtype=np.float64)
    t = np.asarray(triangles, dtype=np.int64)
    n = v.shape[0]
    rows, cols, vals = [], [], []
    for corner in range(3):
        # The angle at `corner` is opposite the edge joining the two other corners.
        i, j, k = t[:, corner], t[:, (corner + 1) % 3], t[:, (corner + 2) % 3]
        e1, e2 = v[j] - v[i], v[k] - v[i]
        # cot = e1·e2 / |e1 x e2| from this corner's own edges (cos over sin, the lengths cancel)
        cross = np.linalg.norm(np.cross(e1, e2), axis=1)
        dot = np.einsum("ij,ij->i", e1, e2)
        with np.errstate(divide="ignore", invalid="ignore"):
            cot = np.where(cross > 0, dot / cross, 0.0)
        rows += [j, k]
        cols += [k, j]
        vals += [0.5 * cot, 0.5 * cot]
    w = sp.coo_matrix(
        (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n)
    ).tocsr()  # duplicates (the two triangles of an edge) summed
    w.setdiag(0.0)
    w.eliminate_zeros()
    n_negative = int((w.data < 0).sum() // 2)
    if clamp:
        w.data = np.maximum(w.data, 0.0)
        w.eliminate_zeros()
    return w, n_negative


#: robust-laplacian's point-cloud Laplacian joins each point to its 30 nearest neighbours
POINT_CLOUD_MIN_POINTS = 31


def robust_weights(vertices: np.ndarray, triangles: np.ndarray) -> tuple[sp.csr_matrix, np.ndarray]:
    """Intrinsic-Delaunay cotangent weights (non-negative) and the matching lumped mass.

    The weights of robust-laplacian (Sharp & Crane 2020; docs/paper.md#normalization). With no
    triangles, robust-laplacian's point-cloud Laplacian (local tufted triangulations), which needs
    :data:`POINT_CLOUD_MIN_POINTS` points not all on one line. A vertex that no triangle references
    (it lies on a side of its polygon, whose fan left that zero-area triangle out) gets no weights
    and no mass: robust-laplacian asserts that every vertex is referenced. The intrinsic Delaunay
    weights are >= 0 up to round-off, which is clamped to 0.

    Args:
        vertices: (n_v, 3) vertex positions (taken as float64).
        triangles: (n_t, 3) vertex indices of the triangles; empty for a point cloud.

    Returns:
        ``(W, mass)``: the symmetric (n_v, n_v) CSR weight matrix (zero diagonal) and robust-laplacian's
            (n_v,) vertex masses (0 for a vertex no triangle references).

    Raises:
        GGConvError: a point cloud has fewer than :data:`POINT_CLOUD_MIN_POINTS` points or all its
            points lie on one line, or robust-laplacian could not build the weights.
    """
    v = np.ascontiguousarray(vertices, dtype=np.float64)
    n = v.shape[0]
    if len(triangles) == 0:
        if n < POINT_CLOUD_MIN_POINTS:
            raise GGConvError(
                f"a point cloud needs at least {POINT_CLOUD_MIN_POINTS} points for its Laplacian "
                f"(each is joined to its 30 nearest neighbours); this one has {n}"
            )
        if np.linalg.matrix_rank(v - v.mean(0), tol=1e-9 * float(np.ptp(v, axis=0).max())) < 2:
            raise GGConvError("the point cloud's points all lie on one line: it has no surface Laplacian")
        stiffness, mass = _robust_call("", robust_laplacian.point_cloud_laplacian, v)
        used = np.arange(n)
    else:
        t = np.asarray(triangles, dtype=np.int64)
        used = np.unique(t)
        local = np.full(n, -1, np.int64)
        local[used] = np.arange(used.size)
        stiffness, mass = _robust_call(
            "; try --weights uniform",
            robust_laplacian.mesh_laplacian,
            np.ascontiguousarray(v[used]),
            np.ascontiguousarray(local[t]),
        )
    w = -sp.csr_matrix(stiffness)
    if used.size < n:  # scatter back to the full vertex numbering
        w = w.tocoo()
        w = sp.csr_matrix((w.data, (used[w.row], used[w.col])), shape=(n, n))
    w.setdiag(0.0)
    w.eliminate_zeros()
    # The intrinsic Delaunay weights are >= 0 up to round-off; clamp the round-off.
    w.data = np.maximum(w.data, 0.0)
    w.eliminate_zeros()
    full_mass = np.zeros(n)
    full_mass[used] = sp.csr_matrix(mass).diagonal()
    return w, full_mass


def _robust_call(hint: str, fn, *args):
    """robust-laplacian's C++ checks raise RuntimeError with its own text: ours is a GGConvError."""
    try:
        return fn(*args)
    except RuntimeError as exc:
        raise GGConvError(
            f"robust-laplacian could not build the weights ({str(exc).splitlines()[0]}){hint}"
        ) from exc


def uniform_weights(edges: np.ndarray, n_vertices: int) -> sp.csr_matrix:
    """Graph weights: 1 on each undirected edge of the polygon graph.

    Quads and polygons keep their own edges (docs/paper.md#computational-mesh); an edge listed twice
    (in either direction) is still one edge of weight 1.

    Args:
        edges: the (E, 2) vertex index pairs of the edges (anything that reshapes to it).
        n_vertices: the number of vertices n_v, the size of the matrix.

    Returns:
        The symmetric (n_v, n_v) CSR weight matrix, 1 on every edge.
    """
    e = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    ones = np.ones(2 * len(e))
    w = sp.coo_matrix(
        (ones, (np.r_[e[:, 0], e[:, 1]], np.r_[e[:, 1], e[:, 0]])), shape=(n_vertices, n_vertices)
    ).tocsr()
    w.data[:] = 1.0  # an edge listed twice is still one edge
    return w


def lumped_mass(vertices: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Barycentric lumped mass (16): a third of the area of each incident triangle.

    Triangle areas come from the cross product (:func:`~ggconv.mesh.geometry.face_areas`), which
    equals Heron's formula in (16) and is stable for needle triangles. The masses sum to the
    surface area (docs/paper.md#mass).

    Args:
        vertices: (n_v, 3) vertex positions.
        triangles: (n_t, 3) vertex indices of the triangles.

    Returns:
        The (n_v,) float64 vertex masses, the diagonal of ``B``; 0 for a vertex that no triangle holds.
    """
    t = np.asarray(triangles, dtype=np.int64)
    area = face_areas(vertices, t)
    return np.bincount(t.ravel(), weights=np.repeat(area / 3.0, 3), minlength=len(vertices))


# ----------------------------------------------------------------------------- Laplacians
def normalized_adjacency(weights: sp.spmatrix) -> tuple[sp.csr_matrix, np.ndarray]:
    """``A = D^-1/2 W D^-1/2`` (7) with the symmetric normalization (docs/paper.md#normalization).

    Isolated vertices (``d_i = 0``) get an empty row instead of a division by zero. ``A`` is
    symmetrized, ``(A + Aᵀ) / 2``, so that it is exactly symmetric despite round-off.

    Args:
        weights: the symmetric (n, n) edge weights ``W``, any scipy sparse format (taken as float64).

    Returns:
        ``(A, degrees)``: ``A`` as an (n, n) CSR matrix with sorted indices, and the (n,) degrees
            ``d_i = sum_j w_ij`` (5).
    """
    w = sp.csr_matrix(weights, dtype=np.float64)
    degrees = np.asarray(w.sum(axis=1)).ravel()
    inv_sqrt = np.zeros_like(degrees)
    positive = degrees > 0
    inv_sqrt[positive] = 1.0 / np.sqrt(degrees[positive])
    scale = sp.diags(inv_sqrt)
    a = (scale @ w @ scale).tocsr()
    a = 0.5 * (a + a.T)  # exact symmetry despite round-off
    a.sort_indices()
    return a.tocsr(), degrees


def normalized_laplacian(weights: sp.spmatrix) -> sp.csr_matrix:
    """``L = I - D^-1/2 W D^-1/2`` (15): symmetric, positive semidefinite, spectrum in [0, 2].

    The spectrum stays in [0, 2] for non-negative weights; with signed (cotangent) weights ``L`` is
    still positive semidefinite, but its spectrum may pass 2 (docs/paper.md#normalization). An
    isolated vertex (``d_i = 0``) keeps the row of ``I`` (:func:`normalized_adjacency`).

    Args:
        weights: the symmetric (n, n) edge weights ``W``, any scipy sparse format.

    Returns:
        ``L`` as an (n, n) CSR matrix with sorted indices.
    """
    a, _ = normalized_adjacency(weights)
    lap = (sp.identity(a.shape[0], format="csr") - a).tocsr()
    lap.sort_indices()
    return lap


def edge_adjacent_faces(triangles: np.ndarray) -> np.ndarray:
    """Pairs (f, g), f < g, of triangles sharing an edge (each pair once).

    At an edge with more than two triangles, each of them is paired with the next one by index.

    Args:
        triangles: (n_t, 3) vertex indices of the triangles.

    Returns:
        An (n_pairs, 2) integer array of face indices, ``f < g`` in each row, in the order of the
            shared edges' sorted vertex indices.
    """
    t = np.asarray(triangles, dtype=np.int64)
    edges = np.sort(np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]]), axis=1)
    face = np.tile(np.arange(t.shape[0]), 3)
    order = np.lexsort((face, edges[:, 1], edges[:, 0]))
    edges, face = edges[order], face[order]
    same = np.all(edges[1:] == edges[:-1], axis=1)
    return np.stack([face[:-1][same], face[1:][same]], axis=1)


def shared_edge_lengths(vertices: np.ndarray, triangles: np.ndarray, pairs: np.ndarray) -> np.ndarray:
    """The length of the edge that each pair (f, g) of :func:`edge_adjacent_faces` shares.

    The dual graph's length weights (docs/paper.md#normal-filtering) are these lengths over their mean.

    Args:
        vertices: (n_v, 3) vertex positions (taken as float64).
        triangles: (n_t, 3) vertex indices of the triangles.
        pairs: (n_pairs, 2) indices of faces that share an edge, as :func:`edge_adjacent_faces`
            returns them.

    Returns:
        The (n_pairs,) float64 edge lengths, in the order of ``pairs``.
    """
    t = np.asarray(triangles, dtype=np.int64)
    first, second = t[pairs[:, 0]], t[pairs[:, 1]]
    shared = (first[:, :, None] == second[:, None, :]).any(axis=2)  # f's corners on g
    corners = np.argsort(~shared, axis=1, kind="stable")[:, :2]
    ends = np.take_along_axis(first, corners, axis=1)
    v = np.asarray(vertices, dtype=np.float64)
    return np.linalg.norm(v[ends[:, 0]] - v[ends[:, 1]], axis=1)


def dual_graph_laplacian(
    triangles: np.ndarray, weights: np.ndarray | None = None, pairs: np.ndarray | None = None
) -> sp.csr_matrix:
    """The normalized Laplacian (15) of the dual graph: one node per triangle.

    Two triangles that share an edge are joined by a dual edge, with unit weight or its entry of
    ``weights``. E-GGC on it filters per-face signals such as the face normals
    (docs/paper.md#normal-filtering).

    Args:
        triangles: (n_t, 3) vertex indices of the triangles.
        weights: one weight per pair of :func:`edge_adjacent_faces`, in its order (default None:
            1 on every dual edge).
        pairs: those pairs, where the caller has them already (default None: computed by
            :func:`edge_adjacent_faces`).

    Returns:
        The (n_t, n_t) CSR normalized Laplacian of the dual graph (:func:`normalized_laplacian`).

    Raises:
        GGConvError: ``weights`` is not of shape ``(len(pairs),)``.
    """
    pairs = edge_adjacent_faces(triangles) if pairs is None else pairs
    n = int(np.asarray(triangles).shape[0])
    if weights is None:
        weights = np.ones(len(pairs))
    elif np.shape(weights) != (len(pairs),):
        raise GGConvError(
            f"dual graph weights: expected {len(pairs)} (one per adjacent face pair), "
            f"got shape {np.shape(weights)}"
        )
    w = sp.coo_matrix((weights, (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    return normalized_laplacian((w + w.T).tocsr())


def laplacian_norm_bound(laplacian: sp.spmatrix) -> float:
    """An upper bound on ``||L||_2`` (docs/paper.md#step-sizes), at most the analytic bound.

    The analytic bound is 2 for non-negative weights, Gershgorin's largest absolute row sum where
    some are negative (signed cotangent weights can push the spectrum beyond 2).

    Below 100,000 nodes: the largest eigenvalue ``θ`` by Lanczos (a dense solver up to 1,000 nodes)
    plus its residual's norm and a round-off margin, or the analytic bound where Lanczos does not
    converge; from there on, the analytic bound (why: docs/paper.md#step-sizes).

    Args:
        laplacian: the symmetric (n, n) sparse normalized Laplacian ``L``.

    Returns:
        The bound, the smaller of ``θ + ||r||`` (plus the margin) and the analytic bound; 0.0 for an
            empty graph.
    """
    n = laplacian.shape[0]
    if n == 0:
        return 0.0
    off_diagonal = sp.csr_matrix(laplacian - sp.diags(laplacian.diagonal()))
    if off_diagonal.nnz and off_diagonal.data.max() > 0:  # a negative weight: L_ij = -A_ij > 0
        analytic = float(np.asarray(abs(sp.csr_matrix(laplacian)).sum(axis=1)).max())
    else:
        analytic = 2.0
    if n > _LANCZOS_NORM_LIMIT:
        return analytic
    if n <= _DENSE_NORM_LIMIT:
        theta = float(np.linalg.eigvalsh(laplacian.toarray())[-1])
        residual = 0.0
    else:
        rng = np.random.default_rng(0)
        try:  # a clustered top spectrum (a 10,000-gon's fan) can take 10^5 iterations: cap them
            vals, vecs = spla.eigsh(
                laplacian, k=1, which="LA", tol=1e-8, v0=rng.standard_normal(n), maxiter=_NORM_LANCZOS_MAXITER
            )
        except spla.ArpackNoConvergence:
            return analytic
        theta = float(vals[0])
        residual = float(np.linalg.norm(laplacian @ vecs[:, 0] - theta * vecs[:, 0]))
    return float(min(analytic, theta + residual + 1e-6 * max(theta, 1.0)))


def locality_order(matrix: sp.spmatrix) -> np.ndarray:
    """A renumbering of a sparse symmetric matrix's nodes that keeps neighbours close in memory.

    The reverse Cuthill–McKee order of the matrix's graph. A sparse product gathers the rows of every
    node's neighbours; in a mesh file's order those lie anywhere (a subdivided mesh appends its new
    vertices at the end), so on a large mesh most gathers miss the cache. Training renumbers its
    arrays by this order and maps the result back (:func:`ggconv.spectral.train_spectral`); on
    556k vertices ``addmm`` with 30 columns took 29 ms in this order against 62 ms in the file's (a
    one-off measurement; benchmarks/speed/bench_scale.py records the training epoch).

    Args:
        matrix: a sparse symmetric (n, n) matrix, e.g. ``L``; only its sparsity pattern counts.

    Returns:
        The (n,) int64 ``order``: new node ``k`` is old node ``order[k]``.
    """
    return np.asarray(reverse_cuthill_mckee(sp.csr_matrix(matrix), symmetric_mode=True), dtype=np.int64)


@dataclass
class Operators:
    """Everything built once per mesh: weights ``W``, degrees, ``L`` (15), mass ``B`` (16).

    What :func:`build_operators` returns (docs/paper.md#normalization).

    Attributes:
        weights_kind: the weights' kind: ``robust``, ``cotan``, ``cotan-clamped`` or ``uniform``.
        weights: the symmetric (n_v, n_v) CSR edge weights ``W`` (zero diagonal).
        degrees: the (n_v,) degrees ``d_i = sum_j w_ij`` (5).
        laplacian: the (n_v, n_v) CSR normalized Laplacian ``L = I - D^-1/2 W D^-1/2`` (15).
        mass: the (n_v,) diagonal of the mass ``B``: the lumped mass (16) of the triangles
            (robust-laplacian's for a point cloud).
        norm_bound: an upper bound on ``||L||_2`` (:func:`laplacian_norm_bound`,
            docs/paper.md#step-sizes).
        n_negative_weights: the number of edges whose cotangent weight is negative (counted before
            clamping; 0 for ``robust`` and ``uniform``).
    """

    weights_kind: str
    weights: sp.csr_matrix
    degrees: np.ndarray
    laplacian: sp.csr_matrix
    mass: np.ndarray
    norm_bound: float
    n_negative_weights: int

    @property
    def n_vertices(self) -> int:
        """The number of vertices n_v (the size of ``L``)."""
        return int(self.laplacian.shape[0])

    @property
    def stiffness(self) -> sp.csr_matrix:
        """The unnormalized Laplacian ``D - W`` (14) of the same weights, as a CSR matrix.

        With the mass ``B`` it gives the Laplace–Beltrami problem ``(D - W) φ = λ B φ`` (21) (the FEM one
        for cotangent weights; docs/paper.md#mass).
        """
        return (sp.diags(self.degrees) - self.weights).tocsr()

    def weight_stats(self) -> dict:
        """Summary of the edge weights, as ``ggconv info`` prints it.

        Returns:
            A dict with ``kind`` (:attr:`weights_kind`), ``n_negative`` (:attr:`n_negative_weights`),
                ``n_zero_degree`` (the vertices of degree <= 0) and, where there is an edge, the ``min``,
                ``max`` and ``mean`` of the weights over the undirected edges (each once).
        """
        data = sp.triu(self.weights, k=1).data
        stats = {
            "kind": self.weights_kind,
            "n_negative": self.n_negative_weights,
            "n_zero_degree": int((self.degrees <= 0).sum()),
        }
        if data.size:
            stats.update(min=float(data.min()), max=float(data.max()), mean=float(data.mean()))
        return stats


def _cache_key(mesh, weights: str) -> str:
    return array_fingerprint(
        f"ggconv-operators-{_CACHE_VERSION}-{weights}", mesh.vertices, mesh.triangles, mesh.edges
    )


def build_operators(mesh, weights: str = "robust", cache: bool = True, cache_dir=None) -> Operators:
    """Build (or load from the disk cache) the operators of a :class:`~ggconv.mesh.Mesh`.

    The weights are symmetrized, ``(W + Wᵀ) / 2``; the mass is the lumped mass (16) of the triangles
    (robust-laplacian's for a point cloud). The cache key hashes the computational vertices,
    triangles, polygon edges and the options, so an edited mesh never reuses a stale operator; each
    entry is signed (:mod:`ggconv._cache`), so a damaged or planted one is rebuilt.

    Args:
        mesh (ggconv.mesh.Mesh): the computational mesh (docs/paper.md#computational-mesh).
        weights: the edge weights (docs/paper.md#normalization): ``robust`` (the default,
            intrinsic-Delaunay cotangent weights, :func:`robust_weights`), ``cotan`` (signed) or
            ``cotan-clamped`` (:func:`cotangent_weights`), or ``uniform`` (:func:`uniform_weights`).
            A point cloud takes ``robust`` only.
        cache: read and write the disk cache (default True); ``cache=False`` neither reads nor
            writes it.
        cache_dir (str | pathlib.Path | None): the cache folder (default None: ``$GGCONV_CACHE_DIR``
            or ``~/.cache/ggconv``).

    Returns:
        The mesh's :class:`Operators`.

    Raises:
        GGConvError: ``weights`` is unknown, a point cloud is given weights other than ``robust``,
            the operators need more memory than is available (estimated before building them), or
            robust-laplacian cannot build the weights.
    """
    if weights not in WEIGHT_KINDS:
        raise GGConvError(f"unknown weights {weights!r}; choose one of {', '.join(WEIGHT_KINDS)}")
    if mesh.is_point_cloud and weights != "robust":
        raise GGConvError(f"{weights!r} weights need faces; a point cloud supports only 'robust'")
    name = f"operators-{_cache_key(mesh, weights)}.npz" if cache else None
    cached = _cache.load(name, cache_dir) if name is not None else None
    if cached is not None:
        with contextlib.suppress(Exception):  # a signed entry of another layout is rebuilt
            return _operators_from(cached, weights, mesh.n_vertices)
    require(operator_estimate(mesh.n_vertices), f"the operators of {mesh.n_vertices:,} vertices")
    n_negative = 0
    if weights == "robust":
        w, mass = robust_weights(mesh.vertices, mesh.triangles)
        if not mesh.is_point_cloud:
            mass = lumped_mass(mesh.vertices, mesh.triangles)
    elif weights in ("cotan", "cotan-clamped"):
        w, n_negative = cotangent_weights(mesh.vertices, mesh.triangles, clamp=weights == "cotan-clamped")
        mass = lumped_mass(mesh.vertices, mesh.triangles)
    else:
        w = uniform_weights(mesh.edges, mesh.n_vertices)
        mass = lumped_mass(mesh.vertices, mesh.triangles)
    w = sp.csr_matrix(w)
    w = 0.5 * (w + w.T)
    lap = normalized_laplacian(w)
    mesh_ops = Operators(
        weights,
        w.tocsr(),
        np.asarray(w.sum(axis=1)).ravel(),
        lap,
        mass,
        laplacian_norm_bound(lap),
        n_negative,
    )
    if name is not None:
        w = mesh_ops.weights.tocsr()
        _cache.save(
            name,
            {
                "indptr": w.indptr,
                "indices": w.indices,
                "data": w.data,
                "shape": np.array(w.shape),
                "mass": mesh_ops.mass,
                "norm_bound": mesh_ops.norm_bound,
                "n_negative": mesh_ops.n_negative_weights,
            },
            cache_dir,
        )
    return mesh_ops


def _operators_from(z: dict, weights: str, n_vertices: int) -> Operators:
    w = sp.csr_matrix((z["data"], z["indices"], z["indptr"]), shape=tuple(z["shape"]))
    if w.shape != (n_vertices, n_vertices):
        raise ValueError(f"a cached operator of shape {w.shape}")
    lap = normalized_laplacian(w)
    return Operators(
        weights,
        w,
        np.asarray(w.sum(axis=1)).ravel(),
        lap,
        z["mass"],
        float(z["norm_bound"]),
        int(z["n_negative"]),
    )

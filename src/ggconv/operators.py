"""Graph operators on the computational mesh: weights, Laplacians, mass, torch operators, cache.

The normalized Laplacian is ``L = I - D^-1/2 W D^-1/2`` ((7), (15)) with the *symmetric*
normalization (docs/paper.md#normalization): it is symmetric positive semidefinite with spectrum in [0, 2]
and ``D^1/2 1`` in its null space. Edge weights are non-negative by construction (docs/paper.md#normalization):

* ``robust`` (default): intrinsic-Delaunay cotangent weights (Sharp & Crane 2020, the
  ``robust-laplacian`` package); also the only choice for point clouds;
* ``cotan``: the cotangent formula (6), negative weights clamped to 0 and counted;
* ``uniform``: 1 on every edge of the polygon graph (quads keep their four edges, docs/paper.md#computational-mesh).

Operators are built once per mesh and cached on disk (``$GGCONV_CACHE_DIR`` or
``~/.cache/ggconv``), keyed by a hash of the computational mesh and the options.
"""
from __future__ import annotations

import os
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
import torch

from ._files import array_fingerprint
from ._memory import operator_estimate, require
from .errors import GGConvError

WEIGHT_KINDS = ("robust", "cotan", "uniform")
_CACHE_VERSION = "1"
_DENSE_NORM_LIMIT = 1000  # below this many vertices ||L||_2 comes from a dense eigensolver
_LANCZOS_NORM_LIMIT = 100_000  # above, the analytic bound 2
_NORM_LANCZOS_MAXITER = 200  # ARPACK restarts for ||L||_2 (meshes need 5-10); past them the analytic bound 2


# ----------------------------------------------------------------------------- weights
def cotangent_weights(vertices: np.ndarray, triangles: np.ndarray) -> tuple[sp.csr_matrix, int]:
    """Cotangent weights (6): ``w_ij = (cot a_ij + cot b_ij) / 2``, negatives clamped to 0.

    Returns the symmetric weight matrix (zero diagonal) and the number of edges whose weight was
    negative before clamping (docs/paper.md#normalization: such weights break ``D^-1/2``).
    """
    v = np.asarray(vertices, dtype=np.float64)
    t = np.asarray(triangles, dtype=np.int64)
    n = v.shape[0]
    rows, cols, vals = [], [], []
    for corner in range(3):
        # The angle at `corner` is opposite the edge joining the two other corners.
        i, j, k = t[:, corner], t[:, (corner + 1) % 3], t[:, (corner + 2) % 3]
        e1, e2 = v[j] - v[i], v[k] - v[i]
        cross = np.linalg.norm(np.cross(e1, e2), axis=1)
        dot = np.einsum("ij,ij->i", e1, e2)
        with np.errstate(divide="ignore", invalid="ignore"):
            cot = np.where(cross > 0, dot / cross, 0.0)
        rows += [j, k]
        cols += [k, j]
        vals += [0.5 * cot, 0.5 * cot]
    w = sp.coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                      shape=(n, n)).tocsr()  # duplicates (the two triangles of an edge) summed
    w.setdiag(0.0)
    w.eliminate_zeros()
    n_negative = int((w.data < 0).sum() // 2)
    w.data = np.maximum(w.data, 0.0)
    w.eliminate_zeros()
    return w, n_negative


#: robust-laplacian's point-cloud Laplacian joins each point to its 30 nearest neighbours
POINT_CLOUD_MIN_POINTS = 31


def robust_weights(vertices: np.ndarray, triangles: np.ndarray) -> tuple[sp.csr_matrix, np.ndarray]:
    """Intrinsic-Delaunay cotangent weights (non-negative) and the matching lumped mass.

    With no triangles, robust-laplacian's point-cloud Laplacian (local tufted triangulations),
    which needs :data:`POINT_CLOUD_MIN_POINTS` points not all on one line. A vertex that no
    triangle references (it lies on a side of its polygon, whose fan left that zero-area triangle
    out) gets no weights and no mass: robust-laplacian asserts that every vertex is referenced.
    """
    import robust_laplacian

    v = np.ascontiguousarray(vertices, dtype=np.float64)
    n = v.shape[0]
    if len(triangles) == 0:
        if n < POINT_CLOUD_MIN_POINTS:
            raise GGConvError(f"a point cloud needs at least {POINT_CLOUD_MIN_POINTS} points for its Laplacian "
                              f"(each is joined to its 30 nearest neighbours); this one has {n}")
        if np.linalg.matrix_rank(v - v.mean(0), tol=1e-9 * float(np.ptp(v, axis=0).max())) < 2:
            raise GGConvError("the point cloud's points all lie on one line: it has no surface Laplacian")
        stiffness, mass = _robust_call("", robust_laplacian.point_cloud_laplacian, v)
        used = np.arange(n)
    else:
        t = np.asarray(triangles, dtype=np.int64)
        used = np.unique(t)
        local = np.full(n, -1, np.int64)
        local[used] = np.arange(used.size)
        stiffness, mass = _robust_call("; try --weights uniform", robust_laplacian.mesh_laplacian,
                                       np.ascontiguousarray(v[used]),
                                       np.ascontiguousarray(local[t]))
    w = -sp.csr_matrix(stiffness)
    if used.size < n:        # scatter back to the full vertex numbering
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
        raise GGConvError(f"robust-laplacian could not build the weights ({str(exc).splitlines()[0]}){hint}") from exc


def uniform_weights(edges: np.ndarray, n_vertices: int) -> sp.csr_matrix:
    """Graph weights: 1 on each undirected edge of the polygon graph."""
    e = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    ones = np.ones(2 * len(e))
    w = sp.coo_matrix((ones, (np.r_[e[:, 0], e[:, 1]], np.r_[e[:, 1], e[:, 0]])),
                      shape=(n_vertices, n_vertices)).tocsr()
    w.data[:] = 1.0  # an edge listed twice is still one edge
    return w


def lumped_mass(vertices: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Barycentric lumped mass (16): a third of the area of each incident triangle.

    Triangle areas come from the cross product, which equals Heron's formula in (16) and is
    stable for needle triangles. The masses sum to the surface area.
    """
    v = np.asarray(vertices, dtype=np.float64)
    t = np.asarray(triangles, dtype=np.int64)
    area = 0.5 * np.linalg.norm(np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]]), axis=1)
    return np.bincount(t.ravel(), weights=np.repeat(area / 3.0, 3), minlength=v.shape[0])


# ----------------------------------------------------------------------------- Laplacians
def normalized_adjacency(weights: sp.spmatrix) -> tuple[sp.csr_matrix, np.ndarray]:
    """``A = D^-1/2 W D^-1/2`` (7) with the symmetric normalization (docs/paper.md#normalization).

    Returns ``A`` and the degrees ``d_i = sum_j w_ij`` (5). Isolated vertices (``d_i = 0``) get an
    empty row instead of a division by zero.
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
    """``L = I - D^-1/2 W D^-1/2`` (15): symmetric, positive semidefinite, spectrum in [0, 2]."""
    a, _ = normalized_adjacency(weights)
    lap = (sp.identity(a.shape[0], format="csr") - a).tocsr()
    lap.sort_indices()
    return lap


def edge_adjacent_faces(triangles: np.ndarray) -> np.ndarray:
    """Pairs (f, g), f < g, of triangles sharing an edge (each pair once)."""
    t = np.asarray(triangles, dtype=np.int64)
    edges = np.sort(np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]]), axis=1)
    face = np.tile(np.arange(t.shape[0]), 3)
    order = np.lexsort((face, edges[:, 1], edges[:, 0]))
    edges, face = edges[order], face[order]
    same = np.all(edges[1:] == edges[:-1], axis=1)
    return np.stack([face[:-1][same], face[1:][same]], axis=1)


def dual_graph_laplacian(triangles: np.ndarray, weights: np.ndarray | None = None,
                         pairs: np.ndarray | None = None) -> sp.csr_matrix:
    """The normalized Laplacian (15) of the dual graph: one node per triangle, an edge between
    triangles that share an edge, with unit weights or ``weights`` (one per pair of
    :func:`edge_adjacent_faces`, in its order; ``pairs``: those pairs, where the caller has them).
    E-GGC on it filters per-face signals such as the face normals (docs/paper.md#normal-filtering)."""
    pairs = edge_adjacent_faces(triangles) if pairs is None else pairs
    n = int(np.asarray(triangles).shape[0])
    if weights is None:
        weights = np.ones(len(pairs))
    elif np.shape(weights) != (len(pairs),):
        raise GGConvError(f"dual graph weights: expected {len(pairs)} (one per adjacent face pair), "
                          f"got shape {np.shape(weights)}")
    w = sp.coo_matrix((weights, (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    return normalized_laplacian((w + w.T).tocsr())


def laplacian_norm_bound(laplacian: sp.spmatrix) -> float:
    """An upper bound on ``||L||_2`` (docs/paper.md#step-sizes), at most 2 (the analytic bound).

    Lanczos (or a dense solver for small graphs) gives the largest eigenvalue ``θ`` with its
    residual ``r``; a symmetric matrix has an eigenvalue within ``||r||`` of ``θ``, so ``θ + ||r||``
    (plus a relative margin for round-off) bounds it. Above 100,000 nodes the analytic 2: there
    the top of a mesh's spectrum crowds against 2 (1.9960 on 556k vertices, 1.9853 on 35k), so
    Lanczos converges ever more slowly (7 s on 556k vertices, more than the weights) for a step
    size 0.2% larger.
    """
    n = laplacian.shape[0]
    if n == 0:
        return 0.0
    if n > _LANCZOS_NORM_LIMIT:
        return 2.0
    if n <= _DENSE_NORM_LIMIT:
        theta = float(np.linalg.eigvalsh(laplacian.toarray())[-1])
        residual = 0.0
    else:
        rng = np.random.default_rng(0)
        try:   # a clustered top spectrum (a 10,000-gon's fan) can take 10^5 iterations: cap them
            vals, vecs = spla.eigsh(laplacian, k=1, which="LA", tol=1e-8, v0=rng.standard_normal(n),
                                    maxiter=_NORM_LANCZOS_MAXITER)
        except spla.ArpackNoConvergence:
            return 2.0
        theta = float(vals[0])
        residual = float(np.linalg.norm(laplacian @ vecs[:, 0] - theta * vecs[:, 0]))
    return float(min(2.0, theta + residual + 1e-6 * max(theta, 1.0)))


def p_laplacian(x: torch.Tensor, operator: "GraphOperator", p: float, eps: float = 0.0) -> torch.Tensor:
    """Mesh p-Laplacian (13) of node features ``x`` (n x c), as the appendix (A.14) defines it.

    ``(Δ_p x)_i = sum_j w_ij^(p/2) (||x_i - x_j||^2 + eps^2)^((p-2)/2) (x_i - x_j)`` with the
    normalized weights ``w_ij = A_ij``. (13) prints ``w^(p/2 - 1)``; the energies of Table 1 and
    the appendix give ``w^(p/2)`` (docs/paper.md#layers). The norm is over the feature vector of the
    edge; ``eps`` guards ``p < 2`` where neighbours coincide. ``p = 2`` gives ``(diag(A 1) - A) x``,
    which is ``L x`` only where the rows of ``A`` sum to 1 (the paper's (12) assumes they do; the
    symmetric normalization of docs/paper.md#normalization does not make them).
    """
    i, j = operator.edges
    diff = x[i] - x[j]
    factor = operator.edge_weight ** (p / 2) * (diff.pow(2).sum(1) + eps**2) ** ((p - 2) / 2)
    flux = factor.unsqueeze(1) * diff
    return torch.zeros_like(x).index_add_(0, i, flux).index_add_(0, j, -flux)


# ----------------------------------------------------------------------------- torch operator
class _SymmetricSparseMatmul(torch.autograd.Function):
    """``y = S x`` for a symmetric sparse ``S``: the backward is one more product with ``S``.

    (A plain CSR product under autograd was measured about 30x slower.) The backward calls the
    same function, so double backward works too. ``S`` itself is not differentiated.
    """

    @staticmethod
    def forward(ctx, matrix, x):
        ctx.matrix = matrix
        return matrix @ x

    @staticmethod
    def backward(ctx, grad):
        return None, _SymmetricSparseMatmul.apply(ctx.matrix, grad)


def locality_order(matrix: sp.spmatrix) -> np.ndarray:
    """A renumbering of the nodes of a sparse symmetric matrix's graph that keeps neighbours
    close in memory (reverse Cuthill–McKee): new node ``k`` is old node ``order[k]``.

    A sparse product gathers the rows of every node's neighbours; in a mesh file's order those
    lie anywhere (a subdivided mesh appends its new vertices at the end), so on a large mesh most
    gathers miss the cache. Training renumbers its arrays by this order and maps the result back
    (:func:`ggconv.tasks.spectral.train_spectral`); on 556k vertices ``addmm`` with 30 columns
    took 29 ms in this order against 62 ms in the file's (a one-off measurement;
    benchmarks/bench_scale.py records the training epoch).
    """
    from scipy.sparse.csgraph import reverse_cuthill_mckee

    return np.asarray(reverse_cuthill_mckee(sp.csr_matrix(matrix), symmetric_mode=True), dtype=np.int64)


#: rows per block of :func:`tall_gram`
GRAM_BLOCK = 16384


class _TallGram(torch.autograd.Function):
    @staticmethod
    def forward(ctx, a, b):
        ctx.save_for_backward(a, b)
        if a.shape[0] <= GRAM_BLOCK:
            return a.T @ b
        out = a.new_zeros(a.shape[1], b.shape[1])
        for start in range(0, a.shape[0], GRAM_BLOCK):
            out.addmm_(a[start:start + GRAM_BLOCK].T, b[start:start + GRAM_BLOCK])
        return out

    @staticmethod
    def backward(ctx, grad):
        a, b = ctx.saved_tensors
        return (b @ grad.T if ctx.needs_input_grad[0] else None,
                a @ grad if ctx.needs_input_grad[1] else None)


def tall_gram(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """``aᵀ b`` of two tall n x k matrices, differentiable, summed over blocks of rows.

    MKL's float64 product with the long dimension as the inner one was measured 4x slower than
    the blocked sum at 139k-556k rows (and far worse per row than at 35k); float32 is unaffected.
    """
    return _TallGram.apply(a, b)


def symmetric_matmul(matrix: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
    """Differentiable product of a symmetric sparse (CSR) tensor with dense ``x`` (n or n x c)."""
    if x.dim() == 1:
        return _SymmetricSparseMatmul.apply(matrix, x.unsqueeze(1)).squeeze(1)
    return _SymmetricSparseMatmul.apply(matrix, x)


class SymmetricOperator:
    """Any symmetric sparse matrix (e.g. the stiffness ``D - W``) as a torch CSR tensor whose
    ``matmul`` has the one-product backward; what the losses need of an operator."""

    def __init__(self, matrix: sp.spmatrix, dtype: torch.dtype = torch.float32, device=None):
        self.matrix = _csr_tensor(sp.csr_matrix(matrix, dtype=np.float64), dtype, device)

    def matmul(self, x: torch.Tensor) -> torch.Tensor:
        return symmetric_matmul(self.matrix, x)


def _csr_tensor(matrix: sp.csr_matrix, dtype, device) -> torch.Tensor:
    # 32-bit indices take MKL's faster sparse kernels (measured 0.30 ms against 0.42 ms for 64-bit
    # on a 35k-vertex Laplacian with 15 channels).
    index = np.int32 if matrix.nnz < 2**31 - 1 else np.int64
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="Sparse CSR tensor support is in beta state")
        return torch.sparse_csr_tensor(
            torch.from_numpy(matrix.indptr.astype(index)),
            torch.from_numpy(matrix.indices.astype(index)),
            torch.from_numpy(matrix.data).to(dtype),
            size=matrix.shape, device=device, check_invariants=False)


class GraphOperator:
    """The normalized Laplacian of one graph as torch tensors, the argument every GGC layer takes.

    Attributes: ``laplacian`` (sparse CSR ``L``), ``edges`` (2 x E, each undirected edge once,
    ``i < j``), ``edge_weight`` (E, the normalized weights ``w_ij = A_ij``), ``num_nodes``,
    ``norm_bound`` (an upper bound on ``||L||_2``).
    """

    def __init__(self, laplacian: sp.csr_matrix, norm_bound: float | None = None,
                 dtype: torch.dtype = torch.float32, device: str | torch.device | None = None):
        laplacian = sp.csr_matrix(laplacian, dtype=np.float64)
        self.num_nodes = int(laplacian.shape[0])
        self.norm_bound = float(laplacian_norm_bound(laplacian) if norm_bound is None else norm_bound)
        self._scipy = laplacian
        upper = sp.triu(laplacian, k=1).tocoo()
        self.laplacian = _csr_tensor(laplacian, dtype, device)
        self.edges = torch.from_numpy(np.vstack([upper.row, upper.col]).astype(np.int64)).to(device)
        self.edge_weight = torch.from_numpy(-upper.data).to(dtype=dtype, device=device)
        # The off-diagonal pattern in CSR order, with the undirected edge behind each entry, so
        # that a symmetric matrix with per-edge values (E-GGC's M) is one gather away.
        n_edges = upper.nnz
        ids = np.arange(1, n_edges + 1, dtype=np.float64)
        pattern = sp.coo_matrix((np.r_[ids, ids], (np.r_[upper.row, upper.col], np.r_[upper.col, upper.row])),
                                shape=laplacian.shape).tocsr()
        pattern.sort_indices()
        index = np.int32 if pattern.nnz < 2**31 - 1 else np.int64
        self._pattern = (torch.from_numpy(pattern.indptr.astype(index)).to(device),
                         torch.from_numpy(pattern.indices.astype(index)).to(device),
                         torch.from_numpy(pattern.data.astype(np.int64) - 1).to(device))

    @property
    def dtype(self) -> torch.dtype:
        return self.edge_weight.dtype

    @property
    def device(self) -> torch.device:
        return self.edge_weight.device

    def to(self, device=None, dtype=None) -> "GraphOperator":
        """A copy on another device and/or with another floating dtype."""
        return GraphOperator(self._scipy, self.norm_bound, dtype=dtype or self.dtype,
                             device=device if device is not None else self.device)

    def edge_matrix(self, values: torch.Tensor) -> torch.Tensor:
        """The symmetric sparse CSR matrix with ``values[e]`` at ``(i, j)`` and ``(j, i)`` of edge e.

        Not differentiable by itself: :mod:`ggconv.nn.functional` uses it inside hand-written
        backward passes.
        """
        crow, col, edge_of_entry = self._pattern
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message="Sparse CSR tensor support is in beta state")
            return torch.sparse_csr_tensor(crow, col, values[edge_of_entry], size=(self.num_nodes,) * 2,
                                           check_invariants=False)

    def matmul(self, x: torch.Tensor) -> torch.Tensor:
        """``L @ x`` with the one-product backward (``L`` is symmetric)."""
        return symmetric_matmul(self.laplacian, x)

    __matmul__ = matmul

    def scipy(self) -> sp.csr_matrix:
        """``L`` as a float64 scipy CSR matrix (for metrics and eigensolvers)."""
        return self._scipy

    @classmethod
    def from_edge_index(cls, edge_index: torch.Tensor, edge_weight: torch.Tensor | None = None,
                        num_nodes: int | None = None, **kwargs) -> "GraphOperator":
        """Build from PyTorch Geometric's ``(edge_index, edge_weight)`` for any graph.

        The graph is taken as undirected (``W = max(W, W^T)``, self-loops dropped) and normalized
        as in (7), (15). Edge weights must be non-negative; they are not differentiated.
        """
        ei = edge_index.detach().cpu().numpy().astype(np.int64)
        if ei.ndim != 2 or ei.shape[0] != 2:
            raise GGConvError(f"edge_index must have shape (2, E), got {tuple(ei.shape)}")
        n = int(num_nodes if num_nodes is not None else (ei.max() + 1 if ei.size else 0))
        if ei.size and (ei.min() < 0 or ei.max() >= n):
            raise GGConvError(f"edge_index refers to nodes outside 0..{n - 1}")
        w = (np.ones(ei.shape[1]) if edge_weight is None
             else edge_weight.detach().cpu().numpy().astype(np.float64).ravel())
        if w.shape[0] != ei.shape[1]:
            raise GGConvError(f"edge_weight has {w.shape[0]} entries for {ei.shape[1]} edges")
        if not np.all(np.isfinite(w)) or np.any(w < 0):
            raise GGConvError("edge weights must be finite and non-negative")
        mat = sp.coo_matrix((w, (ei[0], ei[1])), shape=(n, n)).tocsr()
        mat = mat.maximum(mat.T).tocsr()
        mat.setdiag(0.0)
        mat.eliminate_zeros()
        device = kwargs.pop("device", edge_index.device)
        return cls(normalized_laplacian(mat), device=device, **kwargs)


def as_operator(operator_or_edge_index, edge_weight=None, num_nodes: int | None = None,
                cache: dict | None = None, like: torch.Tensor | None = None) -> GraphOperator:
    """Accept a :class:`GraphOperator` or PyG's ``(edge_index, edge_weight)``.

    ``cache`` (a layer's dict) keeps the operator built from an ``edge_index`` so a layer called
    every epoch on the same graph builds it once. ``like`` sets dtype and device.
    """
    if isinstance(operator_or_edge_index, GraphOperator):
        op = operator_or_edge_index
    elif isinstance(operator_or_edge_index, Operators):
        op = operator_or_edge_index.torch()
    elif torch.is_tensor(operator_or_edge_index):
        ei = operator_or_edge_index
        key = (ei.data_ptr(), tuple(ei.shape), None if edge_weight is None else edge_weight.data_ptr(),
               num_nodes)
        op = cache.get(key) if cache is not None else None
        if op is None:
            op = GraphOperator.from_edge_index(ei, edge_weight, num_nodes)
            if cache is not None:
                cache.clear()
                cache[key] = op
    else:
        raise TypeError("expected a GraphOperator or an edge_index tensor, got "
                        f"{type(operator_or_edge_index).__name__}")
    if like is not None and (op.dtype != like.dtype or op.device != like.device):
        op = op.to(device=like.device, dtype=like.dtype)
        if cache is not None and torch.is_tensor(operator_or_edge_index):
            cache[next(iter(cache))] = op
    return op


# ----------------------------------------------------------------------------- per-mesh bundle
@dataclass
class Operators:
    """Everything built once per mesh: weights ``W``, degrees, ``L`` (15), mass ``B`` (16)."""

    weights_kind: str
    weights: sp.csr_matrix
    degrees: np.ndarray
    laplacian: sp.csr_matrix
    mass: np.ndarray
    norm_bound: float
    n_negative_weights: int

    @property
    def n_vertices(self) -> int:
        return int(self.laplacian.shape[0])

    def torch(self, device=None, dtype: torch.dtype = torch.float32) -> GraphOperator:
        """The torch operator for the layers (float32 for training by default)."""
        return GraphOperator(self.laplacian, self.norm_bound, dtype=dtype, device=device)

    def mass_matrix(self) -> sp.csr_matrix:
        """``B`` as a sparse diagonal matrix, for the ``B^-1 L`` variant (Remark 1)."""
        return sp.diags(self.mass).tocsr()

    @property
    def stiffness(self) -> sp.csr_matrix:
        """The unnormalized Laplacian ``D - W`` (14) of the same weights: with the mass ``B`` the
        Laplace–Beltrami problem ``(D - W) φ = λ B φ`` (21) (the FEM one for cotangent weights)."""
        return (sp.diags(self.degrees) - self.weights).tocsr()

    def weight_stats(self) -> dict:
        """Summary of the edge weights, as ``ggconv info`` prints it."""
        data = sp.triu(self.weights, k=1).data
        stats = {"kind": self.weights_kind, "n_negative_clamped": self.n_negative_weights,
                 "n_zero_degree": int((self.degrees <= 0).sum())}
        if data.size:
            stats.update(min=float(data.min()), max=float(data.max()), mean=float(data.mean()))
        return stats


def _cache_dir(cache_dir) -> Path:
    if cache_dir is not None:
        return Path(cache_dir)
    env = os.environ.get("GGCONV_CACHE_DIR")
    return Path(env) if env else Path.home() / ".cache" / "ggconv"


def _cache_key(mesh, weights: str) -> str:
    return array_fingerprint(f"ggconv-operators-{_CACHE_VERSION}-{weights}", mesh.vertices, mesh.triangles, mesh.edges)


def build_operators(mesh, weights: str = "robust", cache: bool = True, cache_dir=None) -> Operators:
    """Build (or load from the disk cache) the operators of a :class:`~ggconv.mesh.Mesh`.

    The cache key hashes the computational vertices, triangles, polygon edges and the options, so
    an edited mesh never reuses a stale operator. ``cache=False`` neither reads nor writes it.
    """
    if weights not in WEIGHT_KINDS:
        raise GGConvError(f"unknown weights {weights!r}; choose one of {', '.join(WEIGHT_KINDS)}")
    if mesh.is_point_cloud and weights != "robust":
        raise GGConvError(f"{weights!r} weights need faces; a point cloud supports only 'robust'")
    path = _cache_dir(cache_dir) / f"operators-{_cache_key(mesh, weights)}.npz" if cache else None
    if path is not None and path.exists():
        try:
            return _load_operators(path, weights)
        except Exception:  # a damaged cache file is rebuilt, never trusted
            pass
    require(operator_estimate(mesh.n_vertices), f"the operators of {mesh.n_vertices:,} vertices")
    n_negative = 0
    if weights == "robust":
        w, mass = robust_weights(mesh.vertices, mesh.triangles)
        if not mesh.is_point_cloud:
            mass = lumped_mass(mesh.vertices, mesh.triangles)
    elif weights == "cotan":
        w, n_negative = cotangent_weights(mesh.vertices, mesh.triangles)
        mass = lumped_mass(mesh.vertices, mesh.triangles)
    else:
        w = uniform_weights(mesh.edges, mesh.n_vertices)
        mass = lumped_mass(mesh.vertices, mesh.triangles)
    w = sp.csr_matrix(w)
    w = 0.5 * (w + w.T)
    lap = normalized_laplacian(w)
    ops = Operators(weights, w.tocsr(), np.asarray(w.sum(axis=1)).ravel(), lap, mass,
                    laplacian_norm_bound(lap), n_negative)
    if path is not None:
        _save_operators(path, ops)
    return ops


def _save_operators(path: Path, ops: Operators) -> None:
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp.npz")
        w = ops.weights.tocsr()
        np.savez(tmp, indptr=w.indptr, indices=w.indices, data=w.data, shape=np.array(w.shape),
                 mass=ops.mass, norm_bound=ops.norm_bound, n_negative=ops.n_negative_weights)
        os.replace(tmp, path)
    except OSError:
        pass  # an unwritable cache only costs a rebuild next time


def _load_operators(path: Path, weights: str) -> Operators:
    with np.load(path) as z:
        w = sp.csr_matrix((z["data"], z["indices"], z["indptr"]), shape=tuple(z["shape"]))
        lap = normalized_laplacian(w)
        return Operators(weights, w, np.asarray(w.sum(axis=1)).ravel(), lap, z["mass"],
                         float(z["norm_bound"]), int(z["n_negative"]))

"""The torch side of the graph operators: the operator the GGC layers take, and the sparse and
tall-skinny products with hand-written backwards that keep training fast.

Split from :mod:`ggconv.operators` so that what needs only the numpy/scipy side (``ggconv info``,
the operator cache, the baselines) does not pay torch's import; every name here is importable from
``ggconv.operators`` too.
"""

from __future__ import annotations

import warnings

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
import torch

from ._memory import factorization_estimate, require
from .errors import GGConvError
from .operators import Operators, laplacian_norm_bound, normalized_laplacian


# ----------------------------------------------------------------------------- torch operator
def sparse_matmul(
    matrix: torch.Tensor, x: torch.Tensor, alpha: float = 1.0, out: torch.Tensor | None = None
) -> torch.Tensor:
    """``alpha (S x)`` for a sparse CSR ``S`` and a dense ``x`` (n x c), not differentiated.

    Written as ``addmm`` with ``beta = 0``: ``S @ x`` zero-fills a buffer, multiplies into it and
    copies the result out, which made it 1.6-2x slower (a 34,834-vertex Laplacian with 15
    channels: 0.58 ms against 0.36 ms in float32).

    Args:
        matrix: the sparse CSR tensor ``S`` (m x n).
        x: the dense (n, c) tensor.
        alpha: the factor of the product (default 1.0).
        out: a contiguous (m, c) buffer to write into, reused from call to call (default None: a
            fresh tensor of ``x``'s dtype and device).

    Returns:
        The (m, c) tensor ``alpha S x``: ``out`` itself where it is given.
    """
    if out is None:
        out = torch.empty(matrix.shape[0], x.shape[1], dtype=x.dtype, device=x.device)
    return torch.addmm(out, matrix, x, beta=0.0, alpha=alpha, out=out)


class _SymmetricSparseMatmul(torch.autograd.Function):
    """``y = S x`` for a symmetric sparse ``S``: the backward is one more product with ``S``.

    (A plain CSR product under autograd was measured about 30x slower.) The backward calls the
    same function, so double backward works too. ``S`` itself is not differentiated.
    """

    @staticmethod
    def forward(ctx, matrix, x):
        ctx.matrix = matrix
        return sparse_matmul(matrix, x)

    @staticmethod
    def backward(ctx, grad):
        return None, _SymmetricSparseMatmul.apply(ctx.matrix, grad)


#: :func:`tall_gram` splits its rows into at least GRAM_BATCHES batches of about GRAM_ROWS rows
GRAM_ROWS = 4096
GRAM_BATCHES = 8


def _gram(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    n = a.shape[0]
    if n < 32 * GRAM_BATCHES:
        return a.T @ b
    batches = max(GRAM_BATCHES, n // GRAM_ROWS)
    rows = n // batches
    head = rows * batches
    out = torch.bmm(
        a[:head].reshape(batches, rows, -1).transpose(1, 2), b[:head].reshape(batches, rows, -1)
    ).sum(0)
    if head < n:
        out.addmm_(a[head:].T, b[head:])
    return out


class _TallGram(torch.autograd.Function):
    @staticmethod
    def forward(ctx, a, b):
        ctx.save_for_backward(a, b)
        return _gram(a, b)

    @staticmethod
    def backward(ctx, grad):
        a, b = ctx.saved_tensors
        return (
            b @ grad.T if ctx.needs_input_grad[0] else None,
            a @ grad if ctx.needs_input_grad[1] else None,
        )


def tall_gram(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """``aᵀ b`` of two tall matrices, differentiable: one batched product over blocks of rows, summed.

    MKL's product with the long dimension as the inner one runs far below its speed on the same
    flops in other shapes: ``xᵀx`` of a 34,834 x 15 float32 ``x`` took 0.53 ms, ``x @ (15 x 15)``
    0.10 ms, and the batched form 0.12 ms (2-4x faster than the plain product at 2.5k-556k rows
    in both dtypes, and than the earlier sum of 16,384-row blocks). The rows are split into at
    least :data:`GRAM_BATCHES` batches of about :data:`GRAM_ROWS` rows (the rows left over are added
    by one more product); below ``32 * GRAM_BATCHES`` rows it is the plain ``a.T @ b``.

    Args:
        a: a tall (n, k) tensor.
        b: a tall (n, m) tensor with the same rows.

    Returns:
        The (k, m) tensor ``aᵀ b``; the backward gives ``b gᵀ`` to ``a`` and ``a g`` to ``b``.
    """
    return _TallGram.apply(a, b)


class _TallLinear(torch.autograd.Function):
    @staticmethod
    def forward(ctx, x, weight, bias):
        ctx.save_for_backward(x, weight)
        return torch.addmm(bias, x, weight.T)

    @staticmethod
    def backward(ctx, grad):
        x, weight = ctx.saved_tensors
        return (
            grad @ weight if ctx.needs_input_grad[0] else None,
            _gram(grad, x) if ctx.needs_input_grad[1] else None,
            _gram(grad, grad.new_ones(grad.shape[0], 1)).squeeze(1) if ctx.needs_input_grad[2] else None,
        )


def tall_linear(x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor) -> torch.Tensor:
    """``x Wᵀ + b`` for a tall ``x`` (n x k), as ``torch.nn.functional.linear``, with a faster backward.

    The weight's gradient ``gᵀ x`` and the bias's ``gᵀ 1`` come from :func:`tall_gram`'s batched
    product (``g.sum(0)`` of a 34,834 x 15 float32 ``g``: 0.26 ms; ``torch.mv(g.T, 1)`` 0.24 ms;
    batched 0.16 ms).

    Args:
        x: the tall (n, k) input.
        weight: the (m, k) weight ``W`` (``torch.nn.Linear``'s layout).
        bias: the (m,) bias ``b``.

    Returns:
        The (n, m) tensor ``x Wᵀ + b``, differentiable in all three arguments.
    """
    return _TallLinear.apply(x, weight, bias)


def symmetric_matmul(matrix: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
    """Differentiable product of a symmetric sparse (CSR) tensor with dense ``x`` (n or n x c).

    The backward of ``S x`` is one more product with ``S``, since ``S`` is symmetric (a plain CSR
    product under autograd was measured about 30x slower); it is differentiable again (double
    backward). ``S`` itself is not differentiated.

    Args:
        matrix: the symmetric sparse CSR tensor ``S`` (n x n).
        x: a dense (n,) or (n, c) tensor.

    Returns:
        ``S x``, of the shape of ``x``.
    """
    if x.dim() == 1:
        return _SymmetricSparseMatmul.apply(matrix, x.unsqueeze(1)).squeeze(1)
    return _SymmetricSparseMatmul.apply(matrix, x)


class SymmetricOperator:
    """Any symmetric sparse matrix as a torch CSR tensor whose ``matmul`` has the one-product backward.

    What the losses need of an operator, e.g. for the stiffness ``D - W`` (docs/paper.md#mass).

    Args:
        matrix: the symmetric scipy sparse matrix (converted through float64 CSR).
        dtype: the tensor's dtype (default float32).
        device (str | torch.device | None): where the tensor lives (default None: the CPU).

    Attributes:
        matrix (torch.Tensor): the sparse CSR tensor.
    """

    def __init__(self, matrix: sp.spmatrix, dtype: torch.dtype = torch.float32, device=None):
        self.matrix = _csr_tensor(sp.csr_matrix(matrix, dtype=np.float64), dtype, device)

    def matmul(self, x: torch.Tensor) -> torch.Tensor:
        """``S @ x`` with the one-product backward (:func:`symmetric_matmul`).

        Args:
            x: a dense (n,) or (n, c) tensor of the operator's dtype and device.

        Returns:
            ``S x``, of the shape of ``x``.
        """
        return symmetric_matmul(self.matrix, x)


class ShiftedInverse:
    """``(λB + 2L)^-1 B`` of one graph, factored once (SuperLU), for the solved S-GGC layer.

    ``λB + 2L`` is the Hessian of the S-GGC energy (33) with a data term,
    ``λ/2 ||x - y||²_B + tr(xᵀLx)``; its minimizer is ``λ (λB + 2L)^-1 B y``
    (docs/paper.md#solved-sggc). ``B = I`` for the normalized L; with a mass, ``L`` is the
    stiffness and ``B`` the lumped mass (docs/paper.md#mass). The matrix is symmetric positive
    definite for λ > 0.

    Args:
        laplacian: the (n, n) ``L`` (scipy sparse, float64).
        lam: λ > 0.
        mass: the diagonal of B (n), or None for ``B = I`` (the default).

    Raises:
        GGConvError: λ is not positive, or the factors need more memory than is available.
    """

    def __init__(self, laplacian: sp.spmatrix, lam: float, mass: np.ndarray | None = None):
        if not lam > 0:
            raise GGConvError(f"the solved S-GGC layer needs λ > 0, got {lam}")
        n = laplacian.shape[0]
        require(factorization_estimate(n), f"the solved S-GGC layer's factorization of {n:,} vertices")
        self.lam = float(lam)
        self.mass = None if mass is None else np.asarray(mass, dtype=np.float64)
        diagonal = sp.identity(n, format="csc") if mass is None else sp.diags(self.mass, format="csc")
        self._lu = spla.splu((2.0 * sp.csc_matrix(laplacian) + self.lam * diagonal).tocsc())

    def minimizer(self, y: np.ndarray) -> np.ndarray:
        """``λ (λB + 2L)^-1 B y``, the minimizer of ``λ/2 ||x - y||²_B + tr(xᵀLx)``.

        Args:
            y: the (n,) or (n, c) float64 data term.

        Returns:
            The minimizer, of ``y``'s shape, float64.
        """
        y = np.asarray(y, dtype=np.float64)
        if self.mass is not None:
            y = self.mass[:, None] * y if y.ndim == 2 else self.mass * y
        return self.lam * self._lu.solve(y)


class _Minimizer(torch.autograd.Function):
    """``λ (λI + 2L)^-1 y`` in float64 whatever ``y``'s dtype; the backward is the same solve
    (the matrix is symmetric)."""

    @staticmethod
    def forward(ctx, y, inverse):
        ctx.inverse = inverse
        out = inverse.minimizer(y.detach().cpu().double().numpy())
        return torch.from_numpy(out).to(dtype=y.dtype, device=y.device)

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, grad):
        out = ctx.inverse.minimizer(grad.cpu().double().numpy())
        return torch.from_numpy(out).to(dtype=grad.dtype, device=grad.device), None


def shifted_minimizer(inverse: ShiftedInverse, y: torch.Tensor) -> torch.Tensor:
    """``λ (λI + 2L)^-1 y`` for a tensor, differentiable in ``y`` (docs/paper.md#solved-sggc).

    The solve runs on the CPU in float64; the result has ``y``'s dtype and device.

    Args:
        inverse: the factored ``λI + 2L``.
        y: the (n, c) data term.

    Returns:
        The (n, c) minimizer.
    """
    return _Minimizer.apply(y, inverse)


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
            size=matrix.shape,
            device=device,
            check_invariants=False,
        )


class GraphOperator:
    """The normalized Laplacian of one graph as torch tensors, the argument every GGC layer takes.

    Build it from a mesh's operators with :meth:`from_operators`, from PyTorch Geometric's
    ``(edge_index, edge_weight)`` with :meth:`from_edge_index`, or from any normalized Laplacian
    (15) (docs/paper.md#normalization).

    Args:
        laplacian: the (n, n) normalized Laplacian ``L`` (any scipy sparse format; kept as float64
            CSR for :meth:`scipy` and :meth:`to`).
        norm_bound: an upper bound on ``||L||_2`` (default None: computed by
            :func:`~ggconv.operators.laplacian_norm_bound`; docs/paper.md#step-sizes).
        dtype: the tensors' floating dtype (default float32).
        device: where the tensors live (default None: the CPU).

    Attributes:
        laplacian (torch.Tensor): the sparse CSR ``L``.
        edges (torch.Tensor): (2, E) int64, each undirected edge once, ``i < j``.
        edge_weight (torch.Tensor): (E,) the normalized weights ``w_ij = A_ij``.
        num_nodes (int): the number of nodes n.
        norm_bound (float): an upper bound on ``||L||_2``.
        nonnegative (bool): False for signed (cotangent) weights, which E-GGC's ``w^(p/2)`` cannot take.
    """

    @classmethod
    def from_operators(
        cls, ops: Operators, dtype: torch.dtype | None = None, device: str | torch.device | None = None
    ) -> GraphOperator:
        """The torch operator of a mesh's :class:`~ggconv.operators.Operators` for the layers.

        Args:
            ops: what :func:`~ggconv.operators.build_operators` returned for the mesh.
            dtype: the tensors' dtype (default float32, for training).
            device: where the tensors live (default: the CPU).

        Returns:
            The operator of ``ops.laplacian`` with its norm bound ``ops.norm_bound``.
        """
        return cls(ops.laplacian, ops.norm_bound, dtype=dtype or torch.float32, device=device)

    def __init__(
        self,
        laplacian: sp.csr_matrix,
        norm_bound: float | None = None,
        dtype: torch.dtype = torch.float32,
        device: str | torch.device | None = None,
    ):
        laplacian = sp.csr_matrix(laplacian, dtype=np.float64)
        self.num_nodes = int(laplacian.shape[0])
        self.norm_bound = float(laplacian_norm_bound(laplacian) if norm_bound is None else norm_bound)
        self._scipy = laplacian
        self._inverses: dict[float, ShiftedInverse] = {}
        #: the generalized problem the solved S-GGC layer iterates on, (stiffness, lumped mass), or
        #: None for L's own (:meth:`with_problem`)
        self.problem: tuple[sp.csr_matrix, np.ndarray] | None = None
        upper = sp.triu(laplacian, k=1).tocoo()
        self.laplacian = _csr_tensor(laplacian, dtype, device)
        self.edges = torch.from_numpy(np.vstack([upper.row, upper.col]).astype(np.int64)).to(device)
        self.edge_weight = torch.from_numpy(-upper.data).to(dtype=dtype, device=device)
        #: False for signed (cotangent) weights, which E-GGC's w^(p/2) cannot take
        self.nonnegative = bool((upper.data <= 0).all())
        # The off-diagonal pattern in CSR order, with the undirected edge behind each entry, so
        # that a symmetric matrix with per-edge values (E-GGC's M) is one gather away.
        n_edges = upper.nnz
        ids = np.arange(1, n_edges + 1, dtype=np.float64)
        pattern = sp.coo_matrix(
            (np.r_[ids, ids], (np.r_[upper.row, upper.col], np.r_[upper.col, upper.row])),
            shape=laplacian.shape,
        ).tocsr()
        pattern.sort_indices()
        index = np.int32 if pattern.nnz < 2**31 - 1 else np.int64
        self._pattern = (
            torch.from_numpy(pattern.indptr.astype(index)).to(device),
            torch.from_numpy(pattern.indices.astype(index)).to(device),
            torch.from_numpy(pattern.data.astype(np.int64) - 1).to(device),
        )

    @property
    def dtype(self) -> torch.dtype:
        """The floating dtype of the operator's tensors."""
        return self.edge_weight.dtype

    @property
    def device(self) -> torch.device:
        """The device the operator's tensors live on."""
        return self.edge_weight.device

    def to(self, device=None, dtype=None) -> GraphOperator:
        """A copy on another device and/or with another floating dtype.

        Args:
            device (str | torch.device | None): the copy's device (default None: this operator's).
            dtype (torch.dtype | None): the copy's floating dtype (default None: this operator's).

        Returns:
            A new :class:`GraphOperator`, built again from the same float64 ``L`` and norm bound,
            with the same :attr:`problem`.
        """
        copy = GraphOperator(
            self._scipy,
            self.norm_bound,
            dtype=dtype or self.dtype,
            device=device if device is not None else self.device,
        )
        copy.problem = self.problem
        return copy

    def matmul(self, x: torch.Tensor) -> torch.Tensor:
        """``L @ x`` with the one-product backward (``L`` is symmetric).

        Args:
            x: a dense (n,) or (n, c) tensor of the operator's dtype and device.

        Returns:
            ``L x``, of the shape of ``x``.
        """
        return symmetric_matmul(self.laplacian, x)

    __matmul__ = matmul

    def scipy(self) -> sp.csr_matrix:
        """``L`` as a float64 scipy CSR matrix (for metrics and eigensolvers).

        Returns:
            The float64 CSR matrix the operator was built from (not a copy).
        """
        return self._scipy

    def with_problem(self, stiffness: sp.spmatrix, mass: np.ndarray) -> GraphOperator:
        """This operator with the generalized problem ``(D - W) φ = λ B φ`` for the solved layer.

        The stepped layers still propagate with L; the solved S-GGC layer iterates on
        ``(stiffness, mass)`` instead (docs/paper.md#solved-sggc, #mass).

        Args:
            stiffness: the (n, n) stiffness ``D - W``.
            mass: the (n,) lumped mass.

        Returns:
            ``self``, changed in place.
        """
        self.problem = (sp.csr_matrix(stiffness, dtype=np.float64), np.asarray(mass, dtype=np.float64))
        self._inverses.clear()
        return self

    @property
    def mass(self) -> torch.Tensor | None:
        """The lumped mass of :meth:`with_problem` as a tensor of the operator's dtype, or None."""
        if self.problem is None:
            return None
        return torch.as_tensor(self.problem[1], dtype=self.dtype, device=self.device)

    @property
    def spectral_scale(self) -> float:
        """The mean of ``diag(L) / B`` of the solved layer's problem: 1 for the normalized L."""
        if self.problem is None:
            return 1.0
        stiffness, mass = self.problem
        return float(np.mean(stiffness.diagonal() / mass))

    def shifted_inverse(self, lam: float) -> ShiftedInverse:
        """``(λB + 2L)^-1 B``, factored on the first call for each λ and kept with the operator.

        ``L`` and ``B`` are the problem of :meth:`with_problem` where one is set, else L and I.

        Args:
            lam: λ > 0.

        Returns:
            The :class:`ShiftedInverse`.

        Raises:
            GGConvError: from :class:`ShiftedInverse` (λ not positive, too little memory).
        """
        if lam not in self._inverses:
            matrix, mass = (self._scipy, None) if self.problem is None else self.problem
            self._inverses[lam] = ShiftedInverse(matrix, lam, mass)
        return self._inverses[lam]

    @classmethod
    def from_edge_index(
        cls,
        edge_index: torch.Tensor,
        edge_weight: torch.Tensor | None = None,
        num_nodes: int | None = None,
        **kwargs,
    ) -> GraphOperator:
        """Build from PyTorch Geometric's ``(edge_index, edge_weight)`` for any graph.

        The graph is taken as undirected (``W = max(W, W^T)``, self-loops dropped) and normalized
        as in (7), (15) (docs/paper.md#normalization). Edge weights must be non-negative; they are not
        differentiated.

        Args:
            edge_index: the (2, E) integer tensor of the edges' node pairs.
            edge_weight: the (E,) edge weights (default None: 1 on every edge).
            num_nodes: the number of nodes n (default None: one more than the largest index of
                ``edge_index``, 0 for no edges).
            **kwargs (Any): passed on to the constructor (``norm_bound``, ``dtype``, ``device``);
                ``device`` defaults to ``edge_index``'s.

        Returns:
            The operator of the graph's normalized Laplacian.

        Raises:
            GGConvError: ``edge_index`` is not of shape (2, E) or refers to nodes outside ``0..n-1``,
                ``edge_weight`` has not one entry per edge, or a weight is negative or not finite.
        """
        ei = edge_index.detach().cpu().numpy().astype(np.int64)
        if ei.ndim != 2 or ei.shape[0] != 2:
            raise GGConvError(f"edge_index must have shape (2, E), got {tuple(ei.shape)}")
        n = int(num_nodes if num_nodes is not None else (ei.max() + 1 if ei.size else 0))
        if ei.size and (ei.min() < 0 or ei.max() >= n):
            raise GGConvError(f"edge_index refers to nodes outside 0..{n - 1}")
        w = (
            np.ones(ei.shape[1])
            if edge_weight is None
            else edge_weight.detach().cpu().numpy().astype(np.float64).ravel()
        )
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


def as_operator(
    operator_or_edge_index,
    edge_weight=None,
    num_nodes: int | None = None,
    cache: dict | None = None,
    like: torch.Tensor | None = None,
) -> GraphOperator:
    """Accept a :class:`GraphOperator` or PyG's ``(edge_index, edge_weight)``.

    A mesh's :class:`~ggconv.operators.Operators` is accepted too (converted by
    :meth:`GraphOperator.from_operators`, float32 on the CPU).

    Args:
        operator_or_edge_index (GraphOperator | ggconv.operators.Operators | torch.Tensor): the
            operator as it is, a mesh's operators, or a (2, E) ``edge_index`` tensor
            (:meth:`GraphOperator.from_edge_index`).
        edge_weight (torch.Tensor | None): with an ``edge_index``, its (E,) weights (default None:
            1 on every edge).
        num_nodes: with an ``edge_index``, the number of nodes (default None: from ``edge_index``).
        cache: a layer's dict that keeps the operator built from an ``edge_index`` (one entry, keyed
            by the tensors' data pointers, the shape and ``num_nodes``), so a layer called every epoch
            on the same graph builds it once (default None: built on every call).
        like: a tensor whose dtype and device the operator is given (default None: as it is); the
            converted operator replaces the cached one.

    Returns:
        The :class:`GraphOperator`.

    Raises:
        TypeError: ``operator_or_edge_index`` is of another type.
        GGConvError: the ``edge_index`` or its weights are invalid (:meth:`GraphOperator.from_edge_index`).
    """
    graph_op: GraphOperator | None
    if isinstance(operator_or_edge_index, GraphOperator):
        graph_op = operator_or_edge_index
    elif isinstance(operator_or_edge_index, Operators):
        graph_op = GraphOperator.from_operators(operator_or_edge_index)
    elif torch.is_tensor(operator_or_edge_index):
        ei = operator_or_edge_index
        key = (
            ei.data_ptr(),
            tuple(ei.shape),
            None if edge_weight is None else edge_weight.data_ptr(),
            num_nodes,
        )
        graph_op = cache.get(key) if cache is not None else None
        if graph_op is None:
            graph_op = GraphOperator.from_edge_index(ei, edge_weight, num_nodes)
            if cache is not None:
                cache.clear()
                cache[key] = graph_op
    else:
        raise TypeError(
            f"expected a GraphOperator or an edge_index tensor, got {type(operator_or_edge_index).__name__}"
        )
    if like is not None and (graph_op.dtype != like.dtype or graph_op.device != like.device):
        graph_op = graph_op.to(device=like.device, dtype=like.dtype)
        if cache is not None and torch.is_tensor(operator_or_edge_index):
            cache[next(iter(cache))] = graph_op
    return graph_op


# ----------------------------------------------------------------------------- per-mesh bundle

"""Functional forms of the GGC iterations (Propositions 5.1-5.6), their energies, and GST.

Every function takes node features ``x`` (n_v x n_f) and a :class:`~ggconv.torch_operators.GraphOperator`
and runs ``K`` iterations with an explicit step ``alpha``; the layers in :mod:`ggconv.nn` choose
``alpha`` from the convergence bounds. The ``*_energy`` functions return the energy each iteration
descends, as printed or as resolved in docs/paper.md, so that users and tests can check descent.

The paper's λ weighs a different term in each family, and the arguments say which: ``fidelity``
(the data / shrinkage term of S-GGC (33), (38) and E-GGC (51)) and ``sparsity`` (``||x||_p^p`` of
p-GGC (44), (47)).
"""

from __future__ import annotations

import warnings

import torch

from ..errors import GGConvError
from ..torch_operators import GraphOperator, sparse_matmul, tall_gram

_TINY_BETA = 1e-30  # keeps the powers in (40) finite where a threshold is exactly 0


# ----------------------------------------------------------------------------- GST
def gst_threshold(beta: torch.Tensor, p: float) -> torch.Tensor:
    """Threshold ``τ(β)`` of (40) below which GST returns 0 (``τ = β`` at ``p = 1``).

    ``τ = (2β(1-p))^(1/(2-p)) + βp (2β(1-p))^((p-1)/(2-p))``: the ``|z|`` at which the non-zero
    local minimum of (A.9) ties with 0 (docs/paper.md#gst: ``τ = β`` only at ``p = 1``).

    Args:
        beta: the threshold parameter ``β >= 0``, any shape (a float is converted to a tensor);
            for ``p < 1`` values below 1e-30 are raised to 1e-30, which keeps the powers finite.
        p: the exponent, in (0, 1].

    Returns:
        ``τ(β)``, of the shape of ``beta`` (``beta`` itself at ``p = 1``).
    """
    beta = torch.as_tensor(beta)
    if p == 1:
        return beta
    beta = beta.clamp_min(_TINY_BETA)
    base = 2.0 * beta * (1.0 - p)
    return base ** (1.0 / (2.0 - p)) + beta * p * base ** ((p - 1.0) / (2.0 - p))


def gst(z: torch.Tensor, beta, p: float, iters: int = 8) -> torch.Tensor:
    """Generalized soft thresholding ``T_p^GST(z; β)`` (39)-(41) (Zuo et al. 2013).

    Elementwise minimizer of ``h(s) = ½ (s - z)² + β |s|^p`` for ``0 < p <= 1`` (A.9). Where
    ``|z| > τ(β)`` (40), the fixed point ``s <- |z| - βp s^(p-1)`` started at ``s = |z|`` solves (41)
    (it contracts with rate at most p/2, so ``iters`` = 8 is accurate to ~1e-5 relative for
    p = 0.5); the result is ``sign(z) s``, and 0 below the threshold (docs/paper.md#gst). ``p = 1``
    is soft thresholding. ``beta`` broadcasts against ``z`` (a per-feature row for (46)).

    Differentiable almost everywhere: the powers are evaluated only on the support (off it the
    base is replaced by τ), so gradients are finite at and around 0.

    Args:
        z: the input, any shape.
        beta (float | torch.Tensor): ``β >= 0``, broadcasting against ``z``; taken in ``z``'s dtype
            and device.
        p: the exponent, in (0, 1].
        iters: the fixed-point iterations of (41) (default 8; unused at ``p = 1``).

    Returns:
        ``T_p^GST(z; β)``, of the shape of ``z``.

    Raises:
        ValueError: ``p`` is not in (0, 1].
    """
    if not 0.0 < p <= 1.0:
        raise ValueError(f"GST needs 0 < p <= 1, got p={p}")
    beta = torch.as_tensor(beta, dtype=z.dtype, device=z.device)
    magnitude = z.abs()
    if p == 1:
        return torch.sign(z) * torch.relu(magnitude - beta)
    beta = beta.clamp_min(_TINY_BETA)
    tau = gst_threshold(beta, p)
    # Off the support the base is τ > 0, so s^(p-1) stays finite; the support indicator is
    # sign(relu(|z| - τ)) rather than a boolean mask (boolean ops are ~20x slower on CPU here).
    base = torch.maximum(magnitude, tau)
    s = base
    for _ in range(iters):
        s = base - beta * p * s.pow(p - 1.0)
    return torch.sign(z) * torch.sign(torch.relu(magnitude - tau)) * s


# ----------------------------------------------------------------------------- S-GGC
class _SGGCChain(torch.autograd.Function):
    """K steps of ``x <- x A - L (x B) + C``, with a hand-written backward.

    Both S-GGC forms are this recursion: (32) with scalars ``A = 1 - αλ``, ``B = 2α``, ``C = 0``
    (one fused sparse ``addmm`` per step); (37) with ``A = I - αλθ1``, ``B = 2αθ2``, ``C = αλ y θ1``.
    Running the K steps as one function costs one sparse product per step forward and one per
    step backward (``L`` is symmetric), without autograd's per-operation overhead and buffers.
    ``A``/``B`` are Python floats (then not differentiated, and ``C`` is None) or n_f x n_f tensors.
    """

    @staticmethod
    def forward(ctx, laplacian, x, a, b, c, K):
        ctx.laplacian, ctx.K, ctx.scalar, ctx.has_c = laplacian, K, not torch.is_tensor(a), c is not None
        if ctx.scalar:
            ctx.coefficients = (a, b)
            for _ in range(K):
                x = sparse_matmul(laplacian, x, alpha=-b).add_(x, alpha=a)
            return x
        iterates, xb = [], None
        for _ in range(K):
            iterates.append(x)
            # -L (x B) + x A, the second product accumulated in place (no slices, no copies);
            # x B in one reused buffer (a fresh large one costs its pages on every step)
            xb = torch.mm(x, b, out=xb) if xb is not None else x @ b
            x = sparse_matmul(laplacian, xb, alpha=-1.0).addmm_(x, a)
            if c is not None:
                x = x + c
        ctx.save_for_backward(a, b, *iterates)
        return x

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, grad):
        lap = ctx.laplacian
        if ctx.scalar:
            a, b = ctx.coefficients
            for _ in range(ctx.K):
                grad = sparse_matmul(lap, grad, alpha=-b).add_(grad, alpha=a)
            return None, grad, None, None, None, None
        a, b, *iterates = ctx.saved_tensors
        grad_a, grad_b = torch.zeros_like(a), torch.zeros_like(b)
        grad_c = torch.zeros_like(grad) if ctx.has_c else None
        # L G in one buffer and G in two, reused from step to step (a fresh large buffer costs
        # its pages every time); the incoming G is autograd's, never written
        incoming, lap_grad, spare = grad, None, None
        for x in reversed(iterates):
            if grad_c is not None:
                grad_c += grad
            # x' = x A - (L x) B: ∂A = xᵀ G, ∂B = -xᵀ L G (L symmetric), ∂x = G Aᵀ - L G Bᵀ
            lap_grad = sparse_matmul(lap, grad, out=lap_grad)
            grad_a += tall_gram(x, grad)
            grad_b -= tall_gram(x, lap_grad)
            step = torch.mm(grad, a.T, out=spare) if spare is not None else grad @ a.T
            spare, grad = (grad if grad is not incoming else None), step.addmm_(lap_grad, b.T, alpha=-1.0)
        return None, grad, grad_a, grad_b, grad_c, None


def sggc(x: torch.Tensor, operator: GraphOperator, alpha: float, fidelity: float, K: int) -> torch.Tensor:
    """Non-parametric S-GGC iterations (32): ``x <- (I - 2αL - λα) x``, K times (λ = ``fidelity``).

    Gradient descent on ``E(x) = λ/2 ||x||² + tr(xᵀ L x)`` (33); converges for
    ``0 < α < 2 / (λ + 2||L||_2)``. With ``λ = 0``, ``α = 1/2``, one iteration is ``A x`` (Remark 2).
    The K steps run as one fused sparse chain with a hand-written backward (docs/paper.md#updates).

    Args:
        x: the features (n_v x n_f).
        operator: the graph's operator (its ``L``).
        alpha: the step ``α`` (not checked against the bound here; :class:`~ggconv.nn.SGGC` does).
        fidelity: ``λ``.
        K: the number of iterations.

    Returns:
        The iterate after K steps (n_v x n_f), differentiable in ``x`` (``α`` and ``λ`` are floats
        and are not differentiated).
    """
    return _SGGCChain.apply(operator.laplacian, x, 1.0 - alpha * fidelity, 2.0 * alpha, None, K)


def sggc_energy(x: torch.Tensor, operator: GraphOperator, fidelity: float) -> torch.Tensor:
    """``E(x) = λ/2 ||x||_F² + tr(xᵀ L x)`` (33), the energy :func:`sggc` descends.

    See docs/paper.md#updates.

    Args:
        x: the features (n_v x n_f).
        operator: the graph's operator.
        fidelity: ``λ``.

    Returns:
        The energy, a 0-dim tensor.
    """
    return 0.5 * fidelity * x.pow(2).sum() + (x * operator.matmul(x)).sum()


def sggc_parametric(
    x: torch.Tensor,
    operator: GraphOperator,
    theta1: torch.Tensor,
    theta2: torch.Tensor,
    alpha,
    fidelity: float,
    K: int,
    y: torch.Tensor | None = None,
) -> torch.Tensor:
    """Parametric S-GGC iterations (37): ``x <- x - α[λ (x - y) θ1 + 2 L x θ2]`` (λ = ``fidelity``).

    Gradient descent on (38), ``λ/2 ||(x - y) W1||² + tr(W2ᵀ xᵀ L x W2)`` with ``θ = W Wᵀ``;
    converges for ``0 < α < 2 / (λ||θ1||_2 + 2||L||_2 ||θ2||_2)``. ``y = 0`` when omitted
    (Tasks A-D "neglect y", docs/paper.md#layers). The K steps run as one fused sparse chain with a
    hand-written backward (docs/paper.md#updates).

    Args:
        x: the features (n_v x n_f).
        operator: the graph's operator.
        theta1: ``θ1 = W1 W1ᵀ`` (n_f x n_f).
        theta2: ``θ2 = W2 W2ᵀ`` (n_f x n_f).
        alpha (float | torch.Tensor): the step ``α`` (not checked against the bound here), e.g. the
            0-dim tensor of :meth:`~ggconv.nn.SGGC.step_size`.
        fidelity: ``λ``.
        K: the number of iterations.
        y: the data term (n_v x n_f); ``None`` (the default) for ``y = 0``.

    Returns:
        The iterate after K steps (n_v x n_f), differentiable in ``x``, ``θ1``, ``θ2``, ``y`` and
        a tensor ``α``.
    """
    eye = torch.eye(theta1.shape[0], dtype=x.dtype, device=x.device)
    a = eye - alpha * fidelity * theta1
    b = 2.0 * alpha * theta2
    c = None if y is None else alpha * fidelity * (y @ theta1)
    return _SGGCChain.apply(operator.laplacian, x, a, b, c, K)


def sggc_parametric_energy(
    x,
    operator: GraphOperator,
    w1: torch.Tensor,
    w2: torch.Tensor,
    fidelity: float,
    y: torch.Tensor | None = None,
) -> torch.Tensor:
    """(38): ``λ/2 ||(x - y) W1||_F² + tr(W2ᵀ xᵀ L x W2)``, the energy :func:`sggc_parametric` descends.

    See docs/paper.md#updates.

    Args:
        x (torch.Tensor): the features (n_v x n_f).
        operator: the graph's operator.
        w1: ``W1`` (n_f x n_f), with ``θ1 = W1 W1ᵀ``.
        w2: ``W2`` (n_f x n_f), with ``θ2 = W2 W2ᵀ``.
        fidelity: ``λ``.
        y: the data term (n_v x n_f); ``None`` (the default) for ``y = 0``.

    Returns:
        The energy, a 0-dim tensor.
    """
    residual = x if y is None else x - y
    xw2 = x @ w2
    return 0.5 * fidelity * (residual @ w1).pow(2).sum() + (xw2 * operator.matmul(xw2)).sum()


# ----------------------------------------------------------------------------- p-GGC
def pggc(
    x: torch.Tensor,
    operator: GraphOperator,
    alpha: float,
    sparsity: float,
    p: float,
    K: int,
    gst_iters: int = 8,
) -> torch.Tensor:
    """Non-parametric p-GGC iterations (43): ``x <- T_p^GST((I - 2αL) x; αλ)`` (λ = ``sparsity``).

    Proximal gradient on ``E(x) = λ ||x||_p^p + tr(xᵀ L x)`` (44), ``0 < p <= 1``. Monotone descent
    needs ``α <= 1 / (2||L||_2)`` (docs/paper.md#step-sizes; the printed ``1/||L||_2`` is not enough).
    GST: docs/paper.md#gst.

    Args:
        x: the features (n_v x n_f).
        operator: the graph's operator.
        alpha: the step ``α`` (not checked against the bound here; :class:`~ggconv.nn.PGGC` does).
        sparsity: ``λ``; each step thresholds with ``β = αλ``.
        p: the exponent, in (0, 1].
        K: the number of iterations.
        gst_iters: the fixed-point iterations inside each GST (default 8).

    Returns:
        The iterate after K steps (n_v x n_f), differentiable in ``x`` almost everywhere.

    Raises:
        ValueError: ``p`` is not in (0, 1] (raised by :func:`gst`).
    """
    for _ in range(K):
        x = gst(x - 2.0 * alpha * operator.matmul(x), alpha * sparsity, p, gst_iters)
    return x


def pggc_energy(x: torch.Tensor, operator: GraphOperator, sparsity: float, p: float) -> torch.Tensor:
    """(44): ``λ ||x||_p^p + tr(xᵀ L x)``, the energy :func:`pggc` descends.

    ``|x|^p`` has a zero (not NaN) gradient at 0. See docs/paper.md#updates.

    Args:
        x: the features (n_v x n_f).
        operator: the graph's operator.
        sparsity: ``λ``.
        p: the exponent, in (0, 1].

    Returns:
        The energy, a 0-dim tensor.
    """
    return sparsity * _abs_pow(x, p).sum() + (x * operator.matmul(x)).sum()


def pggc_parametric(
    x: torch.Tensor,
    operator: GraphOperator,
    w1_pow: torch.Tensor,
    theta2: torch.Tensor,
    alpha,
    sparsity: float,
    p: float,
    K: int,
    gst_iters: int = 8,
) -> torch.Tensor:
    """Parametric p-GGC iterations (46): ``x <- T_p^GST(x - 2α L x θ2; αλ|w_l|^p)`` (λ = ``sparsity``).

    ``w1_pow`` is ``|w_l|^p`` for the diagonal ``w`` of ``W1`` — the power, not ``w``, because
    it is all (46)-(47) use and at small p it stays finite where ``w`` itself overflows. Feature
    ``l`` is thresholded with ``β_l = αλ|w_l|^p`` (A.12), docs/paper.md#gst. Proximal gradient
    on (47), ``λ ||x W1||_p^p + tr(W2ᵀ xᵀ L x W2)``, monotone for ``α <= 1 / (2||L||_2 ||θ2||_2)``
    (docs/paper.md#step-sizes).

    Args:
        x: the features (n_v x n_f).
        operator: the graph's operator.
        w1_pow: ``|w_l|^p`` (n_f), e.g. :attr:`~ggconv.nn.PGGC.w1_pow`.
        theta2: ``θ2 = W2 W2ᵀ`` (n_f x n_f).
        alpha (float | torch.Tensor): the step ``α`` (not checked against the bound here), e.g. the
            0-dim tensor of :meth:`~ggconv.nn.PGGC.step_size`.
        sparsity: ``λ``.
        p: the exponent, in (0, 1].
        K: the number of iterations.
        gst_iters: the fixed-point iterations inside each GST (default 8).

    Returns:
        The iterate after K steps (n_v x n_f), differentiable almost everywhere in ``x``,
        ``w1_pow``, ``θ2`` and a tensor ``α``.

    Raises:
        ValueError: ``p`` is not in (0, 1] (raised by :func:`gst`).
    """
    beta = alpha * sparsity * w1_pow
    for _ in range(K):
        x = gst(x - 2.0 * alpha * operator.matmul(x @ theta2), beta, p, gst_iters)
    return x


def pggc_parametric_energy(
    x, operator: GraphOperator, w1_pow: torch.Tensor, w2: torch.Tensor, sparsity: float, p: float
) -> torch.Tensor:
    """(47): ``λ ||x W1||_p^p + tr(W2ᵀ xᵀ L x W2)`` with ``W1 = diag(w)``, ``w1_pow = |w|^p``.

    The energy :func:`pggc_parametric` descends; see docs/paper.md#updates.

    Args:
        x (torch.Tensor): the features (n_v x n_f).
        operator: the graph's operator.
        w1_pow: ``|w_l|^p`` (n_f).
        w2: ``W2`` (n_f x n_f), with ``θ2 = W2 W2ᵀ``.
        sparsity: ``λ``.
        p: the exponent, in (0, 1].

    Returns:
        The energy, a 0-dim tensor.
    """
    xw2 = x @ w2
    return sparsity * (_abs_pow(x, p) * w1_pow).sum() + (xw2 * operator.matmul(xw2)).sum()


def _abs_pow(x: torch.Tensor, p: float) -> torch.Tensor:
    # |x|^p with a zero (not NaN) gradient at 0 for p <= 1.
    magnitude = x.abs()
    nonzero = magnitude > 0
    return torch.where(nonzero, torch.where(nonzero, magnitude, 1.0).pow(p), 0.0)


# ----------------------------------------------------------------------------- E-GGC
def _row_sq_norms(a: torch.Tensor) -> torch.Tensor:
    """``(a * a).sum(1)`` as a batched 1 x F by F x 1 product: for the E x F edge differences
    (F ~ 8) measured ~30% faster than the elementwise product and the narrow reduction."""
    return torch.bmm(a.unsqueeze(1), a.unsqueeze(2)).view(-1)


class _EGGCStructures:
    """Per-operator sparse structures of the E-GGC fast path, built once and cached on it.

    ``incidence``: the E x n_v signed edge-vertex matrix (``incidence @ x`` gives ``x_i - x_j``
    per edge in one sparse product, faster than two gathers); ``pattern``: the symmetric
    off-diagonal CSR pattern with the edge behind each entry (``edge_of_entry``) and, per
    edge, the positions of its two entries (``pos_ij``, ``pos_ji``).
    """

    def __init__(self, operator: GraphOperator):
        i, j = operator.edges
        n, n_edges = operator.num_nodes, i.numel()
        device = operator.device
        crow, col, edge_of_entry = operator._pattern
        self.crow, self.col, self.edge_of_entry = crow, col, edge_of_entry
        self.size = (n, n)
        rows = torch.arange(n_edges + 1, device=device, dtype=crow.dtype) * 2
        cols = torch.stack([i, j], 1).reshape(-1).to(col.dtype)
        signs = torch.tensor([1.0, -1.0], device=device).repeat(n_edges)
        self._incidence_parts = (rows, cols, signs, (n_edges, n))
        order = torch.argsort(edge_of_entry, stable=True).reshape(-1, 2)
        # entries of edge e in CSR order: the (i, j) one (row i < j) comes first
        self.pos_ij, self.pos_ji = order[:, 0].contiguous(), order[:, 1].contiguous()
        self._by_dtype: dict = {}

    def _csr(self, crow, col, values, size):
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message="Sparse CSR tensor support is in beta state")
            return torch.sparse_csr_tensor(crow, col, values, size=size, check_invariants=False)

    def _matrices(self, dtype) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        if dtype not in self._by_dtype:
            rows, cols, signs, size = self._incidence_parts
            incidence = self._csr(rows, cols, signs.to(dtype), size)
            pattern = self._csr(
                self.crow,
                self.col,
                torch.zeros(self.col.numel(), dtype=dtype, device=signs.device),
                self.size,
            )
            self._by_dtype[dtype] = (incidence, pattern, incidence.t().to_sparse_csr())
        return self._by_dtype[dtype]

    def incidence(self, dtype) -> torch.Tensor:
        return self._matrices(dtype)[0]

    def incidence_t(self, dtype) -> torch.Tensor:
        """The n_v x E transpose of :meth:`incidence` (CSR): ``incidence_t @ z`` scatters per-edge
        rows to their two vertices with signs."""
        return self._matrices(dtype)[2]

    def matrix(self, edge_values: torch.Tensor) -> torch.Tensor:
        """The symmetric CSR matrix with ``edge_values[e]`` at both entries of edge e."""
        return self._csr(self.crow, self.col, edge_values.index_select(0, self.edge_of_entry), self.size)

    def edge_dots(self, a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
        """Per edge e = (i, j): ``a_i · b_j + a_j · b_i`` (one sampled dense-dense product)."""
        sampled = torch.sparse.sampled_addmm(self._matrices(a.dtype)[1], a, b.T, beta=0.0).values()
        return sampled.index_select(0, self.pos_ij) + sampled.index_select(0, self.pos_ji)


def _eggc_structures(operator: GraphOperator) -> _EGGCStructures:
    cached = getattr(operator, "_eggc_structures", None)
    if cached is None:
        cached = _EGGCStructures(operator)
        operator._eggc_structures = cached  # type: ignore[attr-defined]  # cached on the operator
    return cached


class _MeanEdgeLength(torch.autograd.Function):
    """``mean_e ||x_i - x_j||`` from the edge differences ``diff = incidence @ x`` (computed once
    by the caller and reused by the first E-GGC step), backward by one product with the
    transposed incidence (two row gathers and their scatter-add backward measured ~3x slower)."""

    @staticmethod
    def forward(ctx, operator, x, diff):
        lengths = (_row_sq_norms(diff) + 1e-30).sqrt()
        ctx.operator = operator
        ctx.save_for_backward(diff, lengths)
        return lengths.mean()

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, grad):
        diff, lengths = ctx.saved_tensors
        z = diff * (grad / lengths.numel() / lengths).unsqueeze(1)
        return None, _eggc_structures(ctx.operator).incidence_t(z.dtype) @ z, None


def _edge_differences(x: torch.Tensor, operator: GraphOperator) -> torch.Tensor:
    """``x_i - x_j`` per edge (E x F), one sparse product, outside autograd (the Functions
    that take it carry their own backward through ``x``)."""
    if operator.edges[0].numel() == 0:
        return x.new_zeros(0, x.shape[1])
    return _eggc_structures(operator).incidence(x.dtype) @ x.detach()


def _epsilon(x: torch.Tensor, operator: GraphOperator, eps: float, diff: torch.Tensor) -> torch.Tensor:
    if diff.shape[0] == 0:
        return x.new_tensor(1e-12)
    return eps * _MeanEdgeLength.apply(operator, x, diff) + 1e-12


def eggc_epsilon(x: torch.Tensor, operator: GraphOperator, eps: float) -> torch.Tensor:
    """The guard ``ε = eps × mean edge length of the features x`` (docs/paper.md#layers).

    Computed once from the layer input, so the energy the K iterations descend is fixed.
    A floor of 1e-12 keeps ``(·)^((p-2)/2)`` finite when every feature coincides.

    Args:
        x: the features (n_v x n_f).
        operator: the graph's operator (each undirected edge counts once in the mean).
        eps: the factor.

    Returns:
        ε, a 0-dim tensor: ``eps × mean edge length + 1e-12`` (1e-12 for a graph without edges),
        differentiable in ``x``.
    """
    return _epsilon(x, operator, eps, _edge_differences(x, operator))


class _EGGCStep(torch.autograd.Function):
    """One E-GGC iteration ``x' = (M x + λ y) / (M 1 + λ)`` with a hand-written backward.

    ``M_ij = w_ij s_ij^q`` with ``s_ij = w_ij ||x_i - x_j||² + ε²`` and ``q = (p - 2)/2``. The
    edge differences ``diff`` are one sparse product with the signed incidence matrix (passed in
    when the caller has them already); ``M x`` and the row sums ``M 1`` one sparse product with
    ``[x | 1]``. The backward is two more sparse products (``M`` is symmetric, and the derivative
    through ``s`` is a weighted Laplacian product) and one sampled dense-dense product for the
    per-edge derivative ``g_i·x_j + g_j·x_i`` (measured ~3x faster than four row gathers, and
    as fast as ``g_i·x_i + g_j·x_j - (g_i - g_j)·diff_e``). Plain autograd over gathers and
    ``index_add`` measured about 10x slower. ``fidelity`` is a float or a per-feature row;
    ``eps_sq`` a 0-dim tensor.
    """

    @staticmethod
    def forward(ctx, operator, x, y, fidelity, eps_sq, p, diff=None):
        st = _eggc_structures(operator)
        w = operator.edge_weight
        if diff is None:
            diff = _edge_differences(x, operator)
        s = w * _row_sq_norms(diff) + eps_sq
        m = w * s.pow((p - 2.0) / 2.0)
        x1 = torch.cat([x, x.new_ones(x.shape[0], 1)], 1)
        out = st.matrix(m) @ x1
        mx, degree = out[:, :-1], out[:, -1:]
        den = degree + fidelity
        x_new = (mx + fidelity * y) / den
        ctx.operator, ctx.p = operator, p
        ctx.save_for_backward(x1, y, fidelity if torch.is_tensor(fidelity) else None, s, m, den, x_new)
        ctx.fidelity = fidelity
        return x_new

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, grad):
        x1, y, fidelity_t, s, m, den, x_new = ctx.saved_tensors
        operator, p = ctx.operator, ctx.p
        st = _eggc_structures(operator)
        fidelity = fidelity_t if fidelity_t is not None else ctx.fidelity
        w = operator.edge_weight
        g_num = grad / den
        g_den = -(g_num * x_new)  # per feature; the degree gets the sum over features
        # through M x (M symmetric) and, per edge value m_e, through M x and the row sums of M:
        # g_m[e] = g_i·x_j + g_j·x_i + g_degree_i + g_degree_j = edge_dots([g | g_degree], [x | 1])
        grad_x = st.matrix(m) @ g_num
        g_m = st.edge_dots(torch.cat([g_num, g_den.sum(1, keepdim=True)], 1), x1)
        # m = w s^q  ->  ds = q m / s;  s = w ||x_i - x_j||² + ε²
        g_s = g_m * ((p - 2.0) / 2.0) * m / s
        c = 2.0 * g_s * w  # d s / d(x_i - x_j) = 2 w (x_i - x_j): a Laplacian with edge values c
        cx = st.matrix(c) @ x1
        grad_x = grad_x + cx[:, -1:] * x1[:, :-1] - cx[:, :-1]
        grad_y = g_num * fidelity if ctx.needs_input_grad[2] else None
        grad_fidelity = None
        if ctx.needs_input_grad[3]:
            grad_fidelity = (g_num * y + g_den).sum(0)
            grad_fidelity = grad_fidelity if fidelity_t.dim() else grad_fidelity.sum()
            grad_fidelity = grad_fidelity.reshape(fidelity_t.shape)
        grad_eps = g_s.sum() if ctx.needs_input_grad[4] else None
        return None, grad_x, grad_y, grad_fidelity, grad_eps, None, None


def eggc(
    x: torch.Tensor,
    operator: GraphOperator,
    fidelity,
    p: float,
    K: int,
    y: torch.Tensor | None = None,
    epsilon=None,
    eps: float = 1e-3,
) -> torch.Tensor:
    """E-GGC iterations (49): ``x <- D^-1 (M x + λ y)`` with ``d_i = sum_j M_ij + λ`` (50).

    ``fidelity`` is a scalar (Prop. 5.5) or a per-feature row ``λ θ1_l / θ2_l`` (Prop. 5.6 as
    resolved in docs/paper.md#layers). ``y`` defaults to the input ``x``. Each iteration is a Jacobi
    step on the quadratic majorizer of the ε-smoothed energy (:func:`eggc_energy`); the majorizer's
    Hessian ``L_M + λI`` satisfies ``2 diag - H = D_M + M + λI ≻ 0``, so the energy decreases
    monotonically for ``1 < p <= 2``. ``M_ij = w_ij (w_ij ||x_i - x_j||² + ε²)^((p-2)/2)`` is the
    majorizer's weight; at ε = 0 it is (50) with ``w_ij^(p/2)`` for ``(1 - L_ij)^(p/2)``
    (docs/paper.md#layers). ``epsilon`` defaults to :func:`eggc_epsilon` of ``x`` with factor ``eps``.

    Args:
        x: the features (n_v x n_f), the first iterate.
        operator: the graph's operator; its edge weights must be non-negative.
        fidelity (float | torch.Tensor): ``λ``, a scalar or a per-feature row (n_f).
        p: the exponent, in (1, 2] for the monotone descent (not checked here; :class:`~ggconv.nn.EGGC`
            checks it).
        K: the number of iterations.
        y: the data term (n_v x n_f); ``None`` (the default) uses ``x``.
        epsilon (float | torch.Tensor | None): the guard ε, fixed for the K iterations; ``None``
            (the default) computes it from ``x``.
        eps: the factor of :func:`eggc_epsilon` where ``epsilon`` is ``None`` (default 1e-3).

    Returns:
        The iterate after K steps (n_v x n_f), differentiable in ``x`` (also through ε where it is
        computed from ``x``), ``y``, a tensor ``fidelity`` and a tensor ``epsilon``.

    Raises:
        GGConvError: the operator's edge weights are signed (its ``w_ij`` enter powers).
    """
    if not operator.nonnegative:
        raise GGConvError(
            "E-GGC needs non-negative edge weights (its w_ij enter powers); these are signed: "
            "use --weights robust or cotan-clamped"
        )
    if y is None:
        y = x
    diff = _edge_differences(x, operator)
    if epsilon is None:
        epsilon = _epsilon(x, operator, eps, diff)
    eps_sq = torch.as_tensor(epsilon, dtype=x.dtype, device=x.device) ** 2
    for _ in range(K):
        x = _EGGCStep.apply(operator, x, y, fidelity, eps_sq, p, diff)
        diff = None  # type: ignore[assignment]  # the later steps compute their own
    return x


def eggc_energy(
    x: torch.Tensor, operator: GraphOperator, fidelity, p: float, y: torch.Tensor, epsilon
) -> torch.Tensor:
    """The ε-smoothed (51) (docs/paper.md#layers) that :func:`eggc` descends.

    ``(1/p) sum_{edges} (||(∇x)_ij||² + ε²)^(p/2) + sum_l (λ_l / 2) ||x_l - y_l||²`` with
    ``(∇x)_ij = sqrt(w_ij)(x_i - x_j)`` (8), each undirected edge once.

    Args:
        x: the features (n_v x n_f).
        operator: the graph's operator.
        fidelity (float | torch.Tensor): ``λ_l``, a scalar or a per-feature row (n_f).
        p: the exponent, in (1, 2].
        y: the data term (n_v x n_f).
        epsilon (float | torch.Tensor): the guard ε, e.g. :func:`eggc_epsilon` of the iteration's input.

    Returns:
        The energy, a 0-dim tensor.
    """
    i, j = operator.edges
    grad_sq = operator.edge_weight * (x[i] - x[j]).pow(2).sum(1)
    smooth = (grad_sq + epsilon**2).pow(p / 2.0).sum() / p
    return smooth + 0.5 * (fidelity * (x - y).pow(2)).sum()

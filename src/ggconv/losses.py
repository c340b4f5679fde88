"""The G-GNN loss (59): ``γ1 L1 + γ2 L2 + L3``, in torch (float32 or float64 for training).

Every term takes an optional ``mass`` (the diagonal of the lumped mass B (16)): then the
eigenproblem is the generalized ``L φ = λ B φ`` (21), ``L`` the stiffness, and the inner products
are B's — ``R = xᵀLx / xᵀBx`` (22), ``L1 = Σ_j ||B^-1/2 (L x^j - R_j B x^j)||²``,
``L2 = ||xᵀBx - I||²``, ``L3 = ||x xᵀ B V - V||²_B`` — for Laplace–Beltrami eigenfunctions rather
than graph-Laplacian ones (docs/paper.md#mass).

L1, L2 and the Rayleigh quotients are the differentiable twins of :func:`ggconv.metrics.eigen_residuals`,
:func:`~ggconv.metrics.orthonormality_errors` and :func:`~ggconv.metrics.rayleigh_quotients`
(summed over the columns: L1 = Ne·ER, L2 = Ne·EOR, docs/paper.md#loss): the same formulas on torch
tensors, in the training dtype and with gradients, where the metrics convert to float64 numpy for
reporting. tests/test_losses_metrics.py holds them equal.
"""

from __future__ import annotations

import torch

from .mesh.geometry import face_normals_torch
from .torch_operators import GraphOperator, tall_gram


def _weighted(x: torch.Tensor, mass: torch.Tensor | None) -> torch.Tensor:
    return x if mass is None else mass.unsqueeze(1) * x


def rayleigh_quotients(
    x: torch.Tensor, operator: GraphOperator, mass: torch.Tensor | None = None
) -> torch.Tensor:
    """``R(L, x^j) = <L x^j, x^j> / <x^j, x^j>_B`` ((20), (22)) for every column of ``x``.

    See docs/paper.md#loss (docs/paper.md#mass with ``mass``).

    Args:
        x: the output (n_v x Ne).
        operator: ``L``, anything with a ``matmul`` (with ``mass``, the stiffness of (21)).
        mass: the diagonal of B (n_v); ``None`` (the default) for ``B = I``.

    Returns:
        The Ne quotients, differentiable in ``x``; the denominator is clamped at the dtype's
        smallest positive normal number, so a zero column gives 0.
    """
    return _rayleigh(operator.matmul(x), x, mass)


def _rayleigh(lx, x, mass):
    return (lx * x).sum(0) / (_weighted(x, mass) * x).sum(0).clamp_min(torch.finfo(x.dtype).tiny)


def eigen_residual_loss(
    x: torch.Tensor, operator: GraphOperator, mass: torch.Tensor | None = None
) -> torch.Tensor:
    """L1 = ``sum_j ||L x^j - R(L, x^j) x^j||²`` (59) with the sign fixed (docs/paper.md#loss).

    With ``mass``, ``sum_j ||B^-1/2 (L x^j - R_j B x^j)||²`` (docs/paper.md#mass).

    Args:
        x: the output (n_v x Ne).
        operator: ``L``, anything with a ``matmul`` (with ``mass``, the stiffness of (21)).
        mass: the diagonal of B (n_v); ``None`` (the default) for ``B = I``.

    Returns:
        L1, a 0-dim tensor differentiable in ``x``.
    """
    lx = operator.matmul(x)
    residual = lx - _weighted(x, mass) * _rayleigh(lx, x, mass)
    return residual.pow(2).sum() if mass is None else (residual.pow(2) / mass.unsqueeze(1)).sum()


def orthonormality_loss(x: torch.Tensor, mass: torch.Tensor | None = None) -> torch.Tensor:
    """L2 = ``||xᵀ x - I||_F²`` (59) (``xᵀBx`` with ``mass``).

    See docs/paper.md#loss (docs/paper.md#mass with ``mass``).

    Args:
        x: the output (n_v x Ne).
        mass: the diagonal of B (n_v); ``None`` (the default) for ``B = I``.

    Returns:
        L2, a 0-dim tensor differentiable in ``x``.
    """
    gram = tall_gram(x, _weighted(x, mass))
    return (gram - torch.eye(gram.shape[0], dtype=x.dtype, device=x.device)).pow(2).sum()


def reconstruction_loss(
    x: torch.Tensor, target: torch.Tensor, projection: bool = True, mass: torch.Tensor | None = None
) -> torch.Tensor:
    """L3 (59): ``||x xᵀ V - V||_F²`` (Tasks A-D, the projection (26)) or ``||x - V||_F²`` (Task E);
    with ``mass`` the B-orthogonal projection ``x xᵀ B V`` and the B-norm.

    ``x (xᵀ V)`` is evaluated right to left, so the cost is O(n_v · n_e · 3), never n_v².
    See docs/paper.md#loss (docs/paper.md#mass with ``mass``).

    Args:
        x: the output (n_v x Ne; n_v x 3 for Task E).
        target: the coordinates ``V`` (``Ṽ`` for Task E), n_v x 3.
        projection: True (the default) for the projection form ``||x xᵀ V - V||²``, False for
            ``||x - V||²``.
        mass: the diagonal of B (n_v); ``None`` (the default) for ``B = I``.

    Returns:
        L3, a 0-dim tensor differentiable in ``x``.
    """
    recon = x @ tall_gram(x, _weighted(target, mass)) if projection else x
    return _weighted((recon - target).pow(2), mass).sum()


def _squared_norm(x: torch.Tensor) -> torch.Tensor:
    """``||x||_F²`` of a contiguous tensor as one BLAS dot (``x.pow(2).sum()`` is 3x slower)."""
    flat = x.reshape(-1)
    return torch.dot(flat, flat)


class _SpectralTerms(torch.autograd.Function):
    """``(L1, L2, L3)`` of (59) together (no mass, the projection L3), with a hand-written backward.

    The gradients in closed form, with ``r = L x - x R`` (columnwise ``R``), ``G = xᵀx``,
    ``P = xᵀV`` and ``E = x P - V``:

        ∂L1/∂x = 2 (L r - r R)     (``r_jᵀ x_j = 0``, so R's own derivative drops out)
        ∂L2/∂x = 4 x (G - I)
        ∂L3/∂x = 2 (E Pᵀ + V (xᵀE)ᵀ)

    so that an epoch costs one sparse product forward and one backward, a few tall-skinny
    products, and no autograd buffers per elementwise operation (docs/paper.md#loss).
    """

    @staticmethod
    def forward(ctx, x, operator, target, with_l1):
        gram = tall_gram(x, x)
        projection = tall_gram(x, target)
        error = torch.addmm(target, x, projection, beta=-1.0)
        terms = x.new_zeros(3)
        terms[1] = (gram - torch.eye(gram.shape[0], dtype=x.dtype, device=x.device)).pow(2).sum()
        terms[2] = _squared_norm(error)
        residual = quotients = None
        if with_l1:
            lx = operator.matmul(x)
            # diag(xᵀ L x) as a tall product: (lx * x).sum(0) reduces across rows, 3x slower
            quotients = tall_gram(x, lx).diagonal() / gram.diagonal().clamp_min(torch.finfo(x.dtype).tiny)
            residual = torch.addcmul(lx, x, quotients, value=-1.0)
            terms[0] = _squared_norm(residual)
        ctx.operator = operator
        ctx.save_for_backward(x, target, gram, projection, error, residual, quotients)
        return terms

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, grad_terms):
        x, target, gram, projection, error, residual, quotients = ctx.saved_tensors
        g1, g2, g3 = (float(g) for g in grad_terms)
        eye = torch.eye(gram.shape[0], dtype=x.dtype, device=x.device)
        grad = x @ ((4.0 * g2) * (gram - eye))
        grad.addmm_(error, projection.T, alpha=2.0 * g3)
        grad.addmm_(target, tall_gram(x, error).T, alpha=2.0 * g3)
        if residual is not None and g1:
            grad.add_(ctx.operator.matmul(residual), alpha=2.0 * g1)
            grad.addcmul_(residual, quotients, value=-2.0 * g1)
        return grad, None, None, None


def trace_loss(x: torch.Tensor, operator) -> tuple[torch.Tensor, dict[str, float]]:
    """The trace objective ``tr(xᵀLx)`` of an orthonormal output, and its value by name.

    Over outputs with ``xᵀx = I`` (``xᵀBx = I`` with the mass) its minimum is the sum of the Ne
    smallest eigenvalues, reached exactly by the bases of the lowest eigenspace (Ky Fan), where (59)
    is minimal on any Ne eigenvectors (docs/paper.md#trace-loss).

    Args:
        x: the orthonormal output (n_v x Ne).
        operator: ``L``, anything with a ``matmul`` (with a mass, the stiffness of (21)).

    Returns:
        ``tr(xᵀLx)`` (a 0-dim tensor differentiable in ``x``) and ``{"trace": its value}``.
    """
    total = (x * operator.matmul(x)).sum()
    return total, {"trace": float(total.detach())}


def ggnn_loss(
    x: torch.Tensor,
    operator: GraphOperator,
    target: torch.Tensor,
    gamma1: float,
    gamma2: float,
    projection: bool = True,
    mass: torch.Tensor | None = None,
) -> tuple[torch.Tensor, dict[str, float]]:
    """The loss (59) and its three terms (as floats, for progress bars and logs).

    Without a mass and with the projection L3 (Tasks A-D's usual case) the terms are computed
    together by :class:`_SpectralTerms`; otherwise by the functions above. Both give the same
    values and gradients (tests/test_losses_metrics.py). The gradients in closed form are in
    docs/paper.md#loss. A term whose weight is 0 is left out (L1 not even computed).

    Args:
        x: the output (n_v x Ne).
        operator: ``L``, anything with a ``matmul`` (with ``mass``, the stiffness of (21)).
        target: the coordinates ``V`` (n_v x 3).
        gamma1: ``γ1``, the weight of L1.
        gamma2: ``γ2``, the weight of L2.
        projection: True (the default) for the projection L3 of Tasks A-D, False for Task E's
            ``||x - V||²``.
        mass: the diagonal of B (n_v); ``None`` (the default) for ``B = I`` (docs/paper.md#mass).

    Returns:
        The loss ``γ1 L1 + γ2 L2 + L3`` (a 0-dim tensor differentiable in ``x``) and the terms as
        floats, by name: ``"L3"`` always, ``"L1"`` and ``"L2"`` where their weight is non-zero.
    """
    if mass is None and projection:
        terms = _SpectralTerms.apply(x, operator, target, bool(gamma1))
        total = terms[2] + gamma1 * terms[0] + gamma2 * terms[1]
        values = terms.detach().tolist()
        named = {"L3": values[2]}
        if gamma1:
            named["L1"] = values[0]
        if gamma2:
            named["L2"] = values[1]
        return total, named
    terms = {"L3": reconstruction_loss(x, target, projection, mass)}
    total = terms["L3"]
    if gamma1:
        terms["L1"] = eigen_residual_loss(x, operator, mass)
        total = total + gamma1 * terms["L1"]
    if gamma2:
        terms["L2"] = orthonormality_loss(x, mass)
        total = total + gamma2 * terms["L2"]
    return total, {k: float(v.detach()) for k, v in terms.items()}


def bilateral_normal_consistency(
    x: torch.Tensor, triangles: torch.Tensor, pairs: torch.Tensor, range_sigma: float = 0.3
) -> torch.Tensor:
    """Deep Mesh Prior's bilateral-normal consistency term ``Σ_f (a_f / ā) (1 - n_fᵀ n̄_f)`` of the
    mesh with vertices ``x``: ``n_f`` its unit face normals, ``n̄_f`` the bilateral average of the
    normals of the faces edge-adjacent to f (``pairs``: :func:`~ggconv.operators.edge_adjacent_faces`),
    weighted by area and by ``exp(-|n_f - n_g|² / 2σ²)``, held fixed (no gradient through it): the
    output is pulled towards piecewise-smooth normals (docs/paper.md#normal-filtering).

    Each face counts by its area ``a_f`` over the mean ``ā``, both held fixed in the step: a unit
    normal's gradient grows like ``1/a_f``, so unweighted the smallest faces steered the step, and
    the G-GNN folded a noisy cube in 1 of 5 seeds (MAD 42.5° from the noisy 27.8°; area-weighted
    15.5-21.2° in all five, tests/test_denoise.py).

    Args:
        x: the vertex positions (n_v x 3).
        triangles: the faces (F x 3 vertex indices).
        pairs: the pairs ``(f, g)`` of edge-adjacent faces (P x 2 face indices).
        range_sigma: ``σ``, the width of the range weight (default 0.3).

    Returns:
        The term, a 0-dim tensor differentiable in ``x`` through the normals ``n_f`` only.
    """
    raw = face_normals_torch(x, triangles)
    area = raw.norm(dim=1, keepdim=True).clamp_min(torch.finfo(x.dtype).tiny)
    n = raw / area
    with torch.no_grad():
        f, g = pairs[:, 0], pairs[:, 1]
        w = torch.exp(-((n[f] - n[g]) ** 2).sum(1) / (2 * range_sigma**2))
        avg = torch.zeros_like(n)
        avg.index_add_(0, f, (w[:, None] * area[g]) * n[g])
        avg.index_add_(0, g, (w[:, None] * area[f]) * n[f])
        avg = avg / avg.norm(dim=1, keepdim=True).clamp_min(torch.finfo(x.dtype).tiny)
        weight = area.squeeze(1) / area.mean()
    return (weight * (1 - (n * avg).sum(1))).sum()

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
from .operators import GraphOperator, tall_gram


def _weighted(x: torch.Tensor, mass: torch.Tensor | None) -> torch.Tensor:
    return x if mass is None else mass.unsqueeze(1) * x


def rayleigh_quotients(x: torch.Tensor, operator: GraphOperator, mass: torch.Tensor | None = None) -> torch.Tensor:
    """``R(L, x^j) = <L x^j, x^j> / <x^j, x^j>_B`` ((20), (22)) for every column of ``x``."""
    return _rayleigh(operator.matmul(x), x, mass)


def _rayleigh(lx, x, mass):
    return (lx * x).sum(0) / (_weighted(x, mass) * x).sum(0).clamp_min(torch.finfo(x.dtype).tiny)


def eigen_residual_loss(x: torch.Tensor, operator: GraphOperator, mass: torch.Tensor | None = None) -> torch.Tensor:
    """L1 = ``sum_j ||L x^j - R(L, x^j) x^j||²`` (59) with the sign fixed (docs/paper.md#loss);
    with ``mass``, ``sum_j ||B^-1/2 (L x^j - R_j B x^j)||²``."""
    lx = operator.matmul(x)
    residual = lx - _weighted(x, mass) * _rayleigh(lx, x, mass)
    return residual.pow(2).sum() if mass is None else (residual.pow(2) / mass.unsqueeze(1)).sum()


def orthonormality_loss(x: torch.Tensor, mass: torch.Tensor | None = None) -> torch.Tensor:
    """L2 = ``||xᵀ x - I||_F²`` (59) (``xᵀBx`` with ``mass``)."""
    gram = tall_gram(x, _weighted(x, mass))
    return (gram - torch.eye(gram.shape[0], dtype=x.dtype, device=x.device)).pow(2).sum()


def reconstruction_loss(x: torch.Tensor, target: torch.Tensor, projection: bool = True,
                        mass: torch.Tensor | None = None) -> torch.Tensor:
    """L3 (59): ``||x xᵀ V - V||_F²`` (Tasks A-D, the projection (26)) or ``||x - V||_F²`` (Task E);
    with ``mass`` the B-orthogonal projection ``x xᵀ B V`` and the B-norm.

    ``x (xᵀ V)`` is evaluated right to left, so the cost is O(n_v · n_e · 3), never n_v².
    """
    recon = x @ tall_gram(x, _weighted(target, mass)) if projection else x
    return _weighted((recon - target).pow(2), mass).sum()


def ggnn_loss(x: torch.Tensor, operator: GraphOperator, target: torch.Tensor, gamma1: float,
              gamma2: float, projection: bool = True,
              mass: torch.Tensor | None = None) -> tuple[torch.Tensor, dict[str, float]]:
    """The loss (59) and its three terms (as floats, for progress bars and logs)."""
    terms = {"L3": reconstruction_loss(x, target, projection, mass)}
    total = terms["L3"]
    if gamma1:
        terms["L1"] = eigen_residual_loss(x, operator, mass)
        total = total + gamma1 * terms["L1"]
    if gamma2:
        terms["L2"] = orthonormality_loss(x, mass)
        total = total + gamma2 * terms["L2"]
    return total, {k: float(v.detach()) for k, v in terms.items()}


def bilateral_normal_consistency(x: torch.Tensor, triangles: torch.Tensor, pairs: torch.Tensor,
                                 range_sigma: float = 0.3) -> torch.Tensor:
    """Deep Mesh Prior's bilateral-normal consistency term ``Σ_f (1 - n_fᵀ n̄_f)`` of the mesh with
    vertices ``x``: ``n_f`` its unit face normals, ``n̄_f`` the bilateral average of the normals of
    the faces edge-adjacent to f (``pairs``: :func:`~ggconv.operators.edge_adjacent_faces`), weighted
    by area and by ``exp(-|n_f - n_g|² / 2σ²)``, held fixed (no gradient through it): the output is
    pulled towards piecewise-smooth normals (docs/paper.md#normal-filtering)."""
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
    return (1 - (n * avg).sum(1)).sum()

"""The G-GNN loss (59): ``γ1 L1 + γ2 L2 + L3``, in torch (float32 for training)."""
from __future__ import annotations

import torch

from .operators import GraphOperator


def rayleigh_quotients(x: torch.Tensor, operator: GraphOperator) -> torch.Tensor:
    """``R(L, x^j) = <L x^j, x^j> / <x^j, x^j>`` (20) for every column of ``x``."""
    lx = operator.matmul(x)
    return (lx * x).sum(0) / x.pow(2).sum(0).clamp_min(torch.finfo(x.dtype).tiny)


def eigen_residual_loss(x: torch.Tensor, operator: GraphOperator) -> torch.Tensor:
    """L1 = ``sum_j ||L x^j - R(L, x^j) x^j||²`` (59) with the sign fixed (NOTES.md item 11)."""
    lx = operator.matmul(x)
    r = (lx * x).sum(0) / x.pow(2).sum(0).clamp_min(torch.finfo(x.dtype).tiny)
    return (lx - x * r).pow(2).sum()


def orthonormality_loss(x: torch.Tensor) -> torch.Tensor:
    """L2 = ``||xᵀ x - I||_F²`` (59)."""
    gram = x.T @ x
    return (gram - torch.eye(gram.shape[0], dtype=x.dtype, device=x.device)).pow(2).sum()


def reconstruction_loss(x: torch.Tensor, target: torch.Tensor, projection: bool = True) -> torch.Tensor:
    """L3 (59): ``||x xᵀ V - V||_F²`` (Tasks A-D, the projection (26)) or ``||x - V||_F²`` (Task E).

    ``x (xᵀ V)`` is evaluated right to left, so the cost is O(n_v · n_e · 3), never n_v².
    """
    recon = x @ (x.T @ target) if projection else x
    return (recon - target).pow(2).sum()


def ggnn_loss(x: torch.Tensor, operator: GraphOperator, target: torch.Tensor, gamma1: float,
              gamma2: float, projection: bool = True) -> tuple[torch.Tensor, dict[str, float]]:
    """The loss (59) and its three terms (as floats, for progress bars and logs)."""
    terms = {"L3": reconstruction_loss(x, target, projection)}
    total = terms["L3"]
    if gamma1:
        terms["L1"] = eigen_residual_loss(x, operator)
        total = total + gamma1 * terms["L1"]
    if gamma2:
        terms["L2"] = orthonormality_loss(x)
        total = total + gamma2 * terms["L2"]
    return total, {k: float(v.detach()) for k, v in terms.items()}

"""Functional forms of the GGC iterations (Propositions 5.1-5.6), their energies, and GST.

Every function takes node features ``x`` (n_v x n_f) and a :class:`~ggconv.operators.GraphOperator`
and runs ``K`` iterations with an explicit step ``alpha``; the layers in :mod:`ggconv.nn` choose
``alpha`` from the convergence bounds. The ``*_energy`` functions return the energy each iteration
descends, as printed or as resolved in NOTES.md, so that users and tests can check descent.
"""
from __future__ import annotations

import torch

from ..operators import GraphOperator

_TINY_BETA = 1e-30  # keeps the powers in (40) finite where a threshold is exactly 0


# ----------------------------------------------------------------------------- GST
def gst_threshold(beta: torch.Tensor, p: float) -> torch.Tensor:
    """Threshold ``τ(β)`` of (40) below which GST returns 0 (``τ = β`` at ``p = 1``).

    ``τ = (2β(1-p))^(1/(2-p)) + βp (2β(1-p))^((p-1)/(2-p))``: the ``|z|`` at which the non-zero
    local minimum of (A.9) ties with 0 (NOTES.md item 8: ``τ = β`` only at ``p = 1``).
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
    p = 0.5); the result is ``sign(z) s``, and 0 below the threshold (NOTES.md item 9). ``p = 1``
    is soft thresholding. ``beta`` broadcasts against ``z`` (a per-feature row for (46)).

    Differentiable almost everywhere: the powers are evaluated only on the support (off it the
    base is replaced by τ), so gradients are finite at and around 0.
    """
    if not 0.0 < p <= 1.0:
        raise ValueError(f"GST needs 0 < p <= 1, got p={p}")
    beta = torch.as_tensor(beta, dtype=z.dtype, device=z.device)
    magnitude = z.abs()
    if p == 1:
        return torch.sign(z) * torch.relu(magnitude - beta)
    beta = beta.clamp_min(_TINY_BETA)
    tau = gst_threshold(beta, p)
    support = magnitude > tau
    base = torch.where(support, magnitude, tau.expand_as(magnitude))
    s = base
    for _ in range(iters):
        s = base - beta * p * s.pow(p - 1.0)
    return torch.where(support, torch.sign(z) * s, torch.zeros_like(z))


# ----------------------------------------------------------------------------- S-GGC
def sggc(x: torch.Tensor, operator: GraphOperator, alpha: float, lam: float, K: int) -> torch.Tensor:
    """Non-parametric S-GGC iterations (32): ``x <- (I - 2αL - λα) x``, K times.

    Gradient descent on ``E(x) = λ/2 ||x||² + tr(xᵀ L x)`` (33); converges for
    ``0 < α < 2 / (λ + 2||L||_2)``. With ``λ = 0``, ``α = 1/2``, one iteration is ``A x`` (Remark 2).
    """
    for _ in range(K):
        x = x - alpha * (2.0 * operator.matmul(x) + lam * x)
    return x


def sggc_energy(x: torch.Tensor, operator: GraphOperator, lam: float) -> torch.Tensor:
    """``E(x) = λ/2 ||x||_F² + tr(xᵀ L x)`` (33)."""
    return 0.5 * lam * x.pow(2).sum() + (x * operator.matmul(x)).sum()


def sggc_parametric(x: torch.Tensor, operator: GraphOperator, theta1: torch.Tensor,
                    theta2: torch.Tensor, alpha, lam: float, K: int,
                    y: torch.Tensor | None = None) -> torch.Tensor:
    """Parametric S-GGC iterations (37): ``x <- x - α[λ (x - y) θ1 + 2 L x θ2]``.

    Gradient descent on (38), ``λ/2 ||(x - y) W1||² + tr(W2ᵀ xᵀ L x W2)`` with ``θ = W Wᵀ``;
    converges for ``0 < α < 2 / (λ||θ1||_2 + 2||L||_2 ||θ2||_2)``. ``y = 0`` when omitted
    (Tasks A-D "neglect y", NOTES.md item 7).
    """
    for _ in range(K):
        residual = x if y is None else x - y
        x = x - alpha * (lam * residual @ theta1 + 2.0 * operator.matmul(x @ theta2))
    return x


def sggc_parametric_energy(x, operator: GraphOperator, w1: torch.Tensor, w2: torch.Tensor,
                           lam: float, y: torch.Tensor | None = None) -> torch.Tensor:
    """(38): ``λ/2 ||(x - y) W1||_F² + tr(W2ᵀ xᵀ L x W2)``."""
    residual = x if y is None else x - y
    xw2 = x @ w2
    return 0.5 * lam * (residual @ w1).pow(2).sum() + (xw2 * operator.matmul(xw2)).sum()


# ----------------------------------------------------------------------------- p-GGC
def pggc(x: torch.Tensor, operator: GraphOperator, alpha: float, lam: float, p: float, K: int,
         gst_iters: int = 8) -> torch.Tensor:
    """Non-parametric p-GGC iterations (43): ``x <- T_p^GST((I - 2αL) x; αλ)``.

    Proximal gradient on ``E(x) = λ ||x||_p^p + tr(xᵀ L x)`` (44), ``0 < p <= 1``. Monotone descent
    needs ``α <= 1 / (2||L||_2)`` (NOTES.md item 10; the printed ``1/||L||_2`` is not enough).
    """
    for _ in range(K):
        x = gst(x - 2.0 * alpha * operator.matmul(x), alpha * lam, p, gst_iters)
    return x


def pggc_energy(x: torch.Tensor, operator: GraphOperator, lam: float, p: float) -> torch.Tensor:
    """(44): ``λ ||x||_p^p + tr(xᵀ L x)``."""
    return lam * _abs_pow(x, p).sum() + (x * operator.matmul(x)).sum()


def pggc_parametric(x: torch.Tensor, operator: GraphOperator, w1: torch.Tensor,
                    theta2: torch.Tensor, alpha, lam: float, p: float, K: int,
                    gst_iters: int = 8) -> torch.Tensor:
    """Parametric p-GGC iterations (46): ``x <- T_p^GST(x - 2α L x θ2; αλ|w_l|^p)``.

    ``w1`` is the diagonal of ``W1``; feature ``l`` is thresholded with ``β_l = αλ|w_l|^p``
    (A.12), NOTES.md item 8. Proximal gradient on (47), ``λ ||x W1||_p^p + tr(W2ᵀ xᵀ L x W2)``,
    monotone for ``α <= 1 / (2||L||_2 ||θ2||_2)``.
    """
    beta = alpha * lam * w1.abs().pow(p)
    for _ in range(K):
        x = gst(x - 2.0 * alpha * operator.matmul(x @ theta2), beta, p, gst_iters)
    return x


def pggc_parametric_energy(x, operator: GraphOperator, w1: torch.Tensor, w2: torch.Tensor,
                           lam: float, p: float) -> torch.Tensor:
    """(47): ``λ ||x W1||_p^p + tr(W2ᵀ xᵀ L x W2)`` with ``W1 = diag(w1)``."""
    xw2 = x @ w2
    return lam * _abs_pow(x * w1, p).sum() + (xw2 * operator.matmul(xw2)).sum()


def _abs_pow(x: torch.Tensor, p: float) -> torch.Tensor:
    # |x|^p with a zero (not NaN) gradient at 0 for p <= 1.
    magnitude = x.abs()
    nonzero = magnitude > 0
    return torch.where(nonzero, torch.where(nonzero, magnitude, 1.0).pow(p), 0.0)


# ----------------------------------------------------------------------------- E-GGC
def eggc_epsilon(x: torch.Tensor, operator: GraphOperator, eps: float) -> torch.Tensor:
    """The guard ``ε = eps × mean edge length of the features x`` (NOTES.md item 5).

    Computed once from the layer input, so the energy the K iterations descend is fixed.
    A floor of 1e-12 keeps ``(·)^((p-2)/2)`` finite when every feature coincides.
    """
    i, j = operator.edges
    if i.numel() == 0:
        return x.new_tensor(1e-12)
    lengths = ((x[i] - x[j]).pow(2).sum(1) + 1e-30).sqrt()
    return eps * lengths.mean() + 1e-12


def _eggc_weights(x, operator: GraphOperator, p: float, epsilon) -> torch.Tensor:
    # M_ij = w_ij (w_ij ||x_i - x_j||² + ε²)^((p-2)/2): the IRLS weight of the ε-smoothed
    # energy; at ε = 0 it is (50) with w_ij^(p/2) for (1 - L_ij)^(p/2) (NOTES.md item 5).
    i, j = operator.edges
    w = operator.edge_weight
    return w * (w * (x[i] - x[j]).pow(2).sum(1) + epsilon**2) ** ((p - 2.0) / 2.0)


def eggc(x: torch.Tensor, operator: GraphOperator, lam, p: float, K: int,
         y: torch.Tensor | None = None, epsilon=None) -> torch.Tensor:
    """E-GGC iterations (49): ``x <- D^-1 (M x + λ y)`` with ``d_i = sum_j M_ij + λ`` (50).

    ``lam`` is a scalar (Prop. 5.5) or a per-feature row ``λ θ1_l / θ2_l`` (Prop. 5.6 as
    resolved in NOTES.md item 7). ``y`` defaults to the input ``x``. Each iteration is a Jacobi
    step on the quadratic majorizer of the ε-smoothed energy (:func:`eggc_energy`); the majorizer's
    Hessian ``L_M + λI`` satisfies ``2 diag - H = D_M + M + λI ≻ 0``, so the energy decreases
    monotonically for ``1 < p <= 2``.
    """
    if y is None:
        y = x
    if epsilon is None:
        epsilon = eggc_epsilon(x, operator, 1e-3)
    i, j = operator.edges
    n = x.shape[0]
    for _ in range(K):
        m = _eggc_weights(x, operator, p, epsilon)
        mx = torch.zeros_like(x).index_add(0, i, m.unsqueeze(1) * x[j]).index_add(0, j, m.unsqueeze(1) * x[i])
        d = x.new_zeros(n).index_add(0, i, m).index_add(0, j, m)
        x = (mx + lam * y) / (d.unsqueeze(1) + lam)
    return x


def eggc_energy(x: torch.Tensor, operator: GraphOperator, lam, p: float, y: torch.Tensor,
                epsilon) -> torch.Tensor:
    """The ε-smoothed (51) (NOTES.md items 5, 7) that :func:`eggc` descends.

    ``(1/p) sum_{edges} (||(∇x)_ij||² + ε²)^(p/2) + sum_l (λ_l / 2) ||x_l - y_l||²`` with
    ``(∇x)_ij = sqrt(w_ij)(x_i - x_j)`` (8), each undirected edge once.
    """
    i, j = operator.edges
    grad_sq = operator.edge_weight * (x[i] - x[j]).pow(2).sum(1)
    smooth = (grad_sq + epsilon**2).pow(p / 2.0).sum() / p
    return smooth + 0.5 * (lam * (x - y).pow(2)).sum()

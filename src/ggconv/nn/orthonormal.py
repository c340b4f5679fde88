"""Orthonormal outputs for spectral G-GNNs: the polar factor, its closed-form fold, Rayleigh–Ritz.

A G-GNN that learns Ne eigenfunctions (Tasks A-D) is asked by the loss (59) for an output with
``xᵀx = I`` (L2). Adam reaches that only slowly (the output's Gram matrix is ill-conditioned), so
ggconv can train *through* the orthonormalization instead:

* :func:`polar` — the orthonormal factor ``P = x (xᵀx)^-1/2`` of ``x`` (Löwdin's symmetric
  orthonormalization: the orthonormal matrix nearest to ``x``), computed from the thin SVD
  ``x = U Σ Vᵀ`` as ``U Vᵀ``, never through the Gram matrix (which squares the condition
  number). Its backward is written by hand: with ``Ĝ = Uᵀ G V``,
  ``∂/∂x = U [(Ĝ - Ĝᵀ) / (σ_i + σ_j)] Vᵀ + (I - U Uᵀ) G V Σ⁻¹ Vᵀ`` — the denominators are
  ``σ_i + σ_j``, never the ``σ_i - σ_j`` of a generic SVD backward, so repeated singular values
  are harmless.
* ``mass=B`` gives the B-orthonormal factor ``x (xᵀBx)^-1/2`` (``xᵀBx = I``, the lumped mass (16)):
  ``B^-1/2 polar(B^1/2 x)``.
The closed-form counterparts in float64 (:func:`ggconv.linalg.orthonormalizing_map`,
:func:`ggconv.linalg.rayleigh_ritz`) give the Ne x Ne matrix ``C`` that turns the trained output
into the polar factor or into Ritz vectors; DEC being linear, ``x C`` is DEC with weight ``Cᵀ W``
and bias ``Cᵀ b`` (:meth:`ggconv.nn.GGNN.fold_output`), so the saved network is the paper's plain
G-GNN again.

See ``docs/paper.md#orthonormal-output``.
"""

from __future__ import annotations

import torch

from ..errors import GGConvError
from ..linalg import RANK_TOLERANCE
from ..torch_operators import tall_gram


class _Polar(torch.autograd.Function):
    """``U Vᵀ`` from the thin SVD, with the stable backward of the module docstring."""

    @staticmethod
    def forward(ctx, x):
        # thin QR first, then the SVD of the small R: the same U Σ Vᵀ, measured ~1.5x faster than
        # the SVD of the tall x on a 35k x 15 matrix
        q, r = torch.linalg.qr(x)
        u_r, s, vh = torch.linalg.svd(r)
        u = q @ u_r
        floor = s[..., :1] * RANK_TOLERANCE
        s = torch.maximum(s, floor) if s.numel() else s
        ctx.save_for_backward(u, s, vh)
        return u @ vh

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, grad):
        u, s, vh = ctx.saved_tensors
        v = vh.mT
        ug = tall_gram(u, grad)  # Uᵀ G   (k x k)
        g_hat = ug @ v  # Uᵀ G V
        inner = (g_hat - g_hat.mT) / (s.unsqueeze(-1) + s.unsqueeze(-2))
        h_inv = (v / s.unsqueeze(-2)) @ vh  # V Σ⁻¹ Vᵀ
        return u @ (inner @ vh) + (grad - u @ ug) @ h_inv


def polar(x: torch.Tensor, mass: torch.Tensor | None = None) -> torch.Tensor:
    """The orthonormal factor ``x (xᵀx)^-1/2`` (or ``x (xᵀBx)^-1/2`` with ``mass`` = diag B), differentiable.

    ``x`` is n x k with n >= k and full column rank. Computed as ``U Vᵀ`` from the thin SVD
    ``x = U Σ Vᵀ`` (with ``mass``: ``B^-1/2 polar(B^1/2 x)``), with the hand-written backward of
    the module docstring (docs/paper.md#orthonormal-output; the mass: docs/paper.md#mass). The rank
    is not checked: in the backward, singular values below :data:`~ggconv.linalg.RANK_TOLERANCE`
    (1e-12) times the largest are raised to that floor.

    Args:
        x: the network output ``x̂`` (n x k, n >= k).
        mass: the diagonal of the lumped mass B (n), or ``None`` (the default) for ``xᵀx = I``.

    Returns:
        The polar factor (n x k): ``xᵀx = I`` (``xᵀBx = I`` with ``mass``).

    Raises:
        GGConvError: ``x`` is not a 2-D matrix with at least as many rows as columns.
    """
    if x.dim() != 2 or x.shape[0] < x.shape[1]:
        raise GGConvError(f"polar needs a tall n x k matrix (n >= k), got {tuple(x.shape)}")
    if mass is None:
        return _Polar.apply(x)
    root = mass.to(x.dtype).sqrt().unsqueeze(1)
    return _Polar.apply(root * x) / root

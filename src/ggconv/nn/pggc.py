"""p-GGC, the sparsity-inducing generalized graph convolution (Propositions 5.3 and 5.4)."""

from __future__ import annotations

import torch

from ..errors import GGConvError
from ..torch_operators import GraphOperator
from . import functional as F
from ._base import SteppedGGCLayer, spectral_norm_sq, xavier


class PGGC(SteppedGGCLayer):
    r"""Sparsity-inducing GGC layer, built on generalized soft thresholding (39)-(41).

    **Non-parametric** (Prop. 5.3, (42)-(44)): ``x^{l+1} = p-GGC(x^l; L) Θ``, K proximal-gradient
    steps ``x <- T_p^GST((I - 2αL) x; αλ)`` (43) on

        E(x) = \lambda\|x\|_p^p + \operatorname{tr}(x^T L x), \quad 0 < p \le 1. \quad (44)

    **Parametric** (Prop. 5.4, (45)-(47)): K steps ``x <- T_p^GST(x - 2αLxθ2; αλ|w_l|^p)`` (46) on

        E_\Theta(x) = \lambda\|x W_1\|_p^p + \operatorname{tr}(W_2^T x^T L x W_2)  \quad (47)

    with ``θ2 = W2 W2ᵀ`` and ``W1 = diag(w)``; ``w = exp(v)`` with a free ``v``, and ``|w_l|^p`` — all
    the energy sees — is computed as ``exp(p v)``: at p = 0.1 a trained ``v`` reached 89, where
    ``exp(v)`` overflows float32 and ``exp(p v)`` is 7e3. Monotone descent needs ``α <= 1/(2||L||_2||θ2||_2)``
    (docs/paper.md#step-sizes; the printed ``1/||L||_2`` is not enough for p < 1), which is the default,
    recomputed on every call. See docs/paper.md#updates and, for GST, docs/paper.md#gst.

    Args:
        channels: feature width n_f (input width).
        out_channels: output width of Θ (non-parametric only; default ``channels``).
        p: the exponent of the sparsity term, in (0, 1] (default 0.5).
        parametric: choose the parametric form (θ inside the energy; default False).
        K: iterations per forward (default 4).
        sparsity: λ >= 0, the weight of the sparsity term ``||x||_p^p`` of (44), (47) (default 0.01).
        alpha: step size; ``None`` (the default) = the bound above, recomputed on every call. An
            explicit ``alpha`` above the bound is refused by the non-parametric layer and capped at
            the bound by the parametric one, on every call.
        gst_iters: fixed-point iterations inside GST (41) (default 8).

    Raises:
        GGConvError: ``K`` is not a positive integer, ``alpha`` is not positive, ``p`` is not in
            (0, 1], ``sparsity`` is negative, or a parametric layer is given an ``out_channels``
            other than ``channels``.
    """

    max_step_factor = 1.0

    def __init__(
        self,
        channels: int,
        out_channels: int | None = None,
        *,
        p: float = 0.5,
        parametric: bool = False,
        K: int = 4,
        sparsity: float = 0.01,
        alpha: float | None = None,
        gst_iters: int = 8,
    ):
        super().__init__(K, alpha, parametric)
        if not 0 < p <= 1:
            raise GGConvError(f"p-GGC needs 0 < p <= 1, got p={p}")
        if not sparsity >= 0:
            raise GGConvError(f"sparsity (λ) must be >= 0, got {sparsity}")
        self.p, self.sparsity, self.gst_iters, self.channels = (
            float(p),
            float(sparsity),
            int(gst_iters),
            channels,
        )
        if parametric:
            if out_channels not in (None, channels):
                raise GGConvError("parametric p-GGC keeps the feature width (out_channels = channels)")
            self.log_w1 = torch.nn.Parameter(torch.zeros(channels))
            self.w2 = xavier(channels, channels)
        else:
            self.theta = xavier(channels, out_channels or channels)

    @property
    def w1_pow(self) -> torch.Tensor:
        """``|w_l|^p`` for the diagonal ``w`` of ``W1``, computed as ``exp(p v)`` (n_f; parametric form).

        It is all that (46)-(47) use of ``W1``; ``exp(p v)`` stays finite where ``w = exp(v)`` would
        overflow float32. A non-parametric layer has no ``W1``: the attribute raises
        ``AttributeError`` there.
        """
        return (self.p * self.log_w1).exp()

    def lipschitz(self, operator: GraphOperator) -> torch.Tensor:
        """The Lipschitz constant of the gradient ``2 L x`` (``2 L x θ2``) of the smooth part of (44), (47).

        ``2||L||_2`` (non-parametric) or ``2||L||_2 ||θ2||_2`` (parametric), with the operator's
        ``norm_bound`` for ``||L||_2`` (docs/paper.md#step-sizes).

        Args:
            operator: the graph's operator.

        Returns:
            The constant, a 0-dim tensor: float64 for the non-parametric layer, differentiable in
            ``W2`` for the parametric one.
        """
        if self.parametric:
            return 2.0 * operator.norm_bound * spectral_norm_sq(self.w2)
        return torch.tensor(2.0 * operator.norm_bound, dtype=torch.float64)

    def propagate(self, x, operator: GraphOperator, y=None):
        """K steps of (43) followed by ``Θ``, or K steps of (46), with the step of :meth:`step_size`.

        Args:
            x (torch.Tensor): the layer input (n_v x n_f).
            operator: the graph's operator.
            y (torch.Tensor | None): must be ``None``: p-GGC has no data term.

        Returns:
            (torch.Tensor): The output, n_v x out_channels (non-parametric) or n_v x n_f (parametric).

        Raises:
            GGConvError: ``y`` is given, or a non-parametric layer's explicit ``alpha`` exceeds the
                convergence bound.
        """
        if y is not None:
            raise GGConvError("p-GGC (44)/(47) has no data term y")
        alpha = self.step_size(operator)
        if self.parametric:
            return F.pggc_parametric(
                x,
                operator,
                self.w1_pow,
                self.w2 @ self.w2.T,
                alpha,
                self.sparsity,
                self.p,
                self.K,
                self.gst_iters,
            )
        return F.pggc(x, operator, float(alpha), self.sparsity, self.p, self.K, self.gst_iters) @ self.theta

    def energy(self, x, operator: GraphOperator, y=None) -> torch.Tensor:
        """The energy the K iterations descend: (44) or (47).

        Args:
            x (torch.Tensor): the features (n_v x n_f).
            operator: the graph's operator.
            y (torch.Tensor | None): ignored (p-GGC has no data term).

        Returns:
            The energy, a 0-dim tensor.
        """
        if self.parametric:
            return F.pggc_parametric_energy(x, operator, self.w1_pow, self.w2, self.sparsity, self.p)
        return F.pggc_energy(x, operator, self.sparsity, self.p)

    def extra_repr(self) -> str:
        """The layer's settings in its ``repr``.

        Returns:
            ``"p=..., sparsity=..., K=..., alpha=..., parametric=..."``.
        """
        return f"p={self.p}, sparsity={self.sparsity}, " + super().extra_repr()

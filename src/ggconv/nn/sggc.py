"""S-GGC, the smoothing generalized graph convolution (Propositions 5.1 and 5.2)."""

from __future__ import annotations

import torch

from ..errors import GGConvError
from ..torch_operators import GraphOperator, SymmetricOperator, shifted_minimizer
from . import functional as F
from ._base import GGCLayer, SteppedGGCLayer, spectral_norm_sq, xavier
from .orthonormal import polar


class SGGC(SteppedGGCLayer):
    r"""Smoothing GGC layer (docs/paper.md#updates).

    **Non-parametric** (Prop. 5.1, (31)-(33)): ``x^{l+1} = S-GGC(x^l; L) Θ`` where S-GGC runs K
    steps of ``x <- (I - 2αL - λα) x`` (32), gradient descent on

        E(x) = \tfrac{\lambda}{2}\|x\|_F^2 + \operatorname{tr}(x^T L x)   \quad (33)

    with ``0 < α < 2/(λ + 2||L||_2)``; ``Θ`` (in x out) is learned. ``λ = 0, α = 1/2, K = 1`` gives
    the GCN propagation ``A x Θ`` (Remark 2).

    **Parametric** (Prop. 5.2, (36)-(38)): K steps of ``x <- x - α[λ(x - y)θ1 + 2 L x θ2]`` (37),
    gradient descent on

        E_\Theta(x) = \tfrac{\lambda}{2}\|(x - y)W_1\|_F^2 + \operatorname{tr}(W_2^T x^T L x W_2)  \quad (38)

    with learned ``θ_i = W_i W_iᵀ`` (n_f x n_f, positive semidefinite) and ``y = 0`` unless given
    (Tasks A-D, docs/paper.md#layers). The step is recomputed from ``||θ1||_2, ||θ2||_2`` on every call,
    ``α = 1/(λ||θ1||_2 + 2||L||_2||θ2||_2)``, so the iteration stays convergent while θ trains
    (docs/paper.md#step-sizes).

    Args:
        channels: feature width n_f (input width).
        out_channels: output width of Θ (non-parametric only; default ``channels``).
        parametric: choose Prop. 5.2 instead of 5.1 (default False: Prop. 5.1).
        K: iterations per forward (the paper uses K < 10; default 4).
        fidelity: λ >= 0, the weight of the fidelity / shrinkage term of (33), (38) (default 1).
        alpha: step size; ``None`` (the default) = 1/Lipschitz (the bound above with margin 2). An
            explicit ``alpha`` above 2/Lipschitz is refused by the non-parametric layer and capped at
            that bound by the parametric one, on every call.

    Raises:
        GGConvError: ``K`` is not a positive integer, ``alpha`` is not positive, ``fidelity`` is
            negative, or a parametric layer is given an ``out_channels`` other than ``channels``.
    """

    def __init__(
        self,
        channels: int,
        out_channels: int | None = None,
        *,
        parametric: bool = False,
        K: int = 4,
        fidelity: float = 1.0,
        alpha: float | None = None,
    ):
        super().__init__(K, alpha, parametric)
        if not fidelity >= 0:
            raise GGConvError(f"fidelity (λ) must be >= 0, got {fidelity}")
        self.fidelity = float(fidelity)
        self.channels = channels
        if parametric:
            if out_channels not in (None, channels):
                raise GGConvError("parametric S-GGC keeps the feature width (out_channels = channels)")
            self.w1 = xavier(channels, channels)
            self.w2 = xavier(channels, channels)
        else:
            self.theta = xavier(channels, out_channels or channels)

    def thetas(self) -> tuple[torch.Tensor, torch.Tensor]:
        """``θ1 = W1 W1ᵀ`` and ``θ2 = W2 W2ᵀ`` (parametric form, (37)-(38)).

        Returns:
            ``(θ1, θ2)``, each n_f x n_f and positive semidefinite, differentiable in ``W1``, ``W2``.

        Raises:
            AttributeError: the layer is non-parametric (it has no ``W1``, ``W2``).
        """
        return self.w1 @ self.w1.T, self.w2 @ self.w2.T

    def lipschitz(self, operator: GraphOperator) -> torch.Tensor:
        """The Lipschitz constant of the gradient of (33) or (38) (docs/paper.md#updates).

        ``λ + 2||L||_2`` (non-parametric) or ``λ||θ1||_2 + 2||L||_2 ||θ2||_2`` (parametric), with
        the operator's ``norm_bound`` for ``||L||_2``.

        Args:
            operator: the graph's operator.

        Returns:
            The constant, a 0-dim tensor: float64 for the non-parametric layer, differentiable in
            ``W1``, ``W2`` for the parametric one.
        """
        if self.parametric:
            return self.fidelity * spectral_norm_sq(self.w1) + 2.0 * operator.norm_bound * spectral_norm_sq(
                self.w2
            )
        return torch.tensor(self.fidelity + 2.0 * operator.norm_bound, dtype=torch.float64)

    def propagate(self, x, operator: GraphOperator, y=None):
        """K steps of (32) followed by ``Θ``, or K steps of (37), with the step of :meth:`step_size`.

        Args:
            x (torch.Tensor): the layer input (n_v x n_f).
            operator: the graph's operator.
            y (torch.Tensor | None): the data term of (38) (n_v x n_f), parametric form only;
                ``None`` means ``y = 0`` (docs/paper.md#layers).

        Returns:
            (torch.Tensor): The output, n_v x out_channels (non-parametric) or n_v x n_f (parametric).

        Raises:
            GGConvError: a non-parametric layer is given ``y`` ((33) has no data term), or its
                explicit ``alpha`` exceeds the convergence bound.
        """
        alpha = self.step_size(operator)
        if self.parametric:
            theta1, theta2 = self.thetas()
            return F.sggc_parametric(x, operator, theta1, theta2, alpha, self.fidelity, self.K, y)
        if y is not None:
            raise GGConvError("non-parametric S-GGC (33) has no data term y")
        return F.sggc(x, operator, float(alpha), self.fidelity, self.K) @ self.theta

    def energy(self, x, operator: GraphOperator, y=None) -> torch.Tensor:
        """The energy the K iterations descend: (33) or (38).

        Args:
            x (torch.Tensor): the features (n_v x n_f).
            operator: the graph's operator.
            y (torch.Tensor | None): the data term of (38), ``None`` for ``y = 0``; the
                non-parametric energy (33) ignores it.

        Returns:
            The energy, a 0-dim tensor.
        """
        if self.parametric:
            return F.sggc_parametric_energy(x, operator, self.w1, self.w2, self.fidelity, y)
        return F.sggc_energy(x, operator, self.fidelity)

    def extra_repr(self) -> str:
        """The layer's settings in its ``repr``.

        Returns:
            ``"fidelity=..., K=..., alpha=..., parametric=..."``.
        """
        return f"fidelity={self.fidelity}, " + super().extra_repr()


class SolvedSGGC(GGCLayer):
    r"""S-GGC solved to convergence: the minimizer of (33) with the layer's input as its data term.

    ``x^{l+1} = λ (λI + 2L)^-1 x^l``, the minimizer of

        E(x) = \tfrac{\lambda}{2}\|x - x^l\|_F^2 + \operatorname{tr}(x^T L x),

    the limit K → ∞ of the parametric S-GGC iteration (37) with ``θ1 = θ2 = I`` and ``y = x^l``,
    reached in one sparse solve (:class:`~ggconv.torch_operators.ShiftedInverse`, factored once per
    graph). Each eigencomponent of ``x^l`` is multiplied by ``λ / (λ + 2μ)`` (μ its eigenvalue of L),
    so a stack of these layers is block inverse iteration: the smooth part of the features
    grows against the rest by the ratios ``(λ + 2μ_j) / (λ + 2μ_i)`` per layer. With
    ``orthonormalize`` (the default) the output is replaced by its orthonormal factor
    (:func:`~ggconv.nn.polar`), which keeps the stack's columns independent. The layer has no weights;
    it takes no ``y`` (its data term is its input). λ is relative to the graph's size,
    ``λ = fidelity / n``: the low eigenvalues of a surface mesh's normalized L fall like 1/n
    (docs/paper.md#solved-sggc).

    Args:
        channels: feature width n_f (kept).
        fidelity: λ·n > 0 (default 1).
        orthonormalize: return the orthonormal factor of the minimizer (default True).

    Raises:
        GGConvError: ``fidelity`` is not positive.
    """

    def __init__(self, channels: int, *, fidelity: float = 1.0, orthonormalize: bool = True):
        super().__init__(1, False)
        if not fidelity > 0:
            raise GGConvError(f"the solved S-GGC layer needs a positive fidelity (λ), got {fidelity}")
        self.channels = channels
        self.fidelity = float(fidelity)
        self.orthonormalize = orthonormalize

    def lam(self, operator: GraphOperator) -> float:
        """λ on this graph: ``fidelity / n`` (times the mean of ``diag(L) / B`` with a mass problem).

        Args:
            operator: the graph's operator.

        Returns:
            λ.
        """
        return self.fidelity * operator.spectral_scale / operator.num_nodes

    def propagate(self, x, operator: GraphOperator, y=None):
        """The minimizer ``λ (λI + 2L)^-1 x``, orthonormalized where asked.

        Args:
            x (torch.Tensor): the layer input and data term (n_v x n_f).
            operator: the graph's operator.
            y: must be None (the data term is ``x``).

        Returns:
            (torch.Tensor): The output, n_v x n_f.

        Raises:
            GGConvError: ``y`` is given, or the factorization does not fit in memory.
        """
        if y is not None:
            raise GGConvError("the solved S-GGC layer's data term is its input; it takes no y")
        out = shifted_minimizer(operator.shifted_inverse(self.lam(operator)), x)
        return polar(out, operator.mass) if self.orthonormalize else out

    def energy(self, x, operator: GraphOperator, y) -> torch.Tensor:
        """``λ/2 ||x - y||²_B + tr(xᵀLx)``, the energy the layer minimizes for the input ``y``.

        ``B = I`` and L the normalized Laplacian, or the mass problem of
        :meth:`~ggconv.torch_operators.GraphOperator.with_problem`.

        Args:
            x (torch.Tensor): the features (n_v x n_f).
            operator: the graph's operator.
            y (torch.Tensor): the data term (the layer's input).

        Returns:
            The energy, a 0-dim tensor.
        """
        if operator.problem is None:
            return 0.5 * self.lam(operator) * (x - y).pow(2).sum() + (x * operator.matmul(x)).sum()
        stiffness, mass = operator.problem
        b = torch.as_tensor(mass, dtype=x.dtype, device=x.device).unsqueeze(1)
        kx = SymmetricOperator(stiffness, x.dtype, x.device).matmul(x)
        return 0.5 * self.lam(operator) * (b * (x - y).pow(2)).sum() + (x * kx).sum()

    def extra_repr(self) -> str:
        """The layer's settings in its ``repr``.

        Returns:
            ``"fidelity=..., orthonormalize=..."``.
        """
        return f"fidelity={self.fidelity}, orthonormalize={self.orthonormalize}"

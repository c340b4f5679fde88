"""E-GGC, the enhancing generalized graph convolution (Propositions 5.5 and 5.6)."""

from __future__ import annotations

import torch

from ..errors import GGConvError
from ..torch_operators import GraphOperator
from . import functional as F
from ._base import GGCLayer, xavier


class EGGC(GGCLayer):
    r"""Enhancing GGC layer: the p-Laplacian (13) flow of (51), ``1 < p <= 2``.

    **Non-parametric** (Prop. 5.5, (48)-(51)): ``x^{l+1} = E-GGC(x^l; L) Θ``, K lagged-diffusivity
    steps ``x <- D^-1 (M x + λ y)`` (49) with ``M_ij = w_ij^(p/2) ||x_i - x_j||^(p-2)`` and
    ``d_i = sum_j M_ij + λ`` (50) — reading ``w_ij^(p/2)`` for the printed ``(1 - L_ij)^(p/2)``
    (docs/paper.md#layers). ``y`` is the layer input ``x^l`` (docs/paper.md#layers).

    **Parametric** (Prop. 5.6, (52)-(55)): per feature l,
    ``x_il <- (sum_j M_ij x_jl θ2_l + λ y_il θ1_l) / (d_i θ2_l + λ θ1_l)`` with diagonal positive
    ``θ1, θ2`` (``exp`` of free parameters, both starting at 1): the non-parametric step with a
    per-feature ``λ_l = λ θ1_l / θ2_l``. It descends the energy of docs/paper.md#layers (not (55) as
    printed).

    Both descend the ε-smoothed energy (docs/paper.md#layers)

        \tfrac{1}{p}\sum_{(i,j)}(\|(\nabla x)_{ij}\|^2 + \varepsilon^2)^{p/2}
                  + \sum_l \tfrac{\lambda_l}{2}\|x_l - y_l\|^2,

    for which the iteration uses ``M_ij = w_ij (w_ij ||x_i - x_j||² + ε²)^((p-2)/2)``. ``ε`` is
    ``eps`` (default 1e-3) times the mean edge length of the layer input in feature space,
    fixed for the K iterations of one call.

    The iteration is a Jacobi step on a quadratic majorizer: it takes no step size
    (docs/paper.md#updates).

    Args:
        channels: feature width n_f (input width).
        out_channels: output width of Θ (non-parametric only; default ``channels``).
        p: the exponent of the p-Laplacian, in (1, 2] (default 1.5).
        parametric: choose the parametric form (θ inside the energy; default False).
        K: iterations per forward (default 3).
        fidelity: λ > 0, the weight of the data term ``||x - y||²`` of (51) (default 1).
        eps: the guard ε as a fraction of the input's mean edge length (default 1e-3).

    Raises:
        GGConvError: ``K`` is not a positive integer, ``p`` is not in (1, 2], ``fidelity`` or
            ``eps`` is not positive, or a parametric layer is given an ``out_channels`` other than
            ``channels``.
    """

    def __init__(
        self,
        channels: int,
        out_channels: int | None = None,
        *,
        p: float = 1.5,
        parametric: bool = False,
        K: int = 3,
        fidelity: float = 1.0,
        eps: float = 1e-3,
    ):
        super().__init__(K, parametric)
        if not 1 < p <= 2:
            raise GGConvError(f"E-GGC needs 1 < p <= 2, got p={p}")
        if not fidelity > 0:
            raise GGConvError(f"E-GGC needs fidelity (λ) > 0, got {fidelity}")
        if not eps > 0:
            raise GGConvError(f"eps must be positive, got {eps}")
        self.p, self.fidelity, self.eps, self.channels = float(p), float(fidelity), float(eps), channels
        if parametric:
            if out_channels not in (None, channels):
                raise GGConvError("parametric E-GGC keeps the feature width (out_channels = channels)")
            self.log_theta1 = torch.nn.Parameter(torch.zeros(channels))
            self.log_theta2 = torch.nn.Parameter(torch.zeros(channels))
        else:
            self.theta = xavier(channels, out_channels or channels)

    def feature_fidelity(self) -> torch.Tensor | float:
        """``λ`` (non-parametric) or the per-feature ``λ θ1_l / θ2_l`` (parametric).

        See docs/paper.md#layers.

        Returns:
            The float ``fidelity`` (non-parametric) or a tensor of n_f per-feature weights,
            differentiable in the free parameters of ``θ1``, ``θ2`` (parametric).
        """
        if self.parametric:
            return self.fidelity * (self.log_theta1 - self.log_theta2).exp()
        return self.fidelity

    def epsilon(self, x, operator: GraphOperator) -> torch.Tensor:
        """The guard ε this layer uses for the input ``x`` (the one :meth:`energy` needs).

        ``eps`` times the mean edge length of ``x`` in feature space, plus a floor of 1e-12
        (docs/paper.md#layers; :func:`~ggconv.nn.functional.eggc_epsilon`).

        Args:
            x (torch.Tensor): the layer input (n_v x n_f).
            operator: the graph's operator.

        Returns:
            ε, a 0-dim tensor (differentiable in ``x``).
        """
        return F.eggc_epsilon(x, operator, self.eps)

    def propagate(self, x, operator: GraphOperator, y=None):
        """K iterations of (49) (or the parametric step) followed, in the non-parametric form, by ``Θ``.

        ε is computed from ``x`` (:meth:`epsilon`) and fixed for the K iterations.

        Args:
            x (torch.Tensor): the layer input ``x^l`` (n_v x n_f).
            operator: the graph's operator; its edge weights must be non-negative.
            y (torch.Tensor | None): the data term (n_v x n_f); ``None`` (the default) uses ``x``.

        Returns:
            (torch.Tensor): The output, n_v x out_channels (non-parametric) or n_v x n_f (parametric).

        Raises:
            GGConvError: the operator's edge weights are signed (its ``w_ij`` enter powers).
        """
        out = F.eggc(x, operator, self.feature_fidelity(), self.p, self.K, y, eps=self.eps)
        return out if self.parametric else out @ self.theta

    def energy(self, x, operator: GraphOperator, y, epsilon) -> torch.Tensor:
        """The ε-smoothed energy (51) / docs/paper.md#layers for data ``y`` and guard ``epsilon``.

        Args:
            x (torch.Tensor): the features (n_v x n_f).
            operator: the graph's operator.
            y (torch.Tensor): the data term (n_v x n_f); the layer's own iterations use their input.
            epsilon (float | torch.Tensor): the guard ε, e.g. :meth:`epsilon` of the layer input.

        Returns:
            The energy, a 0-dim tensor (with the layer's :meth:`feature_fidelity`).
        """
        return F.eggc_energy(x, operator, self.feature_fidelity(), self.p, y, epsilon)

    def extra_repr(self) -> str:
        """The layer's settings in its ``repr``.

        Returns:
            ``"p=..., fidelity=..., eps=..., K=..., parametric=..."``.
        """
        return f"p={self.p}, fidelity={self.fidelity}, eps={self.eps}, " + super().extra_repr()

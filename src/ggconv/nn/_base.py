"""What the GGC layers share: operator arguments in both conventions; the step size of the two
layers that take one (S-GGC: gradient descent, p-GGC: proximal gradient; E-GGC takes none)."""

from __future__ import annotations

import torch

from ..errors import GGConvError
from ..torch_operators import GraphOperator, as_operator


class GGCLayer(torch.nn.Module):
    """Base of the GGC layers: ``forward(x, operator)`` or ``forward(x, edge_index, edge_weight)``.

    Subclasses implement ``propagate(x, operator, y)``: ``K`` iterations of their scheme.
    """

    def __init__(self, K: int, parametric: bool):
        super().__init__()
        if int(K) != K or K < 1:
            raise GGConvError(f"K (iterations per layer) must be a positive integer, got {K}")
        self.K = int(K)
        self.parametric = parametric
        self._operator_cache: dict = {}

    def operator(self, x, operator_or_edge_index, edge_weight=None) -> GraphOperator:
        graph_op = as_operator(
            operator_or_edge_index, edge_weight, num_nodes=x.shape[0], cache=self._operator_cache, like=x
        )
        if graph_op.num_nodes != x.shape[0]:
            raise GGConvError(f"features have {x.shape[0]} rows for a graph of {graph_op.num_nodes} nodes")
        return graph_op

    def forward(
        self,
        x: torch.Tensor,
        operator,
        edge_weight: torch.Tensor | None = None,
        *,
        y: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """Apply the layer: ``operator`` is a GraphOperator or an ``edge_index`` (2 x E)."""
        graph_op = self.operator(x, operator, edge_weight)
        return self.propagate(x, graph_op, y)

    def propagate(
        self, x: torch.Tensor, operator: GraphOperator, y: torch.Tensor | None = None
    ) -> torch.Tensor:
        """``K`` iterations of the layer's scheme from ``x`` (data term ``y``, default ``x``)."""
        raise NotImplementedError

    def extra_repr(self) -> str:
        return f"K={self.K}, parametric={self.parametric}"


class SteppedGGCLayer(GGCLayer):
    """A GGC layer whose iteration is a (proximal) gradient step of size ``α`` (S-GGC, p-GGC).

    Subclasses implement ``lipschitz(operator)``, the Lipschitz constant of the gradient of the
    smooth part of their energy (a tensor that may depend on θ).
    """

    #: the largest allowed step as a multiple of 1/Lipschitz (2 for gradient descent on a
    #: quadratic, 1 for proximal gradient with a non-convex prox, docs/paper.md#step-sizes)
    max_step_factor = 2.0

    def __init__(self, K: int, alpha: float | None, parametric: bool):
        super().__init__(K, parametric)
        if alpha is not None and not alpha > 0:
            raise GGConvError(f"alpha must be positive, got {alpha}")
        self.alpha = alpha

    def lipschitz(self, operator: GraphOperator) -> torch.Tensor:
        """The Lipschitz constant of the gradient of the smooth part of the layer's energy."""
        raise NotImplementedError

    def step_size(self, operator: GraphOperator) -> torch.Tensor:
        """``α``: 1/Lipschitz by default; an explicit ``alpha`` must respect the bound.

        For the parametric forms the bound moves with θ during training, so an explicit ``alpha``
        is capped at it on every call: the iteration stays convergent by construction.
        """
        lipschitz = self.lipschitz(operator)
        if self.alpha is None:
            return 1.0 / lipschitz
        bound = self.max_step_factor / lipschitz
        if self.parametric:
            return torch.minimum(torch.as_tensor(self.alpha, dtype=bound.dtype, device=bound.device), bound)
        if self.alpha > float(bound) * (1 + 1e-9):
            raise GGConvError(
                f"alpha={self.alpha} exceeds the convergence bound {float(bound):.6g} "
                f"of {type(self).__name__} (Prop. 5.x)"
            )
        return torch.as_tensor(self.alpha, dtype=bound.dtype, device=bound.device)

    def extra_repr(self) -> str:
        alpha = "auto" if self.alpha is None else self.alpha
        return f"K={self.K}, alpha={alpha}, parametric={self.parametric}"


def spectral_norm_sq(w: torch.Tensor) -> torch.Tensor:
    """``||W Wᵀ||_2 = ||W||_2²`` (differentiable)."""
    return torch.linalg.matrix_norm(w, ord=2).pow(2)


def xavier(rows: int, cols: int) -> torch.nn.Parameter:
    w = torch.empty(rows, cols)
    torch.nn.init.xavier_uniform_(w)
    return torch.nn.Parameter(w)

"""What the GGC layers share: operator arguments in both conventions; the step size of the two
layers that take one (S-GGC: gradient descent, p-GGC: proximal gradient; E-GGC takes none)."""

from __future__ import annotations

import torch

from ..errors import GGConvError
from ..torch_operators import GraphOperator, as_operator


class GGCLayer(torch.nn.Module):
    """Base of the GGC layers: ``forward(x, operator)`` or ``forward(x, edge_index, edge_weight)``.

    Subclasses implement ``propagate(x, operator, y)``: ``K`` iterations of their scheme
    (docs/paper.md#updates).

    Args:
        K: iterations of the scheme per forward, a positive integer (an integral float is taken as
            its int).
        parametric: whether the layer is the parametric form (the weights inside the energy) or the
            non-parametric one (a learned ``Θ`` after the iterations).

    Raises:
        GGConvError: ``K`` is not a positive integer.
    """

    def __init__(self, K: int, parametric: bool):
        super().__init__()
        if int(K) != K or K < 1:
            raise GGConvError(f"K (iterations per layer) must be a positive integer, got {K}")
        self.K = int(K)
        self.parametric = parametric
        self._operator_cache: dict = {}

    def operator(self, x, operator_or_edge_index, edge_weight=None) -> GraphOperator:
        """The :class:`~ggconv.torch_operators.GraphOperator` the layer runs on, in ``x``'s dtype and device.

        A graph given as an ``edge_index`` is built once and kept by the layer (one graph at a time),
        so that a layer called every epoch on the same graph does not rebuild it.

        Args:
            x (torch.Tensor): the node features (n_v x n_f); their row count, dtype and device are
                the operator's.
            operator_or_edge_index (GraphOperator | Operators | torch.Tensor): a GraphOperator, a mesh's
                :class:`~ggconv.operators.Operators`, or PyG's ``edge_index`` (2 x E).
            edge_weight (torch.Tensor | None): with an ``edge_index``, the E non-negative edge weights;
                ``None`` gives every edge weight 1.

        Returns:
            The operator, converted to ``x``'s dtype and device where they differ.

        Raises:
            GGConvError: ``x`` has not one row per node of the graph, or the ``edge_index`` /
                ``edge_weight`` are malformed
                (:meth:`~ggconv.torch_operators.GraphOperator.from_edge_index`).
            TypeError: ``operator_or_edge_index`` is none of the three.
        """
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
        """Apply the layer: ``operator`` is a GraphOperator or an ``edge_index`` (2 x E).

        Args:
            x: the layer input ``x^l`` (n_v x n_f).
            operator (GraphOperator | Operators | torch.Tensor): the graph, as a GraphOperator, a
                mesh's :class:`~ggconv.operators.Operators` or PyG's ``edge_index`` (2 x E); see
                :meth:`operator`.
            edge_weight: with an ``edge_index``, its E edge weights (default 1 for every edge).
            y: the data term of the energy (docs/paper.md#layers); ``None`` for the layer's default
                (see :meth:`propagate`).

        Returns:
            The output ``x^{l+1}`` (n_v x n_out).

        Raises:
            GGConvError: the graph does not fit ``x`` or is malformed (:meth:`operator`), or the
                subclass's ``propagate`` refuses the call (e.g. a ``y`` for a layer without a data
                term, signed edge weights for E-GGC, an explicit ``alpha`` above the bound).
            TypeError: ``operator`` is none of the accepted types.
        """
        graph_op = self.operator(x, operator, edge_weight)
        return self.propagate(x, graph_op, y)

    def propagate(
        self, x: torch.Tensor, operator: GraphOperator, y: torch.Tensor | None = None
    ) -> torch.Tensor:
        """``K`` iterations of the layer's scheme from ``x`` (data term ``y``, default ``x``).

        Args:
            x: the layer input (n_v x n_f).
            operator: the graph's operator.
            y: the data term; what ``None`` means is the subclass's (docs/paper.md#layers).

        Returns:
            The layer output (n_v x n_out).

        Raises:
            NotImplementedError: always, here: the subclasses implement it.
        """
        raise NotImplementedError

    def extra_repr(self) -> str:
        """The layer's settings in its ``repr``.

        Returns:
            ``"K=..., parametric=..."``.
        """
        return f"K={self.K}, parametric={self.parametric}"


class SteppedGGCLayer(GGCLayer):
    """A GGC layer whose iteration is a (proximal) gradient step of size ``α`` (S-GGC, p-GGC).

    Subclasses implement ``lipschitz(operator)``, the Lipschitz constant of the gradient of the
    smooth part of their energy (a tensor that may depend on θ); :meth:`step_size` derives ``α``
    from it (docs/paper.md#step-sizes).

    Args:
        K: iterations per forward, a positive integer.
        alpha: the step size; ``None`` takes 1/Lipschitz, recomputed on every call (see
            :meth:`step_size`).
        parametric: whether the layer is the parametric form.

    Raises:
        GGConvError: ``K`` is not a positive integer, or ``alpha`` is given and not positive.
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
        """The Lipschitz constant of the gradient of the smooth part of the layer's energy.

        Args:
            operator: the graph's operator (its ``norm_bound`` bounds ``||L||_2``).

        Returns:
            The constant, a 0-dim tensor (differentiable in θ for the parametric forms).

        Raises:
            NotImplementedError: always, here: the subclasses implement it.
        """
        raise NotImplementedError

    def step_size(self, operator: GraphOperator) -> torch.Tensor:
        """``α``: 1/Lipschitz by default; an explicit ``alpha`` must respect the bound.

        The bound is ``max_step_factor / Lipschitz`` (2/Lipschitz for S-GGC's gradient descent,
        1/Lipschitz for p-GGC's proximal gradient; docs/paper.md#step-sizes). For the parametric forms
        the bound moves with θ during training, so an explicit ``alpha`` is capped at it on every
        call: the iteration stays convergent by construction.

        Args:
            operator: the graph's operator, for :meth:`lipschitz`.

        Returns:
            The step, a 0-dim tensor in the dtype and on the device of the Lipschitz constant.

        Raises:
            GGConvError: a non-parametric layer's explicit ``alpha`` exceeds the bound (by more than
                a relative 1e-9).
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
        """The layer's settings in its ``repr``.

        Returns:
            ``"K=..., alpha=..., parametric=..."``, ``alpha=auto`` where the step is 1/Lipschitz.
        """
        alpha = "auto" if self.alpha is None else self.alpha
        return f"K={self.K}, alpha={alpha}, parametric={self.parametric}"


def spectral_norm_sq(w: torch.Tensor) -> torch.Tensor:
    """``||W Wᵀ||_2 = ||W||_2²`` (differentiable), the norm of ``θ = W Wᵀ`` in the step bounds.

    See docs/paper.md#step-sizes.

    Args:
        w: the matrix ``W``.

    Returns:
        The squared spectral norm, a 0-dim tensor.
    """
    return torch.linalg.matrix_norm(w, ord=2).pow(2)


def xavier(rows: int, cols: int) -> torch.nn.Parameter:
    """A Xavier-uniform initialized weight, as every ``Θ`` / ``W`` starts (docs/paper.md#ggnn).

    Args:
        rows: the number of rows.
        cols: the number of columns.

    Returns:
        A new ``rows x cols`` parameter (torch's default dtype, on the CPU).
    """
    w = torch.empty(rows, cols)
    torch.nn.init.xavier_uniform_(w)
    return torch.nn.Parameter(w)

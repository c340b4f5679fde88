"""The intrinsic neural field's MLP (Task D; Koestler et al. 2022, the INF ``TextureField``).

``F(v) = f_θ(γ(v))`` (Section 2 of the paper's Task D): ``f_θ`` is this MLP, ``γ`` the feature
embedding of a surface point (Laplace-Beltrami eigenfunctions, the G-GNN's learned ones, random
Fourier features or xyz), built in :mod:`ggconv.tasks.field`.
"""

from __future__ import annotations

import torch

from ..errors import GGConvError


class IntrinsicField(torch.nn.Module):
    """An MLP of ``layers`` linear layers with ReLU and a sigmoid output, as in INF.

    Layer 0 maps the input to ``hidden``; layers 1 .. ``layers - 2`` are ``hidden -> hidden``;
    at layer ``skip`` the input is re-injected through its own linear map, added before the
    activation (``relu(W h + U γ + b)``, INF's ``LinearWithConcatAndActivation``); the last
    layer maps to ``out_features`` (RGB) through a sigmoid. Weights are Xavier-uniform
    initialized, biases keep PyTorch's default (INF's ``init_weights``).

    With the defaults (6 layers of 128, skip 3) and ``in_features = 35`` it has 75,651 parameters.
    Its input ``γ(v)`` may be the G-GNN's learned embedding (docs/paper.md#degree-factor).

    Args:
        in_features: the width of the feature embedding ``γ(v)``.
        hidden: the width of the hidden layers (default 128).
        layers: the number of linear layers, at least 3 (default 6).
        skip: the layer at which the input is re-injected, ``0 < skip < layers - 1`` (default 3).
        out_features: the output width (default 3, RGB).

    Raises:
        GGConvError: a width is not positive, ``layers < 3``, or ``skip`` is outside
            ``0 < skip < layers - 1``.
    """

    def __init__(
        self, in_features: int, hidden: int = 128, layers: int = 6, skip: int = 3, out_features: int = 3
    ):
        super().__init__()
        if in_features < 1 or hidden < 1 or out_features < 1:
            raise GGConvError(
                f"IntrinsicField needs positive widths, got in {in_features}, "
                f"hidden {hidden}, out {out_features}"
            )
        if layers < 3 or not 0 < skip < layers - 1:
            raise GGConvError(
                f"IntrinsicField needs layers >= 3 and 0 < skip < layers - 1, got "
                f"layers {layers}, skip {skip}"
            )
        self.in_features, self.skip = in_features, skip
        self.linears = torch.nn.ModuleList(
            [torch.nn.Linear(in_features, hidden)]
            + [torch.nn.Linear(hidden, hidden) for _ in range(layers - 2)]
            + [torch.nn.Linear(hidden, out_features)]
        )
        self.inject = torch.nn.Linear(in_features, hidden)
        for m in [*self.linears, self.inject]:
            torch.nn.init.xavier_uniform_(m.weight)

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        """``(B, in_features)`` -> ``(B, out_features)`` colours in (0, 1).

        Args:
            features: the embeddings ``γ(v)`` of B surface points (B x in_features).

        Returns:
            The colours ``F(v)`` (B x out_features), each in (0, 1) (sigmoid output).
        """
        h = features
        last = len(self.linears) - 1
        for i, linear in enumerate(self.linears):
            if i == last:
                return torch.sigmoid(linear(h))
            z = linear(h)
            if i == self.skip:
                z = z + self.inject(features)
            h = torch.relu(z)
        raise AssertionError("unreachable")

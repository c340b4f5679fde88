"""G-GNN (28): ENC -> GGC layers -> DEC, built for one fixed mesh or graph."""

from __future__ import annotations

from collections.abc import Sequence
from typing import cast

import torch

from ..errors import GGConvError
from ..torch_operators import GraphOperator, tall_linear
from ._base import GGCLayer


class GGNN(torch.nn.Module):
    """``F(x^0) = DEC ∘ GGC_M ∘ ... ∘ GGC_1 ∘ ENC(x^0)`` (28), as in Section 7.

    ENC is ``Linear(in, hidden)`` + ``LeakyReLU(0.01)`` with He-uniform initialization; the GGC
    layers carry no activation (Section 4); DEC is ``Linear(hidden, out)`` with Xavier
    initialization. Biases start at 0. See docs/paper.md#ggnn.

    Args:
        in_channels: d, the width of ``x^0`` (3 for vertex coordinates).
        hidden_channels: n_f, the width the GGC layers work in.
        out_channels: n_out.
        layers: the GGC layers (any of SGGC / PGGC / EGGC, width n_f in and out), a sequence or a
            single layer; an empty sequence gives ``DEC ∘ ENC``.
        decoder: False drops DEC (not the paper's G-GNN: a variant whose output is the last GGC
            layer's, e.g. so that the zeros of p-GGC's thresholding survive); needs
            ``out_channels == hidden_channels``. Default True.

    Raises:
        GGConvError: ``decoder`` is False and ``out_channels != hidden_channels``, or a layer's
            ``channels`` is not ``hidden_channels``.
    """

    def __init__(
        self,
        in_channels: int,
        hidden_channels: int,
        out_channels: int,
        layers: Sequence[torch.nn.Module] | torch.nn.Module,
        *,
        decoder: bool = True,
    ):
        super().__init__()
        if not decoder and out_channels != hidden_channels:
            raise GGConvError(f"without DEC the output width is n_f = {hidden_channels}, not {out_channels}")
        if isinstance(layers, torch.nn.Module):
            layers = [layers]
        for layer in layers:
            width = getattr(layer, "channels", hidden_channels)
            if width != hidden_channels:
                raise GGConvError(f"a GGC layer of width {width} in a G-GNN of width {hidden_channels}")
        self.encoder = torch.nn.Linear(in_channels, hidden_channels)
        self.layers = torch.nn.ModuleList(layers)
        self.decoder = torch.nn.Linear(hidden_channels, out_channels) if decoder else None
        torch.nn.init.kaiming_uniform_(self.encoder.weight, a=0.01, nonlinearity="leaky_relu")
        torch.nn.init.zeros_(self.encoder.bias)
        if self.decoder is not None:
            torch.nn.init.xavier_uniform_(self.decoder.weight)
            torch.nn.init.zeros_(self.decoder.bias)

    @torch.no_grad()
    def fold_output(self, coefficients) -> None:
        """Replace DEC by DEC followed by ``x ↦ x C`` (``C``: n_out x k): weight ``Cᵀ W``, bias ``Cᵀ b``.

        Exact, since DEC is linear: the network's output becomes ``F(x^0) C`` and the network
        stays the paper's G-GNN (28) (see :mod:`ggconv.nn.orthonormal`,
        docs/paper.md#orthonormal-output). The product is formed in float64 and stored in DEC's
        dtype and on its device; the new DEC has k outputs. Runs without gradient tracking.

        Args:
            coefficients (numpy.ndarray | torch.Tensor): ``C``, an n_out x k matrix (anything
                ``torch.as_tensor`` takes), e.g. :func:`ggconv.linalg.orthonormalizing_map` or the
                ``coefficients`` of :func:`ggconv.linalg.rayleigh_ritz`.

        Raises:
            GGConvError: the network has no DEC, or ``C`` is not a 2-D matrix with n_out rows.
        """
        if self.decoder is None:
            raise GGConvError("a G-GNN without DEC has no linear output map to fold into")
        c = torch.as_tensor(coefficients, dtype=torch.float64)
        if c.dim() != 2 or c.shape[0] != self.decoder.out_features:
            raise GGConvError(
                f"fold_output needs an {self.decoder.out_features} x k matrix, got {tuple(c.shape)}"
            )
        weight = (c.T @ self.decoder.weight.double()).to(self.decoder.weight.dtype)
        bias = (c.T @ self.decoder.bias.double()).to(self.decoder.bias.dtype)
        decoder = torch.nn.Linear(
            self.decoder.in_features, c.shape[1], dtype=weight.dtype, device=weight.device
        )
        decoder.weight.copy_(weight)
        decoder.bias.copy_(bias)
        self.decoder = decoder

    def encode(self, x: torch.Tensor) -> torch.Tensor:
        """ENC: ``LeakyReLU(x W_encᵀ + b_enc, 0.01)`` (docs/paper.md#ggnn).

        Args:
            x: the input ``x^0`` (n_v x in_channels).

        Returns:
            The hidden features (n_v x hidden_channels) the first GGC layer takes.
        """
        h = tall_linear(x, self.encoder.weight, self.encoder.bias)
        return torch.nn.functional.leaky_relu(h, negative_slope=0.01)

    def forward(self, x: torch.Tensor, operator, edge_weight: torch.Tensor | None = None) -> torch.Tensor:
        """``F(x^0)`` (28): ENC, the GGC layers in order, then DEC (docs/paper.md#ggnn).

        Each layer is called with its default data term (``y`` omitted).

        Args:
            x: the input ``x^0`` (n_v x in_channels).
            operator (GraphOperator | Operators | torch.Tensor): a
                :class:`~ggconv.torch_operators.GraphOperator` or PyG's ``edge_index`` (2 x E) (or a
                mesh's :class:`~ggconv.operators.Operators`); anything but a GraphOperator is
                converted by the first layer's :meth:`~ggconv.nn._base.GGCLayer.operator`, which
                keeps an ``edge_index``'s operator for the next call. Unused without GGC layers.
            edge_weight: with an ``edge_index``, its E edge weights (default 1 for every edge).

        Returns:
            The output (n_v x out_channels; n_v x hidden_channels without DEC).

        Raises:
            GGConvError: the graph does not fit ``x`` or is malformed, or a layer refuses it (e.g.
                E-GGC on signed edge weights).
            TypeError: ``operator`` is none of the accepted types (with GGC layers).
        """
        h = self.features(x, operator, edge_weight)
        return h if self.decoder is None else tall_linear(h, self.decoder.weight, self.decoder.bias)

    def features(self, x: torch.Tensor, operator, edge_weight: torch.Tensor | None = None) -> torch.Tensor:
        """``GGC_M ∘ ... ∘ GGC_1 ∘ ENC(x^0)``: the network before DEC (docs/paper.md#ggnn).

        Args:
            x: the input ``x^0`` (n_v x in_channels).
            operator (GraphOperator | Operators | torch.Tensor): the graph, as in :meth:`forward`.
            edge_weight: with an ``edge_index``, its E edge weights (default 1 for every edge).

        Returns:
            The last GGC layer's output (n_v x hidden_channels).

        Raises:
            GGConvError: as :meth:`forward`.
            TypeError: as :meth:`forward`.
        """
        h = self.encode(x)
        if self.layers and not isinstance(operator, GraphOperator):
            operator = cast(GGCLayer, self.layers[0]).operator(h, operator, edge_weight)
        for layer in self.layers:
            h = layer(h, operator)
        return h

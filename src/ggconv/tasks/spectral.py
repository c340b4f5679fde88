"""Training a G-GNN for a spectral basis (Tasks A-D): one GGC layer, x^0 = V, the loss (59).

Shared by ``ggconv eigen`` (S-GGC), ``ggconv reconstruct`` (S-GGC, several Ne), ``ggconv cmodes``
(p-GGC) and the shape-aware embedding of ``ggconv field``.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

from typing import TYPE_CHECKING

import numpy as np

from .. import metrics
from ..errors import GGConvError

if TYPE_CHECKING:  # torch is imported where it is used: the CLI reads SpectralConfig's defaults
    import torch   # to build its help, and `ggconv --help` should not wait for torch.

    from ..nn import GGNN
    from ..operators import Operators
    from ..training import TrainResult


@dataclass
class SpectralConfig:
    """Options of a spectral G-GNN run (the eigen/reconstruct/cmodes flags)."""

    ne: int
    # Defaults from benchmarks/search_spectral.py (bunny152, Ne = 15, 3000 epochs; RESULTS.md).
    epochs: int = 3000
    K: int = 1
    lam: float = 1.0
    gamma1: float = 1.0
    gamma2: float = 100.0
    lr: float = 3e-2
    seed: int = 0
    #: the "orthonormalized output" variant (not the paper's method): x = x̂ (x̂ᵀx̂)^(-1/2)
    orthonormalize: bool = False

    def validate(self, n_vertices: int) -> None:
        if self.ne < 1:
            raise GGConvError(f"--ne must be at least 1, got {self.ne}")
        if self.ne > n_vertices:
            raise GGConvError(f"--ne {self.ne} exceeds the {n_vertices} vertices of the mesh")
        if self.epochs < 0:
            raise GGConvError(f"--epochs must be >= 0, got {self.epochs}")
        if self.K < 1:
            raise GGConvError(f"--iters must be >= 1, got {self.K}")
        if not self.lr > 0:
            raise GGConvError(f"--lr must be positive, got {self.lr}")
        if self.gamma1 < 0 or self.gamma2 < 0:
            raise GGConvError("--gamma1 and --gamma2 must be >= 0")


@dataclass
class SpectralRun:
    basis: np.ndarray          # n_v x Ne, float64: the network output x̂
    result: TrainResult
    model: GGNN


def train_spectral(vertices: np.ndarray, ops: Operators, config: SpectralConfig,
                   layer_factory: Callable[[SpectralConfig], torch.nn.Module], *,
                   out_dir: Path | None = None, resume: bool = False, device: str | None = "cpu",
                   progress: bool = True, description: str = "training",
                   extra_config: dict | None = None, decoder: bool = True) -> SpectralRun:
    """Train ``GGNN(3, Ne, Ne, [layer])`` on one mesh with (59): ``γ1 L1 + γ2 L2 + L3``.

    ``decoder=False``: the variant without DEC (the basis is the layer's output itself).

    ``vertices`` are the normalized coordinates (NOTES.md item 14): ``x^0`` and the target V of
    L3 = ``||x xᵀ V - V||²``. Training runs in float32; the returned basis is float64.
    """
    import torch

    from .. import losses
    from ..nn import GGNN
    from ..training import resolve_device, train

    config.validate(ops.n_vertices)
    torch.manual_seed(config.seed)
    dev = resolve_device(device)
    op = ops.torch(device=dev)
    v = torch.as_tensor(vertices, dtype=torch.float32, device=dev)
    model = GGNN(v.shape[1], config.ne, config.ne, [layer_factory(config)], decoder=decoder).to(dev)

    def output():
        x = model(v, op)
        return symmetric_orthonormalize(x) if config.orthonormalize else x

    def loss_fn():
        return losses.ggnn_loss(output(), op, v, config.gamma1, config.gamma2)

    def monitor():
        x = output()
        return {"ER": float(losses.eigen_residual_loss(x, op)) / config.ne,
                "EOR": float(losses.orthonormality_loss(x)) / config.ne}

    # What a resumed run must share with the checkpoint (more epochs may be asked for).
    variant = {} if decoder else {"decoder": False}  # checkpoints of the paper's G-GNN stay as they were
    run_config = {k: v for k, v in {**asdict(config), **variant, **(extra_config or {})}.items()
                  if k != "epochs"}
    result = train(model, loss_fn, epochs=config.epochs, lr=config.lr, out_dir=out_dir, resume=resume,
                   monitor=monitor, description=description, progress=progress, config=run_config)
    with torch.no_grad():
        basis = output().double().cpu().numpy()
    return SpectralRun(basis, result, model)


def symmetric_orthonormalize(x: torch.Tensor) -> torch.Tensor:
    """``x (xᵀx)^(-1/2)``: the orthonormal matrix closest to ``x`` (Löwdin), differentiable.

    Used only by the clearly named "orthonormalized output" variant, never by the paper's method.
    """
    import torch

    gram = (x.T @ x).double()
    values, vectors = torch.linalg.eigh(gram + 1e-12 * gram.diagonal().mean() * torch.eye(gram.shape[0], dtype=gram.dtype, device=gram.device))
    inv_sqrt = (vectors * values.clamp_min(1e-30).rsqrt()) @ vectors.T
    return x @ inv_sqrt.to(x.dtype)


def basis_metrics(basis: np.ndarray, ops: Operators, vertices: np.ndarray) -> dict:
    """ER (57), EOR (56), SR (27) of ``M^(Ne) = x xᵀ V`` (26), and sorted Rayleigh quotients (20),
    all in float64."""
    lap = ops.laplacian
    return {
        "ER": metrics.er(lap, basis),
        "EOR": metrics.eor(basis),
        "SR": metrics.sr(vertices, metrics.reconstruct(basis, vertices)),
        "eigenvalues": np.sort(metrics.rayleigh_quotients(lap, basis)),
    }

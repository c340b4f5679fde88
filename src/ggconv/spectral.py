"""Training a G-GNN for a spectral basis (Tasks A-D): one GGC layer, x^0 = V, the loss (59).

Shared by ``ggconv eigen`` (S-GGC), ``ggconv reconstruct`` (S-GGC, several Ne), ``ggconv cmodes``
(p-GGC) and the shape-aware embedding of ``ggconv field``.

The paper's method trains the raw G-GNN output with Adam (``output="raw"``, ``--preset paper``).
ggconv's default trains through the orthonormal factor of the output (:func:`ggconv.nn.polar`),
then folds the closed-form post-step (Rayleigh–Ritz or Löwdin, :mod:`ggconv.linalg`) into DEC, so
the saved model is still the paper's G-GNN (28) — see docs/paper.md#orthonormal-output.

A run's options and the eigenproblem it learns are :mod:`ggconv.spectral_config` (without torch,
for the command line's help), re-exported here.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch

from . import losses, metrics, training
from ._memory import require, training_estimate
from .errors import GGConvError
from .linalg import orthonormalizing_map, rayleigh_ritz
from .nn import GGNN, polar
from .nn import functional as F
from .operators import Operators, locality_order
from .spectral_config import (
    DTYPES,
    FLOAT32_FROM_VERTICES,
    INPUTS,
    LOSS_SCALES,
    OUTPUTS,
    POST_STEPS,
    PRESETS,
    Eigenproblem,
    SpectralConfig,
    eigenproblem,
    with_preset,
)
from .torch_operators import GraphOperator, SymmetricOperator

__all__ = [
    "DTYPES",
    "FLOAT32_FROM_VERTICES",
    "INPUTS",
    "LOSS_SCALES",
    "OUTPUTS",
    "POST_STEPS",
    "PRESETS",
    "Eigenproblem",
    "SpectralConfig",
    "SpectralRun",
    "basis_metrics",
    "eigenproblem",
    "finish",
    "loss_weights",
    "network_input",
    "output_scale",
    "select_lowest",
    "train_spectral",
    "training_dtype",
    "with_preset",
]


def training_dtype(dtype: str, n_vertices: int) -> str:
    """The precision a run trains in (docs/paper.md#precision).

    ``dtype`` itself, or for "auto" float32 on meshes of at least :data:`FLOAT32_FROM_VERTICES`
    vertices and float64 below. Metrics are float64 either way.

    Args:
        dtype: ``"auto"``, ``"float32"`` or ``"float64"``.
        n_vertices: the mesh's vertex count.

    Returns:
        ``"float32"`` or ``"float64"`` (or ``dtype`` as given, other than ``"auto"``).
    """
    if dtype != "auto":
        return dtype
    return "float32" if n_vertices >= FLOAT32_FROM_VERTICES else "float64"


@dataclass
class SpectralRun:
    """What :func:`train_spectral` returns.

    Attributes:
        basis: n_v x Ne, float64: the output of the (folded) network.
        result: the training's :class:`~ggconv.training.TrainResult`.
        model: the network in float64, the post-step (and the output scale) folded into DEC.
        network_input: x^0 (n_v x d), the input the network was trained on.
        loss_weights: γ1, γ2 as (59) used them (see :func:`loss_weights`; γ2 is 0 with the
            orthonormal output).
        dtype: the precision training started in.
        float64_from: the epoch from which a float32 run went on in float64 (its L-BFGS had
            stalled), or None.
    """

    basis: np.ndarray  # n_v x Ne, float64: the output of the (folded) network
    result: training.TrainResult
    model: GGNN  # float64, the post-step folded into DEC
    network_input: np.ndarray  # x^0 (n_v x d)
    loss_weights: dict  # γ1, γ2 as (59) used them (see loss_weights)
    dtype: str  # the precision training started in
    #: the epoch from which a float32 run went on in float64 (its L-BFGS had stalled), or None
    float64_from: int | None


def loss_weights(vertices: np.ndarray, mesh_ops: Operators, config: SpectralConfig) -> tuple[float, float]:
    """γ1 and γ2 of (59) as the loss uses them.

    With ``loss_scale="mesh"`` or ``"residual"`` the configured values are relative to the mesh:
    ``γ1 ||V||²/(Ne r_ref)`` and ``γ2 ||V||²/Ne``, where ``r_ref`` is what a unit column of the
    coordinates V gives (``"mesh"``: the square of their mean Rayleigh quotient (20); ``"residual"``:
    their mean eigen residual, the terms of ER (57)). Why, and what each scale follows under
    refinement: docs/paper.md#loss-scale.

    Args:
        vertices: (n_v, 3) the normalized coordinates V.
        mesh_ops: the mesh's operators.
        config: the run's options (``gamma1``, ``gamma2``, ``ne``, ``mass``, ``loss_scale``).

    Returns:
        γ1 and γ2 for (59); with ``loss_scale="none"`` the configured values, and γ1 as
        configured where the reference is not positive.
    """
    if config.loss_scale == "none":
        return config.gamma1, config.gamma2
    problem = eigenproblem(mesh_ops, config.mass)
    v = np.asarray(vertices, dtype=np.float64)
    squares = v * v if problem.mass is None else problem.mass[:, None] * v * v
    norm_v = float(np.sum(squares))
    if config.loss_scale == "mesh":
        reference = float(np.mean(metrics.rayleigh_quotients(problem.matrix, v, problem.mass))) ** 2
    else:
        column_norms = squares.sum(0)
        unit = v / np.sqrt(np.where(column_norms > 0, column_norms, 1.0))
        reference = float(np.mean(metrics.eigen_residuals(problem.matrix, unit, problem.mass)))
    return (
        config.gamma1 * norm_v / (config.ne * reference) if reference > 0 else config.gamma1,
        config.gamma2 * norm_v / config.ne,
    )


def output_scale(n_vertices: int, config: SpectralConfig, decoder: bool = True) -> float:
    """The factor ``s`` of the raw output ``s F(x^0)`` while training.

    ``1/sqrt(n_v)`` for the raw output with DEC and a mesh-scaled loss (``loss_scale`` other than
    ``"none"``), so that the output's columns start near unit norm on any mesh; ``s`` folds into
    DEC after training (:meth:`~ggconv.nn.GGNN.fold_output`). The orthonormal output and the
    no-DEC variant keep 1 (docs/paper.md#loss-scale).

    Args:
        n_vertices: the mesh's vertex count n_v.
        config: the run's options (``loss_scale``, ``output``).
        decoder: the network has DEC (default True); without it the factor is 1.

    Returns:
        ``1/sqrt(n_v)`` for the raw output with DEC and a mesh-scaled loss, else 1.
    """
    if config.loss_scale != "none" and config.output == "raw" and decoder:
        return 1.0 / float(np.sqrt(n_vertices))
    return 1.0


def network_input(vertices: np.ndarray, mesh_ops: Operators, config: SpectralConfig) -> np.ndarray:
    """``x^0``: the normalized coordinates, optionally degree-weighted, then optionally smoothed.

    The normalized coordinates (the paper's), or weighted by ``sqrt(d / mean d)``
    (``input="degree"``; the low eigenvectors of the normalized L carry that D^1/2 factor,
    docs/paper.md#degree-factor; with ``mass`` the Laplace–Beltrami eigenfunctions do not, and the
    coordinates are taken as they are), then ``input_smoothing`` steps of the non-parametric S-GGC
    iteration (32) with λ = 0 and α = 1/(2||L||) (``||L||`` its bound, ``mesh_ops.norm_bound``).

    Args:
        vertices: (n_v, 3) the normalized coordinates.
        mesh_ops: the mesh's operators (its degrees and L).
        config: the run's options (``input``, ``input_smoothing``, ``mass``).

    Returns:
        The (n_v, 3) float64 input.
    """
    x = np.asarray(vertices, dtype=np.float64)
    if config.input == "degree" and not config.mass:  # (D - W, B)'s eigenfunctions lack the factor
        d = mesh_ops.degrees
        x = np.sqrt(d / d.mean())[:, None] * x
    if config.input_smoothing:
        graph_op = GraphOperator.from_operators(mesh_ops, dtype=torch.float64)
        with torch.no_grad():
            x = F.sggc(
                torch.from_numpy(x), graph_op, 0.5 / graph_op.norm_bound, 0.0, config.input_smoothing
            ).numpy()
    return x


def train_spectral(
    vertices: np.ndarray,
    mesh_ops: Operators,
    config: SpectralConfig,
    layer_factory: Callable[[SpectralConfig], torch.nn.Module],
    *,
    out_dir: Path | None = None,
    resume: bool = False,
    device: str | None = "cpu",
    progress: bool = True,
    description: str = "training",
    extra_config: dict | None = None,
    decoder: bool = True,
) -> SpectralRun:
    """Train ``GGNN(d, n_f, Ne, layers)`` on one mesh with (59), ``γ1 L1 + γ2 L2 + L3``, or the trace.

    ``config.loss`` ``"trace"`` trains on tr(xᵀLx) of the orthonormal output
    (:func:`~ggconv.losses.trace_loss`); ``"paper"`` or None on (59).

    ``decoder=False``: the variant without DEC (the basis is the layer's output itself; needs
    ``output="raw"`` and no post-step). ``vertices`` are the normalized coordinates
    (docs/paper.md#frame): the target V of L3 = ``||x xᵀ V - V||²`` and, through
    :func:`network_input`, ``x^0``. With ``output="orthonormal"`` L2 vanishes identically, so γ2
    plays no role. The returned basis is the float64 output of the network with the post-step
    folded into DEC.

    Training runs on the vertices renumbered for locality (the network is permutation-equivariant);
    everything returned is in the file's vertex order. Under ``dtype="auto"`` a float32 L-BFGS that
    stalls goes on in float64 where the memory allows (docs/paper.md#precision).

    Args:
        vertices: (n_v, 3) the normalized coordinates V.
        mesh_ops: the mesh's operators.
        config: the run's options (validated against the mesh here).
        layer_factory: builds the GGC layer or layers (width ``config.hidden``) from ``config``,
            e.g. :func:`~ggconv.tasks.eigen.sggc_layer`.
        out_dir: the folder for checkpoints; None (the default): no checkpoints.
        resume: continue from the checkpoint in ``out_dir`` (default False).
        device: ``"cpu"`` (the default), ``"cuda"``, or None (CUDA where available).
        progress: show a progress bar (default True).
        description: the progress bar's label (default ``"training"``).
        extra_config: more options a resumed run must share with its checkpoint (default none).
        decoder: the G-GNN has DEC (default True).

    Returns:
        The :class:`SpectralRun`: the basis, the training result, the folded float64 network, its
        input, the loss weights used, the training precision and where float64 took over.

    Raises:
        GGConvError: an invalid option, ``decoder=False`` with another output than ``"raw"`` or a
            post-step, too little memory for the training, or an error of
            :func:`~ggconv.training.train` (resuming, non-finite values).
        RankDeficientError: the trained output has fewer than Ne independent columns, so the
            post-step cannot orthonormalize it (:func:`finish`).
    """
    config.validate(mesh_ops.n_vertices)
    if not decoder and (config.output != "raw" or config.post_step != "none"):
        raise GGConvError(
            "without DEC there is no linear output map to orthonormalize or fold: "
            "use --output raw --post-step none"
        )
    dtype_name = training_dtype(config.dtype, mesh_ops.n_vertices)
    dtype = getattr(torch, dtype_name)
    require(
        training_estimate(mesh_ops.n_vertices, config.hidden, dtype.itemsize),
        f"training on {mesh_ops.n_vertices:,} vertices with n_f = {config.hidden} in {dtype}",
    )
    torch.manual_seed(config.seed)
    dev = training.resolve_device(device)
    problem = eigenproblem(mesh_ops, config.mass)
    # The network is permutation-equivariant: train on the vertices renumbered for locality (a
    # large mesh's sparse products miss the cache in the file's order), keep the file's order
    # for everything after (finish).
    order = locality_order(mesh_ops.laplacian)
    x0_np = network_input(vertices, mesh_ops, config)

    def tensors(dtype):
        """The operators, mass, input and target of the loss in ``dtype``."""
        graph_op = GraphOperator(
            mesh_ops.laplacian[order][:, order], mesh_ops.norm_bound, dtype=dtype, device=dev
        )
        if problem.mass is not None:  # the solved layers iterate on the generalized problem
            graph_op.with_problem(problem.matrix[order][:, order], problem.mass[order])
        target_op = (
            graph_op
            if problem.mass is None
            else SymmetricOperator(problem.matrix[order][:, order], dtype, dev)
        )
        mass = None if problem.mass is None else torch.as_tensor(problem.mass[order], dtype=dtype, device=dev)
        return (
            graph_op,
            target_op,
            mass,
            torch.as_tensor(x0_np[order], dtype=dtype, device=dev),
            torch.as_tensor(np.asarray(vertices)[order], dtype=dtype, device=dev),
        )

    graph_op, target_op, mass, x0, v = tensors(dtype)
    model = GGNN(x0.shape[1], config.hidden, config.ne, layer_factory(config), decoder=decoder).to(dev, dtype)
    orthonormal = config.output == "orthonormal"
    gamma1, gamma2 = loss_weights(vertices, mesh_ops, config)
    if orthonormal:
        gamma2 = 0.0

    scale = output_scale(mesh_ops.n_vertices, config, decoder)

    trace = config.loss == "trace"  # validated: the orthonormal output, so DEC is there

    def output():
        if trace:  # the trace of the n_f features; DEC selects the lowest Ne after training
            return polar(model.features(x0, graph_op), mass)
        x = model(x0, graph_op)
        if orthonormal:
            return polar(x, mass)
        return x if scale == 1.0 else x * scale

    def loss_fn():
        if trace:
            return losses.trace_loss(output(), target_op)
        return losses.ggnn_loss(output(), target_op, v, gamma1, gamma2, mass=mass)

    def monitor():
        # ER and EOR while training, from the loss's twins in the training dtype (basis_metrics
        # reports the float64 ones); with the trace, of the features' Ne lowest Ritz vectors
        x = output()
        if trace:
            x = x @ x.new_tensor(_lowest_ritz(x.double().cpu().numpy(), problem, config.ne, order))
        return {
            "ER": float(losses.eigen_residual_loss(x, target_op, mass)) / config.ne,
            "EOR": float(losses.orthonormality_loss(x, mass)) / config.ne,
        }

    float64_from = None

    def to_float64(epoch: int) -> bool:
        # a float32 L-BFGS that ends early has stalled: the useful step is below float32's
        # resolution (docs/paper.md#precision); "auto" then goes on in float64, where it fits
        nonlocal graph_op, target_op, mass, x0, v, float64_from
        if config.dtype != "auto" or x0.dtype == torch.float64:
            return False
        try:
            require(training_estimate(mesh_ops.n_vertices, config.hidden, 8), "float64 training")
        except GGConvError:
            return False
        model.to(torch.float64)
        graph_op, target_op, mass, x0, v = tensors(torch.float64)
        float64_from = epoch
        return True

    variant = {} if decoder else {"decoder": False}
    run_config = training.resume_config(
        {**asdict(config), **variant, **(extra_config or {})}, vertices, mesh_ops
    )
    result = training.train(  # looked up at each call (a test replaces it)
        model,
        loss_fn,
        epochs=config.epoch_budget,
        lr=config.lr,
        optimizer=config.optimizer,
        lbfgs_iters=config.lbfgs_iters,
        out_dir=out_dir,
        resume=resume,
        monitor=monitor,
        description=description,
        progress=progress,
        config=run_config,
        checkpoint_every=config.checkpoint_every,
        on_stall=to_float64,
    )
    if scale != 1.0:
        model.fold_output(np.eye(config.ne) * scale)
    if trace:
        select_lowest(model, x0_np, mesh_ops, config)
    folded, basis = finish(model, x0_np, mesh_ops, config)
    return SpectralRun(
        basis, result, folded, x0_np, {"gamma1": gamma1, "gamma2": gamma2}, dtype_name, float64_from
    )


def layer_operator(mesh_ops: Operators, mass: bool) -> GraphOperator:
    """The float64 operator the layers run on: L, with the generalized problem attached for ``mass``.

    Args:
        mesh_ops: the mesh's operators.
        mass: attach ``(D - W, B)`` for the solved layers
            (:meth:`~ggconv.torch_operators.GraphOperator.with_problem`).

    Returns:
        The :class:`~ggconv.torch_operators.GraphOperator`.
    """
    graph_op = GraphOperator.from_operators(mesh_ops, dtype=torch.float64)
    return graph_op.with_problem(mesh_ops.stiffness, mesh_ops.mass) if mass else graph_op


def _lowest_ritz(features: np.ndarray, problem: Eigenproblem, ne: int, order: np.ndarray | None = None):
    """The n_f x Ne coefficients of the Ne lowest Ritz vectors in the span of ``features``
    (rows in the vertex ``order`` of training, or the file's for None)."""
    matrix, mass = problem.matrix, problem.mass
    if order is not None:
        matrix, mass = matrix[order][:, order], None if mass is None else mass[order]
    return rayleigh_ritz(features, matrix, mass).coefficients[:, :ne]


def select_lowest(model: GGNN, x0: np.ndarray, mesh_ops: Operators, config: SpectralConfig) -> np.ndarray:
    """Set DEC to the Ne lowest Ritz vectors of the features' span (the trace loss's last step).

    DEC becomes ``h ↦ h C`` with ``C`` the n_f x Ne coefficients of Rayleigh–Ritz on the features
    ``h`` (the network before DEC) and no bias, so the output is the lowest Ne Ritz vectors of the
    n_f-dimensional span the trace loss trained (docs/paper.md#trace-loss).

    Args:
        model: the trained network (its DEC is replaced in place).
        x0: (n_v, d) float64 network input, in the file's vertex order.
        mesh_ops: the mesh's operators.
        config: the run's options (``ne``, ``mass``).

    Returns:
        The new output, (n_v, Ne) float64: the Ritz vectors ``h C``.

    Raises:
        RankDeficientError: the features have fewer than n_f independent columns.
    """
    assert model.decoder is not None  # train_spectral refuses the trace without DEC
    probe = copy.deepcopy(model).double().cpu()
    with torch.no_grad():
        h = probe.features(torch.from_numpy(x0), layer_operator(mesh_ops, config.mass))
    features = h.numpy()
    c = _lowest_ritz(features, eigenproblem(mesh_ops, config.mass), config.ne)
    weight = model.decoder.weight
    with torch.no_grad():
        weight.copy_(torch.as_tensor(c.T, dtype=weight.dtype, device=weight.device))
        model.decoder.bias.zero_()
    return features @ c


def finish(
    model: GGNN, x0: np.ndarray, mesh_ops: Operators, config: SpectralConfig
) -> tuple[GGNN, np.ndarray]:
    """A float64 copy of the trained network with the closed-form output step folded into DEC, and its output.

    The step is Rayleigh–Ritz (``post_step="ritz"``), Löwdin (``"lowdin"``, and always for
    the orthonormal output, whose training forward ends with it), or nothing (raw, ``"none"``)
    (docs/paper.md#orthonormal-output).

    Args:
        model: the trained network (not changed).
        x0: (n_v, d) float64 network input, in the file's vertex order.
        mesh_ops: the mesh's operators.
        config: the run's options (``post_step``, ``output``, ``mass``).

    Returns:
        The folded float64 network (on the CPU) and its (n_v, Ne) float64 output.

    Raises:
        RankDeficientError: the output has fewer than Ne independent columns (Rayleigh–Ritz and
            Löwdin need a full-rank output).
    """
    folded = copy.deepcopy(model).double().cpu()
    graph_op = layer_operator(mesh_ops, config.mass)
    x = torch.from_numpy(x0)
    with torch.no_grad():
        basis = folded(x, graph_op).numpy()
    step = "lowdin" if config.post_step == "none" and config.output == "orthonormal" else config.post_step
    if step != "none":
        problem = eigenproblem(mesh_ops, config.mass)
        if step == "ritz":
            coefficients = rayleigh_ritz(basis, problem.matrix, problem.mass).coefficients
        else:
            coefficients = orthonormalizing_map(basis, problem.mass)
        folded.fold_output(coefficients)
        with torch.no_grad():
            basis = folded(x, graph_op).numpy()
    return folded, basis


def basis_metrics(basis: np.ndarray, mesh_ops: Operators, vertices: np.ndarray, mass: bool = False) -> dict:
    """ER (57), EOR (56), SR (27) of ``M^(Ne) = x xᵀ V`` (26), and sorted Rayleigh quotients (20).

    All in float64 (with ``mass``: of the generalized problem, in B's inner product;
    docs/paper.md#metrics).

    Args:
        basis: (n_v, Ne) the functions.
        mesh_ops: the mesh's operators.
        vertices: (n_v, 3) the normalized coordinates V.
        mass: use the generalized problem with the lumped mass (default False).

    Returns:
        ``{"ER", "EOR", "SR", "eigenvalues"}``, the eigenvalues the ascending Rayleigh quotients.
    """
    problem = eigenproblem(mesh_ops, mass)
    lap, b = problem.matrix, problem.mass
    return {
        "ER": metrics.er(lap, basis, b),
        "EOR": metrics.eor(basis, b),
        "SR": metrics.sr(vertices, metrics.reconstruct(basis, vertices, b)),
        "eigenvalues": np.sort(metrics.rayleigh_quotients(lap, basis, b)),
    }

"""Training a G-GNN for a spectral basis (Tasks A-D): one GGC layer, x^0 = V, the loss (59).

Shared by ``ggconv eigen`` (S-GGC), ``ggconv reconstruct`` (S-GGC, several Ne), ``ggconv cmodes``
(p-GGC) and the shape-aware embedding of ``ggconv field``.

The paper's method trains the raw G-GNN output with Adam (``output="raw"``, ``--preset paper``).
ggconv's default trains through the orthonormal factor of the output (:func:`ggconv.nn.polar`),
then folds the closed-form post-step (Rayleigh–Ritz or Löwdin, :mod:`ggconv.linalg`) into DEC, so
the saved model is still the paper's G-GNN (28) — see docs/paper.md#orthonormal-output.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from . import metrics
from .errors import GGConvError

if TYPE_CHECKING:  # torch is imported where it is used: the CLI reads SpectralConfig's defaults
    import scipy.sparse as sp  # to build its help, and `ggconv --help` should not wait for torch.
    import torch

    from .nn import GGNN
    from .operators import Operators
    from .training import TrainResult

OUTPUTS = ("orthonormal", "raw")
POST_STEPS = ("ritz", "lowdin", "none")
DTYPES = ("auto", "float32", "float64")
#: ``dtype="auto"`` trains in float64 below this many vertices — the spectral search's choice on
#: its tuning set, where float32 gave the same ER (benchmarks/results/spectral-float32.md) — and in
#: float32 from it on, where float64's epoch costs more for the same ER and SR (eigen-floor.md,
#: eigen-floor-level1.md)
FLOAT32_FROM_VERTICES = 100_000
INPUTS = ("xyz", "degree")
LOSS_SCALES = ("mesh", "residual", "none")


@dataclass
class SpectralConfig:
    """Options of a spectral G-GNN run (the eigen/reconstruct/cmodes flags).

    The defaults come from benchmarks/search/search_spectral.py on its tuning set
    (docs/paper.md#defaults); :data:`PRESETS` holds the paper's literal setting.

    Attributes:
        ne: Ne, the number of functions learned (the output width).
        epochs: Adam epochs or L-BFGS iterations (default 400).
        K: iterations of the GGC layer; None (the default): the layer's own default
            (``eigen.DEFAULT_K``).
        lam: λ of the GGC layer's energy (the S-GGC fidelity of (33), (38); the p-GGC weight of
            (44), (47)); default 1.
        gamma1: γ1 of the loss (59), the weight of the eigen-residual term L1 (default 1;
            relative to the mesh with ``loss_scale`` other than ``"none"``).
        gamma2: γ2 of (59), the weight of the orthonormality term L2 (default 100; no role with
            the orthonormal output).
        lr: Adam's learning rate (default 3e-2; L-BFGS has a line search instead).
        seed: the seed of torch's generator before the network is built (default 0).
        output: ``"orthonormal"`` (the default): train through x̂ (x̂ᵀx̂)^-1/2 and fold it into DEC
            (docs/paper.md#orthonormal-output); ``"raw"``: the paper's output.
        post_step: the closed-form step folded into DEC after training: ``"ritz"`` (Rayleigh–Ritz,
            the default), ``"lowdin"`` (Löwdin) or ``"none"``.
        optimizer: ``"lbfgs"`` (the default), ``"adam"`` or ``"adam+lbfgs"``.
        lbfgs_iters: L-BFGS iterations after the Adam epochs (optimizer ``"adam+lbfgs"``; default 0).
        dtype: training precision: ``"float32"``, ``"float64"``, or ``"auto"`` (the default: by
            the mesh's size, :func:`training_dtype`; docs/paper.md#precision).
        mass: learn the B-orthonormal basis of the Laplace–Beltrami problem (D - W) φ = λ B φ
            instead of L's (docs/paper.md#mass; default False).
        input: ENC's input: ``"xyz"``, the coordinates, or ``"degree"`` (the default), the
            coordinates weighted by sqrt(degree / mean degree) (docs/paper.md#degree-factor).
        input_smoothing: non-parametric S-GGC steps (32) (λ = 0, α = 1/(2||L||)) applied to the
            input once (default 0).
        width_factor: n_f = width_factor x Ne, the width of ENC and the GGC layer (default 2; 1:
            the paper's n_f = Ne).
        loss_scale: ``"mesh"`` (the default) or ``"residual"``: γ1, γ2 are relative to the mesh's
            scales (:func:`loss_weights`, docs/paper.md#loss-scale); ``"none"``: as in (59).
        checkpoint_every: epochs between checkpoints in the output folder (default 500; 0: only at
            the end or on Ctrl-C).
    """

    ne: int
    # Defaults from benchmarks/search/search_spectral.py on its tuning set
    # (benchmarks/results/spectral-search.md): the lowest ER among the settings that reconstruct
    # the shape better than the first Ne eigenvectors on every tuning mesh and fit Task A's
    # 3 minutes on a 41k-vertex mesh.
    #: Adam epochs or L-BFGS iterations
    epochs: int = 400
    #: iterations of the GGC layer; None: the layer's own default (``eigen.DEFAULT_K``)
    K: int | None = None
    lam: float = 1.0
    gamma1: float = 1.0
    gamma2: float = 100.0
    #: Adam's learning rate (L-BFGS has a line search instead)
    lr: float = 3e-2
    seed: int = 0
    #: "orthonormal": train through x̂ (x̂ᵀx̂)^-1/2 and fold it into DEC; "raw": the paper's output
    output: str = "orthonormal"
    #: closed-form step folded into DEC after training: Rayleigh–Ritz, Löwdin or none
    post_step: str = "ritz"
    optimizer: str = "lbfgs"
    #: L-BFGS iterations after the Adam epochs (optimizer "adam+lbfgs")
    lbfgs_iters: int = 0
    #: training precision: "float32", "float64", or "auto" (by the mesh's size: :func:`training_dtype`)
    dtype: str = "auto"
    #: B-orthonormal basis of the Laplace–Beltrami problem (D - W) φ = λ B φ instead of L's
    mass: bool = False
    #: ENC input: the coordinates, or the coordinates weighted by sqrt(degree / mean degree)
    input: str = "degree"
    #: non-parametric S-GGC steps (32) (λ = 0, α = 1/(2||L||)) applied to the input once
    input_smoothing: int = 0
    #: n_f = width_factor x Ne, the width of ENC and the GGC layer (1: the paper's n_f = Ne)
    width_factor: int = 2
    #: "mesh" / "residual": γ1, γ2 are relative to the mesh's scales (:func:`loss_weights`);
    #: "none": as in (59)
    loss_scale: str = "mesh"
    #: epochs between checkpoints in the output folder (0: only at the end or on Ctrl-C)
    checkpoint_every: int = 500

    @property
    def hidden(self) -> int:
        """n_f, the width of ENC and the GGC layer: ``width_factor * ne``."""
        return self.width_factor * self.ne

    def validate(self, n_vertices: int | None = None) -> None:
        """Check the options alone, and with ``n_vertices`` their fit to the mesh.

        Args:
            n_vertices: the mesh's vertex count (Ne may not exceed it); None (the default) checks
                the options alone.

        Raises:
            GGConvError: Ne is below 1 or above ``n_vertices``, ``epochs``, ``input_smoothing`` or
                ``checkpoint_every`` is negative, ``K`` or ``width_factor`` is below 1, ``lr`` is not
                positive, a γ or λ is negative (or NaN), a choice (output, post-step, dtype, input,
                loss scale, optimizer) is unknown, or ``lbfgs_iters`` is negative.
        """
        if self.ne < 1:
            raise GGConvError(f"--ne must be at least 1, got {self.ne}")
        if n_vertices is not None and self.ne > n_vertices:
            raise GGConvError(f"--ne {self.ne} exceeds the {n_vertices} vertices of the mesh")
        if self.epochs < 0:
            raise GGConvError(f"--epochs must be >= 0, got {self.epochs}")
        if self.K is not None and self.K < 1:
            raise GGConvError(f"--iters must be >= 1, got {self.K}")
        if self.checkpoint_every < 0:
            raise GGConvError(f"--checkpoint-every must be >= 0, got {self.checkpoint_every}")
        if not self.lr > 0:
            raise GGConvError(f"--lr must be positive, got {self.lr}")
        for flag, value in (("--gamma1", self.gamma1), ("--gamma2", self.gamma2), ("--lam", self.lam)):
            if not value >= 0:  # also refuses NaN
                raise GGConvError(f"{flag} must be >= 0, got {value}")
        for flag, choice, choices in (
            ("--output", self.output, OUTPUTS),
            ("--post-step", self.post_step, POST_STEPS),
            ("--dtype", self.dtype, DTYPES),
            ("--input", self.input, INPUTS),
            ("--loss-scale", self.loss_scale, LOSS_SCALES),
        ):
            if choice not in choices:
                raise GGConvError(f"unknown {flag} {choice!r}; choose one of {', '.join(choices)}")
        from .training import optimizer_schedule

        optimizer_schedule(self.optimizer, self.epochs, self.lbfgs_iters)
        if self.input_smoothing < 0:
            raise GGConvError(f"--input-smoothing must be >= 0, got {self.input_smoothing}")
        if self.width_factor < 1:
            raise GGConvError(f"--width-factor must be >= 1, got {self.width_factor}")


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


#: Named settings (``--preset``). ``paper``: the paper's method as printed — the raw output, Adam
#: with its default rate, one S-GGC iteration, and γ1 = γ2 = 1 (Section 7 gives no values: "tuned
#: by a rough grid search"). ``adam-raw``: the raw output with ggconv's earlier searched Adam
#: setting (lr 0.03, γ2 = 100), kept as a comparison row.
PRESETS: dict[str, dict[str, Any]] = {
    "paper": {
        "output": "raw",
        "post_step": "none",
        "optimizer": "adam",
        "lr": 1e-3,
        "K": 1,
        "gamma1": 1.0,
        "gamma2": 1.0,
        "dtype": "float32",
        "mass": False,
        "input": "xyz",
        "input_smoothing": 0,
        "width_factor": 1,
        "loss_scale": "none",
        "epochs": 3000,
    },
    "adam-raw": {
        "output": "raw",
        "post_step": "none",
        "optimizer": "adam",
        "lr": 3e-2,
        "K": 1,
        "gamma1": 1.0,
        "gamma2": 100.0,
        "dtype": "float32",
        "mass": False,
        "input": "xyz",
        "input_smoothing": 0,
        "width_factor": 1,
        "loss_scale": "none",
        "epochs": 3000,
    },
}


def with_preset(config: SpectralConfig, preset: str | None) -> SpectralConfig:
    """``config`` with the settings of a named preset (``--preset``) put over it.

    Args:
        config: the options to start from.
        preset: a key of :data:`PRESETS` (``"paper"``, ``"adam-raw"``), or None: ``config`` as it is.

    Returns:
        A new config with the preset's values, or ``config`` itself for None.

    Raises:
        GGConvError: ``preset`` is not a known preset.
    """
    if preset is None:
        return config
    if preset not in PRESETS:
        raise GGConvError(f"unknown --preset {preset!r}; choose one of {', '.join(PRESETS)}")
    return replace(config, **PRESETS[preset])


@dataclass
class Eigenproblem:
    """The matrix whose eigenpairs are learned: ``L φ = λ φ`` or ``(D - W) φ = λ B φ``.

    Attributes:
        matrix: the normalized Laplacian L (15), or the stiffness D - W with ``mass``.
        mass: the lumped mass B (21) of the generalized problem (docs/paper.md#mass), or None.
        description: the problem in words, for metrics.json.
    """

    matrix: sp.csr_matrix
    mass: np.ndarray | None
    description: str


def eigenproblem(mesh_ops: Operators, mass: bool = False) -> Eigenproblem:
    """The eigenproblem of a run: L's (15), or with ``mass`` the generalized one (21).

    Args:
        mesh_ops: the mesh's operators.
        mass: the Laplace–Beltrami problem ``(D - W) φ = λ B φ`` with the lumped mass
            (docs/paper.md#mass) instead of ``L φ = λ φ`` (default False).

    Returns:
        The :class:`Eigenproblem`.
    """
    if mass:
        return Eigenproblem(
            mesh_ops.stiffness, mesh_ops.mass, "(D - W) phi = lambda B phi, B the lumped mass (21)"
        )
    return Eigenproblem(mesh_ops.laplacian, None, "L phi = lambda phi, L the normalized Laplacian (15)")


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
    result: TrainResult
    model: GGNN  # float64, the post-step folded into DEC
    network_input: np.ndarray  # x^0 (n_v x d)
    loss_weights: dict  # γ1, γ2 as (59) used them (see loss_weights)
    dtype: str  # the precision training started in
    #: the epoch from which a float32 run went on in float64 (its L-BFGS had stalled), or None
    float64_from: int | None


def loss_weights(vertices: np.ndarray, mesh_ops: Operators, config: SpectralConfig) -> tuple[float, float]:
    """γ1 and γ2 of (59) as the loss uses them.

    With ``loss_scale="mesh"`` or ``"residual"`` the configured values are relative: L1 is
    measured against ``Ne r_ref`` and L2 against ``Ne``, both against L3's ``||V||²``, so that
    ``γ1 L1 + γ2 L2 + L3 ∝ γ1 L1/(Ne r_ref) + γ2 L2/Ne + L3/||V||²`` — the same (59) with
    ``γ1 ||V||²/(Ne r_ref)`` and ``γ2 ||V||²/Ne``. ``r_ref`` is what a unit column of the
    coordinate functions V gives: ``"mesh"``, the square of their mean Rayleigh quotient (20),
    ``λ_ref²``; ``"residual"``, their mean eigen residual, the terms of ER (57). Eigenvalues shrink
    as a mesh is refined while L3 grows like n_v, so fixed γ's in (59) would mean different
    trade-offs on every mesh; on a rough (scanned) mesh the coordinates' residual also grows
    against ``λ_ref²`` with refinement, which only ``"residual"`` follows (docs/paper.md#loss-scale).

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
    """The factor ``s`` of the raw output ``s F(x^0)`` while training: ``1/sqrt(n_v)`` when the
    loss is scaled with the mesh (``loss_scale`` other than ``"none"``), else 1.

    ``F(x^0)``'s entries start O(1) whatever the mesh, so its columns' norms grow like
    ``sqrt(n_v)`` where (59) wants unit columns: without ``s`` the weights must end
    ``sqrt(n_v)`` times smaller on a larger mesh, while Adam's steps stay ``lr`` in size. ``s``
    folds into DEC after training (:meth:`~ggconv.nn.GGNN.fold_output`), so the saved network is
    the G-GNN (28); the orthonormal output is scale-free and the no-DEC variant has nothing to
    fold into, so both keep 1 (docs/paper.md#loss-scale).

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
    docs/paper.md#degree-factor), then ``input_smoothing`` steps of the non-parametric S-GGC
    iteration (32) with λ = 0 and α = 1/(2||L||) (``||L||`` its bound, ``mesh_ops.norm_bound``).

    Args:
        vertices: (n_v, 3) the normalized coordinates.
        mesh_ops: the mesh's operators (its degrees and L).
        config: the run's options (``input``, ``input_smoothing``).

    Returns:
        The (n_v, 3) float64 input.
    """
    import torch

    from .nn import functional as F
    from .torch_operators import GraphOperator

    x = np.asarray(vertices, dtype=np.float64)
    if config.input == "degree":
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
    """Train ``GGNN(d, Ne, Ne, [layer])`` on one mesh with (59): ``γ1 L1 + γ2 L2 + L3``.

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
        layer_factory: builds the GGC layer (width ``config.hidden``) from ``config``, e.g.
            :func:`~ggconv.tasks.eigen.sggc_layer`.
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
    import torch

    from . import losses
    from ._memory import require, training_estimate
    from .nn import GGNN, polar
    from .operators import locality_order
    from .torch_operators import GraphOperator, SymmetricOperator
    from .training import resolve_device, resume_config, train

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
    dev = resolve_device(device)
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
    model = GGNN(x0.shape[1], config.hidden, config.ne, [layer_factory(config)], decoder=decoder).to(
        dev, dtype
    )
    orthonormal = config.output == "orthonormal"
    gamma1, gamma2 = loss_weights(vertices, mesh_ops, config)
    if orthonormal:
        gamma2 = 0.0

    scale = output_scale(mesh_ops.n_vertices, config, decoder)

    def output():
        x = model(x0, graph_op)
        if orthonormal:
            return polar(x, mass)
        return x if scale == 1.0 else x * scale

    def loss_fn():
        return losses.ggnn_loss(output(), target_op, v, gamma1, gamma2, mass=mass)

    def monitor():
        # ER and EOR while training, from the loss's twins in the training dtype (basis_metrics
        # reports the float64 ones)
        x = output()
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
    run_config = resume_config({**asdict(config), **variant, **(extra_config or {})}, vertices, mesh_ops)
    result = train(
        model,
        loss_fn,
        epochs=config.epochs,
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
    folded, basis = finish(model, x0_np, mesh_ops, config)
    return SpectralRun(
        basis, result, folded, x0_np, {"gamma1": gamma1, "gamma2": gamma2}, dtype_name, float64_from
    )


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
    import torch

    from .linalg import orthonormalizing_map, rayleigh_ritz
    from .torch_operators import GraphOperator

    folded = copy.deepcopy(model).double().cpu()
    graph_op = GraphOperator.from_operators(mesh_ops, dtype=torch.float64)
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

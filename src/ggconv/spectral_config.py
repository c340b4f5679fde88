"""What a spectral G-GNN run is asked to do, without torch: its options (:class:`SpectralConfig`,
the choices of its flags, the named :data:`PRESETS`) and the eigenproblem it learns
(:func:`eigenproblem`).

The command line builds its help from these and ADMM's compressed modes need only the eigenproblem,
so neither waits for torch; the training is :mod:`ggconv.spectral`, which re-exports all of them.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

from .errors import GGConvError
from .training import optimizer_schedule

if TYPE_CHECKING:
    import numpy as np
    import scipy.sparse as sp

    from .operators import Operators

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
LOSSES = ("trace", "paper")
#: the epochs of a run whose ``epochs`` is None (``ggconv eigen``'s layers have their own,
#: :data:`EIGEN_EPOCHS`)
DEFAULT_EPOCHS = 400
#: ``ggconv eigen``'s epochs and M (the number of GGC layers) per layer where the config leaves them
#: None: 400 epochs and one layer for the stepped S-GGC layers, as in the paper; for the solved
#: layer the choice of benchmarks/search/search_solved.py (benchmarks/results/eigen-solved-search.md)
EIGEN_EPOCHS = {"sggc-solve": 3, "sggc-param": DEFAULT_EPOCHS, "sggc": DEFAULT_EPOCHS}
EIGEN_LAYERS = {"sggc-solve": 8, "sggc-param": 1, "sggc": 1}
#: ``ggconv eigen``'s loss per layer where the config leaves it None (and the output is
#: orthonormal): the trace for the solved layer, built to reach the lowest eigenspace
#: (docs/paper.md#trace-loss); (59) for the stepped layers, as in the paper
EIGEN_LOSS = {"sggc-solve": "trace", "sggc-param": "paper", "sggc": "paper"}


@dataclass
class SpectralConfig:
    """Options of a spectral G-GNN run (the eigen/reconstruct/cmodes flags).

    The defaults come from benchmarks/search/search_spectral.py on its tuning set
    (docs/paper.md#defaults); :data:`PRESETS` holds the paper's literal setting.

    Attributes:
        ne: Ne, the number of functions learned (the output width).
        epochs: Adam epochs or L-BFGS iterations; None (the default): :data:`DEFAULT_EPOCHS` (400),
            or the command's own (:data:`EIGEN_EPOCHS`).
        K: iterations of the GGC layer; None (the default): the layer's own default
            (``eigen.DEFAULT_K``).
        layers: M, the number of GGC layers; None (the default): the layer's own default
            (:data:`EIGEN_LAYERS`).
        loss: ``"trace"``: tr(xᵀLx) of the orthonormal output (docs/paper.md#trace-loss);
            ``"paper"``: (59); None (the default): the command's own (``eigen``: trace;
            reconstruct, cmodes and the field embedding: paper).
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
            the mesh's size, :func:`~ggconv.spectral.training_dtype`; docs/paper.md#precision).
        mass: learn the B-orthonormal basis of the Laplace–Beltrami problem (D - W) φ = λ B φ
            instead of L's (docs/paper.md#mass; default False).
        input: ENC's input: ``"xyz"``, the coordinates, or ``"degree"`` (the default), the
            coordinates weighted by sqrt(degree / mean degree) (docs/paper.md#degree-factor) for L's
            problem; with ``mass`` the coordinates as they are.
        input_smoothing: non-parametric S-GGC steps (32) (λ = 0, α = 1/(2||L||)) applied to the
            input once (default 0).
        width_factor: n_f = width_factor x Ne, the width of ENC and the GGC layer (default 2; 1:
            the paper's n_f = Ne).
        loss_scale: ``"mesh"`` (the default) or ``"residual"``: γ1, γ2 are relative to the mesh's
            scales (:func:`~ggconv.spectral.loss_weights`, docs/paper.md#loss-scale); ``"none"``: as
            in (59).
        checkpoint_every: epochs between checkpoints in the output folder (default 500; 0: only at
            the end or on Ctrl-C).
    """

    ne: int
    # Defaults from benchmarks/search/search_spectral.py on its tuning set
    # (benchmarks/results/spectral-search.md): the lowest ER among the settings that reconstruct
    # the shape better than the first Ne eigenvectors on every tuning mesh and fit Task A's
    # 3 minutes on a 41k-vertex mesh.
    #: Adam epochs or L-BFGS iterations; None: DEFAULT_EPOCHS or the command's own
    epochs: int | None = None
    #: iterations of the GGC layer; None: the layer's own default (``eigen.DEFAULT_K``)
    K: int | None = None
    #: M, the number of GGC layers; None: the layer's own default (:data:`EIGEN_LAYERS`)
    layers: int | None = None
    #: "trace" (tr(xᵀLx) of the orthonormal output) or "paper" ((59)); None: the command's own
    loss: str | None = None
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
    #: training precision: "float32", "float64", or "auto" (by the mesh's size:
    #: :func:`~ggconv.spectral.training_dtype`)
    dtype: str = "auto"
    #: B-orthonormal basis of the Laplace–Beltrami problem (D - W) φ = λ B φ instead of L's
    mass: bool = False
    #: ENC input: the coordinates, or the coordinates weighted by sqrt(degree / mean degree)
    input: str = "degree"
    #: non-parametric S-GGC steps (32) (λ = 0, α = 1/(2||L||)) applied to the input once
    input_smoothing: int = 0
    #: n_f = width_factor x Ne, the width of ENC and the GGC layer (1: the paper's n_f = Ne)
    width_factor: int = 2
    #: "mesh" / "residual": γ1, γ2 are relative to the mesh's scales
    #: (:func:`~ggconv.spectral.loss_weights`);
    #: "none": as in (59)
    loss_scale: str = "mesh"
    #: epochs between checkpoints in the output folder (0: only at the end or on Ctrl-C)
    checkpoint_every: int = 500

    @property
    def epoch_budget(self) -> int:
        """``epochs``, or :data:`DEFAULT_EPOCHS` where it is None."""
        return DEFAULT_EPOCHS if self.epochs is None else self.epochs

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
                loss scale, loss, optimizer) is unknown, ``lbfgs_iters`` is negative, ``layers`` is
                below 1, or the trace loss is asked of the raw output.
        """
        if self.ne < 1:
            raise GGConvError(f"--ne must be at least 1, got {self.ne}")
        if n_vertices is not None and self.ne > n_vertices:
            raise GGConvError(f"--ne {self.ne} exceeds the {n_vertices} vertices of the mesh")
        if n_vertices is not None and self.loss == "trace" and self.hidden > n_vertices:
            raise GGConvError(
                f"--loss trace orthonormalizes the n_f = {self.hidden} features, more than the "
                f"{n_vertices} vertices: lower --width-factor or use --loss paper"
            )
        if self.epochs is not None and self.epochs < 0:
            raise GGConvError(f"--epochs must be >= 0, got {self.epochs}")
        if self.K is not None and self.K < 1:
            raise GGConvError(f"--iters must be >= 1, got {self.K}")
        if self.layers is not None and self.layers < 1:
            raise GGConvError(f"--layers must be >= 1, got {self.layers}")
        if self.loss == "trace" and self.output != "orthonormal":
            raise GGConvError("--loss trace needs --output orthonormal (a raw output's trace falls to 0)")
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
        if self.loss is not None and self.loss not in LOSSES:
            raise GGConvError(f"unknown --loss {self.loss!r}; choose one of {', '.join(LOSSES)}")
        optimizer_schedule(self.optimizer, self.epoch_budget, self.lbfgs_iters)
        if self.input_smoothing < 0:
            raise GGConvError(f"--input-smoothing must be >= 0, got {self.input_smoothing}")
        if self.width_factor < 1:
            raise GGConvError(f"--width-factor must be >= 1, got {self.width_factor}")


#: Named settings (``--preset``). ``paper``: the paper's method as printed — the raw output, Adam
#: with its default rate, one S-GGC iteration, and γ1 = γ2 = 1 (Section 7 gives no values: "tuned
#: by a rough grid search"). ``adam-raw``: the raw output with ggconv's earlier searched Adam
#: setting (lr 0.03, γ2 = 100), kept as a comparison row: the paper's otherwise.
_PAPER: dict[str, Any] = {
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
    "loss": "paper",
    "layers": 1,
}
PRESETS: dict[str, dict[str, Any]] = {
    "paper": _PAPER,
    "adam-raw": {**_PAPER, "lr": 3e-2, "gamma2": 100.0},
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
class PretrainedConfig:
    """Options of ``ggconv eigen-train`` and of the network a model file rebuilds (:mod:`ggconv.eigen_model`).

    Attributes:
        ne: Ne, the eigenpairs the model gives (default 15).
        width_factor: n_f = width_factor x Ne, the features the solved layers carry (default 2).
        layers: M, the solved S-GGC layers (default: ``EIGEN_LAYERS["sggc-solve"]``, as ``eigen``).
        lam: λ·n_v of the solved layers (default 1).
        epochs: L-BFGS iterations over all the training meshes at once (default 20).
        seed: torch's seed before the network is built (default 0).
        checkpoint_every: iterations between checkpoints (default 10; 0: only at the end or on
            Ctrl-C).
    """

    ne: int = 15
    width_factor: int = 2
    layers: int = EIGEN_LAYERS["sggc-solve"]
    lam: float = 1.0
    epochs: int = 20
    seed: int = 0
    checkpoint_every: int = 10

    def validate(self) -> None:
        """Check the options.

        Raises:
            GGConvError: ``ne``, ``width_factor`` or ``layers`` is below 1, ``epochs`` or
                ``checkpoint_every`` is negative, or ``lam`` is not positive.
        """
        for flag, value in (
            ("--ne", self.ne),
            ("--width-factor", self.width_factor),
            ("--layers", self.layers),
        ):
            if value < 1:
                raise GGConvError(f"{flag} must be at least 1, got {value}")
        for flag, value in (("--epochs", self.epochs), ("--checkpoint-every", self.checkpoint_every)):
            if value < 0:
                raise GGConvError(f"{flag} must be >= 0, got {value}")
        if not self.lam > 0:
            raise GGConvError(f"--lam must be positive, got {self.lam}")

    @property
    def hidden(self) -> int:
        """n_f, the features the solved layers carry: ``width_factor * ne``."""
        return self.width_factor * self.ne

    def check_fits(self, n_vertices: int, mesh: str = "the mesh") -> None:
        """Refuse a mesh with fewer vertices than the n_f features (they could not be orthonormal).

        Args:
            n_vertices: the mesh's vertex count.
            mesh: its name, for the message.

        Raises:
            GGConvError: ``n_vertices`` is below n_f.
        """
        if n_vertices < self.hidden:
            raise GGConvError(
                f"{mesh}: {n_vertices} vertices, fewer than the model's n_f = {self.hidden} features"
            )

    def spectral(self) -> SpectralConfig:
        """The per-mesh options of the same network (``ggconv eigen``'s trace loss, degree input).

        Returns:
            The :class:`~ggconv.spectral_config.SpectralConfig`.
        """
        return SpectralConfig(
            ne=self.ne,
            width_factor=self.width_factor,
            layers=self.layers,
            lam=self.lam,
            loss="trace",
            epochs=self.epochs,
            seed=self.seed,
        )

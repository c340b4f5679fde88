"""Task E's G-GNN denoiser (Section 8.5): a G-GNN of non-parametric E-GGC layers.

* :func:`denoise_ggnn` — **single instance**: ``GGNN(3, F, 3, [EGGC(F, p, K, λ)] × M)`` with
  ``x^0 = Ṽ`` (the noisy coordinates, normalized frame), trained for E epochs on
  ``L3 = ||x̂ - Ṽ||²`` only (γ1 = γ2 = 0); the output ``x̂`` is the denoised mesh. The network
  cannot reproduce Ṽ exactly through the E-GGC layers (each is a p-Laplacian flow whose
  smoothing is set by λ and p, with ``y`` = the layer input, docs/paper.md#layers): what it returns
  is the noisy shape as seen through that smoothing. Nothing looks at a clean mesh while it runs.
* :func:`train_multiple` — **multiple instance**: the same network trained on noisy copies of
  one mesh (58), levels uniform in [LO, HI], each copy its own input and target of L3 (the
  paper: "trained on noisy data, without explicit correspondence"); the clean mesh only makes
  the copies; every copy has its own frame and operators, as a noisy file would.
* :func:`apply_model` — inference on a new noisy mesh with the same connectivity: one forward
  pass with the noisy mesh's own operators (what ``ggconv denoise NOISY --model M`` runs).
* :func:`save_model` / :func:`load_model` — model files of data only (:mod:`ggconv.serialization`).

The defaults of λ, p, K and F come from ``benchmarks/search/search_denoise.py`` (benchmarks/results/
denoise-search.md; docs/paper.md#defaults); ``preset="paper"`` is the literal λ = 100, p = 1.8.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from .. import metrics, training
from ..baselines.denoise import taubin
from ..errors import GGConvError
from ..operators import build_operators, edge_adjacent_faces
from .noise import estimate_noise_level, noisy_copy

# torch, and the modules that import it (nn, torch_operators, losses, serialization), are imported
# in the functions that use them: the command line's parser reads this package (DenoiseConfig's
# defaults), and `ggconv --help` must not load torch.

#: the defaults chosen by benchmarks/search/search_denoise.py (benchmarks/results/denoise-search.md)
DEFAULTS: dict[str, Any] = {"lam": 100.0, "p": 1.1, "K": 3, "width": 8, "lr": 1e-2}
#: Section 8.5 as printed: λ = 100, p = 1.8 (p = 1.1 is reported too), Adam with its default lr
PAPER = {"lam": 100.0, "p": 1.8, "lr": 1e-3, "stop": "epochs"}
STOP_RULES = ("epochs", "discrepancy")


@dataclass
class DenoiseConfig:
    """Options of the G-GNN denoiser (the ``ggconv denoise --method ggnn`` flags).

    The defaults of λ, p, K, F and the learning rate are :data:`DEFAULTS`, chosen on the tuning set
    (docs/paper.md#defaults); :meth:`paper` gives Section 8.5's literal setting. :meth:`validate`
    checks the values.

    Args:
        lam: the fidelity λ > 0 of the E-GGC layers (``--lam``).
        p: the E-GGC exponent, 1 < p <= 2 (``--p``).
        layers: the number M of E-GGC layers, >= 1 (``--layers``).
        K: the E-GGC iterations per layer, >= 1 (``--iters``).
        width: the feature width F (n_f) of the G-GNN, >= 1 (``--width``).
        epochs: the Adam epochs, >= 0 (``--epochs``); a cap under the discrepancy rule.
        lr: Adam's learning rate, > 0 (``--lr``).
        eps: the E-GGC guard ε as a fraction of the features' mean edge length
            (docs/paper.md#layers).
        seed: the seed of the network's initialization (:func:`build_model`).
        stop: when to stop: ``epochs`` (all of them) or ``discrepancy`` — Morozov's discrepancy
            principle, the first epoch whose residual ``||x̂ - Ṽ||²`` is at most
            ``stop_factor · n_v σ̂²``, σ̂ the noise estimated from the noisy mesh itself
            (:func:`estimate_noise_level`); ``epochs`` is then a cap. The default, discrepancy at 1.2,
            from benchmarks/search/search_stop.py on the tuning set (benchmarks/results/stop-search.md;
            docs/paper.md#stopping).
        stop_factor: the factor c > 0 of the discrepancy rule (``--stop-factor``).
        checkpoint_every: epochs between checkpoints in the output folder (0: only at the end or on
            Ctrl-C), >= 0 (``--checkpoint-every``).
        input_taubin: single instance: the network's input x^0 is this many Taubin iterations of the
            noisy mesh (Deep Mesh Prior's smoothed input; the target of L3 stays Ṽ); 0: x^0 = Ṽ, the
            paper's. benchmarks/studies/search_ggnn_ideas.py (benchmarks/results/ggnn-ideas.md) measures
            other counts (``--input-taubin``, >= 0).
        normal_weight: single instance: weight c of Deep Mesh Prior's bilateral-normal consistency
            term in the loss, ``L3 + β BNC(x̂)`` with ``β = c n_v σ̂² / BNC(Ṽ)`` (the term starts at c
            times the residual the stop rule aims at); 0: L3 alone, the paper's
            (benchmarks/results/ggnn-ideas.md measures others; ``--normal-weight``, >= 0;
            docs/paper.md#normal-filtering).
    """

    lam: float = DEFAULTS["lam"]
    p: float = DEFAULTS["p"]
    layers: int = 6
    K: int = DEFAULTS["K"]
    width: int = DEFAULTS["width"]
    epochs: int = 2000
    lr: float = DEFAULTS["lr"]
    eps: float = 1e-3
    seed: int = 0
    #: when to stop: ``epochs`` (all of them) or ``discrepancy`` — Morozov's discrepancy principle,
    #: the first epoch whose residual ``||x̂ - Ṽ||²`` is at most ``stop_factor · n_v σ̂²``, σ̂ the
    #: noise estimated from the noisy mesh itself (:func:`estimate_noise_level`); ``epochs`` is then
    #: a cap. The default, discrepancy at 1.2, from benchmarks/search/search_stop.py on the tuning set
    #: (benchmarks/results/stop-search.md)
    stop: str = "discrepancy"
    stop_factor: float = 1.2
    #: epochs between checkpoints in the output folder (0: only at the end or on Ctrl-C)
    checkpoint_every: int = 500
    #: single instance: the network's input x^0 is this many Taubin iterations of the noisy mesh
    #: (Deep Mesh Prior's smoothed input; the target of L3 stays Ṽ); 0: x^0 = Ṽ, the paper's.
    #: benchmarks/studies/search_ggnn_ideas.py (benchmarks/results/ggnn-ideas.md) measures other counts
    input_taubin: int = 0
    #: single instance: weight c of Deep Mesh Prior's bilateral-normal consistency term in the loss,
    #: ``L3 + β BNC(x̂)`` with ``β = c n_v σ̂² / BNC(Ṽ)`` (the term starts at c times the residual the
    #: stop rule aims at); 0: L3 alone, the paper's (benchmarks/results/ggnn-ideas.md measures others)
    normal_weight: float = 0.0

    def validate(self) -> None:
        """Check every option against its range.

        Raises:
            GGConvError: naming the flag of the first option out of range (``p`` must satisfy
                1 < p <= 2 for E-GGC, Prop. 5.5).
        """
        if not 1 < self.p <= 2:
            raise GGConvError(f"--p must satisfy 1 < p <= 2 (E-GGC, Prop. 5.5), got {self.p}")
        if not self.lam > 0:
            raise GGConvError(f"--lam must be positive, got {self.lam}")
        if self.layers < 1:
            raise GGConvError(f"--layers must be >= 1, got {self.layers}")
        if self.K < 1:
            raise GGConvError(f"--iters must be >= 1, got {self.K}")
        if self.width < 1:
            raise GGConvError(f"--width must be >= 1, got {self.width}")
        if self.epochs < 0:
            raise GGConvError(f"--epochs must be >= 0, got {self.epochs}")
        if not self.lr > 0:
            raise GGConvError(f"--lr must be positive, got {self.lr}")
        if self.stop not in STOP_RULES:
            raise GGConvError(f"unknown --stop {self.stop!r}; choose {' or '.join(STOP_RULES)}")
        if not self.stop_factor > 0:
            raise GGConvError(f"--stop-factor must be positive, got {self.stop_factor}")
        if self.checkpoint_every < 0:
            raise GGConvError(f"--checkpoint-every must be >= 0, got {self.checkpoint_every}")
        if self.input_taubin < 0:
            raise GGConvError(f"--input-taubin must be >= 0, got {self.input_taubin}")
        if not self.normal_weight >= 0:
            raise GGConvError(f"--normal-weight must be >= 0, got {self.normal_weight}")

    @classmethod
    def paper(cls, **overrides) -> DenoiseConfig:
        """Section 8.5's setting as printed (:data:`PAPER`: λ = 100, p = 1.8, lr 1e-3, all epochs).

        Args:
            **overrides (Any): field values that replace the defaults and the paper's.

        Returns:
            The configuration.

        Raises:
            TypeError: an override names no field.
        """
        return replace(cls(), **{**PAPER, **overrides})


def build_model(config: DenoiseConfig):
    """``GGNN(3, F, 3, [EGGC(F, p, K, λ)] × M)``: ENC 3 -> F, M non-parametric E-GGC layers, DEC F -> 3.

    The G-GNN (28) of docs/paper.md#ggnn; torch's global generator is seeded with ``config.seed``
    first, so the initialization is reproducible.

    Args:
        config: λ, p, K, ε, F (``width``), M (``layers``) and the seed.

    Returns:
        (ggconv.nn.GGNN): The untrained network.
    """
    import torch  # lazy: torch (see the imports above)

    from ..nn import EGGC, GGNN  # lazy: torch (see the imports above)

    torch.manual_seed(config.seed)
    layers = [
        EGGC(config.width, p=config.p, K=config.K, fidelity=config.lam, eps=config.eps)
        for _ in range(config.layers)
    ]
    return GGNN(3, config.width, 3, layers)


@dataclass
class GGNNResult:
    """What :func:`denoise_ggnn` returns.

    Attributes:
        vertices: the (n_v, 3) float64 denoised vertices, in the normalized frame.
        seconds: wall time of the training.
        epochs: epochs done in total (including resumed ones).
        interrupted: Ctrl-C stopped the training.
        final_loss: the loss of the last history record (None without one).
        model: the trained network.
        stopped_early: the stop rule ended the run before ``config.epochs``.
        noise: :func:`estimate_noise_level`'s output, where the stop rule or BNC used it (else None).
    """

    vertices: np.ndarray  # float64, normalized frame
    seconds: float
    epochs: int
    interrupted: bool
    final_loss: float | None
    model: object
    stopped_early: bool = False  # the stop rule ended the run before config.epochs
    noise: dict | None = None  # estimate_noise_level's output, where the stop rule or BNC used it


def denoise_ggnn(
    mesh,
    mesh_ops,
    config: DenoiseConfig,
    *,
    out_dir: Path | None = None,
    resume: bool = False,
    progress: bool = True,
    model=None,
) -> GGNNResult:
    """Single-instance G-GNN denoising: train on ``L3 = ||x̂ - Ṽ||²``, then return the output ``x̂``.

    Trains for ``config.epochs``, or until the discrepancy principle stops it (``config.stop``,
    docs/paper.md#stopping). The noisy ``mesh``'s vertices (normalized frame) are both ``x^0`` and
    the target (with ``config.input_taubin``, x^0 is their Taubin-smoothed copy); nothing else is
    read. With ``config.normal_weight`` c > 0 the loss adds ``β BNC(x̂)``, ``β = c n_v σ̂² / BNC(Ṽ)``
    (docs/paper.md#normal-filtering). Float32 on the CPU.

    Args:
        mesh (ggconv.mesh.Mesh): the noisy mesh.
        mesh_ops (ggconv.operators.Operators): its operators (:func:`~ggconv.operators.build_operators`).
        config: the options (validated first).
        out_dir: the run folder for checkpoints (default None: no checkpoints).
        resume: continue from the checkpoint in ``out_dir`` (default False; :func:`ggconv.training.train`).
        progress: show the progress bar (default True).
        model (torch.nn.Module | None): the network to train instead of :func:`build_model`'s (other
            layers, 3 channels in and out; default None).

    Returns:
        The :class:`GGNNResult`.

    Raises:
        GGConvError: an option is out of range, the run cannot be resumed, or the loss or the
            parameters became non-finite.
    """
    import torch  # lazy: torch (see the imports above)

    from .. import losses  # lazy: torch (see the imports above)
    from ..torch_operators import GraphOperator  # lazy: torch (see the imports above)

    config.validate()
    graph_op = GraphOperator.from_operators(mesh_ops)
    v = torch.as_tensor(mesh.vertices, dtype=torch.float32)
    x0 = v
    if config.input_taubin:
        x0 = torch.as_tensor(
            taubin(mesh.vertices, mesh.triangles, iterations=config.input_taubin), dtype=torch.float32
        )
    model = build_model(config) if model is None else model
    stop, noise, beta = None, None, 0.0
    if config.stop == "discrepancy" or config.normal_weight:
        noise = estimate_noise_level(mesh.vertices, mesh.triangles, mesh.edges)
        residual = mesh.n_vertices * noise["sigma"] ** 2
    if config.stop == "discrepancy":
        stop = lambda loss, terms: terms["L3"] <= config.stop_factor * residual  # noqa: E731
    if config.normal_weight:
        tri = torch.as_tensor(mesh.triangles, dtype=torch.long)
        pairs = torch.as_tensor(edge_adjacent_faces(mesh.triangles), dtype=torch.long)
        beta = (
            config.normal_weight
            * residual
            / max(float(losses.bilateral_normal_consistency(v, tri, pairs)), torch.finfo(torch.float32).tiny)
        )

    def loss_fn():
        x = model(x0, graph_op)
        total, terms = losses.ggnn_loss(x, graph_op, v, 0.0, 0.0, projection=False)
        if beta:
            term = losses.bilateral_normal_consistency(x, tri, pairs)
            terms["BNC"] = float(term.detach())
            total = total + beta * term
        return total, terms

    result = training.train(
        model,
        loss_fn,
        epochs=config.epochs,
        lr=config.lr,
        out_dir=out_dir,
        resume=resume,
        description="denoise",
        progress=progress,
        config=training.resume_config(asdict(config), mesh.vertices, mesh_ops),
        checkpoint_every=config.checkpoint_every if out_dir is not None else 0,
        stop=stop,
    )
    with torch.no_grad():
        x = model(x0, graph_op).double().numpy()
    final = result.history[-1]["loss"] if result.history else None
    return GGNNResult(
        x, result.seconds, result.epochs, result.interrupted, final, model, result.converged, noise
    )


def infer(model, vertices: np.ndarray, mesh_ops) -> np.ndarray:
    """One forward pass of a trained model on new noisy vertices (normalized frame).

    In float32 on the CPU, without gradients; the model is put in eval mode.

    Args:
        model (torch.nn.Module): the trained network.
        vertices: the (n_v, 3) noisy vertices, in their normalized frame.
        mesh_ops (ggconv.operators.Operators): the operators of the mesh of ``vertices``.

    Returns:
        The network's output as a float64 array: (n_v, 3), the denoised vertices, for a denoiser.
    """
    import torch  # lazy: torch (see the imports above)

    from ..torch_operators import GraphOperator  # lazy: torch (see the imports above)

    model.eval()
    with torch.no_grad():
        return (
            model(torch.as_tensor(vertices, dtype=torch.float32), GraphOperator.from_operators(mesh_ops))
            .double()
            .numpy()
        )


def apply_model(model, noisy, *, cache: bool = True) -> np.ndarray:
    """Multiple-instance inference as a user gets it: the operators and the frame are the noisy mesh's own.

    Nothing comes from a clean mesh. ``ggconv denoise NOISY --model M``, the test copies of
    :func:`train_multiple` and the benchmark all go through here.

    Args:
        model (torch.nn.Module): the trained network (:func:`load_model`).
        noisy (ggconv.mesh.Mesh): the noisy mesh, as loaded from its file.
        cache: use the operators' disk cache (default True; :func:`~ggconv.operators.build_operators`).

    Returns:
        The (n_v, 3) float64 denoised vertices, in ``noisy``'s normalized frame.

    Raises:
        GGConvError: the noisy mesh's operators cannot be built (:func:`~ggconv.operators.build_operators`).
    """
    return infer(model, noisy.vertices, build_operators(noisy, cache=cache))


def check_multiple_options(config: DenoiseConfig, copies: int, levels, test_copies: int) -> None:
    """Check the options of multiple-instance training (``ggconv denoise-train``) before any work.

    Args:
        config: the network's and the training's options.
        copies: the number of noisy training copies.
        levels (tuple[float, float]): ``(LO, HI)``, the range of the noise levels.
        test_copies: the number of test copies.

    Raises:
        GGConvError: an option of ``config`` is out of range, ``input_taubin`` or ``normal_weight``
            is set (they apply to the single-instance G-GNN only), ``levels`` is not
            ``0 <= LO <= HI``, ``copies < 1`` or ``test_copies < 0``.
    """
    config.validate()
    if config.input_taubin:
        raise GGConvError(
            "--input-taubin applies to the single-instance G-GNN ('ggconv denoise'), not to denoise-train"
        )
    if config.normal_weight:
        raise GGConvError(
            "--normal-weight applies to the single-instance G-GNN ('ggconv denoise'), not to denoise-train"
        )
    lo, hi = levels
    if not 0 <= lo <= hi:
        raise GGConvError(f"--levels must be LO:HI with 0 <= LO <= HI, got {lo}:{hi}")
    if copies < 1 or test_copies < 0:
        raise GGConvError(f"--copies must be >= 1 (and --test-copies >= 0), got {copies} ({test_copies})")


def train_multiple(
    meshes,
    config: DenoiseConfig,
    *,
    copies: int = 100,
    levels=(0.1, 0.5),
    test_copies: int = 20,
    seed: int = 0,
    progress: bool = True,
) -> dict:
    """Multiple-instance training (Section 8.5) on noisy copies (58) of ``meshes`` (one mesh or a list).

    ``copies`` noisy copies with levels uniform in ``levels``, the meshes taken in turn; one
    epoch is one Adam step per copy (in a shuffled order), each on ``L3 = ||x̂(Ṽ_c) - Ṽ_c||²`` —
    only the noisy copies enter the loss. Each copy is what a user would load
    (:func:`noisy_copy`): its own frame and its own operators, as at inference. The GGC layers
    take the operator as an argument, so one network serves every mesh. Then MAD on
    ``test_copies`` further draws (another random stream, the meshes in turn), denoised by
    :func:`apply_model`. Ctrl-C ends the training early; the test copies are still scored. The
    steps run in :func:`ggconv.training.train`, the loop of every command (``epochs × copies``
    steps; ``epochs`` in the result counts the complete passes).

    Args:
        meshes (ggconv.mesh.Mesh | list[ggconv.mesh.Mesh]): the clean mesh or meshes (a list or a
            tuple); they only make the copies and score the test copies.
        config: the network's options, ``config.epochs`` and ``config.lr`` (the stop rule and the
            checkpoints are not used here).
        copies: the number of noisy training copies (default 100).
        levels (tuple[float, float]): ``(LO, HI)``, the range of the uniform noise levels (default
            ``(0.1, 0.5)``).
        test_copies: the number of test copies (default 20).
        seed: the seed of the training copies (``seed``), of their order in each epoch
            (``seed + 1``) and of the test copies (``seed + 2``) (default 0).
        progress: show the progress bar (default True).

    Returns:
        ``{"model", "train_seconds", "epochs", "interrupted", "final_loss", "train_levels", "test"}``:
            the network, the training's wall time, the epochs done, whether Ctrl-C stopped it, the
            last step's L3 (None without one), the copies' levels, and per test copy a dict of its
            ``mesh`` name, ``level``, ``MAD_noisy``, ``MAD`` (against the clean mesh) and ``seconds``.

    Raises:
        GGConvError: an option is out of range (:func:`check_multiple_options`), or the loss became
            non-finite.
    """
    import torch  # lazy: torch (see the imports above)

    from ..torch_operators import GraphOperator  # lazy: torch (see the imports above)

    check_multiple_options(config, copies, levels, test_copies)
    lo, hi = levels
    meshes = list(meshes) if isinstance(meshes, (list, tuple)) else [meshes]
    rng = np.random.default_rng(seed)
    train_levels = rng.uniform(lo, hi, copies)
    train_set = []
    for c, lv in enumerate(train_levels):
        copy = noisy_copy(meshes[c % len(meshes)], lv, rng)
        train_set.append(
            (
                torch.as_tensor(copy.vertices, dtype=torch.float32),
                GraphOperator.from_operators(build_operators(copy, cache=False)),
            )
        )
    model = build_model(config)
    order_rng = np.random.default_rng(seed + 1)
    order: list[int] = []

    def loss_fn():  # one Adam step per copy, each epoch over the copies in a new shuffled order
        if not order:
            order.extend(order_rng.permutation(copies).tolist())
        v, graph_op = train_set[order.pop(0)]
        loss = (model(v, graph_op) - v).pow(2).sum()
        return loss, {"L3": float(loss.detach())}

    result = training.train(
        model,
        loss_fn,
        epochs=config.epochs * copies,
        lr=config.lr,
        description="denoise-train (steps: epochs x copies)",
        progress=progress,
        monitor_every=copies,
    )
    train_seconds, interrupted = result.seconds, result.interrupted
    epochs_done = result.epochs // copies
    last = result.history[-1]["L3"] if result.history else None
    test_rng = np.random.default_rng(seed + 2)
    tests = []
    for c, lv in enumerate(test_rng.uniform(lo, hi, test_copies)):
        mesh = meshes[c % len(meshes)]
        noisy = noisy_copy(mesh, lv, test_rng)
        clean = noisy.to_normalized_frame(mesh.vertices_input_frame())  # for scoring only
        t = time.perf_counter()
        out = apply_model(model, noisy, cache=False)
        seconds = time.perf_counter() - t
        tests.append(
            {
                "mesh": mesh.name,
                "level": float(lv),
                "MAD_noisy": metrics.mad(noisy.vertices, clean, mesh.triangles),
                "MAD": metrics.mad(out, clean, mesh.triangles),
                "seconds": seconds,
            }
        )
    return {
        "model": model,
        "train_seconds": train_seconds,
        "epochs": epochs_done,
        "interrupted": interrupted,
        "final_loss": last,
        "train_levels": train_levels.tolist(),
        "test": tests,
    }


# ----------------------------------------------------------------------------- model files
MODEL_KIND = "denoise-model"
_MODEL_FILE = "a model written by 'ggconv denoise-train'"
_RETRAIN = "train one with 'ggconv denoise-train CLEAN... --model MODEL.safetensors'"


def save_model(path: Path, model, config: DenoiseConfig, meshes, extra: dict) -> Path:
    """Write MODEL, a :mod:`ggconv.serialization` file (data only), of a denoiser trained on ``meshes``.

    ``meshes`` is one mesh or a list. A model of one mesh keeps that mesh's vertex count and
    triangles, which :func:`load_model` checks (the paper's setting); a model of several is meant
    for any mesh.

    Args:
        path: the file to write.
        model (torch.nn.Module): the trained network (its ``state_dict``).
        config: its configuration.
        meshes (ggconv.mesh.Mesh | list[ggconv.mesh.Mesh]): the mesh or meshes it was trained on (a
            list or a tuple); their names are stored.
        extra: more entries of the file's state (values :func:`ggconv.serialization.save_state` can
            store).

    Returns:
        ``path``.

    Raises:
        TypeError: ``extra`` holds a value that a state file cannot store.
    """
    from ..serialization import save_state  # lazy: torch (see the imports above)

    meshes = list(meshes) if isinstance(meshes, (list, tuple)) else [meshes]
    # a model of one mesh keeps that mesh's connectivity (the paper's setting, checked at
    # inference); a model of several is meant for any mesh
    single = meshes[0] if len(meshes) == 1 else None
    state = {
        "state_dict": model.state_dict(),
        "config": asdict(config),
        "n_vertices": single.n_vertices if single else None,
        "triangles": np.asarray(single.triangles) if single else None,
        "meshes": [m.name for m in meshes],
        **extra,
    }
    return save_state(path, state, MODEL_KIND)


def load_model(path, mesh):
    """The denoiser of the model file ``path`` and its configuration, for ``mesh``.

    The file is data only (:func:`ggconv.serialization.load_state`); its configuration is checked
    as the command line's would be, and the network it describes is compared with the weights in
    the file before any of it is allocated (a file cannot make ggconv build a network larger
    than the weights it holds).

    Args:
        path (str | pathlib.Path): the model file (:func:`save_model`).
        mesh (ggconv.mesh.Mesh): the mesh to denoise.

    Returns:
        (tuple): ``(model, config)``: the network with the file's weights and its
            :class:`DenoiseConfig`.

    Raises:
        GGConvError: the file is missing, foreign, damaged or inconsistent, or was trained on a
            mesh with other connectivity than ``mesh``.
    """
    import torch  # lazy: torch (see the imports above)

    from ..serialization import load_state  # lazy: torch (see the imports above)

    path = Path(path)
    if not path.is_file():
        raise GGConvError(f"{path}: no such model file")
    state = load_state(path, MODEL_KIND, what=_MODEL_FILE, remedy=_RETRAIN)
    try:
        config = DenoiseConfig(**state["config"])
        config.validate()
        with torch.device("meta"):  # shapes only, nothing allocated
            expected = {k: tuple(v.shape) for k, v in build_model(config).state_dict().items()}
        weights = state["state_dict"]
        if {k: tuple(v.shape) for k, v in weights.items()} != expected:
            raise ValueError("its weights are not those of the network its configuration describes")
        n_vertices, triangles = state["n_vertices"], state["triangles"]
    except (KeyError, TypeError, ValueError, AttributeError, GGConvError) as exc:
        raise GGConvError(f"{path}: not {_MODEL_FILE} ({exc})") from None
    if n_vertices is not None and (
        n_vertices != mesh.n_vertices or not np.array_equal(triangles, mesh.triangles)
    ):
        raise GGConvError(
            f"{path} was trained on a mesh with other vertices or faces "
            f"({n_vertices} vertices; this one has {mesh.n_vertices}); a model "
            f"trained on several meshes applies to any"
        )
    model = build_model(config)
    model.load_state_dict(weights)
    return model, config

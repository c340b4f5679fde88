"""Task A (Section 8.1): learned Laplacian eigenfunctions ("Shape-DNA") with one S-GGC layer.

``ggconv eigen MESH --ne N``: a G-GNN ENC -> S-GGC -> DEC with n_f = Ne, x^0 = the normalized
vertex coordinates, trained on this one mesh with the loss (59); compared with the first Ne
Lanczos eigenpairs of the same L.
"""

from __future__ import annotations

import resource
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np
import scipy.linalg

from .. import metrics
from ..baselines.lanczos import Eigenpairs, ShiftInvert, lanczos_eigenpairs
from ..eigen_model import (
    PretrainedConfig,
    load_pretrained,
    predict,
    refine,
    save_pretrained,
    span_loss,
    train_pretrained,
    training_mesh,
)
from ..errors import GGConvError
from ..mesh import Mesh, save_vertex_arrays
from ..nn import GGNN, SGGC, SolvedSGGC
from ..operators import Operators
from ..serialization import save_state
from ..spectral import (
    Eigenproblem,
    SpectralConfig,
    SpectralRun,
    basis_metrics,
    eigenproblem,
    network_input,
    train_spectral,
)
from ..spectral_config import EIGEN_EPOCHS, EIGEN_LAYERS, EIGEN_LOSS
from ..training import TrainResult
from ._output import check_model_path, write_json
from .figures import eigenfunction_grid, eigenvalue_plot, loss_plot

LAYERS = ("sggc-solve", "sggc-param", "sggc")
#: the layer of ``ggconv eigen`` when none is given (``--preset`` gives the paper's sggc-param)
DEFAULT_LAYER = "sggc-solve"
#: K of each layer when none is given: 8 for the parametric S-GGC (benchmarks/search/search_spectral.py);
#: the non-parametric one keeps the paper's 1 — it has no weights to undo the low-pass filter of
#: more steps, and near Ne = n_v its output loses rank (bunny152, Ne = 152: rank 141 at K = 8)
#: (the solved layer has no K: one solve)
DEFAULT_K = {"sggc": 1, "sggc-param": 8}
NEAREST_DENSE_LIMIT = 5000
NEAREST_MAX_PAIRS = 500
NEAREST_EIGSH_LIMIT = 200_000
#: eigenvalues within this relative distance count as one (a degenerate cluster) in nearest_eigen
TIE_TOLERANCE = 1e-7


def sggc_layer(layer: str):
    """A layer factory for :func:`train_spectral`: M S-GGC layers of width n_f (``config.hidden``).

    M is ``config.layers`` (where None, ``EIGEN_LAYERS`` of the layer, :mod:`ggconv.spectral_config`).
    The stepped layers have λ = ``config.lam`` as their fidelity and ``config.K`` iterations (where None,
    :data:`DEFAULT_K` of the layer); the solved layer (:class:`~ggconv.nn.SolvedSGGC`) has
    λ = ``config.lam`` / n_v.

    Args:
        layer: ``"sggc-solve"`` (S-GGC solved to convergence), ``"sggc-param"`` (parametric,
            Prop. 5.2) or ``"sggc"`` (non-parametric, Prop. 5.1).

    Returns:
        (Callable[[SpectralConfig], list[torch.nn.Module]]): The factory: a config in, the new
        layers out.

    Raises:
        GGConvError: ``layer`` is not one of :data:`LAYERS`.
    """
    if layer not in LAYERS:
        raise GGConvError(f"unknown layer {layer!r} for this task; choose one of {', '.join(LAYERS)}")

    def build(c: SpectralConfig) -> list:
        count = EIGEN_LAYERS[layer] if c.layers is None else c.layers
        if layer == "sggc-solve":
            return [SolvedSGGC(c.hidden, fidelity=c.lam) for _ in range(count)]
        k = DEFAULT_K[layer] if c.K is None else c.K
        return [SGGC(c.hidden, parametric=layer == "sggc-param", K=k, fidelity=c.lam) for _ in range(count)]

    return build


def nearest_eigen(problem: Eigenproblem, learned: np.ndarray, known: Eigenpairs | None = None) -> dict:
    """For each learned Rayleigh quotient, the index of the nearest true eigenvalue of the problem
    (L, or (D - W, B)).

    Dense ``eigh`` up to 5,000 vertices. Beyond, the smallest eigenvalues already ``known`` (the
    Lanczos baseline's) where they reach the largest learned quotient; else, up to 200,000
    vertices, ``eigsh`` — on the baseline's factorization when it has one — for as many pairs as
    Weyl's law (eigenvalue k of a surface grows like k) predicts from the known ones, doubled
    while short, at most 500; otherwise ``{"reason": ...}`` without indices (on a 556k-vertex mesh
    32 more pairs cost a minute). Eigenvalues equal to :data:`TIE_TOLERANCE` (relative) are one
    eigenvalue: the learned quotient of rank j nearest to such a cluster gets the cluster's index
    nearest to j.

    Args:
        problem: the eigenproblem the quotients belong to.
        learned: the learned Rayleigh quotients.
        known: the smallest eigenpairs already computed (the Lanczos baseline's), or None (the
            default).

    Returns:
        ``{"indices", "distances", "method", "n_eigenvalues_computed"}``: per learned quotient the
        index of the nearest eigenvalue and the distance to it; or, where the eigenvalues are not
        computed, ``{"indices": None, "distances": None, "reason"}``.
    """
    lap, mass = problem.matrix, problem.mass
    n = lap.shape[0]
    top = float(np.max(learned))
    spectrum = None
    if n <= NEAREST_DENSE_LIMIT:
        spectrum = scipy.linalg.eigvalsh(lap.toarray(), None if mass is None else np.diag(mass))
        method = "dense eigh"
    elif known is not None and known.values[-1] >= top:
        spectrum, method = known.values, "the Lanczos baseline's"
    elif n > NEAREST_EIGSH_LIMIT:
        below = (
            ""
            if known is None
            else f" above the first {len(known.values)} eigenvalues (up to {known.values[-1]:.4g})"
        )
        return {
            "indices": None,
            "distances": None,
            "reason": f"the largest learned Rayleigh quotient {top:.4g} lies{below}; more eigenvalues "
            f"are not computed above {NEAREST_EIGSH_LIMIT:,} vertices",
        }
    else:
        solver = known.solver if known is not None and known.solver is not None else ShiftInvert(lap, mass)
        method, k = "eigsh", 2 * len(learned) + 2
        if known is not None and known.values[-1] > 0:
            k = max(k, int(np.ceil(1.25 * len(known.values) * top / known.values[-1])) + 2)
        while spectrum is None:
            k = min(k, NEAREST_MAX_PAIRS, n - 2)
            values = solver.eigsh(k, vectors=False)
            if values[-1] >= top:
                spectrum = values
            elif k >= min(NEAREST_MAX_PAIRS, n - 2):
                return {
                    "indices": None,
                    "distances": None,
                    "reason": f"more than {k} eigenvalues lie below the largest learned Rayleigh "
                    f"quotient {top:.4g} (the {k}th is {values[-1]:.4g})",
                }
            else:
                k *= 2
    index = np.abs(spectrum[None, :] - learned[:, None]).argmin(axis=1)
    # a cluster of equal eigenvalues (a symmetric shape's, equal to 1e-7) is one eigenvalue: its
    # members go to the learned quotients in rank order, not all to the cluster's first index
    ties = (
        np.abs(spectrum[None, :] - spectrum[index][:, None])
        <= TIE_TOLERANCE * np.abs(spectrum[index])[:, None]
    )
    rank = np.arange(len(learned))[:, None]
    index = np.where(ties, np.abs(np.arange(len(spectrum))[None, :] - rank), np.inf).argmin(axis=1)
    return {
        "indices": index.tolist(),
        "distances": np.abs(spectrum[index] - learned).tolist(),
        "method": method,
        "n_eigenvalues_computed": int(len(spectrum)),
    }


def ritz_relative_errors(learned: np.ndarray, true: np.ndarray) -> list[float | None]:
    """``|θ_j - λ_j| / λ_j`` per learned Rayleigh quotient against the true eigenvalue of its rank.

    Args:
        learned: the ascending learned Rayleigh quotients θ.
        true: the ascending true eigenvalues λ (at least as many).

    Returns:
        The relative errors, None where λ_j is 0 (to round-off: below 1e-12 of the largest), so the
        constant function's eigenvalue 0 is reported apart.
    """
    true = np.asarray(true, dtype=np.float64)[: len(learned)]
    floor = 1e-12 * float(np.max(np.abs(true))) if len(true) else 0.0
    return [None if abs(t) <= floor else float(abs(v - t) / abs(t)) for v, t in zip(learned, true)]


def nearest_summary(result: dict) -> str:
    """One line on the learned quotients: their nearest true eigenvalues and the Ritz error.

    Args:
        result: what :func:`write_results` returns (``nearest_eigen``, ``ritz_relative_errors``).

    Returns:
        E.g. ``"nearest eigenvalues 1..15 (the lowest 15); max relative error 3.9e-05"``.
    """
    near = result["nearest_eigen"]
    errors = [e for e in result["ritz_relative_errors"] if e is not None]
    error = f"max relative error against Lanczos {max(errors):.2e}" if errors else "no relative error"
    if near["indices"] is None:
        return f"nearest eigenvalues not computed ({near['reason']}); {error}"
    indices = [i + 1 for i in near["indices"]]
    ne = len(indices)
    if indices == list(range(1, ne + 1)):
        return f"nearest eigenvalues 1..{ne} (the lowest {ne}); {error}"
    return f"nearest eigenvalues {', '.join(map(str, indices))} (not the lowest {ne}); {error}"


def peak_memory_bytes() -> int:
    """This process's peak resident memory so far (``getrusage``'s maximum RSS), in bytes."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def lanczos_baseline(
    mesh_ops: Operators, vertices: np.ndarray, ne: int, mass: bool = False
) -> tuple[dict, Eigenpairs]:
    """The first Ne eigenpairs of the same problem (L, or (D - W, B) with ``mass``), their SR and time.

    Args:
        mesh_ops: the mesh's operators.
        vertices: (n_v, 3) the normalized coordinates V.
        ne: Ne, the number of eigenpairs.
        mass: the generalized problem with the lumped mass (default False).

    Returns:
        The summary ``{"eigenvalues", "SR", "seconds", "method"}`` (SR of the reconstruction
        (26)-(27) from the eigenvectors) and the :class:`~ggconv.baselines.lanczos.Eigenpairs`.

    Raises:
        GGConvError: from :func:`~ggconv.baselines.lanczos.lanczos_eigenpairs` (Ne out of range,
            too little memory for the factorization, or a failed factorization).
    """
    problem = eigenproblem(mesh_ops, mass)
    pairs = lanczos_eigenpairs(problem.matrix, ne, mass=problem.mass)
    recon = metrics.reconstruct(pairs.vectors, vertices, problem.mass)
    return (
        {
            "eigenvalues": pairs.values,
            "SR": metrics.sr(vertices, recon),
            "seconds": pairs.seconds,
            "method": pairs.method,
        },
        pairs,
    )


def order_by_rayleigh(basis: np.ndarray, mesh_ops: Operators, mass: bool = False) -> np.ndarray:
    """Columns sorted by Rayleigh quotient (20), so column j goes with ``eigenvalues[j]``.

    Args:
        basis: (n_v, Ne) the functions.
        mesh_ops: the mesh's operators.
        mass: the quotients of the generalized problem with the lumped mass (default False).

    Returns:
        The columns of ``basis`` in ascending Rayleigh quotient (a stable sort).
    """
    problem = eigenproblem(mesh_ops, mass)
    quotients = metrics.rayleigh_quotients(problem.matrix, basis, problem.mass)
    return basis[:, np.argsort(quotients, kind="stable")]


def save_model(path: Path, run: SpectralRun, config: SpectralConfig, layer: str) -> Path:
    """``model.safetensors``: the trained G-GNN with what rebuilds it and its input x^0.

    The G-GNN is float64, the post-step folded into DEC: the paper's plain network (28); what
    rebuilds it is ``GGNN(d, Ne, Ne, [the layer])`` (:mod:`ggconv.serialization`: data only).

    Args:
        path: the file to write.
        run: the training run (its model and network input).
        config: the run's options (stored).
        layer: the layer's name (stored).

    Returns:
        ``path``.
    """
    state = {
        "state_dict": run.model.state_dict(),
        "layer": layer,
        "config": asdict(config),
        "network_input": run.network_input,
    }
    return save_state(path, state, "eigen-model")


def write_results(
    out: Path,
    mesh: Mesh,
    mesh_ops: Operators,
    run: SpectralRun,
    config: SpectralConfig,
    layer: str,
    pictures: bool = True,
    *,
    baseline: bool = True,
    extra: dict | None = None,
) -> dict:
    """Everything ``ggconv eigen`` writes: metrics.json, the functions (npy, ply), figures.

    Writes ``eigenfunctions.npy`` with ``vertex_map.npy``, ``model.safetensors``,
    ``eigenfunctions.ply`` (one ``phi_NN`` field per function and, for L's basis, ``psi_NN`` =
    D^-1/2 phi), ``metrics.json`` and, with ``pictures``, ``eigenvalues.png``, ``loss.png`` and
    ``eigenfunctions.png`` (psi, which it says). The functions
    are sorted by Rayleigh quotient and compared with the Lanczos baseline.

    Args:
        out: the output folder.
        mesh: the mesh.
        mesh_ops: its operators.
        run: the training run.
        config: the run's options.
        layer: the layer's name.
        pictures: write the figures (default True).
        baseline: compute the Lanczos baseline and what compares with it (nearest eigenvalues, Ritz
            errors, span loss); False leaves them None (default True).
        extra: more entries for metrics.json (the pretrained model, the refinement).

    Returns:
        The metrics written to metrics.json.

    Raises:
        GGConvError: the Lanczos baseline fails (:func:`lanczos_baseline`).
    """
    basis = order_by_rayleigh(run.basis, mesh_ops, config.mass)
    found = basis_metrics(basis, mesh_ops, mesh.vertices, config.mass)
    problem = eigenproblem(mesh_ops, config.mass)
    compared: dict = {
        "lanczos": None,
        "nearest_eigen": {"indices": None, "distances": None, "reason": "no baseline (--no-baseline)"},
        "ritz_relative_errors": None,
        "span_loss": None,
    }
    if baseline:
        lanczos, lanczos_pairs = lanczos_baseline(mesh_ops, mesh.vertices, config.ne, config.mass)
        compared = {
            "lanczos": lanczos,
            "nearest_eigen": nearest_eigen(problem, found["eigenvalues"], lanczos_pairs),
            "ritz_relative_errors": ritz_relative_errors(found["eigenvalues"], lanczos["eigenvalues"]),
            "span_loss": span_loss(basis, lanczos_pairs.vectors, problem.mass),
        }
    result = {
        "mesh": mesh.name,
        "n_vertices": mesh.n_vertices,
        "ne": config.ne,
        "layer": layer,
        "problem": problem.description,
        "ER": found["ER"],
        "EOR": found["EOR"],
        "SR": found["SR"],
        "SR_definition": metrics.SR_DEFINITION,
        "eigenvalues": found["eigenvalues"],
        "epochs": run.result.epochs,
        "seconds": run.result.seconds,
        "interrupted": run.result.interrupted,
        **compared,
        **(extra or {}),
        "peak_memory_bytes": peak_memory_bytes(),
        "config": asdict(config),
        "training_dtype": run.dtype,
        "float64_from_epoch": run.float64_from,
        "weights": mesh_ops.weights_kind,
        "converged": run.result.converged,
        "history": run.result.history,
    }
    save_vertex_arrays(out, "eigenfunctions", basis, mesh)
    save_model(out / "model.safetensors", run, config, layer)
    # the low eigenvectors of the normalized L carry a D^1/2 factor: the PLY and the picture add
    # psi = D^-1/2 phi, the smooth functions a user expects (docs/paper.md#degree-factor)
    psi = basis if config.mass else basis / np.sqrt(mesh_ops.degrees)[:, None]
    fields = {f"phi_{j:02d}": basis[:, j] for j in range(config.ne)}
    if not config.mass:
        fields.update({f"psi_{j:02d}": psi[:, j] for j in range(config.ne)})
    mesh.write(out / "eigenfunctions.ply", fields)
    write_json(out / "metrics.json", result)
    if pictures:
        if baseline:
            eigenvalue_plot(out / "eigenvalues.png", found["eigenvalues"], lanczos["eigenvalues"], mesh.name)
        if run.result.history:
            loss_plot(out / "loss.png", run.result.history)
        drawn = "phi" if config.mass else "psi = D^-1/2 phi"
        eigenfunction_grid(out / "eigenfunctions.png", mesh, psi, found["eigenvalues"], drawn)
    return result


@dataclass
class EigenResult:
    """What :func:`run_eigen` returns.

    Attributes:
        metrics: what metrics.json holds (:func:`write_results`).
        run: the training's :class:`~ggconv.spectral.SpectralRun` (the basis, the folded network).
        out_dir: the output folder.
    """

    metrics: dict
    run: SpectralRun
    out_dir: Path


def run_eigen(
    mesh: Mesh,
    mesh_ops: Operators,
    config: SpectralConfig,
    layer: str = DEFAULT_LAYER,
    *,
    out: Path,
    resume: bool = False,
    device: str | None = "cpu",
    progress: bool = True,
    pictures: bool = True,
    pretrained: Pretrained | None = None,
    refine_iterations: int = 0,
    baseline: bool = True,
) -> EigenResult:
    """Train (or apply a pretrained model), evaluate and write the results of Task A into ``out``.

    Args:
        mesh: the mesh.
        mesh_ops: its operators.
        config: the run's options; a ``loss`` of None becomes the layer's ``EIGEN_LOSS`` for the orthonormal
            output (the trace for sggc-solve) and (59) for the raw one, ``epochs`` of None the
            layer's ``EIGEN_EPOCHS`` (:mod:`ggconv.spectral_config`). With ``pretrained`` only ``mass`` is
            read: the rest is the model's.
        layer: ``"sggc-solve"`` (the default), ``"sggc-param"`` or ``"sggc"``.
        out: the output folder (checkpoints and results).
        resume: continue from the checkpoint in ``out`` (default False).
        device: ``"cpu"`` (the default), ``"cuda"``, or None (CUDA where available).
        progress: show a progress bar (default True).
        pictures: write the figures (default True).
        pretrained: a model of ``ggconv eigen-train`` to apply instead of training (default None).
        refine_iterations: LOBPCG iterations with an AMG preconditioner after the network
            (:func:`~ggconv.eigen_model.refine`; default 0: none).
        baseline: compute the Lanczos baseline and the comparisons with it (default True).

    Returns:
        The :class:`EigenResult`.

    Raises:
        GGConvError: an unknown layer, or an error of :func:`train_spectral`,
            :func:`~ggconv.eigen_model.predict`, :func:`~ggconv.eigen_model.refine` or
            :func:`write_results`.
    """
    extra: dict = {}
    if pretrained is not None:
        layer = "sggc-solve"
        config = replace(pretrained.config.spectral(), mass=config.mass)
        run = apply_pretrained(pretrained, mesh, mesh_ops, config)
        extra["pretrained"] = {
            "model": pretrained.source,
            "seconds": run.result.seconds,
            "record": pretrained.record,
        }
    else:
        factory = sggc_layer(layer)
        if config.loss is None:
            config = replace(config, loss=EIGEN_LOSS[layer] if config.output == "orthonormal" else "paper")
        if config.epochs is None:
            config = replace(config, epochs=EIGEN_EPOCHS[layer])
        run = train_spectral(
            mesh.vertices,
            mesh_ops,
            config,
            factory,
            out_dir=out,
            resume=resume,
            device=device,
            progress=progress,
            description=f"eigen {mesh.name}",
            extra_config={"layer": layer, "weights": mesh_ops.weights_kind},
        )
    if refine_iterations:
        problem = eigenproblem(mesh_ops, config.mass)
        network = np.sort(metrics.rayleigh_quotients(problem.matrix, run.basis, problem.mass))
        refined = refine(run.basis, problem.matrix, problem.mass, config.ne, refine_iterations)
        run = replace(run, basis=refined.basis)
        extra["refine"] = {
            "iterations": refined.iterations,
            "seconds": refined.seconds,
            "network_eigenvalues": network,
        }
    return EigenResult(
        write_results(out, mesh, mesh_ops, run, config, layer, pictures, baseline=baseline, extra=extra),
        run,
        out,
    )


@dataclass
class Pretrained:
    """A model of ``ggconv eigen-train``, loaded (:func:`~ggconv.eigen_model.load_pretrained`).

    Attributes:
        model: the network.
        config: its options.
        record: what trained it.
        source: the file as named (``"default"`` for the shipped model).
    """

    model: GGNN
    config: PretrainedConfig
    record: dict
    source: str


def load_model(source: str) -> Pretrained:
    """A model file (or ``"default"``, the shipped one), loaded safely.

    Args:
        source: the path, or ``"default"``.

    Returns:
        The :class:`Pretrained` model.

    Raises:
        StateFileError: the file is missing, foreign, of another kind or damaged.
        GGConvError: its options are unknown or its weights do not fit them.
    """
    model, config, record = load_pretrained(source)
    return Pretrained(model, config, record, str(source))


def apply_pretrained(
    pretrained: Pretrained, mesh: Mesh, mesh_ops: Operators, config: SpectralConfig
) -> SpectralRun:
    """The pretrained network's basis on one mesh, as a run of no training epochs.

    Args:
        pretrained: the model.
        mesh: the mesh.
        mesh_ops: its operators.
        config: the model's per-mesh options (``mass`` from the command).

    Returns:
        A :class:`~ggconv.spectral.SpectralRun` whose result holds the forward pass's seconds.
    """
    t0 = time.perf_counter()
    folded, basis = predict(pretrained.model, pretrained.config, mesh.vertices, mesh_ops, config.mass)
    seconds = time.perf_counter() - t0
    x0 = network_input(mesh.vertices, mesh_ops, config)
    return SpectralRun(basis, TrainResult(0, seconds, False), folded, x0, {}, "float64", None)


@dataclass
class EigenTrainResult:
    """What :func:`run_eigen_train` returns.

    Attributes:
        model_path: the model file written.
        record_path: MODEL.json, the record beside it.
        record: what MODEL.json holds.
    """

    model_path: Path
    record_path: Path
    record: dict


def run_eigen_train(
    meshes: list[Mesh],
    mesh_ops: list[Operators],
    config: PretrainedConfig,
    model_path,
    *,
    sources: list | None = None,
    resume: bool = False,
    progress: bool = True,
    record_extra: dict | None = None,
) -> EigenTrainResult:
    """``ggconv eigen-train``: one network for the lowest eigenpairs of any mesh.

    Writes MODEL, MODEL.json (the record) and, while training, MODEL's checkpoint
    (``<stem>-checkpoint.safetensors`` beside it, removed at the end).

    Args:
        meshes: the training meshes.
        mesh_ops: their operators.
        config: the options.
        model_path (str | os.PathLike): MODEL, ending in ``.safetensors``.
        sources (list | None): the meshes as the user named them (default: their names).
        resume: continue from MODEL's checkpoint (default False).
        progress: show a progress bar (default True).
        record_extra: more entries for the record (e.g. the commit that trained a shipped model).

    Returns:
        The :class:`EigenTrainResult`.

    Raises:
        GGConvError: an invalid option, MODEL not ending in ``.safetensors``, a mesh with fewer
            vertices than n_f, or an error of :func:`~ggconv.eigen_model.train_pretrained`.
    """
    config.validate()
    model_path = check_model_path(model_path)
    sources = [m.name for m in meshes] if sources is None else [str(s) for s in sources]
    training_set = [training_mesh(m.name, m.vertices, o, config) for m, o in zip(meshes, mesh_ops)]
    checkpoint = model_path.with_name(model_path.stem + "-checkpoint.safetensors")
    model, result = train_pretrained(
        training_set, config, checkpoint=checkpoint, resume=resume, progress=progress
    )
    record = {
        "meshes": sources,
        "n_vertices": [m.n_vertices for m in meshes],
        "epochs": result.epochs,
        "seconds": result.seconds,
        "interrupted": result.interrupted,
        "loss": result.history[-1]["loss"] if result.history else None,
        "config": asdict(config),
        **(record_extra or {}),
    }
    save_pretrained(model_path, model, config, record)
    json_path = write_json(model_path.with_suffix(".json"), record)
    if not result.interrupted and checkpoint.exists():
        checkpoint.unlink()
    return EigenTrainResult(model_path, json_path, record)

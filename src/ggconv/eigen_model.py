"""One G-GNN trained once for the lowest eigenpairs of any mesh (``ggconv eigen-train``).

The network of ``ggconv eigen`` — ENC -> M solved S-GGC layers -> DEC — acts per vertex and per
channel, so one set of weights applies to every mesh: ENC turns the degree-weighted coordinates into
n_f hinge functions, the solved layers (block inverse iteration on the mesh's own L) carry them to
its low eigenspace, and DEC is set on each mesh in closed form (the Ne lowest Ritz vectors,
:func:`~ggconv.spectral.select_lowest`). Training minimizes the trace objective summed over many
meshes; applying the model is one forward pass and the n_f x n_f Rayleigh–Ritz. :func:`refine`
optionally continues with LOBPCG preconditioned by smoothed-aggregation AMG (pyamg): sparse
products only, memory linear in n_v. See docs/paper.md#pretrained.
"""

from __future__ import annotations

import copy
import time
import warnings
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
import torch

from . import losses, training
from .errors import GGConvError
from .nn import GGNN, SolvedSGGC, polar
from .operators import Operators
from .serialization import load_state, save_state
from .spectral import network_input, select_lowest
from .spectral_config import PretrainedConfig
from .torch_operators import GraphOperator

#: the model ``--model default`` names, shipped in the package (data only)
DEFAULT_MODEL = Path(__file__).parent / "models" / "eigen-default.safetensors"
MODEL_KIND = "eigen-pretrained"
#: the most weights a model file may ask for (ENC and DEC; the shipped one has 930): a file is data,
#: and a forged configuration must not allocate gigabytes before its weights are read
MAX_WEIGHTS = 10_000_000


def build_network(config: PretrainedConfig) -> GGNN:
    """``GGNN(3, n_f, Ne, [SolvedSGGC] x M)`` in float64, seeded by ``config.seed``.

    Args:
        config: the options.

    Returns:
        The network.
    """
    torch.manual_seed(config.seed)
    layers = [SolvedSGGC(config.hidden, fidelity=config.lam) for _ in range(config.layers)]
    return GGNN(3, config.hidden, config.ne, layers).double()


@dataclass
class TrainingMesh:
    """One mesh of the training set, as the loss needs it.

    Attributes:
        name: the mesh's name (for the record).
        x0: (n_v, 3) the network's input.
        operator: the float64 operator of its L.
    """

    name: str
    x0: torch.Tensor
    operator: GraphOperator


def training_mesh(
    name: str, vertices: np.ndarray, mesh_ops: Operators, config: PretrainedConfig
) -> TrainingMesh:
    """The input and operator of one training mesh.

    Args:
        name: its name.
        vertices: (n_v, 3) its normalized coordinates.
        mesh_ops: its operators.
        config: the options.

    Returns:
        The :class:`TrainingMesh`.

    Raises:
        GGConvError: the mesh has fewer vertices than the n_f features.
    """
    config.check_fits(mesh_ops.n_vertices, name)
    x0 = network_input(vertices, mesh_ops, config.spectral())
    return TrainingMesh(
        name, torch.from_numpy(x0), GraphOperator.from_operators(mesh_ops, dtype=torch.float64)
    )


def multi_mesh_loss(model: GGNN, meshes: list[TrainingMesh]) -> tuple[torch.Tensor, dict]:
    """The mean over the meshes of ``n_v tr(xᵀLx) / n_f`` with ``x`` the orthonormal features.

    Each mesh's trace is scaled by n_v (its low eigenvalues fall like 1/n_v) and divided by n_f, so
    every mesh weighs alike whatever its size (docs/paper.md#pretrained).

    Args:
        model: the network.
        meshes: the training meshes.

    Returns:
        The loss and ``{"trace": its value}``.
    """
    total = torch.zeros((), dtype=torch.float64)
    for mesh in meshes:
        x = polar(model.features(mesh.x0, mesh.operator))
        total = total + losses.trace_loss(x, mesh.operator)[0] * (mesh.operator.num_nodes / x.shape[1])
    total = total / len(meshes)
    return total, {"trace": float(total.detach())}


def train_pretrained(
    meshes: list[TrainingMesh],
    config: PretrainedConfig,
    *,
    checkpoint: Path | None = None,
    resume: bool = False,
    progress: bool = True,
) -> tuple[GGNN, training.TrainResult]:
    """Train one network on all ``meshes`` with L-BFGS on :func:`multi_mesh_loss`.

    Args:
        meshes: the training meshes (:func:`training_mesh`).
        config: the options (validated here).
        checkpoint: the checkpoint file (its folder and name); None: no checkpoints.
        resume: continue from ``checkpoint`` (default False).
        progress: show a progress bar (default True).

    Returns:
        The trained network (its DEC not yet set: :func:`predict` sets it per mesh) and the
        training's result.

    Raises:
        GGConvError: an invalid option, no meshes, or an error of :func:`~ggconv.training.train`.
    """
    config.validate()
    if not meshes:
        raise GGConvError("eigen-train needs at least one mesh")
    model = build_network(config)
    options = {**asdict(config), "meshes": [m.name for m in meshes]}
    options.pop("epochs")
    options.pop("checkpoint_every")
    result = training.train(
        model,
        lambda: multi_mesh_loss(model, meshes),
        epochs=config.epochs,
        lr=1.0,
        optimizer="lbfgs",
        out_dir=None if checkpoint is None else checkpoint.parent,
        resume=resume,
        checkpoint_every=config.checkpoint_every,
        description=f"eigen-train ({len(meshes)} meshes)",
        progress=progress,
        config=options,
        checkpoint_name="checkpoint.safetensors" if checkpoint is None else checkpoint.name,
    )
    return model, result


def predict(
    model: GGNN, config: PretrainedConfig, vertices: np.ndarray, mesh_ops: Operators, mass: bool = False
) -> tuple[GGNN, np.ndarray]:
    """The model on one mesh: its DEC set to the Ne lowest Ritz vectors, and its output.

    Args:
        model: the trained network (not changed).
        config: its options.
        vertices: (n_v, 3) the mesh's normalized coordinates.
        mesh_ops: its operators.
        mass: the Laplace–Beltrami problem (the Ritz vectors of (D - W, B)) (default False).

    Returns:
        The network with this mesh's DEC (float64) and its (n_v, Ne) orthonormal output.

    Raises:
        GGConvError: the mesh has fewer vertices than the n_f features.
        RankDeficientError: the features have fewer than n_f independent columns.
    """
    config.check_fits(mesh_ops.n_vertices)
    spectral = replace(config.spectral(), mass=mass)
    x0 = network_input(vertices, mesh_ops, spectral)
    mine = copy.deepcopy(model).double()
    return mine, select_lowest(mine, x0, mesh_ops, spectral)


@dataclass
class Refined:
    """What :func:`refine` returns.

    Attributes:
        basis: (n_v, Ne) the refined eigenvectors (orthonormal; B-orthonormal with a mass).
        values: (Ne,) their Ritz values, ascending.
        iterations: the LOBPCG iterations run.
        seconds: the wall time (the preconditioner's set-up included).
    """

    basis: np.ndarray
    values: np.ndarray
    iterations: int
    seconds: float


def check_refine(iterations: int) -> None:
    """Refuse a refinement of fewer than one iteration (``--refine N``).

    Args:
        iterations: N.

    Raises:
        GGConvError: N is below 1.
    """
    if iterations < 1:
        raise GGConvError(f"--refine must be at least 1, got {iterations}")


def refine(
    start: np.ndarray,
    matrix: sp.spmatrix,
    mass: np.ndarray | None,
    ne: int,
    iterations: int,
    tol: float = 1e-10,
) -> Refined:
    """LOBPCG from ``start`` with a smoothed-aggregation AMG preconditioner: sparse products only.

    The preconditioner is pyamg's smoothed aggregation of ``matrix + σ B`` (σ a millionth of the
    mean diagonal, so that the singular Laplacian is factored as positive definite), one V-cycle per
    application; no factorization of the full matrix, so memory stays linear in n_v.

    Args:
        start: (n_v, k) the block to start from (k >= ne: the model's n_f features, or its output).
        matrix: L (or the stiffness, with ``mass``).
        mass: the diagonal of B, or None.
        ne: the eigenpairs kept (the lowest).
        iterations: LOBPCG's iteration limit, >= 1.
        tol: LOBPCG's residual tolerance (default 1e-10).

    Returns:
        The :class:`Refined` pairs.

    Raises:
        GGConvError: ``iterations`` is below 1 or the block is narrower than ``ne``.
    """
    check_refine(iterations)
    if start.shape[1] < ne:
        raise GGConvError(f"a block of {start.shape[1]} columns cannot give {ne} eigenpairs")
    import pyamg  # noqa: PLC0415 - 0.4 s on every eigen command's start, used only by --refine

    t0 = time.perf_counter()
    n = matrix.shape[0]
    b = sp.identity(n, format="csr") if mass is None else sp.diags(mass, format="csr")
    shift = 1e-6 * float(matrix.diagonal().mean())
    ml = pyamg.smoothed_aggregation_solver(sp.csr_matrix(matrix + shift * b), symmetry="symmetric")
    preconditioner = ml.aspreconditioner(cycle="V")
    block = spla.LinearOperator(  # one V-cycle per column (pyamg's cycle takes vectors)
        (n, n),
        matvec=preconditioner.matvec,
        matmat=lambda x: np.column_stack([preconditioner.matvec(c) for c in x.T]),
        dtype=np.float64,
    )
    with warnings.catch_warnings():  # "not reaching the requested tolerance": the budget ended it
        warnings.simplefilter("ignore", UserWarning)
        values, vectors, history = spla.lobpcg(
            sp.csr_matrix(matrix),
            np.array(start, dtype=np.float64),
            B=None if mass is None else b,
            M=block,
            tol=tol,
            maxiter=iterations,
            largest=False,
            retResidualNormsHistory=True,
        )
    order = np.argsort(values)[:ne]
    done = min(len(history) - 1, iterations)  # the history holds the start's residuals too
    return Refined(vectors[:, order], values[order], done, time.perf_counter() - t0)


def span_loss(basis: np.ndarray, vectors: np.ndarray, mass: np.ndarray | None = None) -> float:
    """``1 - ||Φᵀ B X||²_F / Ne``: how far the span of ``basis`` is from the true eigenvectors Φ.

    0 when the spans agree, 1 when they are orthogonal (NEO's span loss; with a mass, in B's inner
    product).

    Args:
        basis: (n_v, Ne) X, orthonormal (B-orthonormal).
        vectors: (n_v, Ne) Φ, the first Ne true eigenvectors, orthonormal likewise.
        mass: the diagonal of B, or None.

    Returns:
        The span loss.
    """
    weighted = basis if mass is None else mass[:, None] * basis
    return float(1.0 - np.linalg.norm(vectors.T @ weighted) ** 2 / vectors.shape[1])


def save_pretrained(path: Path, model: GGNN, config: PretrainedConfig, record: dict) -> Path:
    """Write a model file: ENC's and the layers' state, the options and the training record.

    Args:
        path: the file (``.safetensors``).
        model: the trained network.
        config: its options.
        record: what trained it (meshes, command, commit, figures), JSON-like.

    Returns:
        ``path``.
    """
    state = {"state_dict": model.state_dict(), "config": asdict(config), "record": record}
    return save_state(path, state, MODEL_KIND)


def load_pretrained(path: Path | str) -> tuple[GGNN, PretrainedConfig, dict]:
    """Read a model file written by :func:`save_pretrained` (data only, never a pickle).

    Args:
        path: the file, or ``"default"`` for the model shipped in the package.

    Returns:
        The network, its options and its training record.

    Raises:
        StateFileError: the file is missing, foreign, of another kind, or damaged.
        GGConvError: its options are not ones this version knows.
    """
    path = DEFAULT_MODEL if str(path) == "default" else Path(path)
    remedy = "train one with 'ggconv eigen-train MESHES... --model M'"
    state = load_state(path, MODEL_KIND, what="an eigen model written by 'ggconv eigen-train'", remedy=remedy)
    options = state.get("config") if isinstance(state, dict) else None
    types = {f.name: (float, int) if f.name == "lam" else int for f in fields(PretrainedConfig)}
    if (
        not isinstance(options, dict)
        or set(options) != set(types)
        or any(isinstance(v, bool) or not isinstance(v, types[k]) for k, v in options.items())
    ):
        raise GGConvError(f"{path}: its options are not those of this version's eigen models; {remedy}")
    config = PretrainedConfig(**options)
    config.validate()
    weights = config.hidden * (3 + config.ne + 2)
    if weights > MAX_WEIGHTS:
        raise GGConvError(
            f"{path}: asks for a network of {weights:,} weights (at most {MAX_WEIGHTS:,}); {remedy}"
        )
    model = build_network(config)
    try:
        model.load_state_dict(state["state_dict"])
    except (RuntimeError, KeyError, TypeError, ValueError, AttributeError) as exc:
        raise GGConvError(f"{path}: its weights do not fit its options ({exc}); {remedy}") from None
    record = state.get("record", {})
    return model, config, record if isinstance(record, dict) else {}

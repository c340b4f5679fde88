"""Task D (Section 8.4): intrinsic neural fields (INF) fed by a feature embedding of the surface.

``ggconv field DATA --embedding ggnn|lbo|rff|xyz --ne N``: an INF MLP
(:class:`ggconv.nn.field.IntrinsicField`: 6 layers of 128, ReLU, input re-injected at layer 3,
sigmoid output) is fitted with the L1 loss, Adam and batches of 4096 rays to the colours of the
training rays of a field data set (``ggconv field-data``: rendered views of a textured mesh, the
hit triangle and barycentric weights of each object pixel). The input of a ray is its
embedding interpolated with the barycentric weights of its hit:

* ``lbo`` — the first N Laplace-Beltrami eigenfunctions as INF computes them: the cotangent
  stiffness ``S = D - W`` (the ``cotan-clamped`` weights of :mod:`ggconv.operators`, negative
  weights clamped, as Table 6's recorded runs were computed; INF used libigl's signed ``cotmatrix``,
  which is ``--weights cotan``) with the lumped mass ``B`` (16) (INF: the
  Voronoi mass), the generalized problem ``S φ = λ B φ`` (21) by shift-invert Lanczos, N + 1
  pairs with the constant one dropped (``ΦᵀBΦ = I``);
* ``ggnn`` — the paper's shape-aware embedding: N learned eigenfunctions of the normalized
  Laplacian (robust weights) from a G-GNN with one parametric S-GGC layer trained with the loss
  (59) exactly as ``ggconv eigen`` does with its defaults (Tasks A/B, the :class:`SpectralConfig`
  defaults: the orthonormal output with the Rayleigh–Ritz post-step), treated as LBO's are: the
  G-GNN learns N + 1 functions and the lowest (≈ D^1/2 1, the null vector of L, which carries
  the triangulation's degrees and no geometry) is dropped, as LBO drops its constant; the rest
  are mapped to ``ψ = D^-1/2 φ``, the eigenfunctions of the random-walk Laplacian, which are
  smooth as LBO's are where φ carries the √degree factor (docs/paper.md#degree-factor);
* ``ggnn-paper`` — the same G-GNN trained by the paper's method as printed
  (``ggconv eigen --preset paper``: the raw output, Adam at lr 1e-3);
* ``rff`` — random Fourier features of the hit point (INF's "TF+RFF" baseline):
  ``[cos 2πxB, sin 2πxB, x]`` with ``B ~ N(0, σ²)``, ``σ = 8`` (INF's ``embed_std``), and
  ``k = max(1, (N - 3) // 2)`` frequencies, so the width ``2k + 3`` is N for odd N ≥ 5;
* ``xyz`` — the hit point's coordinates (normalized frame), width 3.

``lbo`` and ``ggnn`` columns are each divided by their range ``max - min`` (INF's "standard"
rescaling). ``rff`` and ``xyz`` act on the interpolated hit point itself.

The epoch with the lowest validation L1 loss is kept; the test views are rendered from it and
compared with the ground truth: PSNR over the object pixels, DSSIM = (1 - SSIM)/2 over the
whole image (:mod:`ggconv.metrics`). The training is :func:`ggconv.training.train`'s, one
step per batch: a checkpoint is written after every epoch; Ctrl-C stops after the current batch
and the results so far are written; ``resume=True`` continues to the bytes of an uninterrupted run.
"""

from __future__ import annotations

import copy
import math
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .. import _cache, metrics
from .._files import array_fingerprint
from ..baselines.lanczos import lanczos_eigenpairs
from ..errors import GGConvError
from ..mesh import Mesh, mesh_from_arrays
from ..operators import Operators, build_operators
from ..spectral_config import SpectralConfig, with_preset
from ..training import check_resume_config, read_checkpoint, resolve_device, train
from ._output import save_array, write_json

# The command line's parser reads this module (EMBEDDINGS, FieldConfig's defaults), so torch, the
# modules that import it (nn, spectral, serialization, .eigen) and ggconv.render (matplotlib) are
# imported in the functions that use them: `ggconv --help` must not load them.
if TYPE_CHECKING:
    from ..nn.field import IntrinsicField
    from .field_data import FieldData

EMBEDDINGS = ("ggnn", "lbo", "rff", "xyz", "ggnn-paper")
#: the G-GNN embeddings and the --preset of `ggconv eigen` each is trained with
LEARNED = {"ggnn": None, "ggnn-paper": "paper"}
#: the weights of the operators each embedding is computed with (rff and xyz use none)
EMBEDDING_WEIGHTS = {"lbo": "cotan-clamped", "ggnn": "robust", "ggnn-paper": "robust"}
#: INF's tf_rff configs: embed_std 8 for coordinates in a unit-size frame
RFF_SCALE = 8.0
CHECKPOINT_NAME = "field-checkpoint.safetensors"
#: the trained MLP (the best validation epoch), with its configuration (ggconv.serialization)
MODEL_NAME = "model.safetensors"
_EMBEDDING_CACHE_VERSION = "3"
SR_DEFINITION = (
    "SR = ||M - M^(K)||_F / n_v (27) with M^(K) = Φ Φᵀ M (26); ggnn-paper: Φ = the raw "
    "G-GNN output, as in Tasks A/B; ggnn and lbo: an orthonormal (QR) basis of the span of the N "
    "functions, since they are not orthonormal (ψ = D^-1/2 φ; B-orthonormal); rff/xyz: none. "
    "sr_span: the projection onto the span (QR) for all"
)


@dataclass
class FieldConfig:
    """Options of one ``ggconv field`` run.

    Attributes:
        embedding: the feature embedding, one of :data:`EMBEDDINGS` (default ``"ggnn"``; see the
            module docstring).
        ne: N, the embedding's number of functions (default 35; sets the RFF width too).
        epochs: passes over the training rays (default 80); chosen so that one N = 35 run on 40
            views of 256 x 256 fits in 10 minutes on a 2-core machine
            (benchmarks/results/fields-speed.md).
        lr: Adam's learning rate (default 1e-3). INF uses 1e-4 over 1000 epochs; within our budget
            1e-3 learns far faster than 1e-4 or 3e-3 (a one-off comparison on spot, lbo N = 35,
            8 epochs; no recorded section).
        batch_size: rays per Adam step (default 4096).
        hidden: the MLP's hidden width (default 128).
        layers: the MLP's number of linear layers (default 6).
        skip: the layer at which the input is re-injected (default 3).
        seed: the seed of the MLP's initialization, of the ray order and of the embeddings
            (the G-GNN's, the RFF frequencies); default 0.
        rff_scale: σ of the RFF frequencies (default :data:`RFF_SCALE`, 8).
        ggnn_epochs: epochs of the G-GNN behind the ggnn embedding (the SpectralConfig default
            when None, the default).
    """

    embedding: str = "ggnn"
    ne: int = 35
    #: passes over the training rays; chosen so that one N = 35 run on 40 views of 256 x 256
    #: fits in 10 minutes on a 2-core machine (benchmarks/results/fields-speed.md)
    epochs: int = 80
    #: INF uses 1e-4 over 1000 epochs; within our budget 1e-3 learns far faster than 1e-4 or 3e-3
    #: (a one-off comparison on spot, lbo N = 35, 8 epochs; no recorded section)
    lr: float = 1e-3
    batch_size: int = 4096
    hidden: int = 128
    layers: int = 6
    skip: int = 3
    seed: int = 0
    rff_scale: float = RFF_SCALE
    #: epochs of the G-GNN behind the ggnn embedding (the SpectralConfig default when None)
    ggnn_epochs: int | None = None

    def validate(self, n_vertices: int | None = None) -> None:
        """Check the options alone, and with ``n_vertices`` their fit to the mesh.

        Args:
            n_vertices: the mesh's vertex count (N may not exceed it; for ``lbo`` it must be
                smaller, the constant eigenfunction being dropped); None (the default) checks the
                options alone.

        Raises:
            GGConvError: an unknown embedding, N below 1 or too large for the mesh, negative
                ``epochs`` or ``ggnn_epochs``, a non-positive ``lr`` or RFF scale, or
                ``batch_size`` below 1.
        """
        if self.embedding not in EMBEDDINGS:
            raise GGConvError(
                f"unknown --embedding {self.embedding!r}; choose one of {', '.join(EMBEDDINGS)}"
            )
        if self.ne < 1:
            raise GGConvError(f"--ne must be at least 1, got {self.ne}")
        if n_vertices is not None:
            limit = n_vertices - 1 if self.embedding == "lbo" else n_vertices
            if self.ne > limit:
                why = (
                    f" less one: lbo drops the constant eigenfunction, so N <= {limit}"
                    if self.embedding == "lbo"
                    else ""
                )
                raise GGConvError(f"--ne {self.ne} exceeds the {n_vertices} vertices of the mesh{why}")
        if self.epochs < 0:
            raise GGConvError(f"--epochs must be >= 0, got {self.epochs}")
        if not self.lr > 0:
            raise GGConvError(f"--lr must be positive, got {self.lr}")
        if self.batch_size < 1:
            raise GGConvError(f"--batch-size must be >= 1, got {self.batch_size}")
        if not self.rff_scale > 0:
            raise GGConvError(f"the RFF scale must be positive, got {self.rff_scale}")
        if self.ggnn_epochs is not None and self.ggnn_epochs < 0:
            raise GGConvError(f"--ggnn-epochs must be >= 0, got {self.ggnn_epochs}")


# ----------------------------------------------------------------------------- embeddings
@dataclass
class Embedding:
    """A per-vertex feature embedding of the surface (interpolated per ray).

    ``vertex_features`` (n_v, d0) float32 are interpolated with the barycentric weights of a hit;
    for ``rff`` they are the coordinates and ``frequencies`` (3, k) map the interpolated point to
    ``[cos 2πxB, sin 2πxB, x]``. ``basis`` is the unscaled spectral basis (for SR), if any.

    Attributes:
        kind: the embedding, one of :data:`EMBEDDINGS`.
        vertex_features: (n_v, d0) float32 per-vertex features.
        frequencies: (3, k) RFF frequencies B, or None (the default) for the other kinds.
        basis: the unscaled spectral basis (lbo, ggnn, ggnn-paper), or None (the default).
        info: how it was computed (eigenvalues, solver, timings, cache file, ...); empty by
            default.
    """

    kind: str
    vertex_features: np.ndarray
    frequencies: np.ndarray | None = None
    basis: np.ndarray | None = None
    info: dict = field(default_factory=dict)

    @property
    def dim(self) -> int:
        """The width of a ray's features: d0, or ``2k + d0`` with RFF frequencies."""
        d0 = self.vertex_features.shape[1]
        return d0 if self.frequencies is None else 2 * self.frequencies.shape[1] + d0

    def ray_features(self, corners: np.ndarray, bary: np.ndarray):
        """Features of rays hitting the triangles with vertex indices ``corners`` at the weights ``bary``.

        Args:
            corners: (m, 3) the vertex indices of each ray's hit triangle.
            bary: (m, 3) the barycentric weights of each hit.

        Returns:
            (torch.Tensor): The (m, dim) float32 features: the interpolated vertex features, or for
                RFF ``[cos 2πxB, sin 2πxB, x]`` of the interpolated point x.
        """
        import torch  # lazy: keeps torch out of `ggconv --help`

        f = torch.from_numpy(np.ascontiguousarray(self.vertex_features, dtype=np.float32))
        idx = torch.from_numpy(np.ascontiguousarray(corners, dtype=np.int64))
        w = torch.from_numpy(np.ascontiguousarray(bary, dtype=np.float32))
        x = (f[idx] * w.unsqueeze(-1)).sum(1)
        if self.frequencies is None:
            return x
        proj = (2 * math.pi * x) @ torch.from_numpy(self.frequencies.astype(np.float32))
        return torch.cat([proj.cos(), proj.sin(), x], dim=1)


def unit_range(columns: np.ndarray) -> np.ndarray:
    """Each column divided by its range ``max - min`` (INF's "standard" rescaling).

    A constant column is left as it is.

    Args:
        columns: (n, k) the columns.

    Returns:
        The (n, k) float64 rescaled columns.
    """
    c = np.asarray(columns, dtype=np.float64)
    span = c.max(axis=0) - c.min(axis=0)
    return c / np.where(span > 0, span, 1.0)


def field_mesh(vertices: np.ndarray, triangles: np.ndarray):
    """The computational mesh of a field data set's arrays, which must be one already.

    Args:
        vertices: (n_v, 3) the field data's vertices (normalized frame).
        triangles: (n_t, 3) its triangles.

    Returns:
        (ggconv.mesh.Mesh): The mesh (not normalized again), whose vertices are ``vertices`` in
            their order.

    Raises:
        GGConvError: welding would merge or move vertices (a folder that ``ggconv field-data``
            did not write).
    """
    mesh = mesh_from_arrays(
        np.asarray(vertices, dtype=np.float64),
        np.asarray(triangles, dtype=np.int64),
        name="field",
        normalize=False,
    )
    if mesh.n_vertices != len(vertices) or not np.array_equal(mesh.vertex_map, np.arange(len(vertices))):
        raise GGConvError(
            f"the field data's mesh is not a computational mesh: {len(vertices)} vertices "
            f"become {mesh.n_vertices} (or move) once welded (regenerate it with 'ggconv field-data')"
        )
    return mesh


def field_operators(mesh, embedding: str):
    """The operators of ``mesh`` that the embedding ``embedding`` is computed with.

    Args:
        mesh (ggconv.mesh.Mesh): the field data's mesh (:func:`field_mesh`).
        embedding: one of :data:`EMBEDDINGS`.

    Returns:
        (ggconv.operators.Operators | None): The operators with the embedding's weights
            (:data:`EMBEDDING_WEIGHTS`); None for ``rff`` and ``xyz``, which use none.

    Raises:
        GGConvError: an error of :func:`~ggconv.operators.build_operators`.
    """
    weights = EMBEDDING_WEIGHTS.get(embedding)
    return None if weights is None else build_operators(mesh, weights)


def _operators_of(mesh, weights: str, mesh_ops):
    """``mesh_ops`` where they are ``mesh``'s with ``weights``, built where None."""
    if mesh_ops is None:
        return build_operators(mesh, weights)
    if mesh_ops.weights_kind != weights or mesh_ops.n_vertices != mesh.n_vertices:
        raise ValueError(
            f"the embedding needs the {weights} operators of the {mesh.n_vertices}-vertex mesh, "
            f"not {mesh_ops.weights_kind} ones of {mesh_ops.n_vertices} vertices"
        )
    return mesh_ops


def lbo_eigenfunctions(
    vertices: np.ndarray, triangles: np.ndarray, ne: int, mesh_ops=None
) -> tuple[np.ndarray, np.ndarray, dict]:
    """The first ``ne`` non-constant eigenpairs of ``S φ = λ B φ`` (cotangent stiffness, lumped mass).

    INF's embedding before its rescaling, with ``vectorsᵀ B vectors = I``: ``ne + 1`` pairs by
    shift-invert Lanczos with the ``cotan-clamped`` weights, the lowest (constant) one dropped
    (docs/paper.md#mass).

    Args:
        vertices: (n_v, 3) the computational mesh's vertices.
        triangles: (n_t, 3) its triangles.
        ne: N, the number of eigenpairs.
        mesh_ops (ggconv.operators.Operators | None): the mesh's ``cotan-clamped`` operators
            (:func:`field_operators`); None (the default): built here.

    Returns:
        ``values`` (ne,), ``vectors`` (n_v, ne) and ``info`` (the eigenvalues, the dropped one, the
        solver, its time, the number of negative cotangent weights clamped, the mass).

    Raises:
        GGConvError: the arrays are not a computational mesh (welding would change them), ``ne``
            exceeds the ``n_v - 1`` non-constant eigenfunctions, or the eigensolver fails.
        ValueError: ``mesh_ops`` are not the mesh's ``cotan-clamped`` operators.
    """
    mesh = field_mesh(vertices, triangles)
    if ne + 1 > mesh.n_vertices:
        raise GGConvError(
            f"--ne {ne} exceeds the {mesh.n_vertices - 1} non-constant eigenfunctions "
            f"of the {mesh.n_vertices}-vertex mesh"
        )
    mesh_ops = _operators_of(mesh, EMBEDDING_WEIGHTS["lbo"], mesh_ops)
    pairs = lanczos_eigenpairs(mesh_ops.stiffness, ne + 1, mass=mesh_ops.mass)
    info = {
        "eigenvalues": pairs.values[1:],
        "dropped_eigenvalue": float(pairs.values[0]),
        "solver": pairs.method,
        "solver_seconds": pairs.seconds,
        "negative_cotangent_weights_clamped": mesh_ops.n_negative_weights,
        "mass": "lumped (16)",
    }
    return pairs.values[1:], pairs.vectors[:, 1:], info


def ggnn_config(kind: str, ne: int, seed: int, epochs: int | None = None):
    """The :class:`SpectralConfig` of a learned embedding (``kind`` in :data:`LEARNED`).

    Args:
        kind: ``"ggnn"`` (SpectralConfig's defaults) or ``"ggnn-paper"`` (the ``paper`` preset).
        ne: the number of functions the G-GNN learns.
        seed: the training's seed.
        epochs: the G-GNN's epochs; None (the default) keeps those of the config.

    Returns:
        (ggconv.spectral.SpectralConfig): The G-GNN's options.

    Raises:
        KeyError: ``kind`` is not in :data:`LEARNED`.
    """
    config = with_preset(SpectralConfig(ne=ne, seed=seed), LEARNED[kind])
    return config if epochs is None else replace(config, epochs=epochs)


def ggnn_eigenfunctions(
    vertices: np.ndarray,
    triangles: np.ndarray,
    config,
    *,
    progress: bool = True,
    device: str | None = "cpu",
    drop_trivial: bool = False,
    mesh_ops=None,
) -> tuple[np.ndarray, dict]:
    """Ne learned eigenfunctions: ``ggconv eigen``'s G-GNN (one parametric S-GGC layer, the loss
    (59), trained as ``config`` says) on the normalized Laplacian (robust weights), columns sorted
    by Rayleigh quotient. ``drop_trivial``: the lowest column (≈ the null vector D^1/2 1) is
    dropped and the others mapped to ``ψ = D^-1/2 φ`` (the ``ggnn`` embedding, module docstring).
    ER and EOR in ``info`` are those of the learned φ.

    Args:
        vertices: (n_v, 3) the computational mesh's vertices (normalized frame).
        triangles: (n_t, 3) its triangles.
        config (ggconv.spectral.SpectralConfig): the G-GNN's options (:func:`ggnn_config`).
        progress: show a progress bar (default True).
        device: ``"cpu"`` (the default), ``"cuda"``, or None (CUDA where available).
        drop_trivial: drop the lowest column and map the rest to ``D^-1/2 φ`` (default False).
        mesh_ops (ggconv.operators.Operators | None): the mesh's ``robust`` operators
            (:func:`field_operators`); None (the default): built here.

    Returns:
        The basis, (n_v, ne) float64, or (n_v, ne - 1) with drop_trivial; and ``info`` (the layer,
        the options, the weights, ER, EOR, the eigenvalues, the training's time and epochs).

    Raises:
        GGConvError: the arrays are not a computational mesh, or an error of the training.
        ValueError: ``mesh_ops`` are not the mesh's ``robust`` operators.
        KeyboardInterrupt: Ctrl-C interrupted the training (nothing is returned).
    """
    from ..spectral import basis_metrics, train_spectral  # lazy: imports torch
    from .eigen import order_by_rayleigh, sggc_layer  # lazy: imports torch

    mesh = field_mesh(vertices, triangles)
    mesh_ops = _operators_of(mesh, EMBEDDING_WEIGHTS["ggnn"], mesh_ops)
    run = train_spectral(
        mesh.vertices,
        mesh_ops,
        config,
        sggc_layer("sggc-param"),
        out_dir=None,
        device=device,
        progress=progress,
        description=f"G-GNN embedding (Ne {config.ne})",
    )
    basis = order_by_rayleigh(run.basis, mesh_ops, config.mass)
    found = basis_metrics(basis, mesh_ops, mesh.vertices, config.mass)
    info = {
        "layer": "sggc-param",
        "spectral_config": asdict(config),
        "weights": mesh_ops.weights_kind,
        "ER": found["ER"],
        "EOR": found["EOR"],
        "eigenvalues": found["eigenvalues"],
        "train_seconds": run.result.seconds,
        "epochs": run.result.epochs,
        "interrupted": run.result.interrupted,
    }
    if run.result.interrupted:
        raise KeyboardInterrupt
    if drop_trivial:
        degrees = np.maximum(mesh_ops.degrees, np.finfo(float).tiny)
        basis = basis[:, 1:] / np.sqrt(degrees)[:, None]
        info.update(
            eigenvalues=found["eigenvalues"][1:],
            dropped_eigenvalue=float(found["eigenvalues"][0]),
            functions="psi = D^-1/2 phi, the lowest learned phi dropped",
        )
    return basis, info


def rff_frequencies(k: int, scale: float, seed: int) -> np.ndarray:
    """``B`` (3, k), entries N(0, scale²), from a fixed generator seeded with ``seed``.

    Args:
        k: the number of frequencies.
        scale: their standard deviation σ.
        seed: the generator's seed.

    Returns:
        The (3, k) float64 frequencies.
    """
    return np.random.default_rng(seed).standard_normal((3, k)) * scale


def _embedding_key(kind: str, vertices, triangles, ne: int, seed: int, extra: dict) -> str:
    return array_fingerprint(
        f"ggconv-field-embedding-{_EMBEDDING_CACHE_VERSION}-{kind}-{ne}-{seed}-{sorted(extra.items())}",
        np.asarray(vertices, dtype=np.float64),
        np.asarray(triangles, dtype=np.int64),
    )


def compute_embedding(
    kind: str,
    vertices: np.ndarray,
    triangles: np.ndarray,
    ne: int,
    seed: int = 0,
    *,
    rff_scale: float = RFF_SCALE,
    ggnn_epochs: int | None = None,
    cache: bool = True,
    cache_dir=None,
    progress: bool = True,
    device: str | None = "cpu",
    mesh_ops=None,
) -> Embedding:
    """The ``kind`` embedding of a mesh (see the module docstring).

    ``lbo`` and ``ggnn`` are cached on disk beside the operators (``$GGCONV_CACHE_DIR`` or
    ``~/.cache/ggconv``), keyed by the mesh, N, the seed and the G-GNN's settings, so reruns do
    not retrain the G-GNN.

    Args:
        kind: one of :data:`EMBEDDINGS`.
        vertices: (n_v, 3) the computational mesh's vertices (normalized frame).
        triangles: (n_t, 3) its triangles.
        ne: N, the number of functions (RFF: the width, ``k = max(1, (N - 3) // 2)`` frequencies).
        seed: the seed of the G-GNN's training or of the RFF frequencies (default 0).
        rff_scale: σ of the RFF frequencies (default :data:`RFF_SCALE`).
        ggnn_epochs: the G-GNN's epochs; None (the default): SpectralConfig's.
        cache: read and write the on-disk cache for ``lbo`` and the G-GNN kinds (default True).
        cache_dir (str | os.PathLike | None): the cache folder; None (the default):
            ``$GGCONV_CACHE_DIR`` or ``~/.cache/ggconv``.
        progress: show the G-GNN's progress bar (default True).
        device: ``"cpu"`` (the default), ``"cuda"``, or None (CUDA where available).
        mesh_ops (ggconv.operators.Operators | None): the mesh's operators with the embedding's
            weights (:func:`field_operators`); None (the default): built where they are needed
            (``lbo`` and the G-GNN kinds, not from the cache).

    Returns:
        The :class:`Embedding`; spectral kinds rescaled by :func:`unit_range`.

    Raises:
        GGConvError: an unknown kind, N too large for the mesh, or an error of
            :func:`lbo_eigenfunctions` or :func:`ggnn_eigenfunctions`.
        ValueError: ``mesh_ops`` have other weights than the embedding's or another vertex count.
        KeyboardInterrupt: Ctrl-C interrupted the G-GNN's training.
    """

    if kind not in EMBEDDINGS:
        raise GGConvError(f"unknown embedding {kind!r}; choose one of {', '.join(EMBEDDINGS)}")
    vertices = np.asarray(vertices, dtype=np.float64)
    triangles = np.asarray(triangles, dtype=np.int64)
    n_v = len(vertices)
    if kind == "xyz":
        return Embedding(kind, vertices.astype(np.float32), info={"dim": 3})
    if kind == "rff":
        k = max(1, (ne - 3) // 2)
        freq = rff_frequencies(k, rff_scale, seed)
        return Embedding(
            kind,
            vertices.astype(np.float32),
            frequencies=freq,
            info={"dim": 2 * k + 3, "frequencies": k, "scale": rff_scale, "seed": seed},
        )
    if ne > n_v or (kind in ("lbo", "ggnn") and ne + 1 > n_v):
        raise GGConvError(f"--ne {ne} is too large for the {n_v}-vertex mesh")
    extra: dict[str, Any] = {}
    if kind in LEARNED:  # every setting of the G-GNN, so a changed default never reuses a stale basis
        drop_trivial = kind == "ggnn"  # ggnn-paper stays the paper's N raw outputs
        spectral = ggnn_config(kind, ne + drop_trivial, seed, ggnn_epochs)
        extra = {**asdict(spectral), "layer": "sggc-param", "weights": "robust"}
    name: str | None = (
        f"field-embedding-{_embedding_key(kind, vertices, triangles, ne, seed, extra)}.npz" if cache else None
    )
    cached = _cache.load(name, cache_dir) if name is not None else None
    if (
        name is not None
        and cached is not None
        and cached.get("basis", np.empty(0)).shape == (n_v, ne)
        and "eigenvalues" in cached
    ):
        basis = cached["basis"]
        info: dict[str, Any] = {
            "eigenvalues": cached["eigenvalues"],
            **{k: float(cached[k]) for k in ("ER", "EOR") if k in cached},
            "cached": str(_cache.cache_dir(cache_dir) / name),
        }
        return Embedding(kind, unit_range(basis).astype(np.float32), basis=basis, info={"dim": ne, **info})
    t0 = time.perf_counter()
    if kind == "lbo":
        values, basis, info = lbo_eigenfunctions(vertices, triangles, ne, mesh_ops)
    else:
        basis, info = ggnn_eigenfunctions(
            vertices,
            triangles,
            spectral,
            progress=progress,
            device=device,
            drop_trivial=drop_trivial,
            mesh_ops=mesh_ops,
        )
        values = info["eigenvalues"]
    info["seconds"] = time.perf_counter() - t0
    if name is not None:
        arrays = {"basis": basis, "eigenvalues": np.asarray(values)}
        _cache.save(
            name, {**arrays, **{k: np.asarray(info[k]) for k in ("ER", "EOR") if k in info}}, cache_dir
        )
    return Embedding(kind, unit_range(basis).astype(np.float32), basis=basis, info={"dim": ne, **info})


def embedding_sr(embedding: Embedding, vertices: np.ndarray, span: bool = False) -> float | None:
    """SR (27) of the embedding's basis (see :data:`SR_DEFINITION`); None for rff and xyz.

    ``span=True``: the SR of the orthogonal projection onto the span of the basis (QR), for
    every kind — the best any combination of the N functions does, so ggnn and lbo compare on
    equal terms whatever the orthonormality of the G-GNN output (its EOR).

    Args:
        embedding: the embedding.
        vertices: (n_v, 3) the normalized coordinates.
        span: project onto the span of the basis (QR) for every kind (default False).

    Returns:
        SR, or None where the embedding has no basis (rff, xyz).
    """
    if embedding.basis is None:
        return None
    basis = embedding.basis
    if span or embedding.kind != "ggnn-paper":
        basis = np.linalg.qr(basis)[0]
    return metrics.sr(vertices, metrics.reconstruct(basis, vertices))


# ----------------------------------------------------------------------------- rays
def split_rays(embedding: Embedding, triangles: np.ndarray, views) -> tuple:
    """Features (R, dim) and colours (R, 3) of all rays of ``views``, float32 torch tensors.

    Args:
        embedding: the embedding.
        triangles: (n_t, 3) the mesh's triangles.
        views (list[ggconv.tasks.field_data.FieldView]): the views (their mask pixels are the rays).

    Returns:
        The features and the colours, the views' rays one after the other; empty (0, dim) and
        (0, 3) for no views.
    """
    import torch  # lazy: keeps torch out of `ggconv --help`

    feats, cols = [], []
    for view in views:
        corners = triangles[np.asarray(view.face, dtype=np.int64)]
        feats.append(embedding.ray_features(corners, view.bary))
        cols.append(torch.from_numpy(np.ascontiguousarray(view.colors, dtype=np.float32)))
    if not feats:
        return torch.zeros((0, embedding.dim)), torch.zeros((0, 3))
    return torch.cat(feats), torch.cat(cols)


def _predict(model, x, chunk: int = 65536):
    import torch  # lazy: keeps torch out of `ggconv --help`

    with torch.no_grad():
        return (
            torch.cat([model(x[i : i + chunk]) for i in range(0, len(x), chunk)])
            if len(x)
            else x.new_zeros((0, 3))
        )


def render_view(model, embedding: Embedding, triangles: np.ndarray, view) -> np.ndarray:
    """The predicted image of ``view``: (H, W, 3) float64 in [0, 1], white background.

    The mask pixels are predicted (row-major order of ``np.flatnonzero(mask)``).

    Args:
        model (ggconv.nn.field.IntrinsicField): the trained MLP.
        embedding: the embedding it was trained on.
        triangles: (n_t, 3) the mesh's triangles.
        view (ggconv.tasks.field_data.FieldView): the view.

    Returns:
        The (H, W, 3) float64 image.
    """
    corners = triangles[np.asarray(view.face, dtype=np.int64)]
    rgb = _predict(model, embedding.ray_features(corners, view.bary)).double().numpy()
    image = np.ones(view.mask.shape + (3,))
    image.reshape(-1, 3)[np.flatnonzero(view.mask)] = rgb
    return image


def _to_uint8(image: np.ndarray) -> np.ndarray:
    return np.clip(np.round(np.asarray(image, dtype=np.float64) * 255.0), 0, 255).astype(np.uint8)


# ----------------------------------------------------------------------------- training
def check_field_data(data) -> None:
    """Refuse a field data set that ``ggconv field`` cannot train on.

    Args:
        data (ggconv.tasks.field_data.FieldData): the loaded data set.

    Raises:
        GGConvError: a split without views, a view whose hits do not fit its mask or the mesh's
            triangles, a triangle past the vertices, or training views without an object pixel.
    """
    for name in ("train", "val", "test"):
        if not data.split(name):
            raise GGConvError(f"{data.path}: the field data has no {name!r} views")
    n_v = len(data.vertices)
    for view in data.views:
        face = np.asarray(view.face)
        if face.size and (face.min() < 0 or face.max() >= len(data.triangles)):
            raise GGConvError(
                f"{data.path}: a view hits triangle {int(face.max())}, outside the mesh's "
                f"{len(data.triangles)} triangles"
            )
        if len(face) != int(np.count_nonzero(view.mask)) or np.asarray(view.bary).shape != (len(face), 3):
            raise GGConvError(f"{data.path}: a {view.split} view's hits do not match its mask")
    if np.asarray(data.triangles).size and np.asarray(data.triangles).max() >= n_v:
        raise GGConvError(f"{data.path}: a triangle indexes past the {n_v} vertices")
    if not any(np.count_nonzero(view.mask) for view in data.split("train")):
        raise GGConvError(f"{data.path}: the training views show no object pixel (no training rays)")


class _RayBatches:
    """The training rays in batches, in a new random order each epoch, and the epoch's loss so far.

    An epoch's order is drawn from the generator's state at the epoch's start; that state, the
    batches done and their summed loss are the checkpoint's (:meth:`state_dict`), so an epoch
    interrupted anywhere resumes with the same batches.

    Args:
        n_rays: the number of training rays, at least 1.
        batch_size: rays per batch (the last batch of an epoch may be smaller).
        seed: the generator's seed.
        device (torch.device): where the rays are.
    """

    def __init__(self, n_rays: int, batch_size: int, seed: int, device) -> None:
        import torch  # lazy: keeps torch out of `ggconv --help`

        self.n_rays, self.batch_size, self.device = n_rays, batch_size, device
        self.per_epoch = -(-n_rays // batch_size)
        self.generator = torch.Generator().manual_seed(seed)
        self.start = self.generator.get_state()  # at the start of the current epoch
        self.done, self.loss_sum, self.order = 0, 0.0, None
        self.rays = 0  # rays trained on in this sitting (not in the checkpoint)

    def next(self):
        """The indices of the next batch (torch.Tensor); an epoch's first batch draws its order."""
        import torch  # lazy: keeps torch out of `ggconv --help`

        if self.order is None:
            self.generator.set_state(self.start)
            self.order = torch.randperm(self.n_rays, generator=self.generator).to(self.device)
        first = self.done * self.batch_size
        return self.order[first : first + self.batch_size]

    def step_done(self, loss: float) -> float | None:
        """Count the batch of :meth:`next` as trained on, with its loss.

        Args:
            loss: the batch's loss.

        Returns:
            The epoch's mean loss where the batch was its last, else None.
        """
        self.rays += min(self.batch_size, self.n_rays - self.done * self.batch_size)
        self.done += 1
        self.loss_sum += loss
        if self.done < self.per_epoch:
            return None
        mean = self.loss_sum / self.done
        self.start, self.done, self.loss_sum, self.order = self.generator.get_state(), 0, 0.0, None
        return mean

    def state_dict(self) -> dict:
        """The generator's state at the epoch's start, the batches done and their summed loss."""
        return {"generator": self.start, "done": self.done, "loss_sum": self.loss_sum}

    def load_state_dict(self, state: dict) -> None:
        """Continue from :meth:`state_dict`'s ``state``.

        Args:
            state: a checkpoint's ``state_dict()``.

        Raises:
            ValueError: it stops more batches into an epoch than an epoch has.
            RuntimeError: its generator state is not one.
        """
        import torch  # lazy: keeps torch out of `ggconv --help`

        torch.Generator().set_state(state["generator"])
        done = int(state["done"])
        if not 0 <= done < self.per_epoch:
            raise ValueError(f"it stops {done} batches into an epoch of {self.per_epoch}")
        self.start, self.done, self.loss_sum, self.order = (
            state["generator"],
            done,
            float(state["loss_sum"]),
            None,
        )


class _BestEpoch:
    """The field's validation selection: the epoch of the lowest validation L1 loss, and its weights.

    Args:
        model (ggconv.nn.field.IntrinsicField): the MLP being trained (its initial weights are
            epoch 0's).
        x_val (torch.Tensor): the validation rays' features.
        y_val (torch.Tensor): their colours.
    """

    def __init__(self, model, x_val, y_val) -> None:
        self.model, self.x_val, self.y_val = model, x_val, y_val
        self.epoch, self.val_loss = 0, math.inf
        self.val_psnr: float | None = None
        self.weights = copy.deepcopy(model.state_dict())

    def validate(self) -> tuple[float, float]:
        """The model's validation L1 loss and PSNR (dB; inf for an exact fit)."""
        pred = _predict(self.model, self.x_val)
        l1 = float((pred - self.y_val).abs().mean())
        mse = float(((pred - self.y_val) ** 2).mean())
        return l1, (math.inf if mse == 0 else -10.0 * math.log10(mse))

    def update(self, epoch: int) -> tuple[float, float]:
        """Validate the model after ``epoch`` and keep it where its loss is the lowest so far.

        Args:
            epoch: the epochs done.

        Returns:
            Its validation L1 loss and PSNR.
        """
        self.model.eval()
        val_loss, val_psnr = self.validate()
        self.model.train()
        if val_loss < self.val_loss:
            self.epoch, self.val_loss, self.val_psnr = epoch, val_loss, val_psnr
            self.weights = copy.deepcopy(self.model.state_dict())
        return val_loss, val_psnr

    def state_dict(self) -> dict:
        """The best epoch, its validation loss and PSNR, and its weights."""
        return {
            "epoch": self.epoch,
            "val_loss": self.val_loss,
            "val_psnr": self.val_psnr,
            "state": self.weights,
        }

    def load_state_dict(self, state: dict) -> None:
        """Continue from :meth:`state_dict`'s ``state``.

        Args:
            state: a checkpoint's ``state_dict()``.

        Raises:
            KeyError: an entry is missing.
            RuntimeError: its weights do not fit the model.
        """
        copy.deepcopy(self.model).load_state_dict(state["state"])
        psnr = state["val_psnr"]
        self.epoch, self.val_loss = int(state["epoch"]), float(state["val_loss"])
        self.val_psnr, self.weights = (None if psnr is None else float(psnr)), state["state"]


@dataclass
class FieldResult:
    """What :func:`run_field` returns.

    Attributes:
        metrics: what ``metrics.json`` holds (PSNR, DSSIM, SR, the best epoch, timings, the
            history, the options; :func:`train_field`).
        model: the MLP of the best validation epoch, in eval mode.
        embedding: the embedding it was trained on.
        out_dir: the output folder.
    """

    metrics: dict
    model: IntrinsicField
    embedding: Embedding
    out_dir: Path


def train_field(
    data,
    config: FieldConfig,
    out_dir: str | Path,
    *,
    progress: bool = True,
    resume: bool = False,
    device: str | None = "cpu",
    pictures: bool = True,
    cache: bool = True,
) -> dict:
    """Fit an INF to ``data`` (a :class:`~ggconv.tasks.field_data.FieldData`) and write into
    ``out_dir``: ``metrics.json``, ``model.safetensors`` (the best epoch), ``embedding.npy`` (the
    per-vertex features the MLP saw, n_v x d0), ``test_XX.png`` and ``test_grid.png``
    (ground truth above, prediction below). Returns the metrics dict.

    :func:`run_field` for a data set alone: the embedding builds the operators it needs. The
    training is :func:`ggconv.training.train`'s, one Adam step (torch's default Adam) per
    batch: ``seconds`` is the wall time of this call (embedding, rays, training, test views);
    ``train_seconds`` adds up the training of every sitting of a resumed run. A checkpoint is
    written after every epoch; Ctrl-C stops after the current batch and the results so far are
    written; a resumed run gives the bytes of an uninterrupted one.

    Args:
        data (ggconv.tasks.field_data.FieldData): the field data set.
        config: the run's options.
        out_dir: the output folder.
        progress: show progress bars (default True).
        resume: continue from the checkpoint in ``out_dir`` (default False).
        device: ``"cpu"`` (the default), ``"cuda"``, or None (CUDA where available).
        pictures: write the test images and the grid (default True).
        cache: use the embedding cache (:func:`compute_embedding`; default True).

    Returns:
        The metrics written to metrics.json.

    Raises:
        GGConvError: an invalid option, a data set lacking a split, training rays or views that fit
            its mesh, a checkpoint that cannot be resumed, or an error of :func:`compute_embedding`.
    """
    return _fit_field(
        data,
        config,
        Path(out_dir),
        None,
        progress=progress,
        resume=resume,
        device=device,
        pictures=pictures,
        cache=cache,
    ).metrics


def _fit_field(
    data, config: FieldConfig, out_dir: Path, mesh_ops, *, progress, resume, device, pictures, cache
) -> FieldResult:
    """:func:`train_field` and :func:`run_field`, with the embedding's operators or None."""
    import torch  # lazy: keeps torch out of `ggconv --help`

    from ..nn.field import IntrinsicField  # lazy: imports torch
    from ..render import save_png  # lazy: matplotlib, ~0.5 s, out of `ggconv --help`
    from ..serialization import save_state  # lazy: imports torch

    config.validate(len(data.vertices))
    check_field_data(data)
    run_config = {k: v for k, v in asdict(config).items() if k != "epochs"}
    saved = None
    if resume:  # refused before the embedding is computed (train() reads the checkpoint again)
        saved = read_checkpoint(out_dir, CHECKPOINT_NAME, "field-checkpoint")
        check_resume_config(out_dir, saved.get("config"), run_config)
    dev = resolve_device(device)
    t_start = time.perf_counter()
    triangles = np.asarray(data.triangles, dtype=np.int64)
    embedding = compute_embedding(
        config.embedding,
        data.vertices,
        triangles,
        config.ne,
        config.seed,
        rff_scale=config.rff_scale,
        ggnn_epochs=config.ggnn_epochs,
        cache=cache,
        progress=progress,
        device=device,
        mesh_ops=mesh_ops,
    )
    embedding_seconds = time.perf_counter() - t_start
    x_train, y_train = split_rays(embedding, triangles, data.split("train"))
    x_val, y_val = split_rays(embedding, triangles, data.split("val"))
    x_train, y_train, x_val, y_val = (t.to(dev) for t in (x_train, y_train, x_val, y_val))

    torch.manual_seed(config.seed)
    model = IntrinsicField(embedding.dim, config.hidden, config.layers, config.skip).to(dev)
    batches = _RayBatches(len(x_train), config.batch_size, config.seed, dev)
    best = _BestEpoch(model, x_val, y_val)

    def loss_fn():
        idx = batches.next()
        return (model(x_train[idx]) - y_train[idx]).abs().mean(), {}

    def after_step(steps: int, loss: float, terms: dict, seconds: float) -> dict | None:
        t_epoch = time.perf_counter()
        mean = batches.step_done(loss)
        if mean is None:
            return None
        val_loss, val_psnr = best.update(steps // batches.per_epoch)
        return {
            "epoch": steps // batches.per_epoch,
            "loss": mean,
            "val_loss": val_loss,
            "val_psnr": val_psnr,
            "seconds": seconds + time.perf_counter() - t_epoch,
        }

    run = train(
        model,
        loss_fn,
        epochs=config.epochs * batches.per_epoch,
        lr=config.lr,
        out_dir=out_dir,
        resume=resume,
        checkpoint_every=batches.per_epoch,
        description=f"field {config.embedding} N={config.ne} (steps: epochs x batches)",
        progress=progress,
        config=run_config,
        fused=False,
        after_step=after_step,
        extra_state={"batches": batches, "best": best},
        checkpoint_name=CHECKPOINT_NAME,
        checkpoint_kind="field-checkpoint",
    )
    # the epoch loop of this sitting only (batches.rays counts this sitting)
    loop_seconds = run.seconds - (0.0 if saved is None else float(saved["seconds"]))
    epoch = run.epochs // batches.per_epoch
    model.load_state_dict(best.weights)
    model.eval()
    if epoch == 0:  # nothing trained: the initial network
        best.val_loss, best.val_psnr = best.validate()

    per_psnr, per_dssim, images = [], [], []
    t_render = time.perf_counter()
    for view in data.split("test"):
        image = render_view(model, embedding, triangles, view)
        truth = np.asarray(view.image, dtype=np.float64) / 255.0
        per_psnr.append(metrics.psnr(image, truth, view.mask))
        per_dssim.append(metrics.dssim(image, truth))
        images.append((_to_uint8(image), np.asarray(view.image, dtype=np.uint8)))
    render_seconds = time.perf_counter() - t_render
    seconds_total = time.perf_counter() - t_start
    result = {
        "data": str(data.path),
        "embedding": config.embedding,
        "ne": config.ne,
        "input_dim": embedding.dim,
        "psnr": {
            "mean": float(np.mean(per_psnr)),
            "per_view": per_psnr,
            "definition": "10 log10(1 / MSE) over the object pixels of each test view, colours in [0, 1]",
        },
        "dssim": {
            "mean": float(np.mean(per_dssim)),
            "per_view": per_dssim,
            "definition": "(1 - SSIM) / 2 over the whole image (white background), Gaussian SSIM "
            "sigma 1.5, K1 0.01, K2 0.03",
        },
        "sr": embedding_sr(embedding, data.vertices),
        "sr_definition": SR_DEFINITION,
        "sr_span": embedding_sr(embedding, data.vertices, span=True),
        "seconds": seconds_total,
        "embedding_seconds": embedding_seconds,
        "train_seconds": run.seconds,
        "render_seconds": render_seconds,
        # training throughput of this sitting: the whole epoch loop (steps, validation, checkpoints)
        "rays_per_second": (batches.rays / loop_seconds if batches.rays and loop_seconds > 0 else None),
        "n_train_rays": len(x_train),
        "n_val_rays": len(x_val),
        "n_views": {s: len(data.split(s)) for s in ("train", "val", "test")},
        "image_size": list(data.size),
        "epochs": epoch,
        "best_epoch": best.epoch,
        "best_val_loss": best.val_loss,
        "best_val_psnr": best.val_psnr,
        "interrupted": run.interrupted,
        "config": asdict(config),
        "embedding_info": embedding.info,
        "torch_threads": torch.get_num_threads(),
        "device": str(dev),
        "history": run.history,
    }
    save_state(
        out_dir / MODEL_NAME,
        {"state_dict": best.weights, "in_features": embedding.dim, "config": asdict(config)},
        "field-model",
    )
    save_array(out_dir / "embedding.npy", embedding.vertex_features)
    if embedding.frequencies is not None:
        save_array(out_dir / "rff_frequencies.npy", embedding.frequencies)
    if pictures and images:
        for j, (pred, _) in enumerate(images):
            save_png(out_dir / f"test_{j:02d}.png", pred)
        result["grid"] = str(save_png(out_dir / "test_grid.png", view_grid(images)))
    write_json(out_dir / "metrics.json", result)
    return FieldResult(result, model, embedding, out_dir)


def view_grid(pairs: list[tuple[np.ndarray, np.ndarray]], max_views: int = 8) -> np.ndarray:
    """Ground truth (top row) above prediction (bottom row) for up to ``max_views`` views.

    Args:
        pairs: ``(prediction, truth)`` uint8 images of one size, one pair per view.
        max_views: the most views shown, the first ones (default 8).

    Returns:
        The grid image.
    """
    pairs = pairs[:max_views]
    top = np.concatenate([t for _, t in pairs], axis=1)
    bottom = np.concatenate([p for p, _ in pairs], axis=1)
    return np.concatenate([top, bottom], axis=0)


def run_field(
    mesh: Mesh,
    mesh_ops: Operators | None,
    config: FieldConfig,
    *,
    data: FieldData,
    out: Path,
    resume: bool = False,
    device: str | None = "cpu",
    progress: bool = True,
    pictures: bool = True,
) -> FieldResult:
    """``ggconv field``: fit an INF to the views of ``data`` on its loaded mesh and write into ``out``.

    The same shape as :func:`~ggconv.tasks.cmodes.run_cmodes`: the command line loads the data,
    builds its mesh (:func:`field_mesh`) and the embedding's operators (:func:`field_operators`)
    and chooses the folder. What is written is :func:`train_field`'s.

    Args:
        mesh: the field data's mesh (:func:`field_mesh`).
        mesh_ops: its operators with the embedding's weights (:func:`field_operators`;
            docs/paper.md#normalization); None for ``rff`` and ``xyz``, which use none (for the
            others: built where the embedding is not in the cache).
        config: the options.
        data: the views, whose hits index the triangles of the data's mesh.
        out: the output folder (:func:`~ggconv.tasks._output.output_dir` chose it).
        resume: continue the run whose checkpoint is in ``out`` (default False).
        device: ``"cpu"`` (the default), ``"cuda"``, or None (CUDA where available).
        progress: show progress bars (default True).
        pictures: write the test images and the grid (default True).

    Returns:
        The :class:`FieldResult`.

    Raises:
        GGConvError: an invalid option, a data set that :func:`check_field_data` refuses, a
            checkpoint that cannot be resumed, or an error of :func:`compute_embedding`.
        ValueError: ``mesh`` is not the data's, or ``mesh_ops`` are not its operators with the
            embedding's weights.
    """
    if mesh.n_vertices != len(data.vertices) or not np.array_equal(mesh.vertices, data.vertices):
        raise ValueError("the mesh is not the field data's (field_mesh(data.vertices, data.triangles))")
    weights = EMBEDDING_WEIGHTS.get(config.embedding)
    if weights is not None and mesh_ops is not None:
        _operators_of(mesh, weights, mesh_ops)
    return _fit_field(
        data,
        config,
        Path(out),
        mesh_ops,
        progress=progress,
        resume=resume,
        device=device,
        pictures=pictures,
        cache=True,
    )

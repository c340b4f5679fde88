"""Task E (Section 8.5): mesh denoising with a G-GNN of non-parametric E-GGC layers.

* :func:`add_noise` — the degradation model (58): ``Ṽ = V + ν n`` with ``n`` the unit vertex
  normals and ``ν ~ N(0, σ²)`` one scalar per vertex, ``σ = level × mean edge length``.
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
* :func:`evaluate` — MAD, SR (27), Chamfer and Hausdorff against a clean mesh, in the noisy
  input's normalized frame (docs/paper.md#frame).

The defaults of λ, p, K and F come from ``benchmarks/search_denoise.py`` (its table is in
``benchmarks/RESULTS.md``, docs/paper.md#defaults); ``preset="paper"`` is the literal λ = 100, p = 1.8.
"""
from __future__ import annotations

import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from .. import metrics
from ..errors import GGConvError
from ..mesh.geometry import face_areas, face_normals, vertex_normals

#: the defaults chosen by benchmarks/search_denoise.py (see RESULTS.md, "Denoising defaults")
DEFAULTS = {"lam": 100.0, "p": 1.1, "K": 3, "width": 8, "lr": 1e-2}
#: Section 8.5 as printed: λ = 100, p = 1.8 (p = 1.1 is reported too), Adam with its default lr
PAPER = {"lam": 100.0, "p": 1.8, "lr": 1e-3, "stop": "epochs"}
METHODS = ("ggnn", "eggc-normals", "taubin", "bilateral")
#: what ``ggconv denoise`` runs when neither --method nor a G-GNN option is given: the method with
#: the lowest mean MAD on the tuning set (RESULTS.md: eggc-normals 6.38°, Taubin 8.07°, bilateral
#: 9.58° in "normals-search"; the G-GNN 10.26° with its stop rule in "stop-search")
DEFAULT_METHOD = "eggc-normals"
STOP_RULES = ("epochs", "discrepancy")


# ----------------------------------------------------------------------------- noise (58)
def mean_edge_length(vertices: np.ndarray, edges: np.ndarray) -> float:
    if len(edges) == 0:
        return 0.0
    return float(np.linalg.norm(vertices[edges[:, 0]] - vertices[edges[:, 1]], axis=1).mean())


def add_noise(vertices: np.ndarray, triangles: np.ndarray, edges: np.ndarray, level: float,
              rng: np.random.Generator | int | None = 0) -> np.ndarray:
    """The degradation model (58): ``Ṽ = V + ν n``, ``ν_i ~ N(0, (level × mean edge)²)``.

    One Gaussian scalar per vertex along its unit (area-weighted) normal, as in the denoising
    literature (BASELINES.md). Same vertex order; the faces are untouched.
    """
    if not level >= 0:
        raise GGConvError(f"the noise level must be >= 0, got {level}")
    rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    v = np.asarray(vertices, dtype=np.float64)
    sigma = level * mean_edge_length(v, edges)
    return v + rng.standard_normal(v.shape[0])[:, None] * sigma * vertex_normals(v, triangles)


def noise_mesh(mesh, level: float, seed: int = 0) -> np.ndarray:
    """Noisy positions of a loaded mesh, in its normalized frame (σ relative to its edges)."""
    if mesh.is_point_cloud:
        raise GGConvError("noise along normals needs a mesh with faces, not a point cloud")
    return add_noise(mesh.vertices, mesh.triangles, mesh.edges, level, seed)


def noisy_copy(mesh, level: float, seed=0):
    """A noisy copy (58) of ``mesh`` as a user would load it from a file: same faces, normalized
    in its own frame (so its operators, built by :func:`apply_model`, are the noisy mesh's)."""
    return mesh.with_positions(mesh.to_input_frame(noise_mesh(mesh, level, seed)))


def estimate_noise_level(vertices: np.ndarray, triangles: np.ndarray, edges: np.ndarray,
                         seed: int = 0) -> dict:
    """The noise of (58) estimated from the noisy mesh alone (no clean mesh): ``σ`` and the level
    ``σ / h`` (h the clean mean edge length).

    The normal component of the umbrella vector, ``r_i = n_iᵀ(v_i - mean_{j~i} v_j)``, is
    ``ν_i - mean_j ν_j`` plus a curvature term; the second difference ``q = r - mean_{j~i} r_j``
    cancels a curvature that varies smoothly, and the noise part of ``q`` is a fixed linear map of
    ν. So ``σ = MAD(q) / MAD(q of unit white noise on the same graph)`` (the MAD, 1.4826 × the
    median absolute deviation, ignores the few vertices at sharp features). Noise lengthens the
    edges (``E|e|² = h² + 2σ²`` across an edge), which is undone before dividing. Within 20% of
    the true level at 0.1-0.5 on a sphere and a cube of 6k vertices (tests/test_denoise.py); where
    many vertices lie on sharp edges or the mesh is coarse and curved, low levels read high.
    """
    import scipy.sparse as sp

    v = np.asarray(vertices, dtype=np.float64)
    n = v.shape[0]
    i = np.concatenate([edges[:, 0], edges[:, 1]])
    j = np.concatenate([edges[:, 1], edges[:, 0]])
    adjacency = sp.csr_matrix((np.ones(i.size), (i, j)), shape=(n, n))
    count = np.maximum(np.asarray(adjacency.sum(axis=1)).ravel(), 1.0)

    def second_difference(r):
        r = r - (adjacency @ r) / count
        return r - (adjacency @ r) / count

    def mad(x):
        return 1.4826 * float(np.median(np.abs(x - np.median(x))))

    r = np.einsum("ij,ij->i", vertex_normals(v, triangles), v - (adjacency @ v) / count[:, None])
    r = r - (adjacency @ r) / count
    white = np.random.default_rng(seed).standard_normal(n)
    sigma = mad(r) / mad(second_difference(white))
    lengths_sq = np.sum((v[edges[:, 0]] - v[edges[:, 1]]) ** 2, axis=1)
    lengths = np.sqrt(lengths_sq)
    h = np.sqrt(max(lengths_sq.mean() - 2 * sigma**2, 0.0)) * lengths.mean() / np.sqrt(lengths_sq.mean())
    return {"sigma": sigma, "level": sigma / h if h > 0 else float("inf"), "mean_edge_clean": h}


# ----------------------------------------------------------------------------- comparison
def load_reference(noisy, clean_source) -> tuple[np.ndarray, dict]:
    """The clean mesh's vertices in the noisy input's normalized frame (docs/paper.md#frame).

    The clean mesh must have the same vertices and faces (connectivity) as the noisy one. When
    its centroid is offset from the noisy one's by more than 1e-3 of the bounding-box diagonal
    (dmp-dragon: about 8.7 units in z), it is first translated onto it.
    """
    from ..mesh import load_mesh

    clean = load_mesh(clean_source, normalize=False)
    if clean.n_vertices != noisy.n_vertices or clean.n_input_vertices != noisy.n_input_vertices:
        raise GGConvError(f"the clean mesh has {clean.n_input_vertices} vertices, the noisy one "
                          f"{noisy.n_input_vertices}: they must have the same vertices and faces")
    if (clean.triangles.shape != noisy.triangles.shape or not np.array_equal(clean.triangles, noisy.triangles)
            or not np.array_equal(clean.vertex_map, noisy.vertex_map)):
        raise GGConvError("the clean mesh's faces differ from the noisy mesh's: MAD needs the same connectivity")
    positions = clean.vertices  # file frame (normalize=False)
    offset = noisy.vertices_input_frame().mean(0) - positions.mean(0)
    diagonal = float(np.linalg.norm(np.ptp(positions, axis=0))) or 1.0
    translated = bool(np.linalg.norm(offset) > 1e-3 * diagonal)
    if translated:
        positions = positions + offset
    info = {"clean_translated": translated, "clean_offset": offset.tolist() if translated else [0.0, 0.0, 0.0]}
    return noisy.to_normalized_frame(positions), info


def evaluate(result: np.ndarray, clean: np.ndarray, noisy: np.ndarray, triangles: np.ndarray,
             n_samples: int = 50_000) -> dict:
    """MAD (degrees) of the result and of the noisy input, SR (27), Chamfer and Hausdorff
    (divided by the clean bounding-box diagonal), all in the noisy input's normalized frame."""
    return {
        "MAD": metrics.mad(result, clean, triangles),
        "MAD_noisy": metrics.mad(noisy, clean, triangles),
        "SR": metrics.sr(clean, result),
        "chamfer": metrics.chamfer(result, triangles, clean, n_samples=n_samples),
        "hausdorff": metrics.hausdorff(result, triangles, clean, n_samples=n_samples),
        "SR_definition": metrics.SR_DEFINITION,
        "distance_definition": "chamfer: mean of the two directions' mean closest-point distances; "
                               "hausdorff: larger of the two maxima; between 50,000 area-weighted surface "
                               "samples per mesh, divided by the clean mesh's bounding-box diagonal",
    }


# ----------------------------------------------------------------------------- G-GNN
@dataclass
class DenoiseConfig:
    """Options of the G-GNN denoiser (the ``ggconv denoise --method ggnn`` flags)."""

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
    #: a cap. The default, discrepancy at 1.2, from benchmarks/search_stop.py on the tuning set
    #: (RESULTS.md, "stop-search": mean MAD 10.26° in 1,108 epochs against 10.47° in 2,000)
    stop: str = "discrepancy"
    stop_factor: float = 1.2
    #: epochs between checkpoints in the output folder (0: only at the end or on Ctrl-C)
    checkpoint_every: int = 500
    #: single instance: the network's input x^0 is this many Taubin iterations of the noisy mesh
    #: (Deep Mesh Prior's smoothed input; the target of L3 stays Ṽ); 0: x^0 = Ṽ, the paper's.
    #: benchmarks/search_ggnn_ideas.py (RESULTS.md, "ggnn-ideas"): 10 and 30 lower the tuning mean MAD
    input_taubin: int = 0
    #: single instance: weight c of Deep Mesh Prior's bilateral-normal consistency term in the loss,
    #: ``L3 + β BNC(x̂)`` with ``β = c n_v σ̂² / BNC(Ṽ)`` (the term starts at c times the residual the
    #: stop rule aims at); 0: L3 alone, the paper's. search_ggnn_ideas.py: c 10 lowers the tuning mean
    normal_weight: float = 0.0

    def validate(self) -> None:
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
    def paper(cls, **overrides) -> "DenoiseConfig":
        return replace(cls(), **{**PAPER, **overrides})


def build_model(config: DenoiseConfig):
    """``GGNN(3, F, 3, [EGGC(F, p, K, λ)] × M)``: ENC 3 -> F, M non-parametric E-GGC layers, DEC F -> 3."""
    import torch

    from ..nn import EGGC, GGNN

    torch.manual_seed(config.seed)
    layers = [EGGC(config.width, p=config.p, K=config.K, fidelity=config.lam, eps=config.eps)
              for _ in range(config.layers)]
    return GGNN(3, config.width, 3, layers)


@dataclass
class GGNNResult:
    vertices: np.ndarray      # float64, normalized frame
    seconds: float
    epochs: int
    interrupted: bool
    final_loss: float | None
    model: object
    stopped_early: bool = False       # the stop rule ended the run before config.epochs
    noise: dict | None = None         # estimate_noise_level's output, where the stop rule or BNC used it


def _threads():
    import torch

    return torch.get_num_threads()


def denoise_ggnn(mesh, mesh_ops, config: DenoiseConfig, *, out_dir: Path | None = None,
                 resume: bool = False, progress: bool = True, model=None) -> GGNNResult:
    """Single-instance G-GNN denoising: train on ``L3 = ||x̂ - Ṽ||²`` for ``config.epochs``, or
    until the discrepancy principle stops it (``config.stop``, docs/paper.md#stopping).

    The noisy ``mesh``'s vertices (normalized frame) are both ``x^0`` and the target (with
    ``config.input_taubin``, x^0 is their Taubin-smoothed copy); nothing else is read. Float32 on
    the CPU. ``model``: the network to train instead of :func:`build_model`'s (other layers, 3
    channels in and out).
    """
    import torch

    from .. import losses
    from ..training import resume_config, train

    config.validate()
    graph_op = mesh_ops.torch()
    v = torch.as_tensor(mesh.vertices, dtype=torch.float32)
    x0 = v
    if config.input_taubin:
        from ..baselines.denoise import taubin

        x0 = torch.as_tensor(taubin(mesh.vertices, mesh.triangles, iterations=config.input_taubin),
                             dtype=torch.float32)
    model = build_model(config) if model is None else model
    stop, noise, beta = None, None, 0.0
    if config.stop == "discrepancy" or config.normal_weight:
        noise = estimate_noise_level(mesh.vertices, mesh.triangles, mesh.edges)
        residual = mesh.n_vertices * noise["sigma"] ** 2
    if config.stop == "discrepancy":
        stop = lambda loss, terms: terms["L3"] <= config.stop_factor * residual  # noqa: E731
    if config.normal_weight:
        from ..operators import edge_adjacent_faces

        tri = torch.as_tensor(mesh.triangles, dtype=torch.long)
        pairs = torch.as_tensor(edge_adjacent_faces(mesh.triangles), dtype=torch.long)
        beta = config.normal_weight * residual / max(float(losses.bilateral_normal_consistency(v, tri, pairs)),
                                                     torch.finfo(torch.float32).tiny)

    def loss_fn():
        x = model(x0, graph_op)
        total, terms = losses.ggnn_loss(x, graph_op, v, 0.0, 0.0, projection=False)
        if beta:
            term = losses.bilateral_normal_consistency(x, tri, pairs)
            terms["BNC"] = float(term.detach())
            total = total + beta * term
        return total, terms

    result = train(model, loss_fn, epochs=config.epochs, lr=config.lr, out_dir=out_dir, resume=resume,
                   description="denoise", progress=progress,
                   config=resume_config(asdict(config), mesh.vertices, mesh_ops),
                   checkpoint_every=config.checkpoint_every if out_dir is not None else 0, stop=stop)
    with torch.no_grad():
        x = model(x0, graph_op).double().numpy()
    final = result.history[-1]["loss"] if result.history else None
    return GGNNResult(x, result.seconds, result.epochs, result.interrupted, final, model,
                      result.converged, noise)


# ----------------------------------------------------------------------------- E-GGC on face normals
#: chosen by benchmarks/search_normals.py on the tuning set (RESULTS.md, "normals-search", with
#: unit weights); ``smooth`` "auto" (:data:`AUTO_SMOOTH`) and the length weights by
#: benchmarks/search_smooth.py ("smooth-search")
NORMAL_DEFAULTS = {"p": 1.01, "lam": 3.0, "K": 10, "rounds": 10, "eps": 1e-3, "vertex_iterations": 20,
                   "smooth": "auto", "dual_weights": "length"}
DUAL_WEIGHTS = ("unit", "length")
#: ``smooth="auto"``: where the filtered mesh's Gauss-map spread exceeds ``spread``, the noisy mesh
#: filtered again at exponent ``curved_p`` for ``curved_rounds`` rounds (unless those are the
#: config's own), then Taubin iterations until the residual is white (:func:`whitest_taubin`);
#: elsewhere ``flat_rounds`` more filter rounds on the dual graph with range weights of width
#: ``range_sigma`` (docs/paper.md#normal-filtering); chosen on the extended tuning set
AUTO_SMOOTH = {"spread": 0.166, "curved_p": 1.8, "curved_rounds": 5, "flat_rounds": 60, "range_sigma": 0.2}


def triangle_edges(triangles: np.ndarray) -> np.ndarray:
    """The unique undirected edges (i < j) of a triangle list."""
    from ..mesh.polygons import unique_rows

    sides = np.sort(np.asarray(triangles, dtype=np.int64)[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    return unique_rows(sides)[0]


def residual_whiteness(noisy: np.ndarray, result: np.ndarray, edges: np.ndarray) -> float:
    """The correlation across edges of the residual ``r = noisy - result`` (one 3-vector per
    vertex, its mean removed): ``ρ = 2 Σ_(i,j) r_i·r_j / Σ_(i,j) (|r_i|² + |r_j|²)``, in [-1, 1].
    Noise of (58) is independent per vertex, so the residual of a good denoiser is white (ρ ≈ 0);
    too little smoothing leaves ``r`` the noise minus its own local mean (ρ < 0), too much puts
    the shape's features into it (ρ > 0) (docs/paper.md#normal-filtering). NaN where the
    residual is zero. Reads no clean mesh."""
    r = np.asarray(noisy, dtype=np.float64) - np.asarray(result, dtype=np.float64)
    r -= r.mean(axis=0)
    i, j = edges[:, 0], edges[:, 1]
    power = float(np.sum(r[i] ** 2) + np.sum(r[j] ** 2))
    return 2.0 * float(np.einsum("ij,ij->", r[i], r[j])) / power if power > 0 else float("nan")


def whitest_taubin(start: np.ndarray, noisy: np.ndarray, triangles: np.ndarray,
                   max_iterations: int = 1000) -> tuple[np.ndarray, int, float]:
    """Taubin iterations from ``start`` (λ 0.5, μ 0.53, two at a time) until the residual
    against ``noisy`` turns white: the first even count at which :func:`residual_whiteness`
    reaches 0, or the count before it where that is closer to 0 — the residual whiteness
    principle (docs/paper.md#normal-filtering). Returns the positions, the count and its ρ;
    stops at ``max_iterations``. The same positions as ``taubin(start, iterations=count)``."""
    import trimesh
    import trimesh.smoothing

    mesh = trimesh.Trimesh(vertices=np.array(start, dtype=np.float64), faces=np.asarray(triangles), process=False)
    operator = trimesh.smoothing.laplacian_calculation(mesh)
    edges = triangle_edges(triangles)
    x, count = np.asarray(mesh.vertices, dtype=np.float64).copy(), 0
    rho = residual_whiteness(noisy, x, edges)
    while not rho >= 0 and count < max_iterations:     # NaN: no residual yet
        before = (x, rho)
        mesh = trimesh.smoothing.filter_taubin(mesh, lamb=0.5, nu=0.53, iterations=2, laplacian_operator=operator)
        x, count = np.asarray(mesh.vertices, dtype=np.float64).copy(), count + 2
        rho = residual_whiteness(noisy, x, edges)
        if rho >= 0 and -before[1] < rho:
            return before[0], count - 2, before[1]
    return x, count, rho


def gauss_map_spread(vertices: np.ndarray, triangles: np.ndarray, cells: int = 2000, share: float = 0.8) -> float:
    """The fraction of ``cells`` equal cells of the unit sphere (a Fibonacci point set, each face
    in the cell of its nearest point) needed to hold ``share`` of the surface area, by the unit
    face normals: small where a few planes and cylinders carry the area (CAD shapes), large where
    the normals cover the sphere (organic shapes, and heavy leftover noise). Reads only ``vertices``."""
    area = face_areas(vertices, triangles)
    normals = face_normals(vertices, triangles)
    i = np.arange(cells) + 0.5
    polar, azimuth = np.arccos(1 - 2 * i / cells), np.pi * (1 + 5**0.5) * i
    points = np.stack([np.cos(azimuth) * np.sin(polar), np.sin(azimuth) * np.sin(polar), np.cos(polar)], 1)
    # nearest cell point = largest dot product on the unit sphere; a k-d tree keeps memory O(F)
    # (the dense F x cells product is 18 GB at a million faces)
    from scipy.spatial import cKDTree

    cell = cKDTree(points).query(normals)[1]
    mass = np.sort(np.bincount(cell, weights=area, minlength=cells))[::-1]
    total = mass.sum()
    if not total > 0:
        return 0.0
    return float(np.searchsorted(np.cumsum(mass) / total, share) + 1) / cells


@dataclass
class NormalFilterConfig:
    """Options of ``--method eggc-normals`` (docs/paper.md#normal-filtering)."""

    p: float = NORMAL_DEFAULTS["p"]
    lam: float = NORMAL_DEFAULTS["lam"]
    K: int = NORMAL_DEFAULTS["K"]
    #: filter-then-update rounds, each from the normals of the previous round's vertices
    rounds: int = NORMAL_DEFAULTS["rounds"]
    eps: float = NORMAL_DEFAULTS["eps"]
    vertex_iterations: int = NORMAL_DEFAULTS["vertex_iterations"]
    #: Taubin iterations after the last round, or "auto" (:data:`AUTO_SMOOTH`)
    smooth: int | str = NORMAL_DEFAULTS["smooth"]
    #: the dual graph's weights: "unit", or "length" (each pair of faces by the length of the
    #: edge they share, the discrete total variation on the surface: docs/paper.md#normal-filtering)
    dual_weights: str = NORMAL_DEFAULTS["dual_weights"]

    def validate(self) -> None:
        if not 1 < self.p <= 2:
            raise GGConvError(f"--eggc-p must satisfy 1 < p <= 2 (E-GGC), got {self.p}")
        if not self.lam > 0:
            raise GGConvError(f"--eggc-lam must be positive, got {self.lam}")
        if self.K < 1:
            raise GGConvError(f"--eggc-iters must be >= 1, got {self.K}")
        if self.rounds < 1:
            raise GGConvError(f"--eggc-rounds must be >= 1, got {self.rounds}")
        if not self.eps > 0:
            raise GGConvError(f"--eggc-eps must be positive, got {self.eps}")
        if self.vertex_iterations < 0:
            raise GGConvError(f"--vertex-iters must be >= 0, got {self.vertex_iterations}")
        if self.smooth != "auto" and not (isinstance(self.smooth, int) and self.smooth >= 0):
            raise GGConvError(f"--eggc-smooth must be 'auto' or an integer >= 0, got {self.smooth!r}")
        if self.dual_weights not in DUAL_WEIGHTS:
            raise GGConvError(f"unknown --eggc-weights {self.dual_weights!r}; choose one of {', '.join(DUAL_WEIGHTS)}")


def normal_filter_rounds(vertices: np.ndarray, triangles: np.ndarray, config: NormalFilterConfig, count: int,
                         range_sigma: float = 0.0) -> np.ndarray:
    """``count`` rounds of eggc-normals from ``vertices``: the E-GGC layer (49) on the dual graph
    acting on the face normals, renormalized, then the vertex update. ``config.dual_weights``
    "length" weights the dual edge between faces f, g by the length of their shared edge in the
    round's starting mesh (over the mean); ``range_sigma`` > 0 multiplies in ``exp(-|n_f - n_g|² /
    2σ²)`` of the round's starting normals (bilateral filtering's range weight), so the flow no
    longer mixes across creases."""
    import torch

    from ..baselines.denoise import vertex_update
    from ..nn import functional as F
    from ..operators import GraphOperator, dual_graph_laplacian, edge_adjacent_faces, shared_edge_lengths

    x = np.asarray(vertices, dtype=np.float64)
    by_length = config.dual_weights == "length"
    fixed = range_sigma == 0 and not by_length          # one operator for every round
    pairs = None if fixed else edge_adjacent_faces(triangles)
    graph_op = GraphOperator(dual_graph_laplacian(triangles), dtype=torch.float64) if fixed else None
    for _ in range(count):
        start = face_normals(x, triangles)
        if not fixed:
            weights = np.ones(len(pairs))
            if by_length:
                length = shared_edge_lengths(x, triangles, pairs)
                weights = length / length.mean()
            if range_sigma > 0:
                weights = weights * np.exp(-np.sum((start[pairs[:, 0]] - start[pairs[:, 1]]) ** 2, axis=1)
                                           / (2 * range_sigma**2))
            # the analytic bound ||L|| <= 2: a Lanczos solve per round would cost more than the round
            graph_op = GraphOperator(dual_graph_laplacian(triangles, weights, pairs), norm_bound=2.0, dtype=torch.float64)
        y = torch.from_numpy(start)
        with torch.no_grad():
            filtered = F.eggc(y, graph_op, config.lam, config.p, config.K, y=y, eps=config.eps).numpy()
        norm = np.linalg.norm(filtered, axis=1, keepdims=True)
        x = vertex_update(x, triangles, np.divide(filtered, norm, out=start.copy(), where=norm > 0),
                          config.vertex_iterations)
    return x


def filter_normals_eggc(vertices: np.ndarray, triangles: np.ndarray, config: NormalFilterConfig,
                        info: dict | None = None) -> np.ndarray:
    """E-GGC on the dual graph of faces, acting on the face normals, then the vertex update.

    The non-parametric E-GGC layer (49) — K iterations, fidelity λ to the noisy normals, p close
    to 1 (a total-variation flow that keeps sharp creases) — on the unit normals of the noisy
    faces over :func:`~ggconv.operators.dual_graph_laplacian`; the filtered normals are
    renormalized and the vertices moved to fit them (Sun et al. 2007,
    :func:`ggconv.baselines.denoise.vertex_update`). With ``rounds`` > 1 the filter starts again
    from the normals of the updated vertices (:func:`normal_filter_rounds`). Then ``smooth``
    Taubin iterations; "auto" smooths (:data:`AUTO_SMOOTH`) only where :func:`gauss_map_spread`
    of the filtered mesh is large — a TV flow leaves false creases on curved surfaces, which the
    smoothing removes; there the noisy mesh may first be filtered again at another p and rounds,
    then smoothed until its residual is white (:func:`whitest_taubin`) — and elsewhere, where the
    creases of a piecewise-flat shape are worth keeping, runs more rounds with range weights,
    which straighten them. ``info``, if given, receives the spread, then the iterations and the
    residual's whiteness (curved) or the extra rounds (flat) used. Float64; reads the noisy mesh only.
    """
    from ..baselines.denoise import taubin

    config.validate()
    x = normal_filter_rounds(vertices, triangles, config, config.rounds)
    record = {"smooth_iterations": config.smooth, "extra_rounds": 0}
    if config.smooth != "auto":
        x = taubin(x, triangles, iterations=config.smooth) if config.smooth else x
    else:
        record["gauss_map_spread"] = spread = gauss_map_spread(x, triangles)
        if spread > AUTO_SMOOTH["spread"]:        # curved: refilter (at another p), then smooth until white
            curved = (AUTO_SMOOTH["curved_p"], AUTO_SMOOTH["curved_rounds"])
            if curved != (config.p, config.rounds):
                x = normal_filter_rounds(vertices, triangles, replace(config, p=curved[0]), curved[1])
                record.update(refiltered_p=curved[0], refiltered_rounds=curved[1])
            x, record["smooth_iterations"], record["residual_whiteness"] = whitest_taubin(x, vertices, triangles)
        else:                                     # flat: more rounds with range weights
            record.update(smooth_iterations=0, extra_rounds=AUTO_SMOOTH["flat_rounds"])
            x = normal_filter_rounds(x, triangles, config, AUTO_SMOOTH["flat_rounds"], AUTO_SMOOTH["range_sigma"])
    if info is not None:
        info.update(record)
    return x


def infer(model, vertices: np.ndarray, mesh_ops) -> np.ndarray:
    """One forward pass of a trained model on new noisy vertices (normalized frame)."""
    import torch

    model.eval()
    with torch.no_grad():
        return model(torch.as_tensor(vertices, dtype=torch.float32), mesh_ops.torch()).double().numpy()


def apply_model(model, noisy, *, cache: bool = True) -> np.ndarray:
    """Multiple-instance inference as a user gets it: the operators and the frame are the noisy
    mesh's own (nothing from a clean mesh). Returns the denoised vertices in ``noisy``'s
    normalized frame. ``ggconv denoise NOISY --model M``, the test copies of
    :func:`train_multiple` and the benchmark all go through here."""
    from ..operators import build_operators

    return infer(model, noisy.vertices, build_operators(noisy, cache=cache))


def _check_multiple_options(config: DenoiseConfig, copies: int, levels, test_copies: int) -> None:
    config.validate()
    if config.input_taubin:
        raise GGConvError("--input-taubin applies to the single-instance G-GNN ('ggconv denoise'), not to denoise-train")
    if config.normal_weight:
        raise GGConvError("--normal-weight applies to the single-instance G-GNN ('ggconv denoise'), not to denoise-train")
    lo, hi = levels
    if not 0 <= lo <= hi:
        raise GGConvError(f"--levels must be LO:HI with 0 <= LO <= HI, got {lo}:{hi}")
    if copies < 1 or test_copies < 0:
        raise GGConvError(f"--copies must be >= 1 (and --test-copies >= 0), got {copies} ({test_copies})")


def train_multiple(meshes, config: DenoiseConfig, *, copies: int = 100, levels=(0.1, 0.5),
                   test_copies: int = 20, seed: int = 0, progress: bool = True) -> dict:
    """Multiple-instance training (Section 8.5) on noisy copies (58) of ``meshes`` (one mesh or a list).

    ``copies`` noisy copies with levels uniform in ``levels``, the meshes taken in turn; one
    epoch is one Adam step per copy (in a shuffled order), each on ``L3 = ||x̂(Ṽ_c) - Ṽ_c||²`` —
    only the noisy copies enter the loss. Each copy is what a user would load
    (:func:`noisy_copy`): its own frame and its own operators, as at inference. The GGC layers
    take the operator as an argument, so one network serves every mesh. Then MAD on
    ``test_copies`` further draws (another random stream, the meshes in turn), denoised by
    :func:`apply_model`. Returns ``{"model", "train_seconds", "test": [...], ...}``.
    """
    import torch

    from ..operators import build_operators

    _check_multiple_options(config, copies, levels, test_copies)
    lo, hi = levels
    meshes = list(meshes) if isinstance(meshes, (list, tuple)) else [meshes]
    rng = np.random.default_rng(seed)
    train_levels = rng.uniform(lo, hi, copies)
    train_set = []
    for c, lv in enumerate(train_levels):
        copy = noisy_copy(meshes[c % len(meshes)], lv, rng)
        train_set.append((torch.as_tensor(copy.vertices, dtype=torch.float32),
                          build_operators(copy, cache=False).torch()))
    model = build_model(config)
    optimizer = torch.optim.Adam(model.parameters(), lr=config.lr)
    from tqdm.auto import tqdm

    order_rng = np.random.default_rng(seed + 1)
    t0 = time.perf_counter()
    bar = tqdm(total=config.epochs * copies, desc="denoise-train", unit="step", disable=not progress,
               leave=False, mininterval=0.5)
    interrupted, epochs_done, last = False, 0, None
    try:
        for _ in range(config.epochs):
            for c in order_rng.permutation(copies):
                v, graph_op = train_set[c]
                optimizer.zero_grad(set_to_none=True)
                loss = (model(v, graph_op) - v).pow(2).sum()
                if not torch.isfinite(loss):
                    raise GGConvError("the loss became non-finite; try a smaller --lr")
                loss.backward()
                optimizer.step()
                last = float(loss.detach())
                bar.update(1)
            epochs_done += 1
            bar.set_postfix(L3=f"{last:.3g}", refresh=False)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        bar.close()
    train_seconds = time.perf_counter() - t0
    test_rng = np.random.default_rng(seed + 2)
    tests = []
    for c, lv in enumerate(test_rng.uniform(lo, hi, test_copies)):
        mesh = meshes[c % len(meshes)]
        noisy = noisy_copy(mesh, lv, test_rng)
        clean = noisy.to_normalized_frame(mesh.vertices_input_frame())  # for scoring only
        t = time.perf_counter()
        out = apply_model(model, noisy, cache=False)
        seconds = time.perf_counter() - t
        tests.append({"mesh": mesh.name, "level": float(lv),
                      "MAD_noisy": metrics.mad(noisy.vertices, clean, mesh.triangles),
                      "MAD": metrics.mad(out, clean, mesh.triangles), "seconds": seconds})
    return {"model": model, "train_seconds": train_seconds, "epochs": epochs_done,
            "interrupted": interrupted, "final_loss": last, "train_levels": train_levels.tolist(),
            "test": tests}


# ----------------------------------------------------------------------------- model files
MODEL_KIND = "denoise-model"
_MODEL_FILE = "a model written by 'ggconv denoise-train'"
_RETRAIN = "train one with 'ggconv denoise-train CLEAN... --model MODEL.safetensors'"


def save_model(path: Path, model, config: DenoiseConfig, meshes, extra: dict) -> Path:
    """MODEL (a :mod:`ggconv.serialization` file: data only) of a denoiser trained on ``meshes``
    (one mesh or a list)."""
    from ..serialization import save_state

    meshes = list(meshes) if isinstance(meshes, (list, tuple)) else [meshes]
    # a model of one mesh keeps that mesh's connectivity (the paper's setting, checked at
    # inference); a model of several is meant for any mesh
    single = meshes[0] if len(meshes) == 1 else None
    state = {"state_dict": model.state_dict(), "config": asdict(config),
             "n_vertices": single.n_vertices if single else None,
             "triangles": np.asarray(single.triangles) if single else None, "meshes": [m.name for m in meshes],
             **extra}
    return save_state(path, state, MODEL_KIND)


def load_model(path, mesh):
    """The denoiser of the model file ``path`` and its configuration, for ``mesh``.

    The file is data only (:func:`ggconv.serialization.load_state`); its configuration is checked
    as the command line's would be, and the network it describes is compared with the weights in
    the file before any of it is allocated (a file cannot make ggconv build a network larger
    than the weights it holds).

    Raises:
        GGConvError: the file is missing, foreign, damaged or inconsistent, or was trained on a
            mesh with other connectivity than ``mesh``.
    """
    import torch

    from ..serialization import load_state

    path = Path(path)
    if not path.is_file():
        raise GGConvError(f"{path}: no such model file")
    state = load_state(path, MODEL_KIND, what=_MODEL_FILE, remedy=_RETRAIN)
    try:
        config = DenoiseConfig(**state["config"])
        config.validate()
        with torch.device("meta"):   # shapes only, nothing allocated
            expected = {k: tuple(v.shape) for k, v in build_model(config).state_dict().items()}
        weights = state["state_dict"]
        if {k: tuple(v.shape) for k, v in weights.items()} != expected:
            raise ValueError("its weights are not those of the network its configuration describes")
        n_vertices, triangles = state["n_vertices"], state["triangles"]
    except (KeyError, TypeError, ValueError, AttributeError, GGConvError) as exc:
        raise GGConvError(f"{path}: not {_MODEL_FILE} ({exc})") from None
    if n_vertices is not None and (n_vertices != mesh.n_vertices
                                   or not np.array_equal(triangles, mesh.triangles)):
        raise GGConvError(f"{path} was trained on a mesh with other vertices or faces "
                          f"({n_vertices} vertices; this one has {mesh.n_vertices}); a model "
                          f"trained on several meshes applies to any")
    model = build_model(config)
    model.load_state_dict(weights)
    return model, config


# ----------------------------------------------------------------------------- workflows (CLI)
def run_noise(clean_source, level: float, out, seed: int = 0) -> Path:
    """``ggconv noise``: write a noisy copy (58) in the input's frame, vertex order and faces."""
    from ..mesh import load_mesh, write_obj

    if not level >= 0:
        raise GGConvError(f"--level must be >= 0, got {level}")
    out = Path(out)
    if out.suffix.lower() != ".obj":
        raise GGConvError(f"--out must be an .obj file, got {out}")
    mesh = load_mesh(clean_source)
    noisy = noise_mesh(mesh, level, seed)
    return write_obj(out, mesh.to_input_frame(noisy), mesh.polygons)


def _method_params(method: str, args: dict) -> dict:
    from ..baselines.denoise import BILATERAL_DEFAULTS, TAUBIN_DEFAULTS

    if method == "taubin":
        params = {**TAUBIN_DEFAULTS, **{k: v for k, v in args.items() if k in TAUBIN_DEFAULTS and v is not None}}
    elif method == "bilateral":
        params = {**BILATERAL_DEFAULTS,
                  **{k: v for k, v in args.items() if k in BILATERAL_DEFAULTS and v is not None}}
    elif method == "eggc-normals":
        params = asdict(NormalFilterConfig(**{k: v for k, v in args.items()
                                              if k in NORMAL_DEFAULTS and v is not None}))
    else:
        params = {}
    return params


def resolve_method(method: str | None, *, ggnn_options: bool) -> str:
    """``method``, or, when None, ``ggnn`` where G-GNN options (a model, a config) were given and
    :data:`DEFAULT_METHOD` otherwise."""
    if method is None:
        return "ggnn" if ggnn_options else DEFAULT_METHOD
    if method not in METHODS:
        raise GGConvError(f"unknown --method {method!r}; choose one of {', '.join(METHODS)}")
    return method


def run_denoise(noisy_source, *, method: str | None = None, config: DenoiseConfig | None = None,
                model_path=None, clean=None, out=None, params: dict | None = None,
                pictures: bool = True, progress: bool = True, resume: bool = False,
                overwrite: bool = False) -> tuple[Path, dict]:
    """``ggconv denoise``: denoise one mesh, write ``denoised.obj`` and ``metrics.json``.

    ``method`` None: :func:`resolve_method` (the G-GNN where ``model_path`` or ``config`` is given)."""
    from ..baselines import denoise as classical
    from ..mesh import load_mesh, write_obj
    from ..operators import build_operators
    from ._output import output_dir, save_array, write_json

    method = resolve_method(method, ggnn_options=model_path is not None or config is not None)
    if method != "ggnn" and model_path is not None:
        raise GGConvError("--model applies to --method ggnn only")
    config = config or DenoiseConfig()
    if method == "ggnn":
        config.validate()
    mesh = load_mesh(noisy_source)
    if mesh.is_point_cloud:
        raise GGConvError(f"{noisy_source}: a point cloud; denoising needs a mesh with faces")
    reference, ref_info = (load_reference(mesh, clean) if clean is not None else (None, {}))
    out_dir = output_dir(out, "denoise", mesh.name, resume=resume, overwrite=overwrite)
    record: dict = {"input": str(noisy_source), "method": method, "n_vertices": mesh.n_vertices,
                    "n_triangles": mesh.n_triangles}
    t0 = time.perf_counter()
    if method == "ggnn":
        if model_path is not None:
            model, config = load_model(model_path, mesh)
            t0 = time.perf_counter()
            result = apply_model(model, mesh)
            record.update(mode="multiple instance (inference)", model=str(model_path), epochs=0)
        else:
            mesh_ops = build_operators(mesh)
            run = denoise_ggnn(mesh, mesh_ops, config, out_dir=out_dir, resume=resume, progress=progress)
            result = run.vertices
            record.update(mode="single instance", epochs=run.epochs, interrupted=run.interrupted,
                          final_loss=run.final_loss, stopped_early=run.stopped_early)
            if run.noise is not None:
                record["noise_estimate"] = run.noise
        record["config"] = asdict(config)
        record["torch_threads"] = _threads()
    else:
        params = _method_params(method, params or {})
        if method == "taubin":
            result = classical.taubin(mesh.vertices, mesh.triangles, **params)
        elif method == "eggc-normals":
            info: dict = {}
            result = filter_normals_eggc(mesh.vertices, mesh.triangles, NormalFilterConfig(**params), info)
            record.update(info)
        else:
            result = classical.bilateral(mesh.vertices, mesh.triangles, **params)
        record.update(params=params, epochs=0)
    record["seconds"] = time.perf_counter() - t0
    if reference is not None:
        record.update(evaluate(result, reference, mesh.vertices, mesh.triangles))
        record.update(ref_info, clean=str(clean))
    write_obj(out_dir / "denoised.obj", mesh.to_input_frame(result), mesh.polygons)
    if not np.array_equal(mesh.vertex_map, np.arange(mesh.n_input_vertices)):
        save_array(out_dir / "vertex_map.npy", mesh.vertex_map)
        record["vertex_map"] = ("denoised.obj holds the computational mesh; vertex_map.npy maps the "
                                "file's vertices to its rows (-1: dropped)")
    if pictures:
        record["picture"] = _picture(out_dir / "denoise.png", mesh, result, reference, record)
    write_json(out_dir / "metrics.json", record)
    return out_dir, record


def _picture(path: Path, mesh, result, reference, record) -> str | None:
    try:
        from ..render import render_meshes, save_png
    except ImportError:
        return None
    sets, captions = [mesh.vertices, result], ["noisy", f"denoised ({record['method']})"]
    if reference is not None:
        captions = [f"noisy, MAD {record['MAD_noisy']:.2f}°", f"{record['method']}, MAD {record['MAD']:.2f}°"]
        sets.append(reference)
        captions.append("clean")
    try:
        image = render_meshes(sets, mesh.triangles, captions=captions)
        save_png(path, image)
    except GGConvError:
        raise
    except Exception as exc:  # noqa: BLE001 - a picture must never cost the result
        return f"not written: {exc.__class__.__name__}: {exc}"
    return str(path)


def clean_sources(sources) -> list[Path | str]:
    """The mesh files of ``sources``: files (and ``builtin:NAME``) as given, folders expanded to the
    mesh files directly inside them (sorted), and to ``*/clean.obj`` for a folder of noisy/clean pairs."""
    from ..mesh import SUPPORTED_EXTENSIONS

    files: list[Path] = []
    for source in [sources] if isinstance(sources, (str, Path)) else sources:
        if str(source).startswith("builtin:"):
            files.append(str(source))    # a shape generated in code, as load_mesh takes it
            continue
        source = Path(source)
        if source.is_dir():
            found = sorted(p for p in source.iterdir() if p.is_file() and p.suffix.lower() in SUPPORTED_EXTENSIONS)
            found = found or sorted(source.glob("*/clean.obj"))
            if not found:
                raise GGConvError(f"{source}: no mesh files in this folder")
            files.extend(found)
        else:
            files.append(source)
    return files


def run_denoise_train(clean_source, *, model_path, copies: int = 100, levels=(0.1, 0.5),
                      config: DenoiseConfig | None = None, test_copies: int = 20, seed: int = 0,
                      progress: bool = True) -> tuple[Path, dict]:
    """``ggconv denoise-train``: multiple-instance training on one clean mesh or several
    (:func:`clean_sources`: files and folders); writes MODEL and MODEL.json."""
    from ..mesh import load_mesh
    from ._output import write_json

    config = config or DenoiseConfig(epochs=50)
    _check_multiple_options(config, copies, levels, test_copies)   # before any mesh is read
    model_path = Path(model_path)
    if model_path.suffix != ".safetensors":
        raise GGConvError(f"--model must end in .safetensors (a model file holds data only, not a pickle), "
                          f"got {model_path}")
    sources = clean_sources(clean_source)
    meshes = []
    for source in sources:
        mesh = load_mesh(source)
        if mesh.is_point_cloud:
            raise GGConvError(f"{source}: a point cloud; denoising needs a mesh with faces")
        meshes.append(mesh)
    out = train_multiple(meshes, config, copies=copies, levels=levels, test_copies=test_copies,
                         seed=seed, progress=progress)
    model = out.pop("model")
    save_model(model_path, model, config, meshes, {"levels": list(levels), "copies": copies})
    tests = out["test"]
    record = {"clean": [str(p) for p in sources] if len(sources) > 1 else str(sources[0]), "copies": copies,
              "levels": list(levels), "config": asdict(config),
              **out, "seconds": out["train_seconds"],
              "MAD_test_mean": float(np.mean([t["MAD"] for t in tests])) if tests else None,
              "MAD_noisy_test_mean": float(np.mean([t["MAD_noisy"] for t in tests])) if tests else None,
              "inference_seconds_mean": float(np.mean([t["seconds"] for t in tests])) if tests else None,
              "torch_threads": _threads()}
    json_path = write_json(model_path.with_suffix(".json"), record)
    return json_path, record

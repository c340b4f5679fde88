"""The learned normal filter (``--method learned``): the E-GGC normal filter made trainable.

A G-GNN on the dual graph of faces whose rounds are parametric E-GGC layers: each round filters
the face normals of the current vertices with its own exponent p, per-face fidelity λ and range
width σ (bilateral filtering's range weight on the dual edges), then moves the vertices to the
filtered normals (the fixed vertex update); a learned Taubin finish ends it. The round's
parameters are functions of features the network reads from the noisy mesh alone — the
estimated noise level, the Gauss-map spread and per-face spreads of the pre-filtered normals —
so the branch rules of ``--eggc-smooth auto`` become learned weights. It is trained by
:func:`train_learned_filter` on pairs of independent noisy copies (58) of many meshes
(Noise2Noise: no clean mesh enters the loss), or on noisy → clean pairs (the supervised
variant). Docs/paper.md#learned-filter.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
import torch

from .. import training
from ..errors import GGConvError
from ..mesh.geometry import face_areas, face_normals
from ..operators import edge_adjacent_faces
from ..serialization import load_state, save_state
from .learned_config import (
    DEFAULT_MODEL,
    FACE_FEATURES,
    GLOBAL_FEATURES,
    MODEL_KIND,
    FilterTrainConfig,
    LearnedFilterConfig,
)
from .noise import add_noise, estimate_noise_level
from .normal_filter import residual_whiteness, spread_of_normals, triangle_edges

#: a branch's weight below which it is skipped (in training too: no gradient reopens it there)
GATE_OFF = 0.01
_MODEL_FILE = "a learned filter written by 'ggconv denoise-train'"
_RETRAIN = "train one with 'ggconv denoise-train CLEAN... --model MODEL.safetensors'"


class MeshStructure:
    """A mesh's connectivity as torch index tensors, built once and shared by every noisy copy.

    Args:
        triangles: (n_t, 3) vertex indices of the triangles.
        n_vertices: the number of vertices.

    Attributes:
        triangles (torch.Tensor): (n_t, 3) int64.
        pairs (torch.Tensor): (P, 2) the dual edges, faces that share an edge
            (:func:`~ggconv.operators.edge_adjacent_faces`).
        shared (torch.Tensor): (P, 2) the vertices of the edge each pair shares.
        edges (torch.Tensor): (E, 2) the mesh's unique edges (for the Taubin finish).
        vertex_faces (torch.Tensor): (n_v,) the number of faces at each vertex, at least 1.
        vertex_degree (torch.Tensor): (n_v,) the number of edges at each vertex, at least 1.
    """

    def __init__(self, triangles: np.ndarray, n_vertices: int):
        t = np.asarray(triangles, dtype=np.int64)
        pairs = edge_adjacent_faces(t)
        first, second = t[pairs[:, 0]], t[pairs[:, 1]]
        on_second = (first[:, :, None] == second[:, None, :]).any(axis=2)
        corners = np.argsort(~on_second, axis=1, kind="stable")[:, :2]
        edges = triangle_edges(t)
        self.n_vertices, self.n_faces = int(n_vertices), int(t.shape[0])
        self.triangles = torch.from_numpy(t)
        self.pairs = torch.from_numpy(pairs)
        self.shared = torch.from_numpy(np.take_along_axis(first, corners, axis=1))
        self.edges = torch.from_numpy(edges)
        self.vertex_faces = torch.from_numpy(
            np.maximum(np.bincount(t.ravel(), minlength=n_vertices), 1).astype(np.float64)
        )
        self.vertex_degree = torch.from_numpy(
            np.maximum(np.bincount(edges.ravel(), minlength=n_vertices), 1).astype(np.float64)
        )


def _scatter(values: torch.Tensor, index: torch.Tensor, n: int) -> torch.Tensor:
    return values.new_zeros((n, *values.shape[1:])).index_add_(0, index, values)


def area_normals_t(x: torch.Tensor, triangles: torch.Tensor) -> torch.Tensor:
    """``(x_1 - x_0) × (x_2 - x_0)`` per face: twice the area times the unit normal, differentiable.

    Bilinear in the positions with no squared term of one vertex, so for noise independent across
    vertices with zero mean its expectation is the clean mesh's: a Noise2Noise target for normals
    (docs/paper.md#learned-filter).
    """
    return torch.linalg.cross(
        x[triangles[:, 1]] - x[triangles[:, 0]], x[triangles[:, 2]] - x[triangles[:, 0]]
    )


def _norm(v: torch.Tensor) -> torch.Tensor:
    """Row norms with a finite gradient at zero (a degenerate face, a collapsed edge)."""
    return (v.pow(2).sum(1) + 1e-30).sqrt()


def _unit(n: torch.Tensor) -> torch.Tensor:
    return n / _norm(n)[:, None]


def face_normals_t(x: torch.Tensor, triangles: torch.Tensor) -> torch.Tensor:
    """The unit face normals of positions ``x``, differentiable (zero for a degenerate face)."""
    return _unit(area_normals_t(x, triangles))


def vertex_update_t(x: torch.Tensor, normals: torch.Tensor, mesh: MeshStructure, iterations: int):
    """The vertex update of Sun et al. (2007) in torch, differentiable in ``x`` and ``normals``.

    ``p_v <- p_v + (1/|F(v)|) Σ_{f∋v} n_f <n_f, c_f - p_v>``, the same iteration as
    :func:`ggconv.baselines.denoise.vertex_update` (docs/paper.md#normal-filtering).
    """
    t = mesh.triangles
    count = mesh.vertex_faces.to(x.dtype)[:, None]
    for _ in range(iterations):
        c = x[t].mean(dim=1)  # (n_t, 3) centroids
        along = torch.einsum("fc,fkc->fk", normals, c[:, None, :] - x[t])  # (n_t, 3 corners)
        move = _scatter((along[:, :, None] * normals[:, None, :]).reshape(-1, 3), t.reshape(-1), x.shape[0])
        x = x + move / count
    return x


def eggc_step(n, y, w, fidelity, p, eps_sq, pairs):
    """One E-GGC iteration (49) on the dual graph with per-face fidelity: ``n <- (M n + λ y)/(M 1 + λ)``.

    ``M_fg = w_fg (w_fg |n_f - n_g|² + ε²)^((p-2)/2)`` on the dual edges ``pairs`` (each once); the
    Jacobi step on the quadratic majorizer of :func:`eggc_energy`, so it descends that energy for
    1 < p <= 2 (docs/paper.md#layers).
    """
    i, j = pairs[:, 0], pairs[:, 1]
    s = w * (n[i] - n[j]).pow(2).sum(1) + eps_sq
    m = w * s.pow((p - 2.0) / 2.0)
    rows = torch.cat([i, j])
    mn = _scatter(torch.cat([m[:, None] * n[j], m[:, None] * n[i]]), rows, n.shape[0])
    degree = _scatter(torch.cat([m, m]), rows, n.shape[0])[:, None]
    return (mn + fidelity * y) / (degree + fidelity)


def eggc_energy(n, y, w, fidelity, p, eps, pairs) -> torch.Tensor:
    """The ε-smoothed E-GGC energy :func:`eggc_step` descends, with per-face fidelity λ_f.

    ``(1/p) Σ_(f,g) (w_fg |n_f - n_g|² + ε²)^(p/2) + Σ_f (λ_f/2) |n_f - y_f|²`` (docs/paper.md#layers).
    """
    i, j = pairs[:, 0], pairs[:, 1]
    smooth = (w * (n[i] - n[j]).pow(2).sum(1) + eps**2).pow(p / 2.0).sum() / p
    return smooth + 0.5 * (fidelity * (n - y).pow(2)).sum()


def normalized_dual_weights(a: torch.Tensor, pairs: torch.Tensor, n_faces: int) -> torch.Tensor:
    """``w_fg = a_fg / sqrt(d_f d_g)``, the normalized Laplacian's (15) weights of the dual graph."""
    # the floor and the product of square roots keep float32 finite where range weights vanish
    root = _scatter(torch.cat([a, a]), torch.cat([pairs[:, 0], pairs[:, 1]]), n_faces).clamp_min(1e-12).sqrt()
    return a / (root[pairs[:, 0]] * root[pairs[:, 1]])


def mesh_features(
    vertices: np.ndarray, triangles: np.ndarray, mesh: MeshStructure
) -> tuple[np.ndarray, np.ndarray]:
    """The features the network reads, from the noisy mesh alone (docs/paper.md#learned-filter).

    The normals are pre-filtered once by the fixed E-GGC (p 1.01, λ 0.3, 40 iterations, length
    weights), without a vertex update: strong enough that the spread of a piecewise-flat shape
    falls below a curved one's at the same noise. Global: 1, the estimated noise
    level σ̂/h (:func:`~ggconv.denoise.noise.estimate_noise_level`) and the Gauss-map spread of
    the pre-filtered normals over the noisy areas. Per face: ``1 - |mean of the pre-filtered
    normals of the face and its dual neighbours|`` and the angle (radians) between the noisy and
    the pre-filtered normal.

    Args:
        vertices: (n_v, 3) noisy positions.
        triangles: (n_t, 3) vertex indices of the triangles.
        mesh: the connectivity (:class:`MeshStructure`).

    Returns:
        ``(g, phi)``: the (3,) global and the (n_t, 2) per-face features, float64.
    """
    v = np.asarray(vertices, dtype=np.float64)
    noisy = face_normals(v, triangles)
    pairs = mesh.pairs
    with torch.no_grad():
        x = torch.from_numpy(v)
        y = torch.from_numpy(noisy)
        length = (x[mesh.shared[:, 0]] - x[mesh.shared[:, 1]]).norm(dim=1)
        w = normalized_dual_weights(length / length.mean().clamp_min(1e-30), pairs, mesh.n_faces)
        eps = 1e-3 * (y[pairs[:, 0]] - y[pairs[:, 1]]).norm(dim=1).mean() + 1e-12
        n = y
        for _ in range(40):
            n = eggc_step(n, y, w, 0.3, 1.01, eps**2, pairs)
        n = n / n.norm(dim=1, keepdim=True).clamp_min(1e-30)
        ring = _scatter(
            torch.cat([n[pairs[:, 1]], n[pairs[:, 0]]]), torch.cat([pairs[:, 0], pairs[:, 1]]), mesh.n_faces
        )
        count = _scatter(
            torch.ones(2 * len(pairs), dtype=n.dtype), torch.cat([pairs[:, 0], pairs[:, 1]]), mesh.n_faces
        )
        local = 1.0 - ((ring + n).norm(dim=1) / (count + 1.0))
        residual = torch.atan2(torch.linalg.cross(n, y).norm(dim=1), (n * y).sum(1))
    level = estimate_noise_level(v, triangles, mesh.edges.numpy())["level"]
    spread = spread_of_normals(n.numpy(), face_areas(v, triangles))
    g = np.array([1.0, min(float(level), 2.0), spread])
    return g, np.stack([local.numpy(), residual.numpy()], axis=1)


class LearnedNormalFilter(torch.nn.Module):
    """Two branches of parametric E-GGC rounds on the dual graph, blended by a learned gate.

    Round r, from the current positions x (docs/paper.md#learned-filter):

    * the dual edge (f, g) gets ``a_fg = (ℓ_fg / mean ℓ) exp(-|n_f - n_g|² / 2σ_r²)`` (ℓ the shared
      edge's length, n the round's starting normals), normalized as in (15);
    * K E-GGC iterations (49) on the normals with exponent ``p_r = 1 + sigmoid(α_r·g)`` and per-face
      fidelity ``λ_rf = exp(β_r·g + γ_r·φ_f)``, the data term the round's starting normals;
    * the renormalized normals drive :func:`vertex_update_t`.

    ``σ_r = exp(δ_r·g)``; ``g`` the global features (bias, level, spread), ``φ_f`` the per-face ones
    (:func:`mesh_features`). The piecewise-flat branch: ``rounds`` rounds, then the range stage, one
    more round (its own p, σ, λ) repeated ``range_rounds`` times. The curved branch:
    ``curved_rounds`` rounds from the noisy mesh, then Taubin pairs (λ 0.5, μ 0.53) until the
    residual against the noisy mesh turns white (:func:`~ggconv.denoise.normal_filter.whitest_taubin`'s
    rule, at most ``finish_max_pairs``: its count, not a learned step, sets the smoothing).
    The output is ``s flat + (1 - s) curved`` with ``s = sigmoid(gate·g)``; a branch whose weight
    is below :data:`GATE_OFF` is skipped. At initialization the weights are the fixed filter's
    (``--eggc-smooth auto``): p 1.01, λ 3 and no range weight in the flat rounds, σ 0.2 in its
    range stage; p 1.8 in the curved rounds; the gate a steep step
    to the flat branch where the pre-filtered spread is below ``0.06 + 0.6 level``.

    Args:
        config: the shape (rounds, K, vertex iterations, range stage, curved rounds, finish, ε).
    """

    def __init__(self, config: LearnedFilterConfig | None = None):
        super().__init__()
        self.config = config = config or LearnedFilterConfig()
        config.validate()
        r, c, ng, nf = config.rounds, config.curved_rounds, len(GLOBAL_FEATURES), len(FACE_FEATURES)
        rows = r + 1 + c  # the flat rounds, the range stage's round, the curved rounds

        def start(*biases: tuple[int, float]) -> torch.nn.Parameter:
            w = torch.zeros(rows, ng, dtype=torch.float64)
            for first, bias in biases:
                w[first:, 0] = bias
            return torch.nn.Parameter(w)

        self.alpha = start((0, math.log(0.01 / 0.99)), (r + 1, math.log(0.8 / 0.2)))  # p 1.01, 1.8
        self.beta = start((0, math.log(3.0)))
        self.gamma = torch.nn.Parameter(torch.zeros(rows, nf, dtype=torch.float64))
        self.delta = start((0, math.log(30.0)), (r, math.log(0.2)), (r + 1, math.log(30.0)))
        self.gate = torch.nn.Parameter(torch.tensor([[6.0, 60.0, -100.0]], dtype=torch.float64))

    def round_parameters(self, g: torch.Tensor) -> dict[str, torch.Tensor]:
        """The rounds' p, σ, λ and the gate for global features ``g``.

        Args:
            g: the (3,) global features (:func:`mesh_features`).

        Returns:
            ``{"p", "sigma", "lam"}``: (rounds + 1 + curved_rounds,) each: the flat rounds, the
                range stage's round, the curved rounds (``lam`` the fidelity of a face with zero
                per-face features); ``"gate"``: the flat branch's weight in (0, 1).
        """
        return {
            "p": 1.0 + torch.sigmoid(self.alpha @ g),
            "sigma": (self.delta @ g).exp(),
            "lam": (self.beta @ g).exp(),
            "gate": torch.sigmoid(self.gate @ g)[0],
        }

    def _round(self, x, mesh: MeshStructure, p, sigma, lam) -> torch.Tensor:
        """One round: range-weighted E-GGC on the normals of ``x``, then the vertex update."""
        cfg, pairs = self.config, mesh.pairs
        n0 = face_normals_t(x, mesh.triangles)
        length = _norm(x[mesh.shared[:, 0]] - x[mesh.shared[:, 1]])
        a_length = length / length.mean().clamp_min(1e-30)
        diff_sq = (n0[pairs[:, 0]] - n0[pairs[:, 1]]).pow(2).sum(1)
        eps = cfg.eps * diff_sq.detach().sqrt().mean() + 1e-12
        w = normalized_dual_weights(a_length * torch.exp(-diff_sq / (2 * sigma**2)), pairs, mesh.n_faces)
        n = n0
        for _ in range(cfg.K):
            n = eggc_step(n, n0, w, lam, p, eps**2, pairs)
        return vertex_update_t(x, _unit(n), mesh, cfg.vertex_iterations)

    def _whitest_finish(self, x, noisy, mesh: MeshStructure) -> torch.Tensor:
        """Taubin pairs until the residual against ``noisy`` is white (the count not differentiated)."""
        e, deg = mesh.edges, mesh.vertex_degree.to(x.dtype)[:, None]
        rows, edges = torch.cat([e[:, 0], e[:, 1]]), e.numpy()
        reference = noisy.detach().double().numpy()

        def rho(y):
            return residual_whiteness(reference, y.detach().double().numpy(), edges)

        whiteness = rho(x)
        for _ in range(self.config.finish_max_pairs):
            if whiteness >= 0:  # NaN: no residual yet, go on
                break
            before = (x, whiteness)
            for step in (0.5, -0.53):
                mean = _scatter(torch.cat([x[e[:, 1]], x[e[:, 0]]]), rows, x.shape[0]) / deg
                x = x + step * (mean - x)
            whiteness = rho(x)
            if whiteness >= 0 and -before[1] < whiteness:
                return before[0]
        return x

    def forward(
        self, x: torch.Tensor, mesh: MeshStructure, g: torch.Tensor, phi: torch.Tensor
    ) -> torch.Tensor:
        """Denoise the positions ``x``.

        Args:
            x: (n_v, 3) noisy positions.
            mesh: the connectivity (:class:`MeshStructure`).
            g: (3,) global features; phi: (n_t, 2) per-face features (:func:`mesh_features`).

        Returns:
            (n_v, 3) positions, differentiable in the parameters (through the range stage's last
                ``config.range_grad`` repeats; the earlier ones pass the gradient on as the
                identity; the gate only where both branches run).
        """
        cfg = self.config
        dtype = x.dtype
        g, phi = g.to(dtype), phi.to(dtype)
        params = {k: v.to(dtype) for k, v in self.round_parameters(g.to(self.alpha.dtype)).items()}
        lam_face = (self.gamma.to(dtype) @ phi.T).T.exp()  # (n_t, rows)

        def round_of(x, r):
            lam = (params["lam"][r] * lam_face[:, r])[:, None]
            return self._round(x, mesh, params["p"][r], params["sigma"][r], lam)

        gate = params["gate"]
        s = float(gate.detach())
        flat = curved = None
        if s > GATE_OFF:
            flat = x
            for r in range(cfg.rounds):
                flat = round_of(flat, r)
            untracked = max(cfg.range_rounds - cfg.range_grad, 0)
            with torch.no_grad():
                y = flat
                for _ in range(untracked):
                    y = round_of(y, cfg.rounds)
            # the untracked repeats pass the gradient on as the identity (their values exactly y),
            # so the rounds before the stage still learn
            flat = y + (flat - flat.detach())
            for _ in range(cfg.range_rounds - untracked):
                flat = round_of(flat, cfg.rounds)
        if s < 1.0 - GATE_OFF:
            curved = x
            for r in range(cfg.rounds + 1, cfg.rounds + 1 + cfg.curved_rounds):
                curved = round_of(curved, r)
            curved = self._whitest_finish(curved, x, mesh)
        if flat is not None and curved is not None:
            return curved + gate * (flat - curved)
        result = flat if curved is None else curved
        assert result is not None  # GATE_OFF < 1/2: a branch always runs
        return result


# ----------------------------------------------------------------------------- noise for training
def noise2noise_terms(out, noisy, target, mesh: MeshStructure) -> dict[str, torch.Tensor]:
    """The three terms of the Noise2Noise loss (docs/paper.md#learned-filter), each unbiased.

    ``position``: ``mean_v |x̂_v - t_v|² / h²``; ``edges``: the error's differences across the
    edges, ``mean_(i,j) |e_i - e_j|² / h²``; ``normals``: ``mean_f |N_f(x̂) - N_f(t)|² / |N_f(Ṽ)|²``
    with ``N_f`` the area-weighted normal (:func:`area_normals_t`), bilinear in the positions, and
    ``Ṽ`` the input copy. ``h`` is the input copy's mean edge length. The weights depend on the
    input only, so with target noise of zero mean, independent of the input's, each term's
    expectation is the clean target's plus a constant.

    Args:
        out: (n_v, 3) the filter's output for ``noisy``.
        noisy: (n_v, 3) the input copy Ṽ.
        target: (n_v, 3) the target (a second noisy copy, or the clean mesh).
        mesh: the connectivity.

    Returns:
        ``{"position", "edges", "normals"}``, 0-dim tensors differentiable in ``out``.
    """
    e, t = mesh.edges, mesh.triangles
    h2 = (noisy[e[:, 0]] - noisy[e[:, 1]]).norm(dim=1).mean() ** 2
    error = out - target
    scale = area_normals_t(noisy, t).pow(2).sum(1).clamp_min(1e-12 * h2**2)
    return {
        "position": error.pow(2).sum(1).mean() / h2,
        "edges": (error[e[:, 0]] - error[e[:, 1]]).pow(2).sum(1).mean() / h2,
        "normals": ((area_normals_t(out, t) - area_normals_t(target, t)).pow(2).sum(1) / scale).mean(),
    }


def mean_angle(out, clean, triangles) -> torch.Tensor:
    """MAD in radians between the faces of ``out`` and ``clean``, differentiable (the supervised loss)."""
    a, b = area_normals_t(out, triangles), area_normals_t(clean, triangles)
    return torch.atan2(_norm(torch.linalg.cross(a, b)), (a * b).sum(1)).mean()


class _Counter:
    """The step counter the loss function reads, kept in the checkpoint for a bit-exact resume."""

    def __init__(self):
        self.step = 0

    def state_dict(self) -> dict:
        return {"step": self.step}

    def load_state_dict(self, state: dict) -> None:
        self.step = int(state["step"])


def train_learned_filter(
    meshes: Sequence,
    config: LearnedFilterConfig,
    train: FilterTrainConfig,
    *,
    out_dir: Path | None = None,
    checkpoint_name: str = training.CHECKPOINT_NAME,
    resume: bool = False,
    progress: bool = True,
    dtype: torch.dtype = torch.float32,
) -> dict[str, Any]:
    """Train :class:`LearnedNormalFilter` on noisy pairs of ``meshes`` (Noise2Noise or supervised).

    Step s takes mesh ``s mod len(meshes)``, a level uniform in ``train.levels`` and a kind
    (impulsive with probability ``train.impulsive``), draws the input copy and, for the "noisy"
    target, a second independent copy of the same level and kind; the loss is
    :func:`noise2noise_terms` weighted by ``train`` (position 1, ``edge_weight``,
    ``normal_weight``) over the level². Each term is unbiased, so with zero-mean noise in the
    target the minimizer is the noisy → clean one's (Noise2Noise); the clean positions are read
    only to make the copies. The "clean" target fits :func:`mean_angle` instead (supervised). The steps run in
    :func:`ggconv.training.train` (checkpoints, Ctrl-C, bit-exact resume).

    Args:
        meshes: the training meshes (:class:`~ggconv.mesh.Mesh` with faces).
        config: the network's shape.
        train: the training options.
        out_dir: the folder of the checkpoint (default None: none).
        checkpoint_name: its file name there (default :data:`ggconv.training.CHECKPOINT_NAME`).
        resume: continue from its checkpoint (default False).
        progress: show a progress bar (default True).
        dtype: the training's float type (default float32).

    Returns:
        ``{"model", "seconds", "steps", "interrupted", "history"}``.

    Raises:
        GGConvError: an option is out of range, a mesh has no faces, or the loss became non-finite.
    """
    config.validate()
    train.validate()
    if not meshes:
        raise GGConvError("denoise-train needs at least one training mesh")
    data = []
    for m in meshes:
        if m.is_point_cloud:
            raise GGConvError(f"{m.name}: the learned filter needs a mesh with faces")
        v = np.asarray(m.vertices, dtype=np.float64)
        structure = MeshStructure(m.triangles, m.n_vertices)
        data.append((v, np.asarray(m.triangles), structure.edges.numpy(), structure))
    torch.manual_seed(train.seed)
    model = LearnedNormalFilter(config)
    counter = _Counter()
    lo, hi = train.levels

    def loss_fn():
        s = counter.step
        v, tri, edges, structure = data[s % len(data)]
        rng = np.random.default_rng([train.seed, s])
        level = float(rng.uniform(lo, hi))
        kind = "impulsive" if rng.random() < train.impulsive else "gaussian"
        noisy = add_noise(v, tri, edges, level, rng, kind)
        target = add_noise(v, tri, edges, level, rng, kind) if train.target == "noisy" else v
        g, phi = mesh_features(noisy, tri, structure)
        out = model(
            torch.as_tensor(noisy, dtype=dtype), structure, torch.from_numpy(g), torch.from_numpy(phi)
        )
        if train.target == "clean":  # supervised: MAD itself (radians), which needs the clean mesh
            loss = mean_angle(out.double(), torch.from_numpy(target), structure.triangles)
            return loss, {"loss": float(loss.detach())}
        terms = noise2noise_terms(out.double(), torch.from_numpy(noisy), torch.from_numpy(target), structure)
        # over level²: each step's loss O(1) whatever its noise (a weight known to the sampler)
        weights = {"position": 1.0, "edges": train.edge_weight, "normals": train.normal_weight}
        loss = sum(weights[k] * terms[k] for k in terms) / max(level, 0.05) ** 2
        return loss, {"loss": float(loss.detach()), **{k: float(v.detach()) for k, v in terms.items()}}

    def after(step, loss, terms, seconds):
        counter.step = step
        return {"step": step, **terms} if step % 25 == 0 or step == train.steps else None

    result = training.train(
        model,
        loss_fn,
        epochs=train.steps,
        lr=train.lr,
        out_dir=out_dir,
        resume=resume,
        checkpoint_every=50,
        checkpoint_name=checkpoint_name,
        description="denoise-train (learned filter)",
        progress=progress,
        # the steps may grow on resume; everything else must match
        config={
            "filter": asdict(config),
            "train": {k: v for k, v in asdict(train).items() if k != "steps"},
            "meshes": [m.name for m in meshes],
        },
        after_step=after,
        extra_state={"counter": counter},
        fused=False,
    )
    return {
        "model": model,
        "seconds": result.seconds,
        "steps": result.epochs,
        "interrupted": result.interrupted,
        "history": result.history,
    }


def apply_learned_filter(
    model: LearnedNormalFilter,
    vertices: np.ndarray,
    triangles: np.ndarray,
    dtype: torch.dtype = torch.float32,
) -> np.ndarray:
    """Denoise a noisy mesh with a trained filter (no gradients; reads the noisy mesh only).

    The features are computed in float64, the rounds in ``dtype``: float32 by default, the
    training's precision (on the tuning folders MAD within 1e-4° of float64's, 25% faster).

    Args:
        model: the trained network.
        vertices: (n_v, 3) noisy positions.
        triangles: (n_t, 3) vertex indices of the triangles.
        dtype: the rounds' float type (default float32).

    Returns:
        The (n_v, 3) float64 denoised positions, in the same vertex order.
    """
    structure = MeshStructure(triangles, len(vertices))
    g, phi = mesh_features(vertices, triangles, structure)
    with torch.no_grad():
        x = torch.as_tensor(np.asarray(vertices), dtype=dtype)
        out = model(x, structure, torch.from_numpy(g), torch.from_numpy(phi))
    return out.double().numpy()


# ----------------------------------------------------------------------------- model files
def save_filter(path: Path, model: LearnedNormalFilter, record: dict) -> Path:
    """Write MODEL, a data-only :mod:`ggconv.serialization` file of a trained filter.

    Args:
        path: the file to write (atomically).
        model: the trained network.
        record: what trained it (meshes, options, command, commit), stored with the weights.

    Returns:
        ``path``.
    """
    state = {"state_dict": model.state_dict(), "config": asdict(model.config), "record": record}
    return save_state(path, state, MODEL_KIND)


def load_filter(path) -> tuple[LearnedNormalFilter, dict]:
    """The trained filter in ``path`` (:func:`save_filter`) and its record, read as data only.

    The configuration is validated and the weights' shapes compared with the network it describes
    before the network is built (a file cannot make ggconv allocate more than it holds).

    Args:
        path (str | pathlib.Path): the model file, or "default" for :data:`DEFAULT_MODEL`.

    Returns:
        ``(model, record)``.

    Raises:
        GGConvError: the file is missing, foreign, damaged or inconsistent.
    """
    path = DEFAULT_MODEL if str(path) == "default" else Path(path)
    if not path.is_file():
        raise GGConvError(f"{path}: no such model file")
    state = load_state(path, MODEL_KIND, what=_MODEL_FILE, remedy=_RETRAIN)
    try:
        config = LearnedFilterConfig(**state["config"])
        config.validate()
        if (
            max(config.rounds, config.K, config.vertex_iterations, config.curved_rounds, config.range_rounds)
            > 1000
        ):
            raise ValueError("its rounds or iterations exceed 1000")
        with torch.device("meta"):
            expected = {k: tuple(v.shape) for k, v in LearnedNormalFilter(config).state_dict().items()}
        weights = state["state_dict"]
        if {k: tuple(v.shape) for k, v in weights.items()} != expected:
            raise ValueError("its weights are not those of the network its configuration describes")
        if not all(torch.isfinite(v).all() for v in weights.values()):
            raise ValueError("its weights are not finite")
        record = dict(state.get("record") or {})
    except (KeyError, TypeError, ValueError, AttributeError, GGConvError) as exc:
        raise GGConvError(f"{path}: not {_MODEL_FILE} ({exc})") from None
    model = LearnedNormalFilter(config)
    model.load_state_dict(weights)
    return model, record


__all__ = [
    "DEFAULT_MODEL",
    "FACE_FEATURES",
    "GATE_OFF",
    "GLOBAL_FEATURES",
    "MODEL_KIND",
    "FilterTrainConfig",
    "LearnedFilterConfig",
    "LearnedNormalFilter",
    "MeshStructure",
    "apply_learned_filter",
    "area_normals_t",
    "eggc_energy",
    "eggc_step",
    "face_normals_t",
    "load_filter",
    "mean_angle",
    "mesh_features",
    "noise2noise_terms",
    "normalized_dual_weights",
    "save_filter",
    "train_learned_filter",
    "vertex_update_t",
]

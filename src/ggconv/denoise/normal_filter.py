"""The E-GGC normal filter, the default denoiser (``ggconv denoise``, ``--method eggc-normals``).

The E-GGC layer acts on the face normals over the dual graph, then the vertex update moves the
vertices to the filtered normals, for a number of rounds; ``smooth="auto"`` then reads the result's
Gauss-map spread to finish a curved shape (refilter, then Taubin until the residual is white) or a
piecewise-flat one (more rounds with range weights). Docs/paper.md#normal-filtering.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ..baselines.denoise import taubin, vertex_update
from ..errors import GGConvError
from ..mesh.geometry import face_areas, face_normals
from ..mesh.polygons import unique_rows
from ..operators import dual_graph_laplacian, edge_adjacent_faces, shared_edge_lengths

# torch, and the modules that import it (nn, torch_operators), are imported in the function that
# uses them: the command line's parser reads this package (NORMAL_DEFAULTS, AUTO_SMOOTH, ...), and
# `ggconv --help` must not load torch.

#: chosen by benchmarks/search/search_normals.py on the tuning set (benchmarks/results/normals-search.md, with
#: unit weights); ``smooth`` "auto" (:data:`AUTO_SMOOTH`) and the length weights by
#: benchmarks/search/search_smooth.py ("smooth-search")
NORMAL_DEFAULTS: dict[str, Any] = {
    "p": 1.01,
    "lam": 3.0,
    "K": 10,
    "rounds": 10,
    "eps": 1e-3,
    "vertex_iterations": 20,
    "smooth": "auto",
    "dual_weights": "length",
}
DUAL_WEIGHTS = ("unit", "length")
#: ``smooth="auto"``: where the filtered mesh's Gauss-map spread exceeds ``spread``, the noisy mesh
#: filtered again at exponent ``curved_p`` for ``curved_rounds`` rounds (unless those are the
#: config's own), then Taubin iterations until the residual is white (:func:`whitest_taubin`);
#: elsewhere ``flat_rounds`` more filter rounds on the dual graph with range weights of width
#: ``range_sigma`` (docs/paper.md#normal-filtering); chosen on the extended tuning set
AUTO_SMOOTH: dict[str, Any] = {
    "spread": 0.166,
    "curved_p": 1.8,
    "curved_rounds": 5,
    "flat_rounds": 60,
    "range_sigma": 0.2,
}


def triangle_edges(triangles: np.ndarray) -> np.ndarray:
    """The unique undirected edges (i < j) of a triangle list.

    Args:
        triangles: (n_t, 3) vertex indices of the triangles.

    Returns:
        An (E, 2) int64 array, ``i < j`` in each row, the rows in lexicographic order.
    """
    sides = np.sort(np.asarray(triangles, dtype=np.int64)[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    return unique_rows(sides)[0]


def residual_whiteness(noisy: np.ndarray, result: np.ndarray, edges: np.ndarray) -> float:
    """The correlation across edges of the residual ``r = noisy - result``, in [-1, 1].

    One 3-vector per vertex, its mean removed: ``ρ = 2 Σ_(i,j) r_i·r_j / Σ_(i,j) (|r_i|² + |r_j|²)``.
    Noise of (58) is independent per vertex, so the residual of a good denoiser is white (ρ ≈ 0);
    too little smoothing leaves ``r`` the noise minus its own local mean (ρ < 0), too much puts
    the shape's features into it (ρ > 0) (docs/paper.md#normal-filtering). Reads no clean mesh.

    Args:
        noisy: (n_v, 3) noisy vertex positions.
        result: (n_v, 3) denoised vertex positions, in the same order.
        edges: (E, 2) vertex index pairs of the edges (e.g. :func:`triangle_edges`).

    Returns:
        ρ; NaN where the residual is zero.
    """
    r = np.asarray(noisy, dtype=np.float64) - np.asarray(result, dtype=np.float64)
    r -= r.mean(axis=0)
    i, j = edges[:, 0], edges[:, 1]
    power = float(np.sum(r[i] ** 2) + np.sum(r[j] ** 2))
    return 2.0 * float(np.einsum("ij,ij->", r[i], r[j])) / power if power > 0 else float("nan")


def whitest_taubin(
    start: np.ndarray, noisy: np.ndarray, triangles: np.ndarray, max_iterations: int = 1000
) -> tuple[np.ndarray, int, float]:
    """Taubin iterations from ``start`` until the residual against ``noisy`` turns white.

    λ 0.5, μ 0.53, two at a time: the first even count at which :func:`residual_whiteness`
    reaches 0, or the count before it where that is closer to 0 — the residual whiteness
    principle (docs/paper.md#normal-filtering). The same positions as
    ``taubin(start, iterations=count)``.

    Args:
        start: (n_v, 3) positions to smooth (the filtered mesh).
        noisy: (n_v, 3) noisy positions the residual is taken against.
        triangles: (n_t, 3) vertex indices of the triangles.
        max_iterations: the most Taubin iterations (default 1000); the run stops there.

    Returns:
        ``(positions, count, ρ)``: the (n_v, 3) float64 positions, the iterations run and the
            residual's whiteness there.
    """
    import trimesh  # lazy: a ~1 s import; the command line's parser reads this package
    import trimesh.smoothing

    mesh = trimesh.Trimesh(
        vertices=np.array(start, dtype=np.float64), faces=np.asarray(triangles), process=False
    )
    operator = trimesh.smoothing.laplacian_calculation(mesh)
    edges = triangle_edges(triangles)
    x, count = np.asarray(mesh.vertices, dtype=np.float64).copy(), 0
    rho = residual_whiteness(noisy, x, edges)
    while not rho >= 0 and count < max_iterations:  # NaN: no residual yet
        before = (x, rho)
        mesh = trimesh.smoothing.filter_taubin(
            mesh, lamb=0.5, nu=0.53, iterations=2, laplacian_operator=operator
        )
        x, count = np.asarray(mesh.vertices, dtype=np.float64).copy(), count + 2
        rho = residual_whiteness(noisy, x, edges)
        if rho >= 0 and -before[1] < rho:
            return before[0], count - 2, before[1]
    return x, count, rho


def gauss_map_spread(
    vertices: np.ndarray, triangles: np.ndarray, cells: int = 2000, share: float = 0.8
) -> float:
    """The fraction of the Gauss map's cells needed to hold ``share`` of the surface area.

    ``cells`` equal cells of the unit sphere (a Fibonacci point set, each face in the cell of its
    nearest point), by the unit face normals: small where a few planes and cylinders carry the area
    (CAD shapes), large where the normals cover the sphere (organic shapes, and heavy leftover
    noise; docs/paper.md#normal-filtering). Reads only ``vertices``.

    Args:
        vertices: (n_v, 3) vertex positions.
        triangles: (n_t, 3) vertex indices of the triangles.
        cells: the number of cells of the sphere (default 2000).
        share: the share of the area to hold (default 0.8).

    Returns:
        The spread, the number of cells (the largest first) that hold ``share`` of the area over
            ``cells``; 0.0 where the area is zero.
    """
    return spread_of_normals(face_normals(vertices, triangles), face_areas(vertices, triangles), cells, share)


def spread_of_normals(normals: np.ndarray, areas: np.ndarray, cells: int = 2000, share: float = 0.8) -> float:
    """:func:`gauss_map_spread` of given unit face normals and face areas.

    Args:
        normals: (n_t, 3) unit face normals.
        areas: (n_t,) the faces' areas.
        cells: the number of cells of the sphere (default 2000).
        share: the share of the area to hold (default 0.8).

    Returns:
        The number of cells (the largest first) that hold ``share`` of the area over ``cells``;
            0.0 where the area is zero.
    """
    area = np.asarray(areas, dtype=np.float64)
    i = np.arange(cells) + 0.5
    polar, azimuth = np.arccos(1 - 2 * i / cells), np.pi * (1 + 5**0.5) * i
    points = np.stack([np.cos(azimuth) * np.sin(polar), np.sin(azimuth) * np.sin(polar), np.cos(polar)], 1)
    # nearest cell point = largest dot product on the unit sphere; a k-d tree keeps memory O(F)
    # (the dense F x cells product is 18 GB at a million faces)
    from scipy.spatial import cKDTree  # lazy: +0.15 s; the command line's parser reads this package

    cell = cKDTree(points).query(normals)[1]
    mass = np.sort(np.bincount(cell, weights=area, minlength=cells))[::-1]
    total = mass.sum()
    if not total > 0:
        return 0.0
    return float(np.searchsorted(np.cumsum(mass) / total, share) + 1) / cells


@dataclass
class NormalFilterConfig:
    """Options of ``--method eggc-normals`` (docs/paper.md#normal-filtering).

    The defaults are :data:`NORMAL_DEFAULTS`, chosen on the tuning set (docs/paper.md#defaults);
    :meth:`validate` checks the values.

    Args:
        p: the E-GGC exponent, 1 < p <= 2 (``--eggc-p``).
        lam: the fidelity λ > 0 to the noisy normals (``--eggc-lam``).
        K: the E-GGC iterations per round, >= 1 (``--eggc-iters``).
        rounds: filter-then-update rounds, each from the normals of the previous round's vertices
            (``--eggc-rounds``, >= 1).
        eps: the E-GGC guard ε > 0, as a fraction of the mean edge length of the normals over the
            dual graph (``--eggc-eps``; docs/paper.md#layers).
        vertex_iterations: iterations of the vertex update per round, >= 0
            (``--vertex-iters``).
        smooth: Taubin iterations after the last round (>= 0), or "auto" (the default,
            :data:`AUTO_SMOOTH`; ``--eggc-smooth``).
        dual_weights: the dual graph's weights: "unit", or "length" (each pair of faces by the
            length of the edge they share, the discrete total variation on the surface; the default;
            ``--eggc-weights``).
    """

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
        """Check every option against its range.

        Raises:
            GGConvError: naming the flag of the first option out of range.
        """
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
            raise GGConvError(
                f"unknown --eggc-weights {self.dual_weights!r}; choose one of {', '.join(DUAL_WEIGHTS)}"
            )


def normal_filter_rounds(
    vertices: np.ndarray,
    triangles: np.ndarray,
    config: NormalFilterConfig,
    count: int,
    range_sigma: float = 0.0,
) -> np.ndarray:
    """``count`` rounds of eggc-normals from ``vertices``: filter the face normals, then move the vertices.

    Each round runs the E-GGC layer (49) on the dual graph acting on the face normals, renormalizes
    them, then runs the vertex update. ``config.dual_weights`` "length" weights the dual edge between
    faces f, g by the length of their shared edge in the round's starting mesh (over the mean);
    ``range_sigma`` > 0 multiplies in ``exp(-|n_f - n_g|² / 2σ²)`` of the round's starting normals
    (bilateral filtering's range weight), so the flow no longer mixes across creases
    (docs/paper.md#normal-filtering). Float64; ``config`` is not validated here.

    Args:
        vertices: (n_v, 3) starting vertex positions.
        triangles: (n_t, 3) vertex indices of the triangles.
        config: the filter's options (p, λ, K, ε, the vertex iterations, the dual weights).
        count: the number of rounds.
        range_sigma: the range weight's σ (default 0.0: no range weight).

    Returns:
        The (n_v, 3) float64 positions after the last round.
    """
    import torch  # lazy: torch (see the imports above)

    from ..nn import functional as F  # lazy: torch (see the imports above)
    from ..torch_operators import GraphOperator  # lazy: torch (see the imports above)

    x = np.asarray(vertices, dtype=np.float64)
    by_length = config.dual_weights == "length"
    fixed = range_sigma == 0 and not by_length  # one operator for every round
    pairs = None if fixed else edge_adjacent_faces(triangles)
    graph_op = GraphOperator(dual_graph_laplacian(triangles), dtype=torch.float64) if fixed else None
    for _ in range(count):
        start = face_normals(x, triangles)
        if pairs is not None:  # not fixed
            weights = np.ones(len(pairs))
            if by_length:
                length = shared_edge_lengths(x, triangles, pairs)
                weights = length / length.mean()
            if range_sigma > 0:
                weights = weights * np.exp(
                    -np.sum((start[pairs[:, 0]] - start[pairs[:, 1]]) ** 2, axis=1) / (2 * range_sigma**2)
                )
            # the analytic bound ||L|| <= 2: a Lanczos solve per round would cost more than the round
            graph_op = GraphOperator(
                dual_graph_laplacian(triangles, weights, pairs), norm_bound=2.0, dtype=torch.float64
            )
        y = torch.from_numpy(start)
        assert graph_op is not None
        with torch.no_grad():
            filtered = F.eggc(y, graph_op, config.lam, config.p, config.K, y=y, eps=config.eps).numpy()
        norm = np.linalg.norm(filtered, axis=1, keepdims=True)
        x = vertex_update(
            x,
            triangles,
            np.divide(filtered, norm, out=start.copy(), where=norm > 0),
            config.vertex_iterations,
        )
    return x


def filter_normals_eggc(
    vertices: np.ndarray, triangles: np.ndarray, config: NormalFilterConfig, info: dict | None = None
) -> np.ndarray:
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
    which straighten them (docs/paper.md#normal-filtering). Float64; reads the noisy mesh only.

    Args:
        vertices: (n_v, 3) noisy vertex positions.
        triangles: (n_t, 3) vertex indices of the triangles.
        config: the filter's options (validated first).
        info: a dict that, if given, receives the spread, then the iterations and the residual's
            whiteness (curved) or the extra rounds (flat) used: ``smooth_iterations`` and
            ``extra_rounds`` always; with "auto" also ``gauss_map_spread``, and for a curved shape
            ``residual_whiteness`` (and ``refiltered_p``, ``refiltered_rounds`` where it was filtered
            again). Default None.

    Returns:
        The (n_v, 3) float64 denoised positions, in the same vertex order.

    Raises:
        GGConvError: an option of ``config`` is out of range.
    """
    config.validate()
    x = normal_filter_rounds(vertices, triangles, config, config.rounds)
    record: dict[str, Any] = {"smooth_iterations": config.smooth, "extra_rounds": 0}
    if config.smooth != "auto":
        x = taubin(x, triangles, iterations=int(config.smooth)) if config.smooth else x
    else:
        record["gauss_map_spread"] = spread = gauss_map_spread(x, triangles)
        if spread > AUTO_SMOOTH["spread"]:  # curved: refilter (at another p), then smooth until white
            curved = (AUTO_SMOOTH["curved_p"], AUTO_SMOOTH["curved_rounds"])
            if curved != (config.p, config.rounds):
                x = normal_filter_rounds(vertices, triangles, replace(config, p=curved[0]), curved[1])
                record.update(refiltered_p=curved[0], refiltered_rounds=curved[1])
            x, record["smooth_iterations"], record["residual_whiteness"] = whitest_taubin(
                x, vertices, triangles
            )
        else:  # flat: more rounds with range weights
            record.update(smooth_iterations=0, extra_rounds=AUTO_SMOOTH["flat_rounds"])
            x = normal_filter_rounds(
                x, triangles, config, AUTO_SMOOTH["flat_rounds"], AUTO_SMOOTH["range_sigma"]
            )
    if info is not None:
        info.update(record)
    return x

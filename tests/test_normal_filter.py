"""The E-GGC normal filter's pieces against their definitions (docs/paper.md#normal-filtering).

Small meshes and exact expectations: one round of the filter is the E-GGC layer (49) on the dual
graph with the documented weights followed by the vertex update; the residual whiteness is its
formula; the Taubin count follows the whiteness rule in both of its branches and at its cap. The
end-to-end behaviour (MAD, creases, the auto rule) is in tests/test_denoise.py.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
import trimesh

from ggconv import denoise as dn
from ggconv.baselines.denoise import taubin, vertex_update
from ggconv.errors import GGConvError
from ggconv.mesh import mesh_from_arrays
from ggconv.mesh.geometry import face_normals
from ggconv.nn import functional as F
from ggconv.operators import dual_graph_laplacian, edge_adjacent_faces, shared_edge_lengths
from ggconv.torch_operators import GraphOperator


def _sphere(subdivisions: int):
    s = trimesh.creation.icosphere(subdivisions)
    return mesh_from_arrays(np.array(s.vertices), np.array(s.faces), name="sphere")


def test_triangle_edges_are_int64_rows_i_below_j_whatever_the_input_type():
    edges = dn.triangle_edges(np.array([[2, 1, 0], [3, 1, 2]], dtype=np.int32))
    assert edges.dtype == np.int64
    np.testing.assert_array_equal(edges, [[0, 1], [0, 2], [1, 2], [1, 3], [2, 3]])


def test_residual_whiteness_is_its_formula_after_removing_the_mean():
    """r = [(1,0,0), (-1,1,0), (0,-1,0)] on the path 0-1-2: Σ r_i·r_j = -2 over the edges and
    Σ |r_i|² + |r_j|² = 6, so ρ = 2(-2)/6; a constant offset of every residual is removed first."""
    residual = np.array([[1.0, 0, 0], [-1, 1, 0], [0, -1, 0]])
    result = np.random.default_rng(0).standard_normal((3, 3))
    noisy = result + residual + np.array([5.0, -3.0, 2.0])  # a different offset per coordinate
    rho = dn.residual_whiteness(noisy, result, np.array([[0, 1], [1, 2]]))
    assert rho == pytest.approx(-2.0 / 3.0, abs=1e-12)
    # float32 positions read in float64
    rho32 = dn.residual_whiteness(
        noisy.astype(np.float32), result.astype(np.float32), np.array([[0, 1], [1, 2]])
    )
    assert rho32 == pytest.approx(-2.0 / 3.0, abs=1e-5)


def _whiteness_sequence(noisy, triangles, edges, until):
    return [
        dn.residual_whiteness(noisy, taubin(noisy, triangles, iterations=c), edges)
        for c in range(0, until + 1, 2)
    ]


@pytest.mark.parametrize(("seed", "branch"), [(1, "before"), (0, "first white")])
def test_whitest_taubin_takes_the_count_closer_to_white(seed, branch):
    """Seed 1: the count before the first white one is closer to 0 and is returned; seed 0: the
    first white count is."""
    mesh = _sphere(3)
    edges = dn.triangle_edges(mesh.triangles)
    noisy = dn.noisy_copy(mesh, 0.2, seed=seed).vertices
    x, count, rho = dn.whitest_taubin(noisy, noisy, mesh.triangles)
    rhos = _whiteness_sequence(noisy, mesh.triangles, edges, count + 2)
    first = next(2 * k for k, r in enumerate(rhos) if r >= 0)
    expected = first - 2 if -rhos[first // 2 - 1] < rhos[first // 2] else first
    assert (expected < first) == (branch == "before")  # the instance exercises its branch
    assert count == expected
    np.testing.assert_array_equal(x, taubin(noisy, mesh.triangles, iterations=count))
    assert rho == rhos[count // 2] and x.dtype == np.float64


def test_whitest_taubin_returns_an_already_white_start_unchanged():
    mesh = _sphere(2)
    # a rough start, whose first Taubin steps make the residual anticorrelated; on a grid of 1/1024,
    # so that adding the residual below and taking it back are exact
    start = np.round(dn.noisy_copy(mesh, 0.4, seed=7).vertices * 1024) / 1024
    edges = dn.triangle_edges(mesh.triangles)
    # ρ exactly 0: a zero-mean residual on four vertices no two of which share an edge
    neighbours = {tuple(e) for e in edges.tolist()}
    chosen: list[int] = []
    for v in range(mesh.n_vertices):
        if all((min(v, u), max(v, u)) not in neighbours for u in chosen):
            chosen.append(v)
        if len(chosen) == 4:
            break
    residual = np.zeros_like(mesh.vertices)
    residual[chosen] = [[1.0, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0]]
    noisy = start + residual
    assert dn.residual_whiteness(noisy, start, edges) == 0.0
    assert dn.residual_whiteness(noisy, taubin(start, mesh.triangles, iterations=2), edges) < 0
    x, count, rho = dn.whitest_taubin(start, noisy, mesh.triangles)
    assert count == 0 and rho == 0.0
    np.testing.assert_array_equal(x, start)
    # correlated already (the shape itself in the residual): no smoothing either
    x, count, rho = dn.whitest_taubin(0.5 * start, start, mesh.triangles)
    assert count == 0 and rho > 0.9
    np.testing.assert_array_equal(x, 0.5 * start)


def test_whitest_taubin_stops_at_its_cap_where_the_residual_never_turns_white():
    """Every vertex at the origin (a fixed point of Taubin smoothing, and no vertex may be merged)
    against the graph's highest-frequency function: ρ stays at its negative value."""
    mesh = _sphere(1)
    edges = dn.triangle_edges(mesh.triangles)
    n = mesh.n_vertices
    adjacency = np.zeros((n, n))
    adjacency[edges[:, 0], edges[:, 1]] = adjacency[edges[:, 1], edges[:, 0]] = 1.0
    _, vectors = np.linalg.eigh(np.diag(adjacency.sum(1)) - adjacency)
    noisy = np.zeros((n, 3))
    noisy[:, 0] = vectors[:, -1]
    start = np.zeros((n, 3))
    rho0 = dn.residual_whiteness(noisy, start, edges)
    assert rho0 < -0.3
    for cap, kwargs in ((1000, {}), (6, {"max_iterations": 6})):
        x, count, rho = dn.whitest_taubin(start, noisy, mesh.triangles, **kwargs)
        assert count == cap and rho == rho0
        np.testing.assert_array_equal(x, start)


def _reference_rounds(x, triangles, config, count, range_sigma):
    """Each round as docs/paper.md#normal-filtering states it: the dual graph's weights (the shared
    edge's length over the mean, times the range weight exp(-|n_f - n_g|² / 2σ²)), the E-GGC layer
    (49) with ||L|| bounded by 2 (by Lanczos for the plain dual graph), the normals renormalized,
    the vertex update."""
    x = np.asarray(x, dtype=np.float64)
    pairs = edge_adjacent_faces(triangles)
    for _ in range(count):
        normals = face_normals(x, triangles)
        if config.dual_weights == "unit" and range_sigma == 0:
            operator = GraphOperator(dual_graph_laplacian(triangles), dtype=torch.float64)
        else:
            weights = np.ones(len(pairs))
            if config.dual_weights == "length":
                lengths = shared_edge_lengths(x, triangles, pairs)
                weights = lengths / lengths.mean()
            if range_sigma > 0:
                gap = np.sum((normals[pairs[:, 0]] - normals[pairs[:, 1]]) ** 2, axis=1)
                weights = weights * np.exp(-gap / (2 * range_sigma**2))
            operator = GraphOperator(
                dual_graph_laplacian(triangles, weights, pairs), norm_bound=2.0, dtype=torch.float64
            )
        y = torch.from_numpy(normals)
        with torch.no_grad():
            filtered = F.eggc(y, operator, config.lam, config.p, config.K, y=y, eps=config.eps).numpy()
        filtered /= np.linalg.norm(filtered, axis=1, keepdims=True)
        x = vertex_update(x, triangles, filtered, config.vertex_iterations)
    return x


@pytest.mark.parametrize("weights", ["unit", "length"])
@pytest.mark.parametrize("range_sigma", [0.0, 0.3])
def test_filter_rounds_are_eggc_on_the_dual_graph_then_the_vertex_update(weights, range_sigma):
    mesh = _sphere(2)
    noisy = dn.noisy_copy(mesh, 0.4, seed=5)
    # options away from every default, so that a dropped argument shows
    config = dn.NormalFilterConfig(p=1.5, lam=0.7, K=4, eps=0.3, vertex_iterations=3, dual_weights=weights)
    vertices = noisy.vertices.astype(np.float32)  # read in float64
    kwargs = {"range_sigma": range_sigma} if range_sigma else {}  # 0: the default
    out = dn.normal_filter_rounds(vertices, noisy.triangles, config, 2, **kwargs)
    assert out.dtype == np.float64
    expected = _reference_rounds(vertices, noisy.triangles, config, 2, range_sigma)
    np.testing.assert_allclose(out, expected, rtol=0, atol=1e-12)
    assert np.abs(out - noisy.vertices).max() > 1e-3  # the rounds did move the mesh
    np.testing.assert_array_equal(dn.normal_filter_rounds(vertices, noisy.triangles, config, 0), vertices)


def test_an_integer_smooth_is_that_many_taubin_iterations_after_the_rounds():
    mesh = _sphere(2)
    noisy = dn.noisy_copy(mesh, 0.4, seed=6)
    info: dict = {}
    out = dn.filter_normals_eggc(noisy.vertices, noisy.triangles, dn.NormalFilterConfig(smooth=4), info)
    alone = dn.filter_normals_eggc(noisy.vertices, noisy.triangles, dn.NormalFilterConfig(smooth=0))
    np.testing.assert_array_equal(out, taubin(alone, noisy.triangles, iterations=4))
    assert info == {"smooth_iterations": 4, "extra_rounds": 0}
    config = dn.NormalFilterConfig()
    expected = dn.normal_filter_rounds(noisy.vertices, noisy.triangles, config, config.rounds)
    np.testing.assert_array_equal(alone, expected)  # the default's rounds, nothing after them


def _plane(n=4, tilt=0.0):
    xs, ys = np.meshgrid(np.arange(n + 1.0), np.arange(n + 1.0))
    vertices = np.stack([xs.ravel(), ys.ravel(), tilt * xs.ravel()], 1)
    k = np.arange((n + 1) * n).reshape(n + 1, n)[:n, :n].ravel() + np.repeat(np.arange(n), n)
    triangles = np.concatenate([np.stack([k, k + 1, k + n + 2], 1), np.stack([k, k + n + 2, k + n + 1], 1)])
    return vertices, triangles


def test_gauss_map_spread_counts_cells_by_area():
    """One normal: one cell of 2000. Two normals, 0.9 and 0.1 of the area: the first holds 0.8
    alone, two cells are needed for 0.95. Zero area: 0.0."""
    vertices, triangles = _plane()
    assert dn.gauss_map_spread(vertices, triangles) == 1 / 2000
    assert dn.gauss_map_spread(0.01 * vertices, triangles) == 1 / 2000  # an area far below 1
    assert dn.gauss_map_spread(vertices, triangles, cells=500) == 1 / 500
    two = np.array([[0, 0, 0], [3, 0, 0], [0, 3, 0], [0, 0, 0], [0, 1, 0], [0, 0, 2 / 9]])
    faces = np.array([[0, 1, 2], [3, 4, 5]])  # areas 4.5 and 1/9: 0.976 and 0.024 of the total
    assert dn.gauss_map_spread(two, faces) == 1 / 2000
    assert dn.gauss_map_spread(two, faces, share=0.99) == 2 / 2000
    assert dn.gauss_map_spread(np.zeros((3, 3)), np.array([[0, 1, 2]])) == 0.0


def test_gauss_map_spread_of_uniform_normals_is_near_the_share():
    """Equal cells: normals spread evenly over the sphere need about ``share`` of them."""
    s = trimesh.creation.icosphere(5)
    spread = dn.gauss_map_spread(np.array(s.vertices), np.array(s.faces))
    assert abs(spread - 0.8) < 0.05, spread


@pytest.mark.parametrize(
    ("option", "value", "flag"),
    [
        ("p", 1.0, "--eggc-p"),
        ("p", 2.01, "--eggc-p"),
        ("lam", 0.0, "--eggc-lam"),
        ("lam", float("nan"), "--eggc-lam"),
        ("K", 0, "--eggc-iters"),
        ("rounds", 0, "--eggc-rounds"),
        ("eps", 0.0, "--eggc-eps"),
        ("vertex_iterations", -1, "--vertex-iters"),
        ("smooth", -1, "--eggc-smooth"),
        ("smooth", 2.5, "--eggc-smooth"),
        ("smooth", "more", "--eggc-smooth"),
        ("dual_weights", "area", "--eggc-weights"),
    ],
)
def test_each_filter_option_is_refused_just_outside_its_range(option, value, flag):
    with pytest.raises(GGConvError, match=f"^{flag}|unknown {flag}"):
        dn.NormalFilterConfig(**{option: value}).validate()


def test_an_unknown_dual_weighting_is_refused_with_the_choices():
    with pytest.raises(GGConvError, match=r"^unknown --eggc-weights 'area'; choose one of unit, length$"):
        dn.NormalFilterConfig(dual_weights="area").validate()


def test_the_filter_options_at_the_edges_of_their_ranges_are_accepted():
    dn.NormalFilterConfig(p=2.0, K=1, rounds=1, vertex_iterations=0, smooth=0, dual_weights="unit").validate()
    dn.NormalFilterConfig(p=1.0001, lam=1e-9, eps=1e-9, smooth="auto", dual_weights="length").validate()

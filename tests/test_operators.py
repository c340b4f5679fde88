import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.csgraph as csgraph
import torch
from helpers import reference_p_laplacian, sphere_mesh

from ggconv.errors import GGConvError
from ggconv.mesh import load_mesh, make_sphere, mesh_from_arrays
from ggconv.operators import (
    WEIGHT_KINDS,
    build_operators,
    cotangent_weights,
    dual_graph_laplacian,
    edge_adjacent_faces,
    laplacian_norm_bound,
    locality_order,
)
from ggconv.torch_operators import GraphOperator, symmetric_matmul, tall_gram


@pytest.mark.parametrize("weights", WEIGHT_KINDS)
def test_laplacian_is_symmetric_psd_with_its_spectrum_under_the_norm_bound(weights):
    mesh = sphere_mesh(2, jitter=0.1)
    ops = build_operators(mesh, weights, cache=False)
    lap = ops.laplacian.toarray()
    assert np.abs(lap - lap.T).max() < 1e-14
    ev = np.linalg.eigvalsh(lap)
    assert ev.min() > -1e-12
    assert np.abs(lap @ np.sqrt(ops.degrees)).max() < 1e-12  # D^1/2 1 spans the null space
    assert ev.max() <= ops.norm_bound and ops.norm_bound - ev.max() < 1e-3
    if ops.weights.data.min() >= 0:  # non-negative weights: the spectrum lies in [0, 2]
        assert ops.norm_bound <= 2.0


def test_signed_cotangent_spectrum_beyond_2_is_bounded_by_gershgorin(monkeypatch):
    import ggconv.operators as operators

    # the kite of the test below: its long edge's weight is about -4.9
    v = np.array([[-1.0, 0, 0], [1.0, 0, 0], [0, 0.1, 0], [0, -0.1, 0]])
    mesh = mesh_from_arrays(v, np.array([[0, 1, 2], [1, 0, 3]]), normalize=False)
    lap = build_operators(mesh, "cotan", cache=False).laplacian
    top = np.linalg.eigvalsh(lap.toarray())[-1]
    assert top > 2.0
    monkeypatch.setattr(operators, "_LANCZOS_NORM_LIMIT", 2)  # the analytic path
    assert top <= laplacian_norm_bound(lap) == pytest.approx(np.abs(lap.toarray()).sum(1).max())


def test_eggc_refuses_signed_weights():
    from ggconv.nn import EGGC

    op = GraphOperator.from_operators(
        build_operators(sphere_mesh(2, jitter=0.3), "cotan", cache=False), dtype=torch.float64
    )
    assert not op.nonnegative
    with pytest.raises(
        GGConvError,
        match=r"^E-GGC needs non-negative edge weights \(its w_ij enter powers\); "
        r"these are signed: use --weights robust or cotan-clamped$",
    ):
        EGGC(3)(torch.randn(op.num_nodes, 3, dtype=torch.float64), op)


def test_cotan_with_the_lumped_mass_gives_lapys_eigenvalues_and_robust_comes_close(shared_meshes):
    """LaPy's FEM Laplace-Beltrami solver (lumped mass) on bunny2503: the signed cotangent
    stiffness with our lumped mass is the same matrix pair (eigenvalues 2-20 to round-off); the
    default robust weights (intrinsic Delaunay) come within 0.18% (median), while clamping the 1,027
    negative weights of 7,503 edges moves them by 22%."""
    lapy = pytest.importorskip("lapy")
    from ggconv.baselines.lanczos import lanczos_eigenpairs

    mesh = load_mesh(shared_meshes / "common" / "bunny2503.obj")
    k = 20
    reference = lapy.Solver(lapy.TriaMesh(mesh.vertices, mesh.triangles), lump=True).eigs(k=k)[0][1:]

    def median_deviation(weights):
        ops = build_operators(mesh, weights, cache=False)
        values = lanczos_eigenpairs(ops.stiffness, k, mass=ops.mass).values[1:]
        return float(np.median(np.abs(values / reference - 1)))

    assert median_deviation("cotan") < 1e-9
    assert median_deviation("robust") < 0.005
    assert median_deviation("cotan-clamped") > 0.1


def test_norm_bound_by_lanczos_on_a_larger_mesh():
    mesh = sphere_mesh(4, jitter=0.05)  # 2,562 vertices: the Lanczos path
    lap = build_operators(mesh, cache=False).laplacian
    bound = laplacian_norm_bound(lap)
    top = np.linalg.eigvalsh(lap.toarray())[-1]
    assert top <= bound < top + 1e-3


def test_norm_bound_is_the_analytic_2_above_the_lanczos_limit(monkeypatch):
    import ggconv.operators as operators

    monkeypatch.setattr(operators, "_LANCZOS_NORM_LIMIT", 100)
    lap = build_operators(sphere_mesh(2), cache=False).laplacian
    assert laplacian_norm_bound(lap) == 2.0 >= np.linalg.eigvalsh(lap.toarray())[-1]


@pytest.mark.parametrize("weights", ["robust", "cotan"])
def test_mass_sums_to_surface_area(weights):
    mesh = sphere_mesh(2, jitter=0.1)
    ops = build_operators(mesh, weights, cache=False)
    tri = mesh.vertices[mesh.triangles]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1).sum()
    assert ops.mass.sum() == pytest.approx(area, rel=1e-12)
    assert np.all(ops.mass > 0)


def test_robust_weights_are_non_negative_where_cotan_is_negative():
    # A flat kite whose shared edge (0, 1) faces two angles of about 168.6 degrees.
    v = np.array([[-1.0, 0, 0], [1.0, 0, 0], [0, 0.1, 0], [0, -0.1, 0]])
    f = np.array([[0, 1, 2], [1, 0, 3]])
    w, n_negative = cotangent_weights(v, f)
    # cot 168.58° = -4.95 on each side: w = (cot a + cot b) / 2
    assert n_negative == 1 and w[0, 1] == pytest.approx(1 / np.tan(2 * np.arctan(10)), rel=1e-12)
    clamped, n_clamped = cotangent_weights(v, f, clamp=True)
    assert n_clamped == 1 and clamped[0, 1] == 0.0
    # Edge (0, 2) lies in one triangle, opposite the angle at vertex 1:
    # cot = <(-2, 0), (-1, 0.1)> / |(-2, 0) x (-1, 0.1)| = 2 / 0.2 = 10, so w = 10 / 2.
    for weights in (w, clamped):
        assert weights[0, 2] == pytest.approx(5.0, rel=1e-12)
        assert weights[1, 2] == pytest.approx(5.0, rel=1e-12)
    mesh = mesh_from_arrays(v, f, normalize=False)
    robust = build_operators(mesh, "robust", cache=False)
    assert robust.weights.data.min() >= 0
    for kind in ("cotan", "cotan-clamped"):
        assert build_operators(mesh, kind, cache=False).n_negative_weights == 1
    assert build_operators(mesh, "cotan", cache=False).degrees.min() > 0


def test_cotangent_weights_of_a_right_triangle():
    v = np.array([[0.0, 0, 0], [1.0, 0, 0], [0, 1.0, 0]])
    w, n_negative = cotangent_weights(v, np.array([[0, 1, 2]]))
    # The right angle at vertex 0 faces edge (1, 2): cot 90° = 0; the 45° angles give 1/2.
    assert n_negative == 0
    assert w[1, 2] == pytest.approx(0.0, abs=1e-15)
    assert w[0, 1] == pytest.approx(0.5) and w[0, 2] == pytest.approx(0.5)


def test_isolated_vertices_and_components_give_finite_operators():
    # Two separate edges and one isolated node.
    edge_index = torch.tensor([[0, 1, 2, 3], [1, 0, 3, 2]])
    op = GraphOperator.from_edge_index(edge_index, num_nodes=5, dtype=torch.float64)
    lap = op.scipy().toarray()
    assert np.all(np.isfinite(lap))
    assert lap[4, 4] == 1.0 and np.count_nonzero(lap[4]) == 1
    ev = np.linalg.eigvalsh(lap)
    assert np.sum(ev < 1e-12) == 2  # one zero eigenvalue per component with edges
    x = torch.randn(5, 3, dtype=torch.float64)
    assert torch.isfinite(op.matmul(x)).all()


def test_from_edge_index_matches_mesh_operator():
    mesh = sphere_mesh(1, jitter=0.1)
    ops = build_operators(mesh, cache=False)
    coo = ops.weights.tocoo()
    edge_index = torch.from_numpy(np.vstack([coo.row, coo.col]))
    op = GraphOperator.from_edge_index(edge_index, torch.from_numpy(coo.data), dtype=torch.float64)
    assert abs(op.scipy() - ops.laplacian).max() < 1e-14


def test_from_edge_index_rejects_bad_input():
    with pytest.raises(GGConvError):
        GraphOperator.from_edge_index(torch.tensor([[0, 5]]).T, num_nodes=3)
    with pytest.raises(GGConvError):
        GraphOperator.from_edge_index(torch.tensor([[0, 1], [1, 0]]), torch.tensor([1.0, -1.0]))


def test_sparse_product_and_its_backward_are_products_with_L():
    mesh = sphere_mesh(2, jitter=0.1)
    ops = build_operators(mesh, cache=False)
    op = GraphOperator.from_operators(ops, dtype=torch.float64)
    x = torch.randn(mesh.n_vertices, 4, dtype=torch.float64, requires_grad=True)
    y = op.matmul(x)
    np.testing.assert_allclose(y.detach().numpy(), ops.laplacian @ x.detach().numpy(), atol=1e-13)
    g = torch.randn_like(y)
    (grad,) = torch.autograd.grad(y, x, g)
    np.testing.assert_allclose(grad.numpy(), ops.laplacian @ g.numpy(), atol=1e-13)
    v = torch.randn(mesh.n_vertices, dtype=torch.float64)
    np.testing.assert_allclose(
        symmetric_matmul(op.laplacian, v).numpy(), ops.laplacian @ v.numpy(), atol=1e-13
    )


def test_p_laplacian_at_p_2_is_the_laplacian_of_A():
    op = GraphOperator.from_operators(
        build_operators(sphere_mesh(2, jitter=0.1), cache=False), dtype=torch.float64
    )
    x = torch.randn(op.num_nodes, 3, dtype=torch.float64)
    # (11) with w = A_ij: sum_j w_ij (x_i - x_j) = (diag(A 1) - A) x. It is L x = (I - A) x only
    # where the rows of A sum to 1, which the symmetric normalization does not promise.
    a = np.eye(op.num_nodes) - op.scipy().toarray()
    expected = (np.diag(a.sum(1)) - a) @ x.numpy()
    np.testing.assert_allclose(reference_p_laplacian(x, op, 2.0).numpy(), expected, atol=1e-12)


def test_p_laplacian_is_the_gradient_of_the_smoothed_eggc_energy():
    from ggconv.nn import functional as F

    op = GraphOperator.from_operators(
        build_operators(sphere_mesh(1, jitter=0.1), cache=False), dtype=torch.float64
    )
    x = torch.randn(op.num_nodes, 3, dtype=torch.float64, requires_grad=True)
    p, eps = 1.4, 1e-2
    # the fidelity term vanishes at y = x, so the gradient is the smooth part's alone
    energy = F.eggc_energy(x, op, 1.0, p, x.detach(), torch.tensor(eps, dtype=torch.float64))
    (grad,) = torch.autograd.grad(energy, x)
    torch.testing.assert_close(reference_p_laplacian(x.detach(), op, p, eps), grad)


def test_eggc_converges_to_the_solution_of_its_euler_lagrange_equation():
    """E-GGC's fixed point x* solves Δ_p x* + λ (x* - y) = 0 (the minimizer of (51), ε-smoothed),
    with the p-Laplacian computed independently."""
    from ggconv.nn import functional as F

    op = GraphOperator.from_operators(
        build_operators(sphere_mesh(1, jitter=0.1), cache=False), dtype=torch.float64
    )
    y = torch.randn(op.num_nodes, 2, dtype=torch.float64)
    p, lam = 1.5, 0.7
    epsilon = F.eggc_epsilon(y, op, 1e-1)
    x = F.eggc(y, op, lam, p, K=3000, y=y, epsilon=epsilon)
    residual = reference_p_laplacian(x, op, p, float(epsilon)) + lam * (x - y)
    assert float(residual.abs().max()) < 1e-9 * float(y.abs().max())
    assert float((x - y).abs().max()) > 0.1  # a non-trivial minimizer, not the input


def test_operator_cache_round_trip(tmp_path):
    mesh = sphere_mesh(2, jitter=0.1)
    first = build_operators(mesh, "cotan", cache_dir=tmp_path)
    files = list(tmp_path.glob("operators-*.npz"))
    assert len(files) == 1
    again = build_operators(mesh, "cotan", cache_dir=tmp_path)
    assert abs(again.laplacian - first.laplacian).max() == 0
    assert again.norm_bound == first.norm_bound
    build_operators(mesh, "uniform", cache_dir=tmp_path)
    assert len(list(tmp_path.glob("operators-*.npz"))) == 2
    files[0].write_bytes(b"damaged")  # a damaged cache entry is rebuilt
    assert abs(build_operators(mesh, "cotan", cache_dir=tmp_path).laplacian - first.laplacian).max() == 0


def test_cache_files_are_user_only_and_signed_so_a_planted_entry_is_rebuilt(tmp_path, monkeypatch):
    """An entry planted with the right structure (and a plain checksum would be right too) but
    wrong values fails its HMAC, whose key only this user can read, and is rebuilt."""
    import stat

    from ggconv import _cache, operators

    mesh = sphere_mesh(2, jitter=0.1)
    first = build_operators(mesh, "cotan", cache_dir=tmp_path)
    (entry,) = tmp_path.glob("operators-*.npz")
    assert (
        stat.S_IMODE(entry.stat().st_mode) == 0o600
        and stat.S_IMODE((tmp_path / "key").stat().st_mode) == 0o600
    )
    arrays = _cache.load(entry.name, tmp_path)
    assert arrays is not None
    planted = {**arrays, "data": 2 * arrays["data"]}
    with open(entry, "wb") as fh:  # the same layout, a MAC of another key
        np.savez(fh, **planted, ggconv_mac=np.array(_cache._mac(b"k" * 32, entry.name, planted)))
    entry.chmod(0o600)
    assert _cache.load(entry.name, tmp_path) is None
    again = build_operators(mesh, "cotan", cache_dir=tmp_path)
    assert abs(again.weights - first.weights).max() == 0
    assert _cache.load(entry.name, tmp_path) is not None  # rebuilt and signed again
    # an entry renamed onto another mesh's name is refused (the MAC binds the name)
    other = tmp_path / "operators-0123.npz"
    other.write_bytes(entry.read_bytes())
    other.chmod(0o600)
    assert _cache.load(other.name, tmp_path) is None
    # a key file others can read is not trusted: the cache is then neither read nor written
    (tmp_path / "key").chmod(0o644)
    with monkeypatch.context() as patch:
        patch.setattr(operators, "_operators_from", lambda *a: pytest.fail("read an untrusted cache"))
        build_operators(mesh, "cotan", cache_dir=tmp_path)
    assert _cache.save("x.npz", {"a": np.ones(2)}, tmp_path) is None


def test_unknown_weights_and_point_cloud_options():
    mesh = sphere_mesh(1)
    with pytest.raises(GGConvError, match="unknown weights 'harmonic'; choose one of robust, cotan, "):
        build_operators(mesh, "harmonic", cache=False)
    cloud = mesh_from_arrays(np.random.default_rng(0).standard_normal((200, 3)), None)
    ops = build_operators(cloud, "robust", cache=False)
    ev = np.linalg.eigvalsh(ops.laplacian.toarray())
    assert np.all(np.isfinite(ev)) and ev.min() > -1e-10 and ev.max() < 2 + 1e-10
    with pytest.raises(GGConvError, match="point cloud"):
        build_operators(cloud, "cotan", cache=False)


def _n_components(matrix) -> int:
    return csgraph.connected_components(sp.csr_matrix(matrix), directed=False)[0]


def test_quad_mesh_uniform_graph_keeps_quad_edges(shared_meshes):
    mesh = load_mesh(shared_meshes / "common" / "horse_quad.obj")
    ops = build_operators(mesh, "uniform", cache=False)
    assert sp.triu(ops.weights, k=1).nnz == 4796  # V - E + F = 2400 - 4796 + 2398 = 2
    robust = build_operators(mesh, "robust", cache=False)
    assert sp.triu(robust.weights, k=1).nnz > 4796  # the triangulation adds the diagonals


def test_spot_welds_to_one_connected_operator(shared_meshes):
    mesh = load_mesh(shared_meshes / "spot" / "spot_triangulated.obj")
    assert mesh.n_vertices == 2930
    ops = build_operators(mesh, cache=False)
    assert ops.n_vertices == 2930
    assert _n_components(ops.weights) == 1
    assert np.all(np.isfinite(ops.laplacian.data))


def test_dual_graph_links_faces_that_share_an_edge():
    # a tetrahedron: every face shares an edge with the three others; a strip of two triangles
    # sharing one edge, plus one touching them at a vertex only
    tet = np.array([[0, 1, 2], [0, 3, 1], [1, 3, 2], [0, 2, 3]])
    lap = dual_graph_laplacian(tet).toarray()
    np.testing.assert_allclose(lap, np.eye(4) - (np.ones((4, 4)) - np.eye(4)) / 3)
    strip = np.array([[0, 1, 2], [2, 1, 3], [3, 4, 5]])
    np.testing.assert_array_equal(edge_adjacent_faces(strip), [[0, 1]])
    lap = dual_graph_laplacian(strip).toarray()
    assert lap[0, 1] == pytest.approx(-1.0) and not lap[2, :2].any()  # the third face: no neighbour


def test_dual_graph_laplacian_takes_one_weight_per_adjacent_pair():
    import trimesh

    from ggconv.operators import edge_adjacent_faces

    triangles = np.asarray(trimesh.creation.box().faces)
    pairs = edge_adjacent_faces(triangles)
    unit = dual_graph_laplacian(triangles)
    np.testing.assert_allclose(
        dual_graph_laplacian(triangles, np.full(len(pairs), 3.0)).toarray(), unit.toarray()
    )
    weights = np.linspace(0.1, 1.0, len(pairs))
    weighted = dual_graph_laplacian(triangles, weights).toarray()
    f, g = pairs[0]
    degree = np.zeros(len(triangles))
    np.add.at(degree, pairs[:, 0], weights)
    np.add.at(degree, pairs[:, 1], weights)
    assert weighted[f, g] == pytest.approx(-weights[0] / np.sqrt(degree[f] * degree[g]))
    with pytest.raises(
        GGConvError,
        match=rf"expected {len(pairs)} \(one per adjacent face pair\), got shape \({len(pairs) - 1},\)",
    ):
        dual_graph_laplacian(triangles, weights[:-1])


@pytest.mark.parametrize("rows", [10, 200, 203])
def test_tall_gram_sums_blocks_and_differentiates(monkeypatch, rows):
    import ggconv.torch_operators as torch_operators

    # 10 rows: one product; 200: 28 batches of 7 and 4 rows left; 203: 29 batches of 7
    monkeypatch.setattr(torch_operators, "GRAM_BATCHES", 3)
    monkeypatch.setattr(torch_operators, "GRAM_ROWS", 7)
    a = torch.randn(rows, 4, dtype=torch.float64, requires_grad=True)
    b = torch.randn(rows, 6, dtype=torch.float64)[:, ::2].requires_grad_()  # a strided operand
    torch.testing.assert_close(tall_gram(a, b), a.T @ b, rtol=0, atol=1e-12)
    assert torch.autograd.gradcheck(tall_gram, (a, b))


@pytest.mark.parametrize("rows", [10, 300])
def test_tall_linear_is_linear_and_differentiates(rows):
    from ggconv.torch_operators import tall_linear

    torch.manual_seed(rows)
    x = torch.randn(rows, 4, dtype=torch.float64, requires_grad=True)
    weight = torch.randn(3, 4, dtype=torch.float64, requires_grad=True)
    bias = torch.randn(3, dtype=torch.float64, requires_grad=True)
    torch.testing.assert_close(tall_linear(x, weight, bias), torch.nn.functional.linear(x, weight, bias))
    assert torch.autograd.gradcheck(tall_linear, (x, weight, bias))


def test_sparse_matmul_scales_the_product():
    from ggconv.torch_operators import sparse_matmul

    lap = build_operators(sphere_mesh(subdivisions=1), cache=False).laplacian
    op = GraphOperator(lap, dtype=torch.float64)
    x = torch.randn(lap.shape[0], 5, dtype=torch.float64)
    expected = torch.from_numpy(lap @ x.numpy())
    torch.testing.assert_close(sparse_matmul(op.laplacian, x), expected)
    torch.testing.assert_close(sparse_matmul(op.laplacian, x, alpha=-0.5), -0.5 * expected)


def test_locality_order_is_a_permutation_that_narrows_the_band():
    mesh = sphere_mesh(subdivisions=3)
    lap = build_operators(mesh, cache=False).laplacian
    scrambled = np.random.default_rng(0).permutation(lap.shape[0])
    lap = lap[scrambled][:, scrambled].tocsr()
    order = locality_order(lap)
    assert np.array_equal(np.sort(order), np.arange(lap.shape[0]))
    band = lambda m: int(np.max(np.abs(m.tocoo().row - m.tocoo().col)))  # noqa: E731
    assert band(lap[order][:, order]) < band(lap) / 4
    x = torch.randn(lap.shape[0], 3)
    renumbered = GraphOperator(lap[order][:, order])
    assert torch.allclose(renumbered.matmul(x[order]), GraphOperator(lap).matmul(x)[order], atol=1e-5)


def test_point_clouds_too_small_or_on_a_line_are_refused_in_words():
    from ggconv.operators import POINT_CLOUD_MIN_POINTS, robust_weights

    with pytest.raises(GGConvError, match=f"at least {POINT_CLOUD_MIN_POINTS} points"):
        robust_weights(np.random.default_rng(0).random((4, 3)), np.zeros((0, 3), np.int64))
    t = np.linspace(0, 1, 40)
    with pytest.raises(GGConvError, match="one line"):
        robust_weights(np.stack([t, 2 * t, 0 * t], 1), np.zeros((0, 3), np.int64))
    # off the origin and at a large scale, a line up to round-off relative to its extent is still one
    rng = np.random.default_rng(0)
    line = np.stack([1000 * t + 5, 2000 * t, 0 * t + 7], 1) + 1e-7 * rng.standard_normal((40, 3))
    with pytest.raises(
        GGConvError, match="^the point cloud's points all lie on one line: it has no surface Laplacian$"
    ):
        robust_weights(line, np.zeros((0, 3), np.int64))
    # a flat patch (a plane's sample: rank 2) has a Laplacian
    flat = np.c_[rng.random(40), 0.3 * rng.random(40), np.zeros(40)]
    assert robust_weights(flat, np.zeros((0, 3), np.int64))[0].shape == (40, 40)
    w, mass = robust_weights(rng.random((POINT_CLOUD_MIN_POINTS, 3)), np.zeros((0, 3), np.int64))
    assert w.shape == (POINT_CLOUD_MIN_POINTS,) * 2 and (mass > 0).all()


def test_a_vertex_on_a_polygon_side_gets_no_weights_instead_of_a_crash():
    # the fan of the quad (0, 1, 2, 3) from corner 0 has the zero-area triangle (0, 1, 2): vertex 1
    # lies on the diagonal 0-2, so no triangle of the computational mesh references it
    mesh = mesh_from_arrays(
        np.array([[0, 0, 0], [0.5, 0.5, 0], [1, 1, 0], [0, 1, 0], [0.5, 0.5, 1.0]]),
        [[0, 1, 2, 3], [0, 3, 4], [3, 2, 4], [2, 0, 4]],
    )
    assert 1 not in mesh.triangles
    ops = build_operators(mesh, cache=False)
    assert ops.mass[1] == 0 and ops.degrees[1] == 0 and (np.delete(ops.mass, 1) > 0).all()
    assert np.isfinite(ops.laplacian.data).all()


def test_the_norm_bound_falls_back_to_2_when_lanczos_does_not_converge(monkeypatch):
    import ggconv.operators as operators

    lap = build_operators(make_sphere(4), cache=False).laplacian  # 2,562 vertices: the Lanczos path
    assert lap.shape[0] > operators._DENSE_NORM_LIMIT
    assert operators.laplacian_norm_bound(lap) < 2.0
    monkeypatch.setattr(operators, "_NORM_LANCZOS_MAXITER", 1)
    assert operators.laplacian_norm_bound(lap) == 2.0


def _dense_normalized_laplacian(w: np.ndarray) -> np.ndarray:
    d = w.sum(1)
    inv = np.where(d > 0, 1 / np.sqrt(np.where(d > 0, d, 1)), 0.0)
    return np.eye(len(w)) - inv[:, None] * w * inv[None, :]


@pytest.mark.parametrize("weights", WEIGHT_KINDS)
def test_build_operators_assembles_the_weights_degrees_laplacian_and_mass_of_its_formulas(weights):
    import robust_laplacian

    mesh = sphere_mesh(2, jitter=0.3)  # 48 negative cotangent weights, not intrinsic Delaunay
    v, t = mesh.vertices, mesh.triangles
    n = mesh.n_vertices
    if weights == "uniform":  # (5): 1 on every edge of the polygon graph
        expected = np.zeros((n, n))
        expected[mesh.edges[:, 0], mesh.edges[:, 1]] = expected[mesh.edges[:, 1], mesh.edges[:, 0]] = 1.0
    elif weights == "robust":  # robust-laplacian's stiffness, negated off the diagonal
        stiffness, _ = robust_laplacian.mesh_laplacian(v, t)
        expected = np.maximum(-stiffness.toarray(), 0.0)
        np.fill_diagonal(expected, 0.0)
    else:
        expected = cotangent_weights(v, t, clamp=weights == "cotan-clamped")[0].toarray()
    ops = build_operators(mesh, weights, cache=False)
    assert ops.weights_kind == weights
    np.testing.assert_allclose(ops.weights.toarray(), expected, rtol=1e-12, atol=1e-14)
    assert not ops.weights.diagonal().any()
    np.testing.assert_allclose(ops.degrees, expected.sum(1), rtol=1e-12)
    np.testing.assert_allclose(ops.laplacian.toarray(), _dense_normalized_laplacian(expected), atol=1e-12)
    area = 0.5 * np.linalg.norm(np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]]), axis=1)
    mass = np.zeros(n)
    np.add.at(mass, t.ravel(), np.repeat(area / 3, 3))  # (16) for every kind on a mesh
    np.testing.assert_allclose(ops.mass, mass, rtol=1e-12)
    assert ops.n_negative_weights == (
        int((sp.triu(ops.weights, 1).data < 0).sum())
        if weights == "cotan"
        else cotangent_weights(v, t)[1]
        if weights == "cotan-clamped"
        else 0
    )
    graph_op = GraphOperator.from_operators(ops)
    assert graph_op.dtype == torch.float32 and graph_op.norm_bound == ops.norm_bound
    assert GraphOperator.from_operators(ops, dtype=torch.float64).dtype == torch.float64


def test_a_degenerate_triangle_adds_no_cotangent_weight():
    # triangle (0, 1, 3) has zero area (vertex 3 lies on the edge 0-1): its angles have no cotangent
    v = np.array([[0.0, 0, 0], [1.0, 0, 0], [0, 1.0, 0], [0.5, 0, 0], [0, 0, 0]])
    w, n_negative = cotangent_weights(v, np.array([[0, 1, 2], [0, 1, 3]]))
    assert w.shape == (5, 5) and n_negative == 0 and np.isfinite(w.data).all()
    assert w[0, 1] == pytest.approx(0.5) and w[0, 3] == 0 and w[1, 3] == 0
    assert not w.diagonal().any()


def test_a_last_vertex_that_no_triangle_references_keeps_its_row():
    from ggconv.operators import lumped_mass, robust_weights, uniform_weights

    v = np.array([[0.0, 0, 0], [1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0], [5.0, 5, 5]])
    t = np.array([[0, 1, 2], [0, 3, 1], [1, 3, 2], [0, 2, 3]])  # a tetrahedron; vertex 4 unused
    w, mass = robust_weights(v, t)
    assert w.shape == (5, 5) and mass.shape == (5,) and mass[4] == 0 and w[4].nnz == 0
    np.testing.assert_allclose(mass[:4], lumped_mass(v, t)[:4], rtol=0.5)  # near the barycentric mass
    assert lumped_mass(v, t).shape == (5,) and lumped_mass(v, t)[4] == 0
    assert cotangent_weights(v, t)[0].shape == (5, 5)
    uniform = uniform_weights(np.array([[0, 1], [1, 2], [1, 0]]), 5)  # (1, 0) repeats (0, 1)
    np.testing.assert_array_equal(uniform.toarray()[:3, :3], [[0, 1, 0], [1, 0, 1], [0, 1, 0]])
    assert uniform.shape == (5, 5)


def test_the_norm_bound_of_an_empty_graph_is_0_and_lanczos_adds_its_residual(monkeypatch):
    import ggconv.operators as operators

    assert laplacian_norm_bound(sp.csr_matrix((0, 0))) == 0.0
    lap = build_operators(make_sphere(4), cache=False).laplacian  # the Lanczos path
    top_value, top_vector = _top_eigenpair(lap)
    # an approximate eigenvector (as ARPACK returns at its tolerance): θ below the top, with a residual
    vector = top_vector + 0.01 * np.random.default_rng(0).standard_normal(len(top_vector))
    vector /= np.linalg.norm(vector)
    theta = float(vector @ (lap @ vector))
    residual = float(np.linalg.norm(lap @ vector - theta * vector))
    monkeypatch.setattr(operators.spla, "eigsh", lambda *a, **k: (np.array([theta]), vector[:, None]))
    bound = laplacian_norm_bound(lap)
    assert theta < top_value <= bound
    assert bound == pytest.approx(min(2.0, theta + residual + 1e-6 * max(theta, 1.0)), rel=1e-12)


def _top_eigenpair(lap):
    import scipy.sparse.linalg as spla

    vals, vecs = spla.eigsh(lap, k=1, which="LA", tol=1e-12)
    return float(vals[0]), vecs[:, 0]


def test_the_cache_is_read_back_whole_and_keyed_by_vertices_triangles_and_edges(tmp_path, monkeypatch):
    import ggconv.operators as operators

    # a quad with its last vertex on its diagonal 0-1 and a tent over it (as in the polygon-side test
    # below): the quad's fan leaves that vertex out of every triangle, so the robust weights have an
    # empty last row
    quads = mesh_from_arrays(
        np.array([[0, 0, 0], [1, 1, 0], [0, 1, 0], [0.5, 0.5, 1.0], [0.5, 0.5, 0]]),
        [[0, 4, 1, 2], [0, 2, 3], [2, 1, 3], [1, 0, 3]],
    )
    assert 4 not in quads.triangles
    for kind in WEIGHT_KINDS:
        built = build_operators(quads, kind, cache_dir=tmp_path)
        with monkeypatch.context() as patch:  # a second build must read the file, not rebuild
            for name in ("cotangent_weights", "robust_weights", "uniform_weights"):
                patch.setattr(operators, name, lambda *a, **k: pytest.fail("rebuilt instead of read"))
            read = build_operators(quads, kind, cache_dir=tmp_path)
        assert read.weights_kind == kind and read.n_negative_weights == built.n_negative_weights
        assert read.norm_bound == built.norm_bound
        for field in ("weights", "laplacian"):
            assert abs(getattr(read, field) - getattr(built, field)).max() == 0
        np.testing.assert_array_equal(read.degrees, built.degrees)
        np.testing.assert_array_equal(read.mass, built.mass)
    assert len(list(tmp_path.glob("operators-*.npz"))) == len(WEIGHT_KINDS)
    # the same vertices and triangles with other polygon edges (a square and its fan), or moved
    # vertices, or other triangles: new entries
    corners = np.array([[0.0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]])
    square, fan = (
        mesh_from_arrays(corners, faces, normalize=False)
        for faces in ([[0, 1, 2, 3]], [[0, 1, 2], [0, 2, 3]])
    )
    assert (square.vertices == fan.vertices).all() and (square.triangles == fan.triangles).all()
    moved = mesh_from_arrays(corners + 0.01, [[0, 1, 2, 3]], normalize=False)  # the square's edges
    flipped = mesh_from_arrays(corners, [[0, 2, 1], [0, 3, 2]], normalize=False)  # the fan's edges
    assert (moved.edges == square.edges).all() and (flipped.edges == fan.edges).all()
    for mesh in (square, fan, moved, flipped):
        build_operators(mesh, "uniform", cache_dir=tmp_path)
    assert len(list(tmp_path.glob("operators-*.npz"))) == len(WEIGHT_KINDS) + 4


def test_the_cache_folder_is_the_setting_or_under_home(tmp_path, monkeypatch):
    mesh = sphere_mesh(1)
    monkeypatch.setenv("GGCONV_CACHE_DIR", str(tmp_path / "set"))
    build_operators(mesh, "uniform")
    assert len(list((tmp_path / "set").glob("operators-*.npz"))) == 1
    monkeypatch.delenv("GGCONV_CACHE_DIR")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    build_operators(mesh, "uniform")
    assert len(list((tmp_path / "home" / ".cache" / "ggconv").glob("operators-*.npz"))) == 1


def test_robust_laplacians_own_errors_are_reported_with_a_hint(monkeypatch):
    import robust_laplacian

    from ggconv.operators import robust_weights

    def fail(*args):
        raise RuntimeError("non-manifold vertex 7\n  at mesh.cpp:12")

    monkeypatch.setattr(robust_laplacian, "mesh_laplacian", fail)
    monkeypatch.setattr(robust_laplacian, "point_cloud_laplacian", fail)
    mesh = sphere_mesh(1)
    with pytest.raises(
        GGConvError,
        match=r"^robust-laplacian could not build the weights "
        r"\(non-manifold vertex 7\); try --weights uniform$",
    ):
        robust_weights(mesh.vertices, mesh.triangles)
    with pytest.raises(
        GGConvError, match=r"^robust-laplacian could not build the weights \(non-manifold vertex 7\)$"
    ):
        robust_weights(mesh.vertices, np.zeros((0, 3), np.int64))


def test_weight_stats_summarize_each_edge_once():
    v = np.array([[-1.0, 0, 0], [1.0, 0, 0], [0, 0.1, 0], [0, -0.1, 0]])  # the kite: one negative weight
    mesh = mesh_from_arrays(v, np.array([[0, 1, 2], [1, 0, 3]]), normalize=False)
    ops = build_operators(mesh, "cotan", cache=False)
    upper = sp.triu(ops.weights, 1).data
    assert len(upper) == 5
    assert ops.weight_stats() == {
        "kind": "cotan",
        "n_negative": 1,
        "n_zero_degree": 0,
        "min": upper.min(),
        "max": upper.max(),
        "mean": pytest.approx(upper.mean(), rel=1e-15),
    }
    assert ops.weight_stats()["min"] == pytest.approx(1 / np.tan(2 * np.arctan(10)))
    lonely = mesh_from_arrays(
        np.array([[0, 0, 0], [0.5, 0.5, 0], [1, 1, 0], [0, 1, 0], [0.5, 0.5, 1.0]]),
        [[0, 1, 2, 3], [0, 3, 4], [3, 2, 4], [2, 0, 4]],
    )
    stats = build_operators(lonely, "robust", cache=False).weight_stats()  # vertex 1 has no weights
    assert stats["n_zero_degree"] == 1 and stats["n_negative"] == 0 and stats["min"] > 0
    right = mesh_from_arrays(np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]]), [[0, 1, 2]], normalize=False)
    right_ops = build_operators(right, "cotan", cache=False)  # degrees 1, 1/2, 1/2: none is zero
    assert right_ops.degrees.max() <= 1 and right_ops.weight_stats()["n_zero_degree"] == 0
    edgeless = mesh_from_arrays(np.random.default_rng(0).random((40, 3)), None)
    assert set(build_operators(edgeless, "robust", cache=False).weight_stats()) >= {"min", "max", "mean"}


def test_shared_edge_lengths_measure_the_edge_each_face_pair_shares():
    import trimesh

    from ggconv.operators import edge_adjacent_faces, shared_edge_lengths

    vertices = np.array([[0.0, 0, 0], [2, 0, 0], [0, 3, 0], [2, 3, 0]])
    triangles = np.array([[0, 1, 2], [2, 1, 3]])  # they share the diagonal 1-2
    pairs = edge_adjacent_faces(triangles)
    np.testing.assert_allclose(shared_edge_lengths(vertices, triangles, pairs), [np.sqrt(13.0)])
    box = trimesh.creation.box(extents=(1.0, 2.0, 4.0))
    pairs = edge_adjacent_faces(np.asarray(box.faces))
    lengths = shared_edge_lengths(np.asarray(box.vertices), np.asarray(box.faces), pairs)
    # each box edge and each face diagonal once: 4 edges of each extent, 6 diagonals
    expected = sorted(
        [1.0] * 4 + [2.0] * 4 + [4.0] * 4 + [np.sqrt(5.0)] * 2 + [np.sqrt(17.0)] * 2 + [np.sqrt(20.0)] * 2
    )
    np.testing.assert_allclose(sorted(lengths), expected)


def test_shared_edge_lengths_are_the_lengths_of_the_common_sides_in_pair_order():
    """A fan of three triangles around vertex 0: the pairs share the sides 0-2 and 0-3. Float32
    positions are read in float64 and int32 triangles are taken as they are."""
    from ggconv.operators import edge_adjacent_faces, shared_edge_lengths

    vertices = np.array([[0, 0, 0], [1.1, 0, 0], [0.3, 0.7, 0], [-0.9, 0.2, 0.1]], dtype=np.float32)
    triangles = np.array([[0, 1, 2], [0, 2, 3], [0, 3, 1]], dtype=np.int32)
    pairs = edge_adjacent_faces(triangles)
    lengths = shared_edge_lengths(vertices, triangles, pairs)
    assert lengths.dtype == np.float64
    v = vertices.astype(np.float64)
    expected = []
    for f, g in pairs:
        (a, b) = sorted(set(triangles[f]) & set(triangles[g]))
        expected.append(np.linalg.norm(v[a] - v[b]))
    np.testing.assert_array_equal(lengths, expected)
    assert len(set(np.round(lengths, 6))) == 3  # three different sides: the order matters


def test_a_signed_cache_entry_of_another_shape_is_rebuilt(tmp_path):
    from ggconv import _cache
    from ggconv.operators import _cache_key

    mesh = make_sphere(1)
    built = build_operators(mesh, cache_dir=tmp_path)
    name = f"operators-{_cache_key(mesh, 'robust')}.npz"
    wrong = sp.identity(3, format="csr")
    _cache.save(
        name,
        {"data": wrong.data, "indices": wrong.indices, "indptr": wrong.indptr, "shape": [3, 3]},
        tmp_path,
    )
    again = build_operators(mesh, cache_dir=tmp_path)
    assert (again.laplacian != built.laplacian).nnz == 0

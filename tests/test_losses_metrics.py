import numpy as np
import pytest
import scipy.sparse as sp
import torch
from helpers import sphere_operator

from ggconv import losses, metrics


@pytest.fixture(scope="module")
def mesh_op():
    return sphere_operator(2)


def test_exact_eigenvectors_have_zero_er_eor_and_sr_with_full_basis(mesh_op):
    mesh, op = mesh_op
    lap = op.scipy()
    vals, vecs = np.linalg.eigh(lap.toarray())
    basis = vecs[:, :10]
    assert metrics.er(lap, basis) < 1e-24
    assert metrics.eor(basis) < 1e-24
    np.testing.assert_allclose(metrics.rayleigh_quotients(lap, basis), vals[:10], atol=1e-12)
    assert metrics.sr(mesh.vertices, metrics.reconstruct(vecs, mesh.vertices)) < 1e-12
    x = torch.from_numpy(basis)
    assert float(losses.eigen_residual_loss(x, op)) < 1e-22
    assert float(losses.orthonormality_loss(x)) < 1e-22
    torch.testing.assert_close(losses.rayleigh_quotients(x, op), torch.from_numpy(vals[:10]))


def test_metrics_hand_computed():
    lap = sp.csr_matrix(np.array([[1.0, -1.0], [-1.0, 1.0]]))
    x = np.array([[1.0], [0.0]])
    # R = 1, L x - R x = (1, -1) - (1, 0) = (0, -1): ER = 1; xᵀx - I = 0: EOR = 0.
    assert metrics.rayleigh_quotients(lap, x)[0] == pytest.approx(1.0)
    assert metrics.er(lap, x) == pytest.approx(1.0)
    assert metrics.eor(2 * x) == pytest.approx(9.0)  # (4 - 1)² / 1
    m = np.array([[1.0, 2.0], [3.0, 4.0]])
    assert metrics.sr(m, np.zeros_like(m)) == pytest.approx(np.sqrt(30.0) / 2)


def test_loss_59_terms_and_weights(mesh_op):
    mesh, op = mesh_op
    torch.manual_seed(0)
    x = torch.randn(op.num_nodes, 5, dtype=torch.float64) / 10
    v = torch.from_numpy(mesh.vertices)
    total, terms = losses.ggnn_loss(x, op, v, gamma1=2.0, gamma2=3.0)
    lap = op.scipy()
    l1 = metrics.er(lap, x.numpy()) * 5  # ER is L1 / Ne
    l2 = metrics.eor(x.numpy()) * 5
    recon = metrics.reconstruct(x.numpy(), mesh.vertices)
    l3 = np.sum((recon - mesh.vertices) ** 2)
    assert terms["L1"] == pytest.approx(l1) and terms["L2"] == pytest.approx(l2)
    assert terms["L3"] == pytest.approx(l3)
    assert float(total) == pytest.approx(2 * l1 + 3 * l2 + l3)
    direct, terms = losses.ggnn_loss(v + 0.1, op, v, 0.0, 0.0, projection=False)
    assert set(terms) == {"L3"} and float(direct) == pytest.approx(0.01 * v.numel())


@pytest.mark.parametrize("gamma1, gamma2", [(2.0, 3.0), (0.0, 3.0), (2.0, 0.0)])
def test_the_fused_loss_gives_the_terms_functions_values_and_gradients(mesh_op, gamma1, gamma2):
    mesh, op = mesh_op
    torch.manual_seed(1)
    x = (torch.randn(op.num_nodes, 6, dtype=torch.float64) / 10).requires_grad_()
    v = torch.from_numpy(mesh.vertices)
    total, terms = losses.ggnn_loss(x, op, v, gamma1, gamma2)
    (grad,) = torch.autograd.grad(total, x)
    x_ref = x.detach().clone().requires_grad_()
    reference = losses.reconstruction_loss(x_ref, v)
    expected = {"L3": float(reference.detach())}
    for name, gamma, term in (
        ("L1", gamma1, losses.eigen_residual_loss(x_ref, op)),
        ("L2", gamma2, losses.orthonormality_loss(x_ref)),
    ):
        if gamma:
            reference = reference + gamma * term
            expected[name] = float(term.detach())
    (grad_ref,) = torch.autograd.grad(reference, x_ref)
    assert terms.keys() == expected.keys()
    for name in expected:
        assert terms[name] == pytest.approx(expected[name], rel=1e-12)
    assert float(total.detach()) == pytest.approx(float(reference.detach()), rel=1e-12)
    torch.testing.assert_close(grad, grad_ref, rtol=1e-10, atol=1e-12)


def test_the_fused_loss_passes_gradcheck_on_a_small_graph():
    from ggconv.torch_operators import GraphOperator

    lap = sp.csr_matrix(
        np.array(
            [[1.0, -0.5, -0.5, 0.0], [-0.5, 1.0, 0.0, -0.5], [-0.5, 0.0, 1.0, -0.5], [0.0, -0.5, -0.5, 1.0]]
        )
    )
    op = GraphOperator(lap, dtype=torch.float64)
    torch.manual_seed(2)
    x = torch.randn(4, 2, dtype=torch.float64, requires_grad=True)
    v = torch.randn(4, 3, dtype=torch.float64)
    assert torch.autograd.gradcheck(lambda y: losses.ggnn_loss(y, op, v, 0.7, 1.3)[0], (x,))


def test_the_loss_terms_are_the_metrics_twins_with_the_mass():
    """L1 = Ne·ER, L2 = Ne·EOR and the Rayleigh quotients of the generalized problem (22), torch
    against the float64 metrics (docs/paper.md#mass)."""
    from helpers import sphere_mesh

    from ggconv.operators import build_operators
    from ggconv.torch_operators import SymmetricOperator

    mesh = sphere_mesh(2, jitter=0.1)
    ops = build_operators(mesh, "cotan", cache=False)
    x = np.random.default_rng(0).standard_normal((mesh.n_vertices, 4)) / 10
    stiffness, mass = ops.stiffness, ops.mass
    op, b, xt = SymmetricOperator(stiffness, torch.float64), torch.from_numpy(mass), torch.from_numpy(x)
    assert float(losses.eigen_residual_loss(xt, op, b)) == pytest.approx(
        4 * metrics.er(stiffness, x, mass), rel=1e-12
    )
    assert float(losses.orthonormality_loss(xt, b)) == pytest.approx(4 * metrics.eor(x, mass), rel=1e-12)
    np.testing.assert_allclose(
        losses.rayleigh_quotients(xt, op, b).numpy(),
        metrics.rayleigh_quotients(stiffness, x, mass),
        rtol=1e-12,
    )


def test_bilateral_normal_consistency_vanishes_on_a_plane_and_grows_with_noise():
    from ggconv.losses import bilateral_normal_consistency
    from ggconv.mesh import make_grid
    from ggconv.operators import edge_adjacent_faces

    grid = make_grid(12, 12)
    tri = torch.as_tensor(grid.triangles)
    pairs = torch.as_tensor(edge_adjacent_faces(grid.triangles))
    flat = torch.as_tensor(grid.vertices)
    assert float(bilateral_normal_consistency(flat, tri, pairs)) == pytest.approx(0.0, abs=1e-12)
    bumped = flat.clone()
    bumped[:, 2] += 0.02 * torch.as_tensor(np.random.default_rng(0).standard_normal(len(flat)))
    small, large = (
        float(bilateral_normal_consistency(flat + s * (bumped - flat), tri, pairs)) for s in (0.5, 1.0)
    )
    assert 0 < small < large
    # the average is held fixed: the gradient is that of sum(1 - n_f . n̄_f) with n̄ constant
    x = bumped.clone().requires_grad_(True)
    bilateral_normal_consistency(x, tri, pairs).backward()
    assert torch.isfinite(x.grad).all() and x.grad.abs().sum() > 0


def test_mass_weighted_loss_terms_against_the_dense_formulas(mesh_op):
    """With the lumped mass B (docs/paper.md#mass, the module docstring of ggconv.losses):
    R = xᵀLx / xᵀBx (22), L1 = Σ_j ||B^-1/2 (L x_j - R_j B x_j)||², L2 = ||xᵀBx - I||²,
    L3 = ||x xᵀ B V - V||²_B, each computed here densely, and (59) their weighted sum."""
    mesh, op = mesh_op
    rng = np.random.default_rng(1)
    n = op.num_nodes
    b = rng.uniform(0.5, 2.0, n)
    x = rng.standard_normal((n, 4)) / 10
    v = mesh.vertices
    lap = op.scipy().toarray()
    lx = lap @ x
    r = np.einsum("ij,ij->j", x, lx) / np.einsum("ij,ij->j", x, b[:, None] * x)
    l1 = np.sum((lx - r * (b[:, None] * x)) ** 2 / b[:, None])
    l2 = np.sum((x.T @ (b[:, None] * x) - np.eye(4)) ** 2)
    l3 = np.sum(b[:, None] * (x @ (x.T @ (b[:, None] * v)) - v) ** 2)
    xt, vt, bt = torch.from_numpy(x), torch.from_numpy(v), torch.from_numpy(b)
    np.testing.assert_allclose(losses.rayleigh_quotients(xt, op, bt).numpy(), r, rtol=1e-12)
    assert float(losses.eigen_residual_loss(xt, op, bt)) == pytest.approx(l1, rel=1e-12)
    assert float(losses.orthonormality_loss(xt, bt)) == pytest.approx(l2, rel=1e-12)
    assert float(losses.reconstruction_loss(xt, vt, mass=bt)) == pytest.approx(
        l3, rel=1e-12
    )  # projection by default
    total, terms = losses.ggnn_loss(xt, op, vt, 2.0, 3.0, mass=bt)
    assert terms == pytest.approx({"L1": l1, "L2": l2, "L3": l3}, rel=1e-12)
    assert float(total) == pytest.approx(2.0 * l1 + 3.0 * l2 + l3, rel=1e-12)
    y = rng.standard_normal((n, 3))  # Task E's L3 = ||x - V||²_B
    assert float(losses.reconstruction_loss(torch.from_numpy(y), vt, False, bt)) == pytest.approx(
        np.sum(b[:, None] * (y - v) ** 2), rel=1e-12
    )


def _bnc_reference(v, tri, pairs, sigma):
    """Σ_f (a_f / mean a) (1 - n_fᵀ n̄_f), n̄_f the normalized Σ_g exp(-|n_f - n_g|²/2σ²) a_g n_g over
    the faces g edge-adjacent to f (a_g: the area, up to the factor 2 that the ratios drop)."""
    cross = np.cross(v[tri[:, 1]] - v[tri[:, 0]], v[tri[:, 2]] - v[tri[:, 0]])
    area = np.linalg.norm(cross, axis=1)
    normal = cross / area[:, None]
    avg = np.zeros_like(normal)
    for f, g in pairs:
        for a, c in ((f, g), (g, f)):
            avg[a] += np.exp(-np.sum((normal[a] - normal[c]) ** 2) / (2 * sigma**2)) * area[c] * normal[c]
    avg /= np.linalg.norm(avg, axis=1, keepdims=True)
    return float(np.sum(area / area.mean() * (1 - np.sum(normal * avg, axis=1))))


def test_bilateral_normal_consistency_is_its_formula():
    from ggconv.losses import bilateral_normal_consistency
    from ggconv.mesh import make_grid
    from ggconv.operators import edge_adjacent_faces

    grid = make_grid(10, 10)
    rng = np.random.default_rng(2)
    v = grid.vertices + rng.uniform(-0.02, 0.02, grid.vertices.shape) * [1, 1, 0]  # unequal areas
    v[:, 2] += 0.04 * rng.standard_normal(len(v))  # normals ~0.3 apart: the range weights matter
    pairs = edge_adjacent_faces(grid.triangles)
    args = torch.from_numpy(v), torch.as_tensor(grid.triangles), torch.as_tensor(pairs)
    assert float(bilateral_normal_consistency(*args)) == pytest.approx(
        _bnc_reference(v, grid.triangles, pairs, 0.3), rel=1e-10
    )  # the default σ = 0.3
    assert float(bilateral_normal_consistency(*args, range_sigma=0.1)) == pytest.approx(
        _bnc_reference(v, grid.triangles, pairs, 0.1), rel=1e-10
    )


def test_cumulative_sr_is_the_sr_of_each_leading_block():
    rng = np.random.default_rng(4)
    v = rng.standard_normal((40, 3))
    basis = np.linalg.qr(rng.standard_normal((40, 6)))[0]
    expected = [metrics.sr(v, metrics.reconstruct(basis[:, : j + 1], v)) for j in range(6)]
    np.testing.assert_allclose(metrics.cumulative_sr(basis, v), expected, rtol=1e-12)
    mass = rng.uniform(0.5, 2.0, 40)
    b_basis = basis / np.sqrt(mass)[:, None]  # B-orthonormal: ψᵀ B ψ = I
    weighted = [metrics.sr(v, metrics.reconstruct(b_basis[:, : j + 1], v, mass)) for j in range(6)]
    np.testing.assert_allclose(metrics.cumulative_sr(b_basis, v, mass), weighted, rtol=1e-12)


def test_surface_samples_lie_on_the_triangles_in_proportion_to_their_areas():
    # two triangles of areas 0.5 and 4.5 (ratio 1 : 9), in different planes
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 5], [3, 0, 5], [0, 3, 5]], dtype=np.float32)
    t = np.array([[0, 1, 2], [3, 4, 5]])
    s = metrics.surface_samples(v, t, 20_000, seed=3)
    assert s.dtype == np.float64 and s.shape == (20_000, 3)
    upper = s[:, 2] > 2.5
    assert np.all(np.isclose(s[:, 2], 0.0) | np.isclose(s[:, 2], 5.0))  # on one of the two planes
    assert np.all(s[:, :2] >= -1e-12)
    assert np.all(s[~upper, 0] + s[~upper, 1] <= 1 + 1e-12) and np.all(s[upper, 0] + s[upper, 1] <= 3 + 1e-12)
    assert abs(upper.mean() - 0.9) < 0.01  # 3 standard deviations: 0.006
    # uniform within a triangle: the mean is the centroid
    np.testing.assert_allclose(s[upper, :2].mean(0), [1.0, 1.0], atol=0.03)
    np.testing.assert_array_equal(s, metrics.surface_samples(v, t, 20_000, seed=3))
    assert not np.array_equal(s, metrics.surface_samples(v, t, 20_000, seed=4))


def test_chamfer_and_hausdorff_of_a_shifted_plane_are_the_shift():
    v = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], dtype=np.float64)
    t = np.array([[0, 1, 2], [0, 2, 3]])
    shifted = v + [0.0, 0.0, 0.1]
    diagonal = np.sqrt(2.0)
    # every sample's nearest neighbour on the other square is about 0.1 away (just above: the
    # samples do not coincide in x, y)
    c = metrics.chamfer(shifted, t, v, n_samples=4000)
    h = metrics.hausdorff(shifted, t, v, n_samples=4000)
    assert 0.1 / diagonal <= c < 0.105 / diagonal
    assert c <= h < 0.15 / diagonal
    assert metrics.chamfer(v, t, v, n_samples=4000) == 0.0


def test_psnr_of_a_known_error_in_both_colour_types():
    target = np.full((4, 4, 3), 0.5)
    prediction = target + 0.1  # MSE 0.01: 20 dB
    assert metrics.psnr(prediction, target) == pytest.approx(20.0, abs=1e-9)
    as_u8 = lambda a: np.round(a * 255).astype(np.uint8)  # noqa: E731
    assert metrics.psnr(as_u8(prediction), as_u8(target)) == pytest.approx(
        10 * np.log10(1 / np.mean((as_u8(prediction) / 255.0 - as_u8(target) / 255.0) ** 2)), abs=1e-9
    )
    mask = np.zeros((4, 4), bool)
    mask[0, 0] = True
    prediction[1:, :] = 0.0  # outside the mask: not counted
    assert metrics.psnr(prediction, target, mask) == pytest.approx(20.0, abs=1e-9)
    assert metrics.psnr(target, target) == float("inf")


def test_metrics_edge_cases_zero_columns_no_faces_single_pixels_and_their_errors():
    lap = sp.csr_matrix(np.array([[1.0, -1.0], [-1.0, 1.0]]))
    x = np.array([[1.0, 0.0], [-1.0, 0.0]])  # the second column is zero
    np.testing.assert_array_equal(metrics.rayleigh_quotients(lap, x), [2.0, 0.0])
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], dtype=np.float64)
    t = np.array([[0, 1, 2], [1, 3, 2]])
    tilted = v.copy()
    tilted[3, 2] = 1.0  # tilts the second face only
    angle = np.degrees(np.arccos(1 / np.sqrt(3)))  # its normal becomes (-1, -1, 1)/√3
    assert metrics.mad(tilted, v, t) == pytest.approx(angle / 2, rel=1e-12)
    assert metrics.mad(v, v, np.zeros((0, 3), np.int64)) == 0.0
    assert metrics.psnr(np.array([[0.5, 0.5, 0.4]]), np.array([[0.5, 0.5, 0.5]])) == pytest.approx(
        10 * np.log10(3 / 0.01)
    )
    with pytest.raises(ValueError, match="no pixels"):
        metrics.psnr(np.zeros((2, 2, 3)), np.zeros((2, 2, 3)), np.zeros((2, 2)))
    with pytest.raises(ValueError, match="shapes differ"):
        metrics.psnr(np.zeros((2, 2, 3)), np.zeros((3, 2, 3)))


def _reference_ssim(x: np.ndarray, y: np.ndarray, sigma=1.5, truncate=3.5, k1=0.01, k2=0.03) -> float:
    """SSIM written out: an explicit normalized Gaussian window of radius int(truncate σ + 0.5),
    half-sample symmetric padding, the map averaged away from the border, then over channels."""
    radius = int(truncate * sigma + 0.5)
    g = np.exp(-0.5 * (np.arange(-radius, radius + 1) / sigma) ** 2)
    g /= g.sum()

    def blur(a):
        padded = np.pad(a, radius, mode="symmetric")
        rows = np.stack([padded[:, i : i + a.shape[1]] for i in range(2 * radius + 1)]).T @ g
        rows = rows.T
        return np.stack([rows[i : i + a.shape[0], :] for i in range(2 * radius + 1)], -1) @ g

    values = []
    for c in range(x.shape[2]):
        a, b = x[..., c], y[..., c]
        ua, ub = blur(a), blur(b)
        va, vb, vab = blur(a * a) - ua**2, blur(b * b) - ub**2, blur(a * b) - ua * ub
        c1, c2 = k1**2, k2**2
        s = (2 * ua * ub + c1) * (2 * vab + c2) / ((ua**2 + ub**2 + c1) * (va + vb + c2))
        values.append(s[radius:-radius, radius:-radius].mean())
    return float(np.mean(values))


def test_ssim_and_dssim_against_a_written_out_gaussian_ssim():
    rng = np.random.default_rng(8)
    x = rng.uniform(size=(24, 20, 2))
    y = np.clip(x + 0.1 * rng.standard_normal(x.shape), 0, 1)
    expected = _reference_ssim(x, y)
    assert metrics.ssim(x, y) == pytest.approx(expected, abs=1e-12)
    assert metrics.dssim(x, y) == pytest.approx((1 - expected) / 2, abs=1e-12)
    assert metrics.ssim(x, y, sigma=1.0) == pytest.approx(_reference_ssim(x, y, sigma=1.0), abs=1e-12)
    with pytest.raises(ValueError, match="images of one shape"):
        metrics.ssim(x[..., 0], y[..., 0])


def test_spectral_metrics_take_torch_tensors_and_vectors():
    rng = np.random.default_rng(9)
    basis = np.linalg.qr(rng.standard_normal((30, 4)))[0]
    basis[:, 0] *= 1.1  # not quite orthonormal
    assert metrics.eor(torch.from_numpy(basis)) == metrics.eor(basis) > 0
    unit = basis[:, 1] / np.linalg.norm(basis[:, 1])
    assert metrics.eor(unit) == pytest.approx(0.0, abs=1e-28)  # a vector is one column


def test_surface_samples_of_a_zero_area_mesh_spread_over_its_faces():
    v = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0]], dtype=np.float64)  # collinear
    t = np.array([[0, 1, 2], [1, 2, 3]])
    s = metrics.surface_samples(v, t, 4000, seed=0)
    assert np.isfinite(s).all() and np.all(s[:, 1:] == 0)
    # equal odds for the two faces: samples of the second reach beyond x = 2
    assert abs((s[:, 0] > 2).mean() - 0.25) < 0.05


def test_chamfer_uses_the_reference_triangles():
    # the unit square as 2 triangles, and as 8 triangles on a 3 x 3 grid
    v = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], dtype=np.float64)
    t = np.array([[0, 1, 2], [0, 2, 3]])
    g = np.array([[i / 2, j / 2, 0] for j in range(3) for i in range(3)], dtype=np.float64)
    gt = np.array(
        [[j * 3 + i, j * 3 + i + 1, (j + 1) * 3 + i + 1] for j in range(2) for i in range(2)]
        + [[j * 3 + i, (j + 1) * 3 + i + 1, (j + 1) * 3 + i] for j in range(2) for i in range(2)]
    )
    same = metrics.chamfer(v, t, g, gt, n_samples=4000)
    assert same < 0.02  # the same square
    assert metrics.hausdorff(v, t, g, gt, n_samples=4000) < 0.05


@pytest.mark.parametrize("collapsed", [False, True])
def test_chamfer_and_hausdorff_equal_brute_force_also_for_a_collapsed_surface(collapsed):
    from ggconv.mesh import make_sphere

    sphere = make_sphere(2)
    moved = np.zeros_like(sphere.vertices) if collapsed else sphere.vertices * 1.1 + 0.01  # all on the centre
    a = metrics.surface_samples(moved, sphere.triangles, 400)
    b = metrics.surface_samples(sphere.vertices, sphere.triangles, 400)
    distances = np.linalg.norm(a[:, None] - b[None], axis=2)
    diagonal = np.linalg.norm(np.ptp(sphere.vertices, axis=0))
    expected_chamfer = 0.5 * (distances.min(1).mean() + distances.min(0).mean()) / diagonal
    expected_hausdorff = max(distances.min(1).max(), distances.min(0).max()) / diagonal
    assert metrics.chamfer(moved, sphere.triangles, sphere.vertices, n_samples=400) == pytest.approx(
        expected_chamfer, rel=1e-12
    )
    assert metrics.hausdorff(moved, sphere.triangles, sphere.vertices, n_samples=400) == pytest.approx(
        expected_hausdorff, rel=1e-12
    )


def test_metrics_compute_in_float64_from_float32_arrays_and_from_tensors_that_require_grad():
    lap = sphere_operator(2)[1].scipy()
    x32 = np.random.default_rng(0).standard_normal((lap.shape[0], 4)).astype(np.float32)
    expected = metrics.rayleigh_quotients(lap, x32.astype(np.float64))
    np.testing.assert_array_equal(metrics.rayleigh_quotients(lap, x32), expected)
    np.testing.assert_array_equal(
        metrics.rayleigh_quotients(lap, torch.tensor(x32, requires_grad=True)), expected
    )
    assert metrics.er(lap, torch.tensor(x32, requires_grad=True)) == metrics.er(lap, x32.astype(np.float64))


def test_surface_samples_of_no_triangle_one_triangle_and_unequal_small_triangles():
    v = np.array([[0.0, 0, 0], [0.1, 0, 0], [0, 0.1, 0], [0.1, 0.1, 0]])
    np.testing.assert_array_equal(metrics.surface_samples(v, np.zeros((0, 3), np.int64)), v)  # the points
    one = metrics.surface_samples(v, np.array([[0, 1, 2]]), 500)
    assert one.shape == (500, 3) and (one >= -1e-15).all() and (one.sum(1) <= 0.1 + 1e-15).all()
    # total area 0.06 (< 1): triangle 0 (x >= 0) of area 0.045, triangle 1 (x <= 0) of area 0.015
    w = np.array([[0.0, 0, 0], [0.3, 0, 0], [0, 0.3, 0], [-0.1, 0, 0]])
    t = np.array([[0, 1, 2], [0, 2, 3]])
    samples = metrics.surface_samples(w, t, 20_000)
    assert (samples[:, 0] < 0).mean() == pytest.approx(0.015 / 0.06, abs=0.02)  # drawn by area
    np.testing.assert_array_equal(metrics.surface_samples(w, t), metrics.surface_samples(w, t, 50_000, 0))


def test_chamfer_and_hausdorff_take_their_seed_and_defaults_and_scale_by_any_diagonal():
    from scipy.spatial import cKDTree

    square = np.array([[0.0, 0, 0], [0.1, 0, 0], [0.1, 0.1, 0], [0, 0.1, 0]])
    t = np.array([[0, 1, 2], [0, 2, 3]])
    lifted = square + [0, 0, 0.01]  # a translated copy: the same barycentric samples, 0.01 apart
    diagonal = 0.1 * np.sqrt(2)  # under 1: the distances are still divided by it
    assert metrics.chamfer(lifted, t, square) == pytest.approx(0.01 / diagonal, rel=1e-9)
    assert metrics.hausdorff(lifted, t, square) == pytest.approx(0.01 / diagonal, rel=1e-9)
    bumped = square + [[0, 0, 0], [0, 0, 0.02], [0, 0, 0], [0, 0, 0]]
    for seed in (0, 1):
        a, b = metrics.surface_samples(bumped, t, 2000, seed), metrics.surface_samples(square, t, 2000, seed)
        d_ab, d_ba = cKDTree(b).query(a)[0], cKDTree(a).query(b)[0]
        assert metrics.chamfer(bumped, t, square, n_samples=2000, seed=seed) == pytest.approx(
            0.5 * (d_ab.mean() + d_ba.mean()) / diagonal, rel=1e-12
        )
        assert metrics.hausdorff(bumped, t, square, n_samples=2000, seed=seed) == pytest.approx(
            max(d_ab.max(), d_ba.max()) / diagonal, rel=1e-12
        )
    for metric in (metrics.chamfer, metrics.hausdorff):
        assert metric(bumped, t, square) == metric(bumped, t, square, n_samples=50_000, seed=0)
    # a reference collapsed to one point has no diagonal: the distances stay as they are
    point = np.zeros((3, 3))
    assert metrics.hausdorff(lifted, t, point, reference_triangles=np.array([[0, 1, 2]])) == pytest.approx(
        np.linalg.norm([0.1, 0.1, 0.01]), rel=1e-2
    )


def test_dssim_passes_its_options_to_ssim_and_small_images_use_the_whole_map():
    rng = np.random.default_rng(0)
    a, b = rng.random((24, 24, 3)), rng.random((24, 24, 3))
    assert metrics.dssim(a, b, sigma=0.8) == pytest.approx((1 - metrics.ssim(a, b, sigma=0.8)) / 2, rel=1e-15)
    assert metrics.ssim(a, b, sigma=0.8) != metrics.ssim(a, b)
    small_a, small_b = a[:6, :6], (0.5 * a + 0.5 * b)[:6, :6]  # no pixel half a window from the border
    value = metrics.ssim(small_a, small_b)
    assert np.isfinite(value) and 0 < value < 1 and metrics.ssim(small_a, small_a) == pytest.approx(1.0)
    with pytest.raises(ValueError, match="^psnr: no pixels to compare$"):
        metrics.psnr(a, b, mask=np.zeros((24, 24), bool))

import numpy as np
import pytest
import scipy.sparse as sp
import torch

from ggconv import losses, metrics

from helpers import sphere_operator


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


def test_the_loss_terms_are_the_metrics_twins_with_the_mass():
    """L1 = Ne·ER, L2 = Ne·EOR and the Rayleigh quotients of the generalized problem (22), torch
    against the float64 metrics (docs/paper.md#mass)."""
    from helpers import sphere_mesh

    from ggconv.operators import SymmetricOperator, build_operators

    mesh = sphere_mesh(2, jitter=0.1)
    ops = build_operators(mesh, "cotan", cache=False)
    x = np.random.default_rng(0).standard_normal((mesh.n_vertices, 4)) / 10
    stiffness, mass = ops.stiffness, ops.mass
    op, b, xt = SymmetricOperator(stiffness, torch.float64), torch.from_numpy(mass), torch.from_numpy(x)
    assert float(losses.eigen_residual_loss(xt, op, b)) == pytest.approx(4 * metrics.er(stiffness, x, mass), rel=1e-12)
    assert float(losses.orthonormality_loss(xt, b)) == pytest.approx(4 * metrics.eor(x, mass), rel=1e-12)
    np.testing.assert_allclose(losses.rayleigh_quotients(xt, op, b).numpy(),
                               metrics.rayleigh_quotients(stiffness, x, mass), rtol=1e-12)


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
    small, large = (float(bilateral_normal_consistency(flat + s * (bumped - flat), tri, pairs)) for s in (0.5, 1.0))
    assert 0 < small < large
    # the average is held fixed: the gradient is that of sum(1 - n_f . n̄_f) with n̄ constant
    x = bumped.clone().requires_grad_(True)
    bilateral_normal_consistency(x, tri, pairs).backward()
    assert torch.isfinite(x.grad).all() and x.grad.abs().sum() > 0

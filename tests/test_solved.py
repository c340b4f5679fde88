"""The solved S-GGC layer and the trace objective of ``ggconv eigen`` (docs/paper.md#solved-sggc,
#trace-loss): the layer's output is the minimizer of its energy, its backward is the solve's, the
trace's minimum is the sum of the smallest eigenvalues, and a trained network gives the lowest
eigenpairs of a mesh."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
import torch

from ggconv import losses
from ggconv.errors import GGConvError
from ggconv.mesh import make_blob, make_sphere
from ggconv.nn import SolvedSGGC
from ggconv.nn import functional as F
from ggconv.operators import build_operators
from ggconv.spectral import SpectralConfig, train_spectral
from ggconv.tasks.eigen import nearest_summary, ritz_relative_errors, sggc_layer
from ggconv.torch_operators import GraphOperator, ShiftedInverse, shifted_minimizer


@pytest.fixture(scope="module")
def blob():
    mesh = make_blob(2)
    ops = build_operators(mesh, cache=False)
    return mesh, ops, GraphOperator.from_operators(ops, dtype=torch.float64)


def test_output_is_the_minimizer_of_its_energy(blob):
    _, _, op = blob
    layer = SolvedSGGC(6, fidelity=3.0, orthonormalize=False)
    y = torch.randn(op.num_nodes, 6, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    x = layer(y, op).requires_grad_(True)
    lam = 3.0 / op.num_nodes
    assert layer.lam(op) == pytest.approx(lam)
    energy = layer.energy(x, op, y)
    (grad,) = torch.autograd.grad(energy, x)
    energy = energy.detach()
    assert float(grad.abs().max()) < 1e-10 * float(y.abs().max())
    # any other point has a higher energy (strictly convex)
    for scale in (1e-3, 1e-1):
        other = x.detach() + scale * torch.randn_like(x)
        assert float(layer.energy(other, op, y)) > float(energy)
    # the K -> infinity limit of the parametric S-GGC iteration (37) with θ1 = θ2 = I and y = x^l
    eye = torch.eye(6, dtype=torch.float64)
    alpha = 1.0 / (lam + 2.0 * op.norm_bound)
    stepped = F.sggc_parametric(y, op, eye, eye, alpha, lam, 20000, y)
    assert torch.allclose(stepped, x.detach(), atol=1e-6 * float(y.abs().max()))


def test_orthonormalized_output_spans_the_minimizer(blob):
    _, _, op = blob
    y = torch.randn(op.num_nodes, 5, dtype=torch.float64, generator=torch.Generator().manual_seed(1))
    raw = SolvedSGGC(5, orthonormalize=False)(y, op)
    out = SolvedSGGC(5)(y, op)
    assert torch.allclose(out.T @ out, torch.eye(5, dtype=torch.float64), atol=1e-12)
    coefficients = torch.linalg.lstsq(raw, out).solution
    assert torch.allclose(raw @ coefficients, out, atol=1e-10)


def test_minimizer_gradcheck(blob):
    _, ops, op = blob
    inverse = ShiftedInverse(ops.laplacian, 0.05)
    y = torch.randn(op.num_nodes, 3, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda t: shifted_minimizer(inverse, t), (y,))
    # float32 in, float32 out (the solve itself is float64)
    assert shifted_minimizer(inverse, y.detach().float()).dtype == torch.float32


def test_factorization_is_kept_per_lambda(blob):
    _, _, op = blob
    assert op.shifted_inverse(0.5) is op.shifted_inverse(0.5)
    assert op.shifted_inverse(0.25) is not op.shifted_inverse(0.5)


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan")])
def test_refuses_a_non_positive_lambda(blob, bad):
    _, ops, op = blob
    with pytest.raises(GGConvError, match="λ > 0|positive"):
        ShiftedInverse(ops.laplacian, bad)
    with pytest.raises(GGConvError, match="positive"):
        SolvedSGGC(4, fidelity=bad)


def test_refuses_a_data_term(blob):
    _, _, op = blob
    x = torch.zeros(op.num_nodes, 2, dtype=torch.float64)
    with pytest.raises(GGConvError, match="takes no y"):
        SolvedSGGC(2)(x, op, y=x)


def test_trace_minimum_is_the_sum_of_the_smallest_eigenvalues(blob):
    _, ops, op = blob
    values, vectors = scipy.linalg.eigh(ops.laplacian.toarray())
    k = 7
    low = torch.from_numpy(vectors[:, :k])
    assert float(losses.trace_loss(low, op)[0]) == pytest.approx(values[:k].sum(), rel=1e-10)
    rng = np.random.default_rng(2)
    for _ in range(5):  # any other orthonormal basis is above it (Ky Fan)
        q, _ = np.linalg.qr(vectors[:, :k] + 0.1 * rng.standard_normal((ops.n_vertices, k)))
        assert float(losses.trace_loss(torch.from_numpy(q), op)[0]) > values[:k].sum() + 1e-9


def test_trained_network_gives_the_lowest_eigenpairs():
    mesh = make_blob(3)  # 642 vertices
    ops = build_operators(mesh, cache=False)
    config = SpectralConfig(ne=10, epochs=5, loss="trace", layers=4)
    run = train_spectral(mesh.vertices, ops, config, sggc_layer("sggc-solve"), progress=False)
    values = scipy.linalg.eigvalsh(ops.laplacian.toarray())[:10]
    ritz = np.sort(np.einsum("ij,ij->j", run.basis, ops.laplacian @ run.basis))
    errors = ritz_relative_errors(ritz, values)
    assert errors[0] is None and max(e for e in errors[1:] if e is not None) < 1e-3
    assert np.allclose(run.basis.T @ run.basis, np.eye(10), atol=1e-10)
    # DEC is the closed-form selection of the lowest Ritz vectors: no bias
    assert run.model.decoder is not None and float(run.model.decoder.bias.detach().abs().max()) == 0.0


def test_sphere_eigenspaces_are_reached():
    # the normalized L of a sphere: eigenvalue groups of sizes 1, 3, 5 (spherical harmonics)
    mesh = make_sphere(3)
    ops = build_operators(mesh, cache=False)
    config = SpectralConfig(ne=9, epochs=3, loss="trace", layers=6)
    run = train_spectral(mesh.vertices, ops, config, sggc_layer("sggc-solve"), progress=False)
    _, vectors = scipy.linalg.eigh(ops.laplacian.toarray())
    span_loss = 1.0 - np.linalg.norm(vectors[:, :9].T @ run.basis) ** 2 / 9
    assert span_loss < 1e-6


def test_trace_needs_the_orthonormal_output_and_dec(blob):
    mesh, ops, _ = blob
    with pytest.raises(GGConvError, match="needs --output orthonormal"):
        SpectralConfig(ne=3, loss="trace", output="raw").validate()
    with pytest.raises(GGConvError, match="--layers must be >= 1"):
        SpectralConfig(ne=3, layers=0).validate()
    with pytest.raises(GGConvError, match="unknown --loss"):
        SpectralConfig(ne=3, loss="l2").validate()
    config = SpectralConfig(ne=3, epochs=1, loss="trace")
    with pytest.raises(GGConvError, match="without DEC"):
        train_spectral(mesh.vertices, ops, config, sggc_layer("sggc-solve"), progress=False, decoder=False)


def test_nearest_summary_names_the_indices():
    exact = {"nearest_eigen": {"indices": list(range(4))}, "ritz_relative_errors": [None, 1e-5, 2e-5, 3e-6]}
    assert (
        nearest_summary(exact)
        == "nearest eigenvalues 1..4 (the lowest 4); max relative error against Lanczos 2.00e-05"
    )
    off = {"nearest_eigen": {"indices": [0, 0, 3]}, "ritz_relative_errors": [None, 0.5, 0.1]}
    assert nearest_summary(off).startswith("nearest eigenvalues 1, 1, 4 (not the lowest 3)")
    assert ritz_relative_errors(np.array([1e-18, 2.0]), np.array([0.0, 1.0, 5.0])) == [None, 1.0]


def test_nearest_eigen_counts_a_degenerate_cluster_once():
    import scipy.sparse as sp

    from ggconv.spectral import Eigenproblem
    from ggconv.tasks.eigen import nearest_eigen

    problem = Eigenproblem(sp.diags([0.0, 1.0, 1.0, 2.0]).tocsr(), None, "")
    assert nearest_eigen(problem, np.array([0.0, 1.0 + 1e-9, 1.0 + 2e-9, 2.0]))["indices"] == [0, 1, 2, 3]
    # three quotients at a double eigenvalue: the third is not the lowest four
    assert nearest_eigen(problem, np.array([0.0, 1.0, 1.0, 1.0]))["indices"] == [0, 1, 2, 2]
    # eigenvalues 1e-3 apart are not a cluster
    apart = Eigenproblem(sp.diags([0.0, 1.0, 1.001, 2.0]).tocsr(), None, "")
    assert nearest_eigen(apart, np.array([0.0, 1.0, 1.0, 2.0]))["indices"] == [0, 1, 1, 3]


def test_mass_problem_layer_is_the_generalized_minimizer(blob):
    _, ops, _ = blob
    op = GraphOperator.from_operators(ops, dtype=torch.float64).with_problem(ops.stiffness, ops.mass)
    y = torch.randn(op.num_nodes, 4, dtype=torch.float64, generator=torch.Generator().manual_seed(3))
    layer = SolvedSGGC(4, orthonormalize=False)
    x = layer(y, op).requires_grad_(True)
    (grad,) = torch.autograd.grad(layer.energy(x, op, y), x)
    assert float(grad.abs().max()) < 1e-9 * float(y.abs().max())
    out = SolvedSGGC(4)(y, op)  # B-orthonormal
    b = torch.from_numpy(ops.mass).unsqueeze(1)
    assert torch.allclose(out.T @ (b * out), torch.eye(4, dtype=torch.float64), atol=1e-10)
    assert layer.lam(op) == pytest.approx(float(np.mean(ops.stiffness.diagonal() / ops.mass)) / op.num_nodes)


def test_mass_training_gives_the_lowest_laplace_beltrami_pairs():
    mesh = make_blob(2)
    ops = build_operators(mesh, cache=False)
    config = SpectralConfig(ne=6, epochs=2, loss="trace", layers=6, mass=True)
    run = train_spectral(mesh.vertices, ops, config, sggc_layer("sggc-solve"), progress=False)
    values = scipy.linalg.eigvalsh(ops.stiffness.toarray(), np.diag(ops.mass))[:6]
    basis = run.basis
    ritz = np.sort(np.einsum("ij,ij->j", basis, ops.stiffness @ basis))
    assert np.allclose(basis.T @ (ops.mass[:, None] * basis), np.eye(6), atol=1e-10)
    assert np.max(np.abs(ritz[1:] - values[1:]) / values[1:]) < 1e-3


def test_smooth_reconstruction_and_face_angle():
    from ggconv import metrics
    from ggconv.mesh import make_grid

    grid = make_grid(6, 6)
    assert metrics.adjacent_face_angle(grid.vertices, grid.triangles) == pytest.approx(0.0, abs=1e-9)
    folded = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    assert metrics.adjacent_face_angle(folded, np.array([[0, 1, 2], [0, 3, 1]])) == pytest.approx(90.0)
    # rotated, a flat pair's normals meet at a cosine of 1 + 2e-16 and a pair folded back onto
    # itself at -1 - 2e-16: the clip keeps arccos finite (0° and 180°)
    from scipy.spatial.transform import Rotation

    pair = np.array([[0, 1, 2], [1, 3, 2]])
    flat = (
        np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]])
        @ Rotation.random(random_state=1).as_matrix().T
    )
    back = (
        np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [1, -1, 0]])
        @ Rotation.random(random_state=3).as_matrix().T
    )
    assert metrics.adjacent_face_angle(flat, pair) == pytest.approx(0.0, abs=1e-6)
    assert metrics.adjacent_face_angle(back, pair) == pytest.approx(180.0)
    mesh = make_blob(2)
    ops = build_operators(mesh, cache=False)
    root = np.sqrt(ops.degrees)
    null = (root / np.linalg.norm(root))[:, None]  # L's null vector, orthonormal
    shape = metrics.smooth_reconstruct(null, mesh.vertices, ops.degrees)
    centroid = (ops.degrees[:, None] * mesh.vertices).sum(0) / ops.degrees.sum()
    assert np.allclose(shape, centroid[None, :], atol=1e-12)  # the D-weighted mean, not a spiky x xᵀ V

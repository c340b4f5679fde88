import numpy as np
import pytest

from ggconv import metrics
from ggconv.baselines.lanczos import lanczos_eigenpairs
from ggconv.errors import GGConvError
from ggconv.mesh import make_blob
from ggconv.operators import build_operators


@pytest.fixture(scope="module")
def blob_ops():
    mesh = make_blob(3)  # 642 vertices, a simple (non-degenerate) spectrum
    return mesh, build_operators(mesh, cache=False)


@pytest.mark.parametrize("generalized", [False, True])
def test_eigsh_agrees_with_dense_eigh(blob_ops, generalized):
    mesh, ops = blob_ops
    k = 12
    mass = ops.mass if generalized else None
    sparse = lanczos_eigenpairs(ops.laplacian, k, mass=mass, method="eigsh")
    dense = lanczos_eigenpairs(ops.laplacian, k, mass=mass, method="dense")
    assert sparse.method == "eigsh" and dense.method == "dense"
    np.testing.assert_allclose(sparse.values, dense.values, atol=1e-8)
    gaps = np.diff(dense.values)
    simple = np.r_[gaps[0], np.minimum(gaps[:-1], gaps[1:]), gaps[-1]] > 1e-6
    assert simple[1:].all()  # the test is meaningful: simple eigenvalues past the first
    for j in np.flatnonzero(simple):  # eigenvectors up to sign (signs are fixed by the solver)
        a, b = sparse.vectors[:, j], dense.vectors[:, j]
        assert min(np.abs(a - b).max(), np.abs(a + b).max()) < 1e-8
    b = np.diag(ops.mass) if generalized else np.eye(mesh.n_vertices)
    np.testing.assert_allclose(sparse.vectors.T @ b @ sparse.vectors, np.eye(k), atol=1e-8)


def test_full_lanczos_basis_reconstructs_exactly(blob_ops):
    mesh, ops = blob_ops
    pairs = lanczos_eigenpairs(ops.laplacian, mesh.n_vertices)
    assert pairs.method == "dense"
    assert metrics.sr(mesh.vertices, metrics.reconstruct(pairs.vectors, mesh.vertices)) < 1e-10


def test_repeated_eigenvalues_span_the_same_subspace():
    from ggconv.mesh import make_sphere

    ops = build_operators(make_sphere(3), cache=False)  # icosahedral symmetry: multiplicity 3, 5, ...
    sparse = lanczos_eigenpairs(ops.laplacian, 9, method="eigsh")
    dense = lanczos_eigenpairs(ops.laplacian, 9, method="dense")
    np.testing.assert_allclose(sparse.values, dense.values, atol=1e-8)
    # Projectors onto the first 1 + 3 + 5 eigenvectors agree (a whole eigenspace each).
    proj = lambda v: v @ v.T
    assert np.abs(proj(sparse.vectors) - proj(dense.vectors)).max() < 1e-8


def test_bad_requests(blob_ops):
    _, ops = blob_ops
    with pytest.raises(GGConvError):
        lanczos_eigenpairs(ops.laplacian, 0)
    with pytest.raises(GGConvError):
        lanczos_eigenpairs(ops.laplacian, ops.n_vertices - 1, method="eigsh")

"""The orthonormal output (polar factor), its fold into DEC, and Rayleigh–Ritz."""

import numpy as np
import pytest
import scipy.sparse as sp
import torch
from helpers import sphere_operator

from ggconv.errors import GGConvError
from ggconv.linalg import orthonormalizing_map, polar_factor, rayleigh_ritz
from ggconv.nn import GGNN, SGGC, polar


def _tall(n=40, k=6, seed=0, condition=1e3):
    rng = np.random.default_rng(seed)
    q1, _ = np.linalg.qr(rng.standard_normal((n, k)))
    q2, _ = np.linalg.qr(rng.standard_normal((k, k)))
    return (q1 * np.geomspace(1.0, 1.0 / condition, k)) @ q2  # singular values 1 .. 1/condition


@pytest.mark.parametrize("with_mass", [False, True])
def test_polar_is_orthonormal_to_1e10_for_any_full_rank_input(with_mass):
    rng = np.random.default_rng(1)
    mass = rng.uniform(0.1, 2.0, 40) if with_mass else None
    for condition in (1.0, 1e3, 1e6):
        x = torch.tensor(_tall(condition=condition))
        p = polar(x, None if mass is None else torch.tensor(mass)).numpy()
        gram = p.T @ (p if mass is None else mass[:, None] * p)
        assert np.abs(gram - np.eye(6)).max() < 1e-10
        # the nearest (B-)orthonormal matrix: the numpy SVD route agrees, and so does x S
        np.testing.assert_allclose(p, polar_factor(x.numpy(), mass), atol=1e-10)
        np.testing.assert_allclose(p, x.numpy() @ orthonormalizing_map(x.numpy(), mass), atol=1e-9)


def test_polar_gradcheck_including_repeated_singular_values():
    x = torch.tensor(_tall(20, 4, condition=10.0), requires_grad=True)
    assert torch.autograd.gradcheck(polar, (x,))
    q = torch.tensor(
        np.linalg.qr(np.random.default_rng(2).standard_normal((20, 4)))[0] * 3.0, requires_grad=True
    )
    assert torch.autograd.gradcheck(polar, (q,))  # all singular values equal: the σi - σj case
    mass = torch.rand(20, dtype=torch.float64) + 0.5
    assert torch.autograd.gradcheck(lambda a: polar(a, mass), (x,))


def test_polar_of_an_orthonormal_matrix_is_itself_and_rank_deficiency_is_refused():
    q = np.linalg.qr(np.random.default_rng(3).standard_normal((30, 5)))[0]
    np.testing.assert_allclose(polar(torch.tensor(q)).numpy(), q, atol=1e-12)
    deficient = q.copy()
    deficient[:, 4] = deficient[:, 0]
    with pytest.raises(GGConvError, match="rank 4 < 5"):
        orthonormalizing_map(deficient)
    with pytest.raises(GGConvError, match="tall"):
        polar(torch.zeros(3, 5))


@pytest.mark.parametrize("with_mass", [False, True])
def test_rayleigh_ritz_returns_exact_eigenpairs_contained_in_the_span(with_mass):
    _, op = sphere_operator(2)
    lap = op.scipy()
    n = lap.shape[0]
    mass = np.random.default_rng(4).uniform(0.5, 1.5, n) if with_mass else None
    import scipy.linalg

    values, vectors = scipy.linalg.eigh(lap.toarray(), None if mass is None else np.diag(mass))
    pick = [0, 3, 7, 20]
    span = vectors[:, pick] @ np.random.default_rng(5).standard_normal((4, 4))  # mixed, not orthonormal
    pairs = rayleigh_ritz(span, sp.csr_matrix(lap), mass)
    np.testing.assert_allclose(pairs.values, values[pick], atol=1e-10)
    ritz = span @ pairs.coefficients
    b = np.ones(n) if mass is None else mass
    np.testing.assert_allclose(ritz.T @ (b[:, None] * ritz), np.eye(4), atol=1e-10)
    residual = lap @ ritz - b[:, None] * ritz * pairs.values
    assert np.abs(residual).max() < 1e-10


def test_ritz_vectors_have_the_smallest_er_of_the_orthonormal_bases_of_a_span():
    from ggconv import metrics

    _, op = sphere_operator(2)
    lap = op.scipy()
    x = np.random.default_rng(6).standard_normal((lap.shape[0], 5))
    ritz = x @ rayleigh_ritz(x, lap).coefficients
    lowdin = polar_factor(x)
    rotated = ritz @ np.linalg.qr(np.random.default_rng(7).standard_normal((5, 5)))[0]
    assert metrics.er(lap, ritz) < metrics.er(lap, lowdin)
    assert metrics.er(lap, ritz) < metrics.er(lap, rotated)


def test_fold_output_leaves_the_network_output_unchanged():
    _, op = sphere_operator(1)
    torch.manual_seed(0)
    net = GGNN(3, 6, 4, [SGGC(6, parametric=True, K=2)]).double()
    x0 = torch.randn(op.num_nodes, 3, dtype=torch.float64)
    with torch.no_grad():
        before = net(x0, op).numpy()
    c = orthonormalizing_map(before)
    net.fold_output(c)
    with torch.no_grad():
        after = net(x0, op).numpy()
    np.testing.assert_allclose(after, before @ c, atol=1e-12)
    assert np.abs(after.T @ after - np.eye(4)).max() < 1e-10
    # the folded network is a plain G-GNN: DEC is still one Linear layer
    assert isinstance(net.decoder, torch.nn.Linear) and net.decoder.weight.shape == (4, 6)


def test_float32_inputs_are_computed_in_float64():
    x = _tall(condition=1e3)
    x32 = x.astype(np.float32)
    for b32 in (None, np.random.default_rng(4).uniform(0.1, 2.0, 40).astype(np.float32)):
        p = polar_factor(x32, b32)
        assert p.dtype == np.float64
        # the float32 values, converted exactly, then every step in float64
        exact = polar_factor(x32.astype(np.float64), None if b32 is None else b32.astype(np.float64))
        np.testing.assert_allclose(p, exact, rtol=0, atol=1e-13)
        assert orthonormalizing_map(x32, b32).dtype == np.float64


def test_the_rank_test_is_relative_to_the_largest_singular_value():
    """Singular values 1e3 and 1e3 · RANK_TOLERANCE: exactly at the tolerance counts as zero, just
    above it as independent; 1e3 and 1e-10 is rank 1 whatever the scale."""
    from ggconv.linalg import RANK_TOLERANCE

    message = (
        r"^the output has rank 1 < 2: its columns cannot be orthonormalized "
        r"\(a column is zero or repeats others\)$"
    )
    for small in (RANK_TOLERANCE * 1e3, 1e-10):
        x = np.zeros((4, 2))
        x[0, 0], x[1, 1] = 1e3, small
        with pytest.raises(GGConvError, match=message):
            polar_factor(x)
    x[1, 1] = RANK_TOLERANCE * 1e3 * 1.01
    assert np.abs(polar_factor(x).T @ polar_factor(x) - np.eye(2)).max() < 1e-12


def test_an_empty_basis_is_refused_as_rank_zero():
    with pytest.raises(GGConvError, match=r"rank 0 < 3"):
        polar_factor(np.zeros((0, 3)))
    with pytest.raises(GGConvError, match=r"rank 0 < 2"):
        orthonormalizing_map(np.zeros((0, 2)))

"""Each GGC layer descends its energy at every iteration and reaches the energy's minimizer."""

import numpy as np
import pytest
import torch
from helpers import brute_force_prox, prox_objective, sphere_operator

from ggconv.errors import GGConvError
from ggconv.nn import EGGC, GGNN, PGGC, SGGC
from ggconv.nn import functional as F


@pytest.fixture(autouse=True)
def _seed():
    torch.manual_seed(0)


@pytest.fixture(scope="module")
def op():
    return sphere_operator(2)[1]  # 162 vertices, float64


def _descent(step, energy, x, iters):
    """Run `iters` single iterations; return the energies before and after each."""
    values = [float(energy(x))]
    for _ in range(iters):
        x = step(x)
        values.append(float(energy(x)))
    return x, np.array(values)


def _assert_monotone(values, rtol=1e-12):
    increases = np.diff(values) / np.maximum(np.abs(values[:-1]), 1e-300)
    assert increases.max() <= rtol, f"energy rose by {increases.max():.3g} (relative)"


def test_sggc_descends_33_and_reaches_its_minimizer(op):
    layer = SGGC(4, fidelity=0.5, K=1).double()
    alpha = float(layer.step_size(op))
    assert alpha == pytest.approx(1.0 / (0.5 + 2.0 * op.norm_bound))
    x0 = torch.randn(op.num_nodes, 4, dtype=torch.float64)
    x, values = _descent(lambda x: F.sggc(x, op, alpha, 0.5, 1), lambda x: F.sggc_energy(x, op, 0.5), x0, 300)
    _assert_monotone(values)
    # (33) is strictly convex with minimizer 0: its gradient 2Lx + λx vanishes.
    assert (2 * op.matmul(x) + 0.5 * x).norm() < 1e-8 * (2 * op.matmul(x0) + 0.5 * x0).norm()


def test_sggc_remark_2_is_gcn_propagation(op):
    layer = SGGC(4, out_channels=3, fidelity=0.0, alpha=0.5, K=1).double()
    x = torch.randn(op.num_nodes, 4, dtype=torch.float64)
    adjacency = np.eye(op.num_nodes) - op.scipy().toarray()  # A = I - L (15)
    expected = adjacency @ x.numpy() @ layer.theta.detach().numpy()
    np.testing.assert_allclose(layer(x, op).detach().numpy(), expected, atol=1e-12)


def test_sggc_rejects_a_step_beyond_the_bound(op):
    with pytest.raises(GGConvError, match="convergence bound"):
        SGGC(4, fidelity=1.0, alpha=1.0).double()(torch.randn(op.num_nodes, 4, dtype=torch.float64), op)


def test_parametric_sggc_descends_38_and_solves_its_optimality_condition():
    _, op = sphere_operator(1)  # 42 vertices: a dense solve of the optimality system is cheap
    layer = SGGC(3, parametric=True, fidelity=2.0, K=1).double()
    with torch.no_grad():  # well-conditioned θ so that 4000 plain gradient steps converge
        layer.w1.copy_(torch.eye(3) + 0.3 * torch.randn(3, 3))
        layer.w2.copy_(torch.eye(3) + 0.3 * torch.randn(3, 3))
    theta1, theta2 = (t.detach() for t in layer.thetas())
    alpha = layer.step_size(op).detach()
    y = torch.randn(op.num_nodes, 3, dtype=torch.float64)
    x0 = torch.randn(op.num_nodes, 3, dtype=torch.float64)
    w1, w2 = layer.w1.detach(), layer.w2.detach()
    x, values = _descent(
        lambda x: F.sggc_parametric(x, op, theta1, theta2, alpha, 2.0, 1, y),
        lambda x: F.sggc_parametric_energy(x, op, w1, w2, 2.0, y),
        x0,
        4000,
    )
    _assert_monotone(values)
    # Minimizer of (38): λ (x - y) θ1 + 2 L x θ2 = 0, i.e. (λ θ1ᵀ⊗I + 2 θ2ᵀ⊗L) vec x = λ (θ1ᵀ⊗I) vec y.
    lap = op.scipy().toarray()
    n = op.num_nodes
    system = 2.0 * np.kron(theta1.numpy().T, np.eye(n)) + 2.0 * np.kron(theta2.numpy().T, lap)
    rhs = 2.0 * np.kron(theta1.numpy().T, np.eye(n)) @ y.numpy().ravel(order="F")
    exact = np.linalg.solve(system, rhs).reshape(n, 3, order="F")
    np.testing.assert_allclose(x.numpy(), exact, atol=1e-6)


def _dense(op):
    return op.scipy().toarray()


def _norm2(a):
    return float(np.linalg.norm(a, 2))


def test_sggc_layer_is_32_then_theta(op):
    """Non-parametric S-GGC: ``((1 - αλ) I - 2αL)^K x Θ`` (32) with ``α = 1/(λ + 2||L||_2)``."""
    layer = SGGC(4, out_channels=3, fidelity=0.5, K=3).double()
    alpha = 1.0 / (0.5 + 2.0 * op.norm_bound)
    assert float(layer.step_size(op)) == pytest.approx(alpha, rel=1e-12)
    lap = _dense(op)
    assert np.linalg.eigvalsh(lap).max() <= op.norm_bound * (1 + 1e-9)  # ||L||_2 is bounded above
    x = torch.randn(op.num_nodes, 4, dtype=torch.float64)
    expected = x.numpy()
    for _ in range(3):
        expected = (1.0 - alpha * 0.5) * expected - 2.0 * alpha * lap @ expected
    np.testing.assert_allclose(
        layer(x, op).detach().numpy(), expected @ layer.theta.detach().numpy(), rtol=0, atol=1e-12
    )


@pytest.mark.parametrize("alpha", [None, 1e-3, 10.0])
def test_parametric_sggc_step_is_capped_at_its_bound_and_the_layer_is_37(op, alpha):
    """The step of Prop. 5.2: ``1/Lip`` by default, an explicit ``alpha`` capped at ``2/Lip`` with
    ``Lip = λ||θ1||_2 + 2||L||_2||θ2||_2`` (docs/paper.md#step-sizes); the layer runs (37) with it."""
    fidelity = 0.7
    layer = SGGC(4, parametric=True, fidelity=fidelity, K=3, alpha=alpha).double()
    with torch.no_grad():
        layer.w2.mul_(3.0)  # training enlarges θ2: the bound moves with it
    w1, w2 = layer.w1.detach().numpy(), layer.w2.detach().numpy()
    theta1, theta2 = w1 @ w1.T, w2 @ w2.T
    lip = fidelity * _norm2(theta1) + 2.0 * op.norm_bound * _norm2(theta2)
    expected_alpha = 1.0 / lip if alpha is None else min(alpha, 2.0 / lip)
    if alpha == 10.0:
        assert expected_alpha < alpha  # the cap is active ...
    if alpha == 1e-3:
        assert expected_alpha == alpha  # ... and here it is not
    step = float(layer.step_size(op).detach())
    assert step == pytest.approx(expected_alpha, rel=1e-10)
    lap = _dense(op)
    x = torch.randn(op.num_nodes, 4, dtype=torch.float64)
    y = torch.randn(op.num_nodes, 4, dtype=torch.float64)
    for data in (None, y):
        ref = x.numpy()
        yy = 0.0 if data is None else data.numpy()
        for _ in range(3):  # (37): x <- x - α[λ (x - y) θ1 + 2 L x θ2]
            ref = ref - expected_alpha * (fidelity * (ref - yy) @ theta1 + 2.0 * lap @ ref @ theta2)
        out = layer(x, op, y=data).detach().numpy()
        np.testing.assert_allclose(out, ref, rtol=0, atol=1e-10 * np.abs(ref).max())
        assert np.abs(out - x.numpy()).max() > 1e-3 * np.abs(x.numpy()).max()  # it did move


def _pggc_reference(x, lap, theta2, beta, p, steps):
    """``steps`` iterations of (43)/(46) computed independently: ``z = x - 2α L x θ2`` (α inside
    ``lap``'s factor, see the callers), then the brute-force prox per entry with threshold row
    ``beta``. Returns the iterate and, per step, ``(z, output)``."""
    history = []
    for _ in range(steps):
        z = x - lap @ x @ theta2
        x = brute_force_prox(z, beta, p)
        history.append((z, x))
    return x, history


def _assert_prox_of(out, z, beta, p):
    """``out`` minimizes ½(t - z)² + β|t|^p entrywise: never worse than the brute-force minimizer,
    and equal to it away from a tie of the two local minima (p < 1, where either is correct)."""
    brute = brute_force_prox(z, beta, p)
    h_out, h_brute = prox_objective(out, z, beta, p), prox_objective(brute, z, beta, p)
    assert np.all(h_out <= h_brute + 1e-12)
    tie = (np.abs(prox_objective(0.0, z, beta, p) - h_brute) < 1e-8) & (brute != 0)
    np.testing.assert_allclose(out[~tie], brute[~tie], rtol=0, atol=1e-7)
    zero = out == 0
    assert zero.any() and (~zero).any()  # the thresholds matter: some entries cut, some kept
    return zero


@pytest.mark.parametrize("p", [0.3, 0.5, 1.0])
def test_pggc_step_is_the_prox_of_the_gradient_step_43(op, p):
    """One non-parametric step is ``GST((I - 2αL) x; αλ)`` (43) with ``α = 1/(2||L||_2)``, checked
    against an independent minimization of ½(t - z)² + αλ|t|^p per entry; the layer then applies Θ."""
    sparsity = 0.4
    layer = PGGC(4, p=p, sparsity=sparsity, K=1, gst_iters=60).double()
    alpha = 1.0 / (2.0 * op.norm_bound)
    x = torch.randn(op.num_nodes, 4, dtype=torch.float64) * 0.5
    z = x.numpy() - 2.0 * alpha * _dense(op) @ x.numpy()
    out = F.pggc(x, op, alpha, sparsity, p, 1, gst_iters=60).numpy()
    _assert_prox_of(out, z, alpha * sparsity, p)
    np.testing.assert_allclose(
        layer(x, op).detach().numpy(), out @ layer.theta.detach().numpy(), rtol=0, atol=1e-12
    )


@pytest.mark.parametrize("p", [0.3, 0.5, 1.0])
def test_parametric_pggc_step_is_the_prox_with_per_feature_thresholds_46(op, p):
    """One parametric step is ``GST(x - 2αLxθ2; αλ|w_l|^p)`` (46), (A.12): feature l has its own
    threshold, with ``|w_l|^p`` computed here from ``w = exp(v)``, and ``α = 1/(2||L||_2||θ2||_2)``."""
    sparsity = 0.4
    layer = PGGC(4, p=p, sparsity=sparsity, parametric=True, K=1, gst_iters=60).double()
    with torch.no_grad():
        layer.log_w1.copy_(torch.tensor([0.0, 0.9, -0.9, 1.6]))
    w = np.exp(layer.log_w1.detach().numpy())
    w2 = layer.w2.detach().numpy()
    theta2 = w2 @ w2.T
    alpha = 1.0 / (2.0 * op.norm_bound * _norm2(theta2))
    assert float(layer.step_size(op).detach()) == pytest.approx(alpha, rel=1e-10)
    x = torch.randn(op.num_nodes, 4, dtype=torch.float64) * 0.5
    z = x.numpy() - 2.0 * alpha * _dense(op) @ x.numpy() @ theta2
    beta = alpha * sparsity * np.abs(w) ** p
    zero = _assert_prox_of(layer(x, op).detach().numpy(), z, beta, p)
    # the features' thresholds differ, and so do the fractions they cut
    assert len(set(np.round(zero.mean(0), 3))) > 1


@pytest.mark.parametrize("parametric", [False, True])
def test_pggc_k_steps_are_k_independent_prox_steps(parametric):
    """K = 5 steps of the layer equal five independent prox-gradient steps (compounding errors in
    the threshold or the step would show), each on an iterate that is not 0."""
    _, op = sphere_operator(1)
    p, sparsity, K = 0.5, 0.05, 5
    layer = PGGC(3, p=p, sparsity=sparsity, parametric=parametric, K=K, gst_iters=60).double()
    if parametric:
        with torch.no_grad():
            layer.log_w1.copy_(torch.tensor([0.5, -0.5, 0.0]))
        w2 = layer.w2.detach().numpy()
        theta2 = w2 @ w2.T
        alpha = 1.0 / (2.0 * op.norm_bound * _norm2(theta2))
        beta = alpha * sparsity * np.exp(layer.log_w1.detach().numpy()) ** p
    else:
        theta2, alpha, beta = np.eye(3), 1.0 / (2.0 * op.norm_bound), 1.0 / (2.0 * op.norm_bound) * sparsity
    x = torch.randn(op.num_nodes, 3, dtype=torch.float64)
    ref, history = _pggc_reference(x.numpy(), 2.0 * alpha * _dense(op), theta2, beta, p, K)
    assert all(0 < np.mean(out == 0) < 0.9 for _, out in history)  # cut entries, but not all
    out = layer(x, op).detach().numpy()
    if not parametric:
        ref = ref @ layer.theta.detach().numpy()
    np.testing.assert_allclose(out, ref, rtol=0, atol=1e-6)


@pytest.mark.parametrize("p", [0.1, 0.5, 1.0])
def test_pggc_descends_44_and_reaches_its_minimizer(op, p):
    sparsity = 0.02
    layer = PGGC(4, p=p, sparsity=sparsity, K=1).double()
    alpha = float(layer.step_size(op))
    assert alpha == pytest.approx(1.0 / (2.0 * op.norm_bound))  # docs/paper.md#step-sizes
    x0 = torch.randn(op.num_nodes, 4, dtype=torch.float64) * 0.3 + 0.2
    step = lambda x: F.pggc(x, op, alpha, sparsity, p, 1, gst_iters=40)
    energy = lambda x: F.pggc_energy(x, op, sparsity, p)
    first = step(x0)
    assert (first == 0).any() and (first != 0).any()  # GST zeroes entries exactly, not all of them
    x, values = _descent(step, energy, x0, 3000)
    _assert_monotone(values, rtol=1e-9)
    # (44) is a sum of non-negative terms that vanish only at x = 0: its global minimizer,
    # which the iteration reaches exactly (a fixed point of (43)). It is the only fixed point of
    # (43)/(46): on its support a fixed point solves 2(Lxθ2)_il + λ|w_l|^p p|x_il|^(p-1) sign x_il = 0;
    # times x_il and summed, 2 tr(W2ᵀxᵀLxW2) = -λp Σ|w_l|^p |x_il|^p, sides of opposite signs unless
    # x = 0. Nonzero iterates are checked in test_pggc_k_steps_are_k_independent_prox_steps.
    assert torch.all(x == 0) and values[-1] == 0.0
    torch.testing.assert_close(step(x), x)


@pytest.mark.parametrize("p", [0.3, 1.0])
def test_parametric_pggc_descends_47(op, p):
    sparsity = 0.05
    layer = PGGC(4, p=p, sparsity=sparsity, parametric=True, K=1).double()
    with torch.no_grad():
        layer.log_w1.copy_(torch.tensor([0.0, 0.5, -0.5, 1.0]))
    w1_pow, w2 = layer.w1_pow.detach(), layer.w2.detach()
    alpha = layer.step_size(op).detach()
    assert float(alpha) == pytest.approx(1.0 / (2 * op.norm_bound * np.linalg.norm(w2.numpy(), 2) ** 2))
    step = lambda x: F.pggc_parametric(x, op, w1_pow, w2 @ w2.T, alpha, sparsity, p, 1, gst_iters=40)
    x0 = torch.randn(op.num_nodes, 4, dtype=torch.float64) * 0.3
    x, values = _descent(step, lambda x: F.pggc_parametric_energy(x, op, w1_pow, w2, sparsity, p), x0, 1500)
    _assert_monotone(values, rtol=1e-9)
    assert (x == 0).any()
    torch.testing.assert_close(step(x), x, atol=1e-8, rtol=0)


def test_parametric_pggc_stays_finite_where_w1_overflows(op):
    # a Task C training at p = 0.1 drove log w1 to 89, past float32's exp overflow (88.7)
    layer = PGGC(4, p=0.1, sparsity=1e-5, parametric=True, K=2)
    with torch.no_grad():
        layer.log_w1.fill_(200.0)
    x = torch.randn(op.num_nodes, 4)
    out = layer.propagate(x, op.to(dtype=torch.float32))
    out.sum().backward()
    assert torch.isfinite(out).all() and torch.isfinite(layer.log_w1.grad).all()


@pytest.mark.parametrize("p", [1.1, 1.5, 1.8])
@pytest.mark.parametrize("parametric", [False, True])
def test_eggc_descends_the_smoothed_energy_and_reaches_its_minimizer(op, p, parametric):
    layer = EGGC(3, p=p, fidelity=0.5, parametric=parametric, K=1).double()
    if parametric:
        with torch.no_grad():
            layer.log_theta1.copy_(torch.tensor([0.0, 0.7, -0.7]))
            layer.log_theta2.copy_(torch.tensor([0.3, 0.0, 0.2]))
    fidelity = layer.feature_fidelity()
    fidelity = fidelity.detach() if torch.is_tensor(fidelity) else fidelity
    y = torch.randn(op.num_nodes, 3, dtype=torch.float64)
    # A guard of 5% of the mean edge length: the smoothed energy is then well conditioned
    # enough for the lagged-diffusivity iteration to reach its minimizer in a few hundred steps.
    epsilon = F.eggc_epsilon(y, op, 0.05)
    step = lambda x: F.eggc(x, op, fidelity, p, 1, y, epsilon)
    energy = lambda x: F.eggc_energy(x, op, fidelity, p, y, epsilon)
    x, values = _descent(step, energy, y.clone(), 1500)
    _assert_monotone(values)
    assert values[-1] < values[0]
    xg = x.clone().requires_grad_(True)
    (grad,) = torch.autograd.grad(energy(xg), xg)
    assert grad.norm() < 1e-6  # the optimality condition (A.13)/(A.20), ε-smoothed


def test_energies_are_their_formulas(op):
    """(33), (38), (44), (47) and the ε-smoothed (51) of docs/paper.md#layers, computed densely."""
    rng = np.random.default_rng(3)
    n = op.num_nodes
    x, y = rng.standard_normal((n, 3)), rng.standard_normal((n, 3))
    w1, w2 = rng.standard_normal((3, 3)), rng.standard_normal((3, 3))
    w1_pow = rng.uniform(0.5, 2.0, 3)
    lap = _dense(op)
    t = torch.from_numpy
    quad = np.trace(x.T @ lap @ x)
    quad2 = np.trace(w2.T @ x.T @ lap @ x @ w2)
    assert float(F.sggc_energy(t(x), op, 0.7)) == pytest.approx(0.35 * np.sum(x**2) + quad, rel=1e-12)
    assert float(F.sggc_parametric_energy(t(x), op, t(w1), t(w2), 0.7, t(y))) == pytest.approx(
        0.35 * np.sum(((x - y) @ w1) ** 2) + quad2, rel=1e-12
    )
    assert float(F.sggc_parametric_energy(t(x), op, t(w1), t(w2), 0.7)) == pytest.approx(
        0.35 * np.sum((x @ w1) ** 2) + quad2, rel=1e-12
    )
    xs = x.copy()
    xs[::3] = 0.0  # zeros contribute 0 to ||x||_p^p
    assert float(F.pggc_energy(t(xs), op, 0.3, 0.5)) == pytest.approx(
        0.3 * np.sum(np.abs(xs) ** 0.5) + np.trace(xs.T @ lap @ xs), rel=1e-12
    )
    assert float(F.pggc_parametric_energy(t(xs), op, t(w1_pow), t(w2), 0.3, 0.5)) == pytest.approx(
        0.3 * np.sum(np.abs(xs) ** 0.5 * w1_pow) + np.trace(w2.T @ xs.T @ lap @ xs @ w2), rel=1e-12
    )
    i, j = (e.numpy() for e in op.edges)
    w = -lap[i, j]  # L = I - A: the off-diagonal entries are -w_ij (normalized)
    fid = np.array([0.5, 1.0, 2.0])
    for p in (1.3, 2.0):
        smooth = np.sum((w * np.sum((x[i] - x[j]) ** 2, 1) + 0.01**2) ** (p / 2)) / p
        expected = smooth + 0.5 * np.sum(fid * (x - y) ** 2)
        assert float(F.eggc_energy(t(x), op, t(fid), p, t(y), 0.01)) == pytest.approx(expected, rel=1e-12)


@pytest.mark.parametrize("parametric", [False, True])
def test_eggc_step_is_49_with_the_guarded_weights(op, parametric):
    """One E-GGC step ``x' = (M x + λ y) / (M 1 + λ)`` (49)-(50) with ``M_ij = w_ij (w_ij||x_i - x_j||² +
    ε²)^((p-2)/2)`` (docs/paper.md#layers), per-feature λ in the parametric form, computed densely;
    ε = eps × the mean edge length of the input in feature space."""
    p, eps = 1.4, 0.05
    layer = EGGC(3, p=p, fidelity=0.8, parametric=parametric, K=1, eps=eps).double()
    if parametric:
        with torch.no_grad():
            layer.log_theta1.copy_(torch.tensor([0.0, 0.7, -0.7]))
            layer.log_theta2.copy_(torch.tensor([0.3, 0.0, 0.2]))
        fid = 0.8 * np.exp(layer.log_theta1.detach().numpy() - layer.log_theta2.detach().numpy())
    else:
        fid = np.full(3, 0.8)
    x = torch.randn(op.num_nodes, 3, dtype=torch.float64)
    xn = x.numpy()
    lap = _dense(op)
    i, j = (e.numpy() for e in op.edges)
    epsilon = eps * np.mean(np.linalg.norm(xn[i] - xn[j], axis=1))
    assert float(layer.epsilon(x, op)) == pytest.approx(epsilon, rel=1e-9)
    m = np.zeros_like(lap)
    w = -lap[i, j]
    m[i, j] = m[j, i] = w * (w * np.sum((xn[i] - xn[j]) ** 2, 1) + epsilon**2) ** ((p - 2) / 2)
    expected = (m @ xn + fid * xn) / (m.sum(1, keepdims=True) + fid)  # y = the layer input
    out = layer(x, op).detach().numpy()
    if not parametric:
        expected = expected @ layer.theta.detach().numpy()
    np.testing.assert_allclose(out, expected, rtol=1e-10, atol=1e-12)
    y = torch.randn(op.num_nodes, 3, dtype=torch.float64)  # an explicit data term
    given = F.eggc(x, op, torch.from_numpy(fid), p, 1, y, epsilon).numpy()
    np.testing.assert_allclose(
        given, (m @ xn + fid * y.numpy()) / (m.sum(1, keepdims=True) + fid), rtol=1e-10, atol=1e-12
    )


def test_sparsity_energy_gradient_is_the_quadratic_ones_at_zero_entries(op):
    """|x|^p has a zero (not NaN) gradient at 0 in (44)/(47): there only 2Lx remains."""
    x = torch.randn(op.num_nodes, 3, dtype=torch.float64)
    x[::2] = 0.0
    x.requires_grad_(True)
    (grad,) = torch.autograd.grad(F.pggc_energy(x, op, 0.3, 0.5), x)
    assert torch.isfinite(grad).all()
    torch.testing.assert_close(grad[::2], (2.0 * op.matmul(x.detach()))[::2])


def test_eggc_guard_floor_graph_without_edges_and_argument_types(op):
    """ε's floor 1e-12 where all features coincide or there are no edges; without edges the step is
    ``λ y / λ = y``; the default ``eps`` is 1e-3; a float ε is taken in x's dtype."""
    from ggconv.torch_operators import GraphOperator

    constant = torch.ones(op.num_nodes, 3, dtype=torch.float64)
    assert float(EGGC(3).double().epsilon(constant, op)) == pytest.approx(1e-12, rel=1e-9)
    empty = GraphOperator.from_edge_index(
        torch.zeros(2, 0, dtype=torch.long), torch.zeros(0), num_nodes=5, dtype=torch.float64
    )
    x = torch.randn(5, 3, dtype=torch.float64)
    layer = EGGC(3, K=2).double()
    assert float(layer.epsilon(x, empty)) == pytest.approx(1e-12, rel=1e-9)
    torch.testing.assert_close(layer(x, empty), x @ layer.theta, rtol=0, atol=1e-15)
    one = GraphOperator.from_edge_index(
        torch.tensor([[0], [1]]), torch.ones(1), num_nodes=2, dtype=torch.float64
    )
    x2 = torch.tensor([[0.0, 1.0, 2.0], [1.0, 1.0, 0.0]], dtype=torch.float64)
    w = float(-one.scipy().toarray()[0, 1])  # one edge: M_01 = w (w||x_0 - x_1||² + ε²)^((p-2)/2)
    epsilon = 1e-3 * np.sqrt(5.0)
    m = w * (w * 5.0 + epsilon**2) ** ((1.5 - 2) / 2)
    expected = (m * x2.flip(0) + 0.5 * x2) / (m + 0.5)
    torch.testing.assert_close(F.eggc(x2, one, 0.5, 1.5, 1), expected, rtol=1e-10, atol=0)
    x = torch.randn(op.num_nodes, 3, dtype=torch.float64)
    assert torch.equal(F.eggc(x, op, 0.5, 1.5, 2), F.eggc(x, op, 0.5, 1.5, 2, eps=1e-3))
    assert torch.equal(
        F.eggc(x, op, 0.5, 1.5, 2, epsilon=0.01),
        F.eggc(x, op, 0.5, 1.5, 2, epsilon=torch.tensor(0.01, dtype=torch.float64)),
    )


def test_eggc_has_no_nan_when_neighbours_coincide(op):
    layer = EGGC(3, p=1.1, fidelity=1.0, K=5).double()
    x = torch.zeros(op.num_nodes, 3, dtype=torch.float64)
    x[:10] = 1.0  # most edges have coincident ends
    x.requires_grad_(True)
    out = layer(x, op)
    out.sum().backward()
    assert torch.isfinite(out).all() and torch.isfinite(x.grad).all()
    constant = torch.ones(op.num_nodes, 3, dtype=torch.float64, requires_grad=True)
    out = layer(constant, op)
    out.sum().backward()
    assert torch.isfinite(out).all() and torch.isfinite(constant.grad).all()


def test_layers_accept_pyg_edge_index(op):
    coo = op.scipy().tocoo()
    off = coo.row != coo.col
    edge_index = torch.from_numpy(np.vstack([coo.row[off], coo.col[off]]))
    # Weights that normalize to the same L: recover W from A = I - L (W = A works: its degrees give
    # a different normalization, so compare against the operator rebuilt from the same edges).
    from ggconv.torch_operators import GraphOperator

    weight = torch.from_numpy(-coo.data[off])
    rebuilt = GraphOperator.from_edge_index(edge_index, weight, dtype=torch.float64)
    x = torch.randn(op.num_nodes, 4, dtype=torch.float64)
    for layer in [SGGC(4), PGGC(4, parametric=True), EGGC(4, parametric=True)]:
        layer = layer.double()
        torch.testing.assert_close(layer(x, edge_index, weight), layer(x, rebuilt))


def _leaky_relu(a, slope):
    return np.where(a > 0, a, slope * a)


@pytest.mark.parametrize("decoder", [True, False])
def test_ggnn_forward_is_dec_of_layers_of_leaky_relu_of_enc(op, decoder):
    """(28) with Section 7's blocks: ``DEC(GGC_M(... GGC_1(LeakyReLU(ENC x^0, 0.01))))``, ENC and DEC
    affine (nonzero biases here, so a dropped bias shows), no activation after the GGC layers."""
    layers = [SGGC(8, parametric=True, K=2), PGGC(8, K=2), EGGC(8, K=2)]
    net = GGNN(3, 8, 5 if decoder else 8, layers, decoder=decoder).double()
    with torch.no_grad():
        net.encoder.bias.normal_()
        if decoder:
            net.decoder.bias.normal_()
    x0 = torch.randn(op.num_nodes, 3, dtype=torch.float64)
    we, be = net.encoder.weight.detach().numpy(), net.encoder.bias.detach().numpy()
    pre = x0.numpy() @ we.T + be
    assert (pre < 0).mean() > 0.2  # the slope of the negative part matters
    h = torch.from_numpy(_leaky_relu(pre, 0.01))
    with torch.no_grad():
        for layer in layers:
            h = layer(h, op)
    expected = h.numpy()
    if decoder:
        expected = expected @ net.decoder.weight.detach().numpy().T + net.decoder.bias.detach().numpy()
    out = net(x0, op)
    np.testing.assert_allclose(out.detach().numpy(), expected, rtol=0, atol=1e-12)
    out.pow(2).sum().backward()
    assert all(q.grad is not None and torch.isfinite(q.grad).all() for q in net.parameters())
    with pytest.raises(GGConvError, match="width"):
        GGNN(3, 8, 5, [SGGC(6)])


def _assert_uniform(w: torch.Tensor, bound: float):
    """``w`` looks drawn from U(-bound, bound): inside it, filling it, with its variance bound²/3."""
    w = w.detach().double().flatten()
    assert w.numel() >= 500
    assert w.abs().max() <= bound and w.abs().max() >= 0.95 * bound
    assert abs(float(w.mean())) < 0.1 * bound
    assert float(w.var()) == pytest.approx(bound**2 / 3, rel=0.15)  # ~4 standard errors at n >= 500


def test_ggnn_and_layer_initializations_are_section_7s():
    """ENC: He-uniform for LeakyReLU(0.01), bound sqrt(6 / ((1 + 0.01²) fan_in)); DEC and the GGC
    layers' matrices: Xavier-uniform, bound sqrt(6 / (fan_in + fan_out)); biases 0; the diagonal
    parameters start at 1 (w of (46), θ1 and θ2 of Prop. 5.6: their logs at 0)."""
    torch.manual_seed(0)
    n = 200
    layers = [
        SGGC(n, parametric=True),
        SGGC(n, out_channels=n),
        PGGC(n, parametric=True),
        PGGC(n),
        EGGC(n, parametric=True),
        EGGC(n),
    ]
    net = GGNN(3, n, 64, layers)
    _assert_uniform(net.encoder.weight, np.sqrt(6.0 / ((1 + 0.01**2) * 3)))
    _assert_uniform(net.decoder.weight, np.sqrt(6.0 / (n + 64)))
    assert torch.all(net.encoder.bias == 0) and torch.all(net.decoder.bias == 0)
    xavier = np.sqrt(6.0 / (2 * n))
    for w in (layers[0].w1, layers[0].w2, layers[1].theta, layers[2].w2, layers[3].theta, layers[5].theta):
        _assert_uniform(w, xavier)
    for v in (layers[2].log_w1, layers[4].log_theta1, layers[4].log_theta2):
        assert torch.all(v == 0)


def test_saved_state_holds_only_the_learned_tensors():
    """What a saved model holds (``state_dict``): the learned tensors, none of the layers' option
    names (``fidelity``, ``sparsity``, ``p``, ``K``), so renaming an option keeps old models loadable."""
    assert set(SGGC(4).state_dict()) == {"theta"}
    assert set(SGGC(4, parametric=True).state_dict()) == {"w1", "w2"}
    assert set(PGGC(4, parametric=True).state_dict()) == {"log_w1", "w2"}
    assert set(EGGC(4, parametric=True).state_dict()) == {"log_theta1", "log_theta2"}
    assert not hasattr(EGGC(4), "step_size") and not hasattr(EGGC(4), "alpha")  # E-GGC takes no step


def test_layer_option_errors():
    with pytest.raises(GGConvError):
        PGGC(4, p=1.5)
    with pytest.raises(GGConvError):
        EGGC(4, p=1.0)
    with pytest.raises(GGConvError):
        SGGC(4, K=0)
    with pytest.raises(GGConvError):
        SGGC(4, alpha=-1.0)

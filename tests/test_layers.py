"""Each GGC layer descends its energy at every iteration and reaches the energy's minimizer."""
import numpy as np
import pytest
import torch

from ggconv.errors import GGConvError
from ggconv.nn import EGGC, GGNN, PGGC, SGGC
from ggconv.nn import functional as F

from helpers import sphere_operator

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
    x, values = _descent(lambda x: F.sggc_parametric(x, op, theta1, theta2, alpha, 2.0, 1, y),
                         lambda x: F.sggc_parametric_energy(x, op, w1, w2, 2.0, y), x0, 4000)
    _assert_monotone(values)
    # Minimizer of (38): λ (x - y) θ1 + 2 L x θ2 = 0, i.e. (λ θ1ᵀ⊗I + 2 θ2ᵀ⊗L) vec x = λ (θ1ᵀ⊗I) vec y.
    lap = op.scipy().toarray()
    n = op.num_nodes
    system = 2.0 * np.kron(theta1.numpy().T, np.eye(n)) + 2.0 * np.kron(theta2.numpy().T, lap)
    rhs = 2.0 * np.kron(theta1.numpy().T, np.eye(n)) @ y.numpy().ravel(order="F")
    exact = np.linalg.solve(system, rhs).reshape(n, 3, order="F")
    np.testing.assert_allclose(x.numpy(), exact, atol=1e-6)


def test_parametric_sggc_step_follows_theta(op):
    layer = SGGC(4, parametric=True, fidelity=1.0, K=2).double()
    x = torch.randn(op.num_nodes, 4, dtype=torch.float64)
    with torch.no_grad():
        layer.w2.mul_(10.0)  # training enlarges θ2: the step shrinks and stays convergent
    alpha = float(layer.step_size(op).detach())
    t1, t2 = (np.linalg.norm(t.detach().numpy(), 2) for t in layer.thetas())
    assert alpha == pytest.approx(1.0 / (t1 + 2 * op.norm_bound * t2), rel=1e-10)
    capped = SGGC(4, parametric=True, fidelity=1.0, alpha=10.0).double()
    assert float(capped.step_size(op).detach()) < 10.0
    assert torch.isfinite(layer(x, op)).all()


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
    # which the iteration reaches exactly (a fixed point of (43)).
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
    from ggconv.operators import GraphOperator
    weight = torch.from_numpy(-coo.data[off])
    rebuilt = GraphOperator.from_edge_index(edge_index, weight, dtype=torch.float64)
    x = torch.randn(op.num_nodes, 4, dtype=torch.float64)
    for layer in [SGGC(4), PGGC(4, parametric=True), EGGC(4, parametric=True)]:
        layer = layer.double()
        torch.testing.assert_close(layer(x, edge_index, weight), layer(x, rebuilt))


def test_ggnn_architecture_and_training_step(op):
    torch.manual_seed(0)
    net = GGNN(3, 8, 5, [SGGC(8, parametric=True), PGGC(8), EGGC(8)]).double()
    assert isinstance(net.encoder, torch.nn.Linear) and net.decoder.out_features == 5
    x0 = torch.randn(op.num_nodes, 3, dtype=torch.float64)
    out = net(x0, op)
    assert out.shape == (op.num_nodes, 5)
    out.pow(2).sum().backward()
    grads = [p.grad for p in net.parameters()]
    assert all(g is not None and torch.isfinite(g).all() for g in grads)
    with pytest.raises(GGConvError, match="width"):
        GGNN(3, 8, 5, [SGGC(6)])


def test_layer_option_errors():
    with pytest.raises(GGConvError):
        PGGC(4, p=1.5)
    with pytest.raises(GGConvError):
        EGGC(4, p=1.0)
    with pytest.raises(GGConvError):
        SGGC(4, K=0)
    with pytest.raises(GGConvError):
        SGGC(4, alpha=-1.0)

"""torch.autograd.gradcheck in float64 for the sparse product and every layer."""

import pytest
import torch
from helpers import sphere_operator
from torch.func import functional_call

from ggconv.nn import EGGC, GGNN, PGGC, SGGC


@pytest.fixture(scope="module")
def op():
    return sphere_operator(1)[1]  # 42 vertices


def test_gradcheck_sparse_product(op):
    x = torch.randn(op.num_nodes, 3, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(op.matmul, (x,))
    assert torch.autograd.gradgradcheck(op.matmul, (x,))


LAYERS = {
    "sggc": lambda: SGGC(3, K=3),
    "sggc-param": lambda: SGGC(3, parametric=True, K=3, fidelity=0.7),
    "pggc": lambda: PGGC(3, p=0.5, sparsity=0.05, K=2),
    "pggc-p1": lambda: PGGC(3, p=1.0, sparsity=0.05, K=2),
    "pggc-param": lambda: PGGC(3, p=0.5, sparsity=0.05, parametric=True, K=2),
    "eggc": lambda: EGGC(3, p=1.5, K=2),
    "eggc-param": lambda: EGGC(3, p=1.2, parametric=True, K=2),
}


@pytest.mark.parametrize("name", sorted(LAYERS))
def test_gradcheck_layer_inputs_and_parameters(op, name):
    torch.manual_seed(1)
    layer = LAYERS[name]().double()
    names = [n for n, _ in layer.named_parameters()]
    params = tuple(p.detach().clone().requires_grad_(True) for p in layer.parameters())
    x = (torch.randn(op.num_nodes, 3, dtype=torch.float64) + 0.5).requires_grad_(True)

    def run(x, *ps):
        return functional_call(layer, dict(zip(names, ps)), (x, op))

    assert torch.autograd.gradcheck(run, (x, *params), eps=1e-6, atol=1e-5)


def test_gradcheck_ggnn(op):
    torch.manual_seed(2)
    net = GGNN(3, 4, 2, [SGGC(4, parametric=True, K=2)]).double()
    x = torch.randn(op.num_nodes, 3, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda x: net(x, op), (x,))


def test_gradcheck_eggc_epsilon(op):
    from ggconv.nn.functional import eggc_epsilon

    x = torch.randn(op.num_nodes, 3, dtype=torch.float64, requires_grad=True)
    i, j = op.edges
    expected = 0.1 * (x[i] - x[j]).norm(dim=1).mean() + 1e-12
    assert torch.allclose(eggc_epsilon(x, op, 0.1), expected)
    assert torch.autograd.gradcheck(lambda x: eggc_epsilon(x, op, 0.1), (x,))

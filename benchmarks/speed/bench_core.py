"""Forward+backward time of the sparse product and of every GGC layer, ggconv against PyG.

The same computation written with PyTorch Geometric's ``MessagePassing`` (the framework the paper
used) runs in the same process on the same data, so the ratio is measured in one run.

    python benchmarks/speed/bench_core.py [--mesh PATH] [--channels 15] [--K 8] [--repeats 20] [--record]

It also times the orthonormal output's polar factor and Rayleigh–Ritz post-step against one
training epoch of ``ggconv eigen`` (both cost O(n_v Ne²) and must stay a small fraction of it).

``--record`` rewrites the "Core" section of benchmarks/RESULTS.md. Needs torch_geometric
(``pip install -e .[bench]``) and ../shared/meshes.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/: the shared helpers
from _results import add_output_arguments, finish, header  # noqa: E402  (benchmarks/ is on sys.path)

ROOT = Path(__file__).resolve().parents[2]
DEFAULT_MESH = ROOT.parent / "shared" / "meshes" / "common" / "stanford-bunny.obj"


def _pyg_layers(op, channels, K, torch_geometric):
    """PyG versions of the same iterations: L x = x - sum_j w_ij x_j by message passing."""
    from torch_geometric.nn import MessagePassing

    from ggconv.nn import functional as F

    i, j = op.edges
    edge_index = torch.cat([torch.stack([j, i]), torch.stack([i, j])], dim=1)  # source -> target
    weight = torch.cat([op.edge_weight, op.edge_weight])

    class Propagate(MessagePassing):
        def __init__(self):
            super().__init__(aggr="add")

        def forward(self, x, w):
            return self.propagate(edge_index, x=x, w=w)

        def message(self, x_j, w):
            return w.unsqueeze(1) * x_j

    class EdgeWeights(MessagePassing):
        """E-GGC's M x and row sums of M in one pass (M depends on x_i and x_j)."""

        def __init__(self, p, eps):
            super().__init__(aggr="add")
            self.p, self.eps = p, eps

        def forward(self, x):
            return self.propagate(edge_index, x=x, w=weight)

        def message(self, x_i, x_j, w):
            m = w * (w * (x_i - x_j).pow(2).sum(1) + self.eps**2) ** ((self.p - 2) / 2)
            return torch.cat([m.unsqueeze(1) * x_j, m.unsqueeze(1)], dim=1)

    prop = Propagate()

    def lap(x):
        return x - prop(x, weight)

    def sggc(x, theta, alpha, lam):
        for _ in range(K):
            x = x - alpha * (2 * lap(x) + lam * x)
        return x @ theta

    def sggc_param(x, t1, t2, alpha, lam):
        for _ in range(K):
            x = x - alpha * (lam * x @ t1 + 2 * lap(x @ t2))
        return x

    def pggc(x, theta, alpha, lam, p):
        for _ in range(K):
            x = F.gst(x - 2 * alpha * lap(x), alpha * lam, p)
        return x @ theta

    def eggc(x, theta, lam, p, eps):
        y = x
        mp = EdgeWeights(p, eps)
        for _ in range(K):
            out = mp(x)
            x = (out[:, :-1] + lam * y) / (out[:, -1:] + lam)
        return x @ theta

    return lap, sggc, sggc_param, pggc, eggc


def _median_seconds(fn, repeats):
    """Median seconds of ``fn()`` over ``repeats`` calls, after 3 warm-up calls."""
    for _ in range(3):
        fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def _time(fn, x, repeats):
    """Median seconds of forward + backward (an upstream gradient fixed in advance)."""
    upstream = torch.randn_like(x)

    def once():
        x.grad = None
        fn(x).backward(upstream)

    return _median_seconds(once, repeats)


def run(mesh_path: Path, channels: int, K: int, repeats: int) -> list[tuple[str, float, float]]:
    try:
        import torch_geometric
    except ImportError:
        sys.exit("error: torch_geometric is not installed (pip install -e .[bench])")
    from ggconv import GraphOperator, build_operators, load_mesh
    from ggconv.nn import EGGC, PGGC, SGGC

    mesh = load_mesh(mesh_path)
    op = GraphOperator.from_operators(build_operators(mesh))
    torch.manual_seed(0)
    x = torch.randn(mesh.n_vertices, channels, requires_grad=True)
    lap, sggc, sggc_param, pggc, eggc = _pyg_layers(op, channels, K, torch_geometric)

    s, sp_, pg, eg = (
        SGGC(channels, K=K),
        SGGC(channels, parametric=True, K=K),
        PGGC(channels, p=0.5, sparsity=0.05, K=K),
        EGGC(channels, p=1.5, K=K),
    )
    theta1, theta2 = (t.detach() for t in sp_.thetas())
    alpha_s = float(s.step_size(op))
    alpha_sp = float(sp_.step_size(op).detach())
    alpha_p = float(pg.step_size(op))
    eps = float(eg.epsilon(x.detach(), op))
    cases = [
        ("sparse product L x", op.matmul, lap),
        ("S-GGC", lambda x: s(x, op), lambda x: sggc(x, s.theta, alpha_s, s.fidelity)),
        (
            "S-GGC parametric",
            lambda x: sp_(x, op),
            lambda x: sggc_param(x, theta1, theta2, alpha_sp, sp_.fidelity),
        ),
        ("p-GGC (p = 0.5)", lambda x: pg(x, op), lambda x: pggc(x, pg.theta, alpha_p, pg.sparsity, 0.5)),
        ("E-GGC (p = 1.5)", lambda x: eg(x, op), lambda x: eggc(x, eg.theta, eg.fidelity, 1.5, eps)),
    ]
    rows = []
    for name, ours, theirs in cases:
        with torch.no_grad():  # both compute the same thing
            a, b = ours(x), theirs(x)
            assert torch.allclose(a, b, rtol=1e-3, atol=1e-4 * float(a.abs().max())), name
        rows.append((name, _time(ours, x, repeats), _time(theirs, x, repeats)))
    return rows


def output_steps(mesh_path: Path, ne: int, repeats: int) -> list[tuple[str, float]]:
    """Milliseconds of the orthonormal output's steps beside one training epoch of ``ggconv eigen``
    (its default setting, float32 for the per-epoch rows): the polar factor (forward + backward,
    every epoch) and the closed-form Rayleigh–Ritz post-step (float64, once per run)."""
    from dataclasses import replace

    from ggconv import GraphOperator, build_operators, load_mesh, losses
    from ggconv.linalg import rayleigh_ritz
    from ggconv.nn import GGNN, polar
    from ggconv.spectral import SpectralConfig, loss_weights, network_input
    from ggconv.tasks.eigen import DEFAULT_K, sggc_layer

    mesh = load_mesh(mesh_path)
    ops = build_operators(mesh)
    op = GraphOperator.from_operators(ops)
    config = replace(SpectralConfig(ne=ne), dtype="float32")
    x0 = torch.as_tensor(network_input(mesh.vertices, ops, config), dtype=torch.float32)
    v = torch.as_tensor(mesh.vertices, dtype=torch.float32)
    torch.manual_seed(0)
    net = GGNN(x0.shape[1], config.hidden, ne, [sggc_layer("sggc-param")(config)])
    gamma1, _ = loss_weights(mesh.vertices, ops, config)

    def epoch():
        net.zero_grad()
        loss, _ = losses.ggnn_loss(polar(net(x0, op)), op, v, gamma1, 0.0)
        loss.backward()

    def timed(fn):
        return 1e3 * _median_seconds(fn, repeats)

    out = torch.randn(mesh.n_vertices, ne, requires_grad=True)
    upstream = torch.randn_like(out)
    with torch.no_grad():
        basis = net(x0, op).double().numpy()
    return [
        (
            f"one training epoch (forward + backward, K = {DEFAULT_K['sggc-param']}, n_f = {config.hidden})",
            timed(epoch),
        ),
        (
            f"polar factor of the {mesh.n_vertices} x {ne} output (forward + backward)",
            timed(lambda: polar(out).backward(upstream)),
        ),
        (
            "Rayleigh–Ritz post-step (float64, once per run)",
            timed(lambda: rayleigh_ritz(basis, ops.laplacian)),
        ),
    ]


def _table(rows, args, n_vertices) -> str:
    head = (
        header(
            f"--channels {args.channels} --K {args.K} --repeats {args.repeats}{' --record' if args.record else ''}",
            machine_note=f", torch {torch.__version__} ({torch.get_num_threads()} threads)",
        )
        + "\n"
        f"Mesh: {args.mesh.name} ({n_vertices} vertices), {args.channels} channels, K = {args.K}, "
        f"float32, median of {args.repeats} forward+backward passes (backward from a fixed upstream gradient)\n\n"
        "| computation | ggconv (ms) | PyG MessagePassing (ms) | speed-up |\n|---|---|---|---|\n"
    )
    body = "".join(
        f"| {name} | {ours * 1e3:.2f} | {theirs * 1e3:.2f} | {theirs / ours:.1f}x |\n"
        for name, ours, theirs in rows
    )
    return head + body


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mesh", type=Path, default=DEFAULT_MESH)
    parser.add_argument("--channels", type=int, default=15)
    parser.add_argument("--K", type=int, default=8)
    parser.add_argument("--repeats", type=int, default=20)
    add_output_arguments(parser)
    args = parser.parse_args()
    if not args.mesh.exists():
        sys.exit(f"error: {args.mesh} not found (the shared meshes are needed)")
    from ggconv import load_mesh

    rows = run(args.mesh, args.channels, args.K, args.repeats)
    text = _table(rows, args, load_mesh(args.mesh).n_vertices)
    steps = output_steps(args.mesh, args.channels, args.repeats)
    epoch_ms = steps[0][1]
    text += (
        "\nThe orthonormal output's steps (docs/paper.md#orthonormal-output) beside one epoch of `ggconv eigen` "
        f"with its defaults, Ne = {args.channels}, median of {args.repeats}:\n\n"
        "| step | ms | share of an epoch |\n|---|---|---|\n"
        + "".join(f"| {name} | {ms:.2f} | {ms / epoch_ms:.0%} |\n" for name, ms in steps)
    )
    finish(args, "core", "Core: sparse product and GGC layers against PyTorch Geometric", text)


if __name__ == "__main__":
    main()

"""Task A's training speed (issue 13): 10,000 epochs of the paper's network on the 35k-vertex
bunny, and the same network and loss written with PyTorch Geometric's MessagePassing, in one run.

    python benchmarks/speed/bench_task_a.py [--epochs 10000] [--pyg-epochs 200] [--record]
    python benchmarks/speed/bench_task_a.py --profile 50

The network as printed (the ``paper`` preset: ENC → one parametric S-GGC layer with K = 1 → DEC,
n_f = Ne = 15, float32, the raw output, Adam with lr 1e-3, γ1 = γ2 = 1) is trained by
:func:`ggconv.spectral.train_spectral` — the ``eigen`` command's own loop, its ER/EOR monitor
included, without the progress bar — for ``--epochs`` epochs (its training time, not loading or
the operators). Then the same epoch — forward, loss (59), backward, Adam step — from the same
initial weights, written as a PyG user writes it: the S-GGC iteration's and the loss's ``L x`` by
PyG message passing (the framework the paper used), ENC and DEC as ``torch.nn.Linear``, (59) in
plain torch operations and ``torch.optim.Adam``'s defaults, for ``--pyg-epochs`` epochs; the
script checks that both give the same first loss. The ratio is PyG's seconds per epoch over ggconv's. Needs torch_geometric
(``pip install -e .[bench]``) and ../shared/meshes. ``--record`` writes section ``task-a-speed``.
``--profile N`` instead prints torch.profiler's table of N of ggconv's epochs (after 20 unprofiled
ones), where the epoch's time goes. The record also gives the milliseconds of ggconv's epoch spent
in dense products, which both versions share: PyG's epoch over them bounds the ratio.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/: the shared helpers
from _results import ROOT, add_output_arguments, finish, header  # noqa: E402  (benchmarks/ is on sys.path)

MESH = ROOT.parent / "shared" / "meshes" / "common" / "stanford-bunny.obj"


def _pyg_epochs(mesh, mesh_ops, config, epochs: int) -> tuple[float, float]:
    """Seconds per epoch of the PyG version, and its first loss."""
    from torch_geometric.nn import MessagePassing

    from ggconv.nn import GGNN
    from ggconv.operators import locality_order
    from ggconv.spectral import loss_weights, network_input
    from ggconv.tasks.eigen import sggc_layer
    from ggconv.torch_operators import GraphOperator

    order = locality_order(mesh_ops.laplacian)  # as train_spectral renumbers
    graph_op = GraphOperator.from_operators(mesh_ops)
    lap = mesh_ops.laplacian[order][:, order].tocoo()
    off = lap.row != lap.col
    edge_index = torch.from_numpy(
        np.vstack([lap.col[off], lap.row[off]]).astype(np.int64)
    )  # source -> target
    weight = torch.from_numpy(-lap.data[off]).float()  # A_ij = -L_ij off the diagonal

    class Propagate(MessagePassing):
        def __init__(self):
            super().__init__(aggr="add")

        def forward(self, x):
            return self.propagate(edge_index, x=x, w=weight)

        def message(self, x_j, w):
            return w.unsqueeze(1) * x_j

    propagate = Propagate()

    class PyGOperator:
        """What the loss needs of an operator: ``L x = x - A x`` by message passing."""

        @staticmethod
        def matmul(x):
            return x - propagate(x)

    x0 = torch.as_tensor(network_input(mesh.vertices, mesh_ops, config)[order], dtype=torch.float32)
    v = torch.as_tensor(mesh.vertices[order], dtype=torch.float32)
    torch.manual_seed(config.seed)  # the same initial weights as train_spectral's
    model = GGNN(x0.shape[1], config.hidden, config.ne, sggc_layer("sggc-param")(config))
    layer = model.layers[0]
    gamma1, gamma2 = loss_weights(mesh.vertices, mesh_ops, config)
    optimizer = torch.optim.Adam(model.parameters(), lr=config.lr)

    def forward():
        h = torch.nn.functional.leaky_relu(model.encoder(x0), negative_slope=0.01)
        alpha = layer.step_size(graph_op)
        theta1, theta2 = layer.thetas()
        for _ in range(layer.K):  # (37): x <- x - α[λ x θ1 + 2 L x θ2]
            h = h - alpha * (layer.fidelity * h @ theta1 + 2.0 * PyGOperator.matmul(h @ theta2))
        return model.decoder(h)

    eye = torch.eye(config.ne)

    def loss_59(x):  # (59) in plain torch, as a PyG user writes it
        lx = PyGOperator.matmul(x)
        quotients = (lx * x).sum(0) / (x * x).sum(0)
        l1 = (lx - x * quotients).pow(2).sum()
        l2 = (x.T @ x - eye).pow(2).sum()
        l3 = (x @ (x.T @ v) - v).pow(2).sum()
        return l3 + gamma1 * l1 + gamma2 * l2

    first = None
    t0 = time.perf_counter()
    for _ in range(epochs):
        optimizer.zero_grad()
        loss = loss_59(forward())
        loss.backward()
        optimizer.step()
        first = float(loss) if first is None else first
    return (time.perf_counter() - t0) / epochs, first


def _profiled(mesh, mesh_ops, config, epochs: int, **profiler_options):
    """torch.profiler over ``epochs`` of train_spectral's own loss, by Adam as its loop steps it
    (after 20 unprofiled ones): the profiler, and the seconds per epoch under it."""
    import ggconv.training as training
    from ggconv.spectral import train_spectral
    from ggconv.tasks.eigen import sggc_layer

    plain_train = training.train
    profiled = {}

    def profiled_train(model, loss_fn, **kwargs):
        optimizer = training._make_optimizer("adam", model.parameters(), config.lr)  # the loop's own Adam

        def epoch():
            optimizer.zero_grad()
            loss_fn()[0].backward()
            optimizer.step()

        for _ in range(20):
            epoch()
        with torch.profiler.profile(**profiler_options) as profiler:
            t = time.perf_counter()
            for _ in range(epochs):
                epoch()
            profiled["seconds"] = (time.perf_counter() - t) / epochs
        profiled["profiler"] = profiler
        return plain_train(model, loss_fn, **{**kwargs, "epochs": 1})

    training.train = profiled_train
    try:
        train_spectral(mesh.vertices, mesh_ops, config, sggc_layer("sggc-param"), progress=False)
    finally:
        training.train = plain_train
    return profiled["profiler"], profiled["seconds"]


def _dense_share(mesh, mesh_ops, config, epochs: int = 50) -> float:
    """Milliseconds per epoch in dense products (``mm``, ``addmm(_)``, ``bmm`` without an n x n
    sparse operand), by the profiler's self times: work the PyG version does too, in the same
    kernels (its ENC, DEC, ``x θ`` and the loss's products), so that PyG's epoch over it bounds
    the ratio however fast our sparse products and the rest become. The bias gradients ``gᵀ1``
    (a ``bmm`` with one column), which the PyG version sums instead, are left out."""
    profiler, _ = _profiled(mesh, mesh_ops, config, epochs, record_shapes=True)
    n = mesh.n_vertices
    dense = 0.0
    for event in profiler.key_averages(group_by_input_shape=True):
        shapes = event.input_shapes
        bias_gradient = event.key == "aten::bmm" and shapes[1][-1] == 1
        if (
            event.key in ("aten::mm", "aten::addmm", "aten::addmm_", "aten::bmm")
            and [n, n] not in shapes
            and not bias_gradient
        ):
            dense += event.self_cpu_time_total
    return dense / epochs / 1e3


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--epochs", type=int, default=10_000)
    parser.add_argument("--pyg-epochs", type=int, default=200)
    add_output_arguments(parser)
    parser.add_argument("--profile", type=int, default=0, metavar="N", help="profile N epochs instead")
    args = parser.parse_args()
    if not MESH.exists():
        sys.exit(f"error: {MESH} is missing (../shared/meshes)")
    if importlib.util.find_spec("torch_geometric") is None:
        sys.exit("error: torch_geometric is not installed (pip install -e .[bench])")
    from ggconv.mesh import load_mesh
    from ggconv.operators import build_operators
    from ggconv.spectral import SpectralConfig, basis_metrics, train_spectral, with_preset
    from ggconv.tasks.eigen import sggc_layer

    load = os.getloadavg()
    mesh = load_mesh(MESH)
    mesh_ops = build_operators(mesh)
    config = replace(with_preset(SpectralConfig(ne=15), "paper"), epochs=args.epochs, checkpoint_every=0)
    if args.profile:
        profiler, _ = _profiled(mesh, mesh_ops, config, args.profile)
        print(profiler.key_averages().table(sort_by="self_cpu_time_total", row_limit=20))
        return
    run = train_spectral(mesh.vertices, mesh_ops, config, sggc_layer("sggc-param"), progress=False)
    ours = run.result.seconds / args.epochs
    scores = basis_metrics(run.basis, mesh_ops, mesh.vertices)
    theirs, pyg_first = _pyg_epochs(mesh, mesh_ops, config, args.pyg_epochs)
    ours_first = run.result.history[0]["loss"]
    assert abs(pyg_first - ours_first) <= 1e-3 * abs(ours_first), (pyg_first, ours_first)
    dense_ms = _dense_share(mesh, mesh_ops, config)
    text = "\n".join(
        [
            header(
                f"--epochs {args.epochs} --pyg-epochs {args.pyg_epochs} --record",
                machine_note=f", torch {torch.__version__} ({torch.get_num_threads()} threads); "
                f"load average at the start {load[0]:.2f}, {load[1]:.2f}, {load[2]:.2f}",
            ),
            "",
            f"{MESH.name} ({mesh.n_vertices:,} vertices), the `paper` preset (one parametric S-GGC layer, K = 1, "
            "n_f = Ne = 15, float32, raw output, Adam lr 1e-3, γ1 = γ2 = 1); the first losses agree "
            f"({ours_first:.6g} and {pyg_first:.6g}):",
            "",
            "| | epochs | seconds | ms per epoch |",
            "|---|---|---|---|",
            f"| ggconv (`train_spectral`, the eigen command's loop) | {args.epochs:,} | {run.result.seconds:.1f} | {1e3 * ours:.2f} |",
            f"| the same network and loss with PyG MessagePassing | {args.pyg_epochs:,} | {theirs * args.pyg_epochs:.1f} | "
            f"{1e3 * theirs:.2f} |",
            "",
            f"**{args.epochs:,} epochs in {run.result.seconds:.1f} s** (target: 10,000 in at most 120 s); "
            f"**PyG / ggconv per epoch: {theirs / ours:.1f}x** (target: at least 15x). After training: "
            f"ER {scores['ER']:.3g}, EOR {scores['EOR']:.3g}, SR {scores['SR']:.3g}.",
            "",
            f"Of ggconv's epoch, {dense_ms:.2f} ms (under the profiler, 50 epochs) are dense products — ENC, DEC, "
            "`x θ1`, `x θ2` and the loss's Gram products — that the PyG version computes too, by the same kernels; "
            f"so however fast the rest, the ratio stays below PyG's epoch over them: **{1e3 * theirs / dense_ms:.1f}x**.",
        ]
    )
    finish(args, "task-a-speed", "Task A: training speed against PyG (issue 13)", text)


if __name__ == "__main__":
    main()

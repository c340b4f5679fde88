"""Issue 13's ``eigen`` epoch target (≤ 0.4 s at 556k vertices): what an epoch costs at its floor.

    python benchmarks/speed/eigen_floor.py [--levels 0 2] [--epochs 5] [--quality-epochs 400] [--quality-level 0]
                                     [--configs 0 1 ...] [--record]

Per mesh (stanford-bunny subdivided ``level`` times, bench_scale.py's files), in one process:

* one sparse product ``L x`` with the mesh's normalized Laplacian, as the layers run it
  (``torch_operators.sparse_matmul``, in training's reverse Cuthill–McKee order), for 15 and 30
  columns in float32 and float64 (median of 20);
* one Adam epoch (one forward and one backward: bench_scale.py's ``adam_epoch``) of ``eigen``'s
  network, ``--ne 15``, for the default network (n_f = 2 Ne = 30, K = 8) in float64 (the
  default below 100,000 vertices) and float32 (the default from there on), and cheaper ones
  (n_f = Ne, fewer S-GGC steps);
* at ``--quality-level`` (default 0: 34,834 vertices) each configuration's ER (57) and SR (27)
  after ``--quality-epochs`` of its own training (L-BFGS, the default), against the first 15
  Lanczos eigenvectors' SR.

``--configs`` picks configurations of ``CONFIGS`` by index (default all).

An epoch of K S-GGC steps makes 2K + 2 sparse products (K forward, K backward, and L1's ``L x̂``
with its backward), so ``(2K + 2) × (one product)`` is a floor under its time that no dense
kernel work can lower; the dense products' floor is their flops at the machine's best dense
rate. The process restarts itself once with glibc's huge pages, as the ``ggconv`` command does.
``--record`` writes section ``eigen-floor`` (``eigen-floor-levelN`` with
``--quality-level N`` > 0).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/: the shared helpers
from _results import add_output_arguments, code_commit, finish, header, restart_with_huge_pages  # noqa: E402
from bench_scale import ROOT, _mesh_file  # noqa: E402

WORK = ROOT / "ggconv-out" / "bench-scale"

#: (label, SpectralConfig overrides): the default network first
CONFIGS = (
    ("float64, n_f 30, K 8", {"dtype": "float64"}),
    ("float32, n_f 30, K 8", {"dtype": "float32"}),
    ("float32, n_f 15, K 8", {"dtype": "float32", "width_factor": 1}),
    ("float32, n_f 15, K 4", {"dtype": "float32", "width_factor": 1, "K": 4}),
    ("float32, n_f 15, K 2", {"dtype": "float32", "width_factor": 1, "K": 2}),
)


def _product_ms(matrix, columns: int, dtype) -> float:
    import torch

    from ggconv.torch_operators import sparse_matmul

    x = torch.randn(matrix.shape[0], columns, dtype=dtype)
    sparse_matmul(matrix, x)
    times = []
    for _ in range(20):
        t = time.perf_counter()
        sparse_matmul(matrix, x)
        times.append(time.perf_counter() - t)
    return 1e3 * statistics.median(times)


def _gemm_rate(dtype) -> float:
    """The machine's best dense rate in GFLOP/s: a 2048 x 2048 product (best of 5)."""
    import torch

    a = torch.randn(2048, 2048, dtype=dtype)
    a @ a
    best = min(_seconds(lambda: a @ a) for _ in range(5))
    return 2 * 2048**3 / best / 1e9


def _seconds(fn) -> float:
    t = time.perf_counter()
    fn()
    return time.perf_counter() - t


def _dense_gflop(train) -> float:
    """The dense products' GFLOP in ``train()``: every ``mm``, ``addmm(_)`` and ``bmm`` whose
    operands are both dense (the sparse ``L x`` is counted apart, in the floor of products)."""
    from torch.utils._python_dispatch import TorchDispatchMode

    class DenseFlops(TorchDispatchMode):
        flops = 0

        def __torch_dispatch__(self, func, types, args=(), kwargs=None):
            name = func.overloadpacket.__name__
            if name in ("mm", "addmm", "addmm_", "bmm", "baddbmm", "baddbmm_"):
                a, b = args[:2] if name in ("mm", "bmm") else args[1:3]
                if not (a.is_sparse_csr or b.is_sparse_csr):
                    self.flops += 2 * a.numel() * b.shape[-1]  # 2 m k n, batched or not
            return func(*args, **(kwargs or {}))

    with DenseFlops() as counter:
        train()
    return counter.flops / 1e9


def _level(level: int, epochs: int, quality_epochs: int, quality_level: int, configs) -> dict:
    import torch

    from ggconv import metrics
    from ggconv.baselines.lanczos import lanczos_eigenpairs
    from ggconv.mesh import load_mesh
    from ggconv.operators import build_operators, locality_order
    from ggconv.spectral import SpectralConfig, basis_metrics, train_spectral
    from ggconv.tasks.eigen import sggc_layer
    from ggconv.torch_operators import GraphOperator

    mesh = load_mesh(_mesh_file(level, WORK))
    ops = build_operators(mesh, cache=False)
    row = {
        "level": level,
        "n_vertices": mesh.n_vertices,
        "products": {},
        "epochs": {},
        "gflop": {},
        "quality": {},
    }
    order = locality_order(ops.laplacian)
    ordered = ops.laplacian[order][:, order].tocsr()
    for dtype in (torch.float32, torch.float64):
        matrix = GraphOperator(ordered, ops.norm_bound, dtype=dtype).laplacian
        for columns in (15, 30):
            row["products"][f"{str(dtype)[6:]} x{columns}"] = _product_ms(matrix, columns, dtype)
    measure_quality = level == quality_level and quality_epochs
    for label, overrides in configs:
        config = SpectralConfig(ne=15, epochs=epochs, optimizer="adam", **overrides)
        run = train_spectral(mesh.vertices, ops, config, sggc_layer("sggc-param"), progress=False)
        row["epochs"][label] = run.result.seconds / epochs

        def train(n):
            config = SpectralConfig(ne=15, epochs=n, optimizer="adam", checkpoint_every=0, **overrides)
            train_spectral(mesh.vertices, ops, config, sggc_layer("sggc-param"), progress=False)

        row["gflop"][label] = _dense_gflop(lambda: train(2)) - _dense_gflop(lambda: train(1))  # one epoch
        if measure_quality:
            config = SpectralConfig(ne=15, epochs=quality_epochs, **overrides)
            run = train_spectral(mesh.vertices, ops, config, sggc_layer("sggc-param"), progress=False)
            row["quality"][label] = basis_metrics(run.basis, ops, mesh.vertices)
    if measure_quality:
        lanczos = lanczos_eigenpairs(ops.laplacian, 15).vectors
        row["lanczos_sr"] = metrics.sr(mesh.vertices, metrics.reconstruct(lanczos, mesh.vertices))
    return row


def main() -> None:
    restart_with_huge_pages()
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--levels", type=int, nargs="+", default=[0, 2])
    parser.add_argument(
        "--epochs", type=int, default=5, help="Adam epochs timed per configuration (default 5)"
    )
    parser.add_argument(
        "--quality-epochs",
        type=int,
        default=400,
        help="epochs of each configuration's training for ER and SR (0: skip)",
    )
    parser.add_argument(
        "--quality-level", type=int, default=0, help="the level ER and SR are measured at (default 0)"
    )
    parser.add_argument(
        "--configs",
        type=int,
        nargs="+",
        default=None,
        help=f"indices into CONFIGS (default all {len(CONFIGS)}: "
        + "; ".join(f"{i} {label}" for i, (label, _) in enumerate(CONFIGS))
        + ")",
    )
    add_output_arguments(parser)
    args = parser.parse_args()
    import torch

    commit = code_commit()
    load = os.getloadavg()
    configs = CONFIGS if args.configs is None else [CONFIGS[i] for i in args.configs]
    rows = [
        _level(level, args.epochs, args.quality_epochs, args.quality_level, configs) for level in args.levels
    ]
    rates = {str(dtype)[6:]: _gemm_rate(dtype) for dtype in (torch.float32, torch.float64)}
    from ggconv.spectral import SpectralConfig
    from ggconv.tasks.eigen import DEFAULT_K

    shape = {}  # label -> (dtype, n_f, K) of the configuration as train_spectral runs it
    for label, overrides in configs:
        config = SpectralConfig(ne=15, **overrides)
        shape[label] = (
            config.dtype,
            config.hidden,
            DEFAULT_K["sggc-param"] if config.K is None else config.K,
        )
    lines = [
        "| level | vertices | " + " | ".join(f"L x, {k} (ms)" for k in rows[0]["products"]) + " |",
        "|---" * (2 + len(rows[0]["products"])) + "|",
    ]
    for r in rows:
        lines.append(
            f"| {r['level']} | {r['n_vertices']:,} | "
            + " | ".join(f"{v:.1f}" for v in r["products"].values())
            + " |"
        )
    lines += [
        "",
        "| configuration | "
        + " | ".join(
            f"epoch s at {r['n_vertices']:,} | floor (2K+2) products s | dense GFLOP | dense floor s | floor s"
            for r in rows
        )
        + f" | ER at level {args.quality_level} | SR at level {args.quality_level} |",
        "|---" * (1 + 5 * len(rows) + 2) + "|",
    ]
    for label, _ in configs:
        dtype, width, k = shape[label]
        cells = []
        for r in rows:
            products = (2 * k + 2) * r["products"][f"{dtype} x{width}"] / 1e3
            dense = r["gflop"][label] / rates[dtype]
            cells.append(
                f"{r['epochs'][label]:.3f} | {products:.3f} | {r['gflop'][label]:.2f} | {dense:.3f} | "
                f"{products + dense:.3f}"
            )
        quality = next((r["quality"].get(label) for r in rows if r["quality"]), None)
        cells.append(f"{quality['ER']:.3g} | {quality['SR']:.3g}" if quality else "– | –")
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    lanczos = next((r["lanczos_sr"] for r in rows if "lanczos_sr" in r), None)
    text = "\n".join(
        [
            header(
                f"--levels {' '.join(map(str, args.levels))} --epochs {args.epochs} "
                f"--quality-epochs {args.quality_epochs} --quality-level {args.quality_level}"
                + (f" --configs {' '.join(map(str, args.configs))}" if args.configs else "")
                + f"{' --record' if args.record else ''}",
                commit=commit,
                machine_note=f", torch {torch.__version__}, {torch.get_num_threads()} threads; "
                f"load average at the start {load[0]:.2f}, {load[1]:.2f}, {load[2]:.2f}",
            ),
            "",
            "One sparse product L x (median of 20), one Adam epoch of `eigen --ne 15`'s network (one forward and "
            "backward), the floor (2K + 2) × that product, the epoch's dense products in GFLOP (counted: every "
            "dense `mm`/`addmm`/`bmm`) and their floor at the machine's best dense rate (a 2048 x 2048 product: "
            f"{rates['float32']:.0f} GFLOP/s in float32, {rates['float64']:.0f} in float64), the two floors' sum, "
            f"and at level {args.quality_level} the ER and SR after "
            f"{args.quality_epochs} epochs of each configuration's training (L-BFGS)"
            + (f"; the first 15 Lanczos eigenvectors' SR {lanczos:.3g}" if lanczos is not None else "")
            + ".",
            "",
            *lines,
        ]
    )
    section = "eigen-floor" if args.quality_level == 0 else f"eigen-floor-level{args.quality_level}"
    finish(args, section, "Scale: the eigen epoch's floor (issue 13)", text)


if __name__ == "__main__":
    main()

"""The shipped eigen model on a coarse level, then LOBPCG on the full mesh: can it beat eigsh?

    python benchmarks/studies/eigen_coarse_start.py [--level 2] [--iterations 7] [--record]

A study of issue 31's speed target (the refined command at most 0.5x eigsh at 556k vertices):
the model's forward pass on the full mesh needs a factorization (the solved layers), as costly as
eigsh's own. Instead, on stanford-bunny subdivided ``--level`` times (as bench_scale.py builds it):

1. pyamg's smoothed aggregation of L (near-null vector D^1/2 1) gives a hierarchy;
2. the shipped model runs on its first coarse level, the Galerkin ``Tᵀ L T`` of the tentative
   prolongator T (orthonormal columns; scaled by n / n_c so that λ = fidelity / n_c acts as on a
   mesh of n_c vertices), its input ``Tᵀ x^0``;
3. the features are prolonged by the smoothed prolongator P, smoothed by 10 Jacobi steps and then
   refined on the full L by either scipy's LOBPCG with pyamg's V-cycle (as ``--refine``), or a
   plain block LOBPCG in torch (SVQB orthonormalization) with a block V-cycle of damped Jacobi
   (3 + 3 sweeps) on the same hierarchy, every column at once.

It prints, per iteration, the seconds since the start (mesh and operators loaded, not timed), the
span loss and the largest relative error of the eigenvalues 2..15 against eigsh, and eigsh's
seconds in the same run. ``--record`` writes the section ``eigen-coarse-start``.
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/: the shared helpers
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "speed"))
from _results import add_output_arguments, finish, header  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
NE = 15


def _tensor(matrix) -> torch.Tensor:
    matrix = sp.csr_matrix(matrix)
    matrix.sort_indices()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return torch.sparse_csr_tensor(
            torch.from_numpy(matrix.indptr.astype(np.int64)),
            torch.from_numpy(matrix.indices.astype(np.int64)),
            torch.from_numpy(matrix.data),
            size=matrix.shape,
        )


class BlockVCycle:
    """A symmetric V-cycle of damped Jacobi (ω = 4 / (3 ρ(D⁻¹A))) on a block, pyamg's levels."""

    def __init__(self, ml, sweeps: int = 3):
        from pyamg.util.linalg import approximate_spectral_radius

        self.levels = []
        for level in ml.levels[:-1]:
            a = sp.csr_matrix(level.A)
            dinv = 1.0 / a.diagonal()
            omega = 4.0 / (3.0 * approximate_spectral_radius(sp.diags(dinv) @ a))
            p = sp.csr_matrix(level.P)
            self.levels.append(
                (_tensor(a), torch.from_numpy(omega * dinv)[:, None], _tensor(p), _tensor(p.T))
            )
        coarsest = torch.from_numpy(ml.levels[-1].A.toarray())
        self.coarsest = torch.linalg.pinv(coarsest, hermitian=True)
        self.sweeps = sweeps

    def __call__(self, b: torch.Tensor, i: int = 0) -> torch.Tensor:
        if i == len(self.levels):
            return self.coarsest @ b
        a, w, p, r = self.levels[i]
        x = w * b
        for _ in range(self.sweeps - 1):
            x = x + w * (b - a @ x)
        x = x + p @ self(r @ (b - a @ x), i + 1)
        for _ in range(self.sweeps):
            x = x + w * (b - a @ x)
        return x


def _svqb(s: torch.Tensor) -> torch.Tensor:
    """C with ``S C`` orthonormal (Stathopoulos–Wu), directions below 1e-10 of the largest dropped."""
    gram = s.T @ s
    scale = torch.diagonal(gram).clamp_min(1e-300).rsqrt()
    values, vectors = torch.linalg.eigh(scale[:, None] * gram * scale[None, :])
    keep = values > 1e-10 * values.max()
    return scale[:, None] * vectors[:, keep] * values[keep].rsqrt()


def torch_lobpcg(a: torch.Tensor, x: torch.Tensor, precondition, iterations: int, report) -> None:
    """Block LOBPCG (Knyazev) without locking; ``report(iteration, X)`` after each iteration."""
    m = x.shape[1]
    x = x @ _svqb(x)
    ax = a @ x
    lam, v = torch.linalg.eigh(x.T @ ax)
    x, ax = x @ v, ax @ v
    p = ap = None
    for it in range(iterations):
        w = precondition(ax - x * lam)
        aw = a @ w
        s = torch.cat([x, w] if p is None else [x, w, p], 1)
        as_ = torch.cat([ax, aw] if p is None else [ax, aw, ap], 1)
        c = _svqb(s)
        g = c.T @ (s.T @ as_) @ c
        values, v = torch.linalg.eigh(0.5 * (g + g.T))
        cm = c @ v[:, :m]
        cp = cm.clone()
        cp[:m] = 0  # the W and P part of the new block: the next search direction
        x, ax, p, ap, lam = s @ cm, as_ @ cm, s @ cp, as_ @ cp, values[:m]
        report(it + 1, x)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--level", type=int, default=2)
    parser.add_argument("--iterations", type=int, default=7)
    add_output_arguments(parser)
    args = parser.parse_args()
    import pyamg
    from bench_scale import _mesh_file

    from ggconv import build_operators, load_mesh
    from ggconv.baselines.lanczos import lanczos_eigenpairs
    from ggconv.eigen_model import load_pretrained, span_loss
    from ggconv.nn import polar
    from ggconv.spectral import network_input
    from ggconv.torch_operators import GraphOperator

    torch.set_num_threads(2)
    mesh = load_mesh(_mesh_file(args.level, ROOT / "ggconv-out" / "bench-eigen"))
    ops = build_operators(mesh)
    lap = sp.csr_matrix(ops.laplacian)
    n = lap.shape[0]
    t0 = time.perf_counter()
    true = lanczos_eigenpairs(lap, NE)
    eigsh_seconds = time.perf_counter() - t0
    rows = []  # (method, iterations, seconds, span loss, max eigenvalue error)

    def row(method, iteration, seconds, x):
        x = np.asarray(x)[:, :NE]
        values = np.sort(np.einsum("ij,ij->j", x, lap @ x))
        error = float(np.max(np.abs(values[1:] - true.values[1:]) / true.values[1:]))
        rows.append((method, iteration, seconds, span_loss(x, true.vectors), error))
        print(rows[-1], flush=True)

    model, config, _ = load_pretrained("default")
    for method in ("scipy lobpcg + pyamg V-cycle", "torch block lobpcg + Jacobi V-cycle"):
        start = time.perf_counter()
        ml = pyamg.smoothed_aggregation_solver(
            lap + 1e-6 * sp.identity(n, format="csr"),
            B=np.sqrt(ops.degrees)[:, None],
            symmetry="symmetric",
            keep=True,
        )
        tentative, smoothed = sp.csr_matrix(ml.levels[0].T), sp.csr_matrix(ml.levels[0].P)
        n_c = tentative.shape[1]
        coarse = GraphOperator(sp.csr_matrix(tentative.T @ lap @ tentative) * (n / n_c), dtype=torch.float64)
        x0 = tentative.T @ network_input(mesh.vertices, ops, config.spectral())
        with torch.no_grad():
            features = polar(model.features(torch.from_numpy(x0), coarse))
        y = _tensor(smoothed) @ features
        full = _tensor(lap)
        for _ in range(10):
            y = y - (full @ y) / 3.0
        q = y @ _svqb(y)
        ritz = np.linalg.eigh((q.T @ (full @ q)).numpy())[1]
        begin = q.numpy() @ ritz
        prepared = time.perf_counter() - start
        row(method, 0, prepared, begin)
        if method.startswith("torch"):
            report = lambda it, x: row(method, it, time.perf_counter() - start, x)  # noqa: E731
            torch_lobpcg(full, y, BlockVCycle(ml), args.iterations, report)
            continue
        vcycle = ml.aspreconditioner(cycle="V")
        block = spla.LinearOperator(
            (n, n),
            matvec=vcycle.matvec,
            matmat=lambda b: np.column_stack([vcycle.matvec(c) for c in b.T]),
            dtype=np.float64,
        )
        for iterations in range(1, args.iterations + 1, 2):  # lobpcg has no per-iteration hook: rerun
            again = time.perf_counter()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                values, vectors = spla.lobpcg(
                    lap, begin.copy(), M=block, tol=1e-10, maxiter=iterations, largest=False
                )
            seconds = prepared + time.perf_counter() - again
            row(method, iterations, seconds, vectors[:, np.argsort(values)])
    table = [
        "| method | iterations | seconds | ÷ eigsh | span loss | max eigenvalue error 2..15 |",
        "|---|---|---|---|---|---|",
        f"| eigsh (the reference) | – | {eigsh_seconds:.1f} | 1.00 | – | – |",
        *(
            f"| {m} | {i} | {s:.1f} | {s / eigsh_seconds:.2f} | {sl:.2e} | {e:.2e} |"
            for m, i, s, sl, e in rows
        ),
    ]
    text = "\n".join(
        [
            header(),
            "",
            f"stanford-bunny subdivided {args.level} times, {n:,} vertices, Ne = {NE}, 2 threads; seconds "
            "from the start of each method (the hierarchy, the coarse forward pass, the prolongation and "
            "the iterations; the mesh and its operators loaded before, not timed).",
            "",
            *table,
        ]
    )
    data = {"eigsh_seconds": eigsh_seconds, "rows": rows}
    finish(args, "eigen-coarse-start", "Task A: the shipped model on a coarse level, then LOBPCG", text, data)


if __name__ == "__main__":
    main()

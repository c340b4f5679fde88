"""What the spectral figures can and cannot mean: four computed checks (Tasks A-B).

    python benchmarks/studies/spectral_evidence.py [--epochs 3000] [--record]

1. **The optimizer, not the model, limits the raw output.** GGNN(3, 15, 15, [parametric S-GGC])
   on bunny2503 trained as ``--preset adam-raw`` (the raw output, Adam): the spectrum of the
   output's Gram matrix x̂ᵀx̂ before and after training, and the EOR / loss (59) of the same
   trained network once ``S = (x̂ᵀx̂)^-1/2`` is folded into DEC (a plain G-GNN, no retraining).
2. **Table 3 is linear algebra.** At Ne = n_v (bunny152) the untrained network's output spans
   R^n_v; a closed-form Rayleigh–Ritz solve for DEC (by the SVD) gives ER, EOR and SR near
   round-off. Through the Gram matrix (its condition number is printed) the same solve fails.
3. **SR alone is no evidence.** Any orthonormal basis whose span contains the three coordinate
   functions has SR = 0: QR of [V, random columns] for Ne = 8 on bunny152, with its ER.
4. **The ER scale of Task A.** On stanford-bunny (34,834 vertices), 15 random orthonormal
   mixtures of eigenvectors 20-60 of L, and of eigenvectors 1-30, with their ER beside the
   paper's 3.27e-7.

``--record`` writes the figures into benchmarks/RESULTS.md.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/: the shared helpers
from _results import add_output_arguments, finish, header  # noqa: E402  (benchmarks/ is on sys.path)

ROOT = Path(__file__).resolve().parents[2]
MESHES = ROOT.parent / "shared" / "meshes" / "common"


def _commit() -> str:
    try:
        return subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True, check=True
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def _fmt(values) -> str:
    return ", ".join(f"{v:.2g}" for v in values)


def optimizer_check(epochs: int) -> list[str]:
    import torch

    from ggconv import GraphOperator, build_operators, load_mesh, losses, metrics
    from ggconv.linalg import orthonormalizing_map
    from ggconv.spectral import SpectralConfig, train_spectral, with_preset
    from ggconv.tasks.eigen import sggc_layer

    mesh = load_mesh(MESHES / "bunny2503.obj")
    ops = build_operators(mesh)
    lines = []
    spectra = {}
    for e in (0, epochs):
        config = replace(with_preset(SpectralConfig(ne=15), "adam-raw"), epochs=e)  # the preset sets epochs
        run = train_spectral(mesh.vertices, ops, config, sggc_layer("sggc-param"), progress=False)
        x = run.basis
        spectra[e] = np.linalg.eigvalsh(x.T @ x)
        if e == epochs:
            op = GraphOperator.from_operators(ops, dtype=torch.float64)
            v = torch.from_numpy(mesh.vertices)

            def loss_of(basis):
                value, _ = losses.ggnn_loss(torch.from_numpy(basis), op, v, config.gamma1, config.gamma2)
                return float(value)

            run.model.fold_output(orthonormalizing_map(x))
            with torch.no_grad():
                folded = run.model(torch.from_numpy(run.network_input), op).numpy()
            lines += [
                f"- Gram eigenvalues of the raw output at initialization: {_fmt(spectra[0][[0, 7, 14]])} "
                f"(smallest, median, largest); after {epochs} Adam epochs: {_fmt(spectra[e][[0, 7, 14]])}.",
                f"- After training: EOR {metrics.eor(x):.3g}, loss (59) {loss_of(x):.4g}; the same network with "
                f"S = (x̂ᵀx̂)^-1/2 folded into DEC: EOR {metrics.eor(folded):.2g}, loss (59) {loss_of(folded):.4g} "
                f"(ER {metrics.er(ops.laplacian, x):.3g} → {metrics.er(ops.laplacian, folded):.3g}, "
                f"SR {metrics.sr(mesh.vertices, metrics.reconstruct(x, mesh.vertices)):.3g} → "
                f"{metrics.sr(mesh.vertices, metrics.reconstruct(folded, mesh.vertices)):.3g}). "
                "The network that Adam could not find is one closed-form step away.",
            ]
    return lines


def table3_check() -> list[str]:
    import torch

    from ggconv import GraphOperator, build_operators, load_mesh, metrics
    from ggconv.linalg import rayleigh_ritz
    from ggconv.nn import GGNN, SGGC

    mesh = load_mesh(MESHES / "bunny152.obj")
    ops = build_operators(mesh)
    n = mesh.n_vertices
    torch.manual_seed(0)
    net = GGNN(3, n, n, [SGGC(n, parametric=True, K=1)]).double()
    with torch.no_grad():
        x = net(
            torch.from_numpy(mesh.vertices), GraphOperator.from_operators(ops, dtype=torch.float64)
        ).numpy()
    lines = []
    ritz = x @ rayleigh_ritz(x, ops.laplacian).coefficients
    lines.append(
        f"- Untrained GGNN(3, {n}, {n}, [parametric S-GGC]) on bunny152, DEC replaced by the closed-form "
        f"Rayleigh–Ritz solve (SVD): ER {metrics.er(ops.laplacian, ritz):.2g}, EOR {metrics.eor(ritz):.2g}, "
        f"SR {metrics.sr(mesh.vertices, metrics.reconstruct(ritz, mesh.vertices)):.2g} "
        "(Table 3, parametric: SR 1.11e-4, ER 2.20e-3, EOR 9.46e-5)."
    )
    gram = x.T @ x
    values, vectors = np.linalg.eigh(gram)
    singular = np.linalg.svd(x, compute_uv=False)
    condition = (singular[0] / singular[-1]) ** 2  # the Gram matrix's, from x̂'s own (accurate) SVD
    through_gram = x @ ((vectors / np.sqrt(np.abs(values))) @ vectors.T)
    lines.append(
        f"- The same orthonormalization through the Gram matrix (condition number {condition:.1e}): "
        f"EOR {metrics.eor(through_gram):.2g} — it fails; the SVD route works on x̂ itself "
        "(condition number the square root)."
    )
    return lines


def sr_check() -> list[str]:
    from ggconv import build_operators, load_mesh, metrics
    from ggconv.baselines.lanczos import lanczos_eigenpairs

    mesh = load_mesh(MESHES / "bunny152.obj")
    ops = build_operators(mesh)
    rng = np.random.default_rng(0)
    basis, _ = np.linalg.qr(np.hstack([mesh.vertices, rng.standard_normal((mesh.n_vertices, 5))]))
    lanczos = lanczos_eigenpairs(ops.laplacian, 8).vectors
    return [
        f"- bunny152, Ne = 8: an orthonormal basis of [V, 5 random columns] has SR "
        f"{metrics.sr(mesh.vertices, metrics.reconstruct(basis, mesh.vertices)):.1g} and ER "
        f"{metrics.er(ops.laplacian, basis):.3g}; the first 8 eigenvectors have SR "
        f"{metrics.sr(mesh.vertices, metrics.reconstruct(lanczos, mesh.vertices)):.3g} and ER 0. A lower SR "
        "than the eigenvectors' is therefore no evidence of a better *eigen*basis: ER must stand beside it."
    ]


def mixture_check() -> list[str]:
    from ggconv import build_operators, load_mesh, metrics
    from ggconv.baselines.lanczos import lanczos_eigenpairs

    mesh = load_mesh(MESHES / "stanford-bunny.obj")
    ops = build_operators(mesh)
    pairs = lanczos_eigenpairs(ops.laplacian, 61)
    rng = np.random.default_rng(0)
    lines = []
    for lo, hi in ((20, 60), (0, 30)):
        block = pairs.vectors[:, lo : hi + 1]
        mix = block @ np.linalg.qr(rng.standard_normal((block.shape[1], 15)))[0]
        lines.append(
            f"- stanford-bunny: 15 random orthonormal mixtures of eigenvectors {lo + 1}-{hi + 1} "
            f"(eigenvalues {pairs.values[lo]:.2g}-{pairs.values[hi]:.2g}): ER {metrics.er(ops.laplacian, mix):.2g}, "
            f"EOR {metrics.eor(mix):.1g}."
        )
    lines.append(
        "- The paper's Task A ER, 3.27e-7, is thus met by bases that are far from eigenvectors on this "
        "mesh (its low eigenvalues are ~1e-4..1e-3, so ER ~ (spread of the mixed eigenvalues)²)."
    )
    return lines


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--epochs", type=int, default=3000)
    add_output_arguments(parser)
    args = parser.parse_args()
    if not MESHES.exists():
        sys.exit(f"error: {MESHES} not found (the shared meshes are needed)")
    sections = [
        ("1. The optimizer, not the model, limits the raw output", optimizer_check(args.epochs)),
        ("2. Table 3 at Ne = n_v is a linear-algebra check", table3_check()),
        ("3. SR alone is no evidence of a better basis", sr_check()),
        ("4. The ER scale of Task A", mixture_check()),
    ]
    lines = [
        header(
            f"--epochs {args.epochs}{' --record' if args.record else ''}", commit=_commit(), commit_note=""
        ),
        "All figures float64; ER (57) with the squared norm, EOR (56), SR (27) first form.",
        "",
    ]
    for title, body in sections:
        lines += [f"**{title}.**", "", *body, ""]
    text = "\n".join(lines)
    finish(args, "spectral-evidence", "Tasks A-B: what the spectral figures can and cannot mean", text)


if __name__ == "__main__":
    main()

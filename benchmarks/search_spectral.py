"""Grid search for the spectral defaults (γ1, γ2, lr, K, λ), as the paper's "rough grid search".

    python benchmarks/search_spectral.py [--mesh bunny152.obj] [--ne 15] [--epochs 3000] [--record]

Trains one parametric S-GGC G-GNN per grid point and ranks them by their worst figure relative to
the paper's Table 3 (parametric S-GGC: SR 1.11e-4, ER 2.20e-3, EOR 9.46e-5): the score is
``max(SR / 1.11e-4, ER / 2.20e-3, EOR / 9.46e-5)``, so a configuration must be good at all three
(a plain product rewards an ER of 1e-4 bought with a basis that is not orthonormal at all).
``--record`` writes the table into benchmarks/RESULTS.md.
"""
from __future__ import annotations

import argparse
import datetime
import itertools
import os
import platform
import sys
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MESHES = ROOT.parent / "shared" / "meshes" / "common"

GRIDS = {
    # the defaults of the spectral commands: bunny152, Ne = 15, 3000 epochs
    "default": {"lr": [1e-2, 3e-2], "gamma1": [1.0, 100.0, 1e4], "gamma2": [10.0, 100.0, 1000.0],
                "K": [1, 2], "lam": [1.0]},
    # a probe for large meshes (Task A's 35k-vertex bunny): L3 grows with n_v, L2 does not
    "large-mesh": {"lr": [3e-2, 1e-1], "gamma1": [1.0], "gamma2": [100.0, 1e4, 1e5], "K": [1], "lam": [1.0]},
}
PAPER = {"SR": 1.11e-4, "ER": 2.20e-3, "EOR": 9.46e-5}  # Table 3, parametric S-GGC


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mesh", default="bunny152.obj")
    parser.add_argument("--ne", type=int, default=15)
    parser.add_argument("--epochs", type=int, default=3000)
    parser.add_argument("--layer", default="sggc-param")
    parser.add_argument("--grid", choices=sorted(GRIDS), default="default")
    parser.add_argument("--record", action="store_true")
    args = parser.parse_args()
    if not (MESHES / args.mesh).exists():
        sys.exit(f"error: {MESHES / args.mesh} not found")
    import torch

    from ggconv import build_operators, load_mesh
    from ggconv.tasks.eigen import sggc_layer
    from ggconv.tasks.spectral import SpectralConfig, basis_metrics, train_spectral

    mesh = load_mesh(MESHES / args.mesh)
    ops = build_operators(mesh)
    grid = GRIDS[args.grid]
    rows = []
    for values in itertools.product(*grid.values()):
        config = replace(SpectralConfig(ne=args.ne, epochs=args.epochs), **dict(zip(grid, values)))
        run = train_spectral(mesh.vertices, ops, config, sggc_layer(args.layer), progress=False)
        m = basis_metrics(run.basis, ops, mesh.vertices)
        score = max(m["SR"] / PAPER["SR"], m["ER"] / PAPER["ER"], m["EOR"] / PAPER["EOR"])
        rows.append((score, dict(zip(grid, values)), m, run.result.seconds))
        print(dict(zip(grid, values)), f"ER {m['ER']:.3g} EOR {m['EOR']:.3g} SR {m['SR']:.3g}", flush=True)
    rows.sort(key=lambda r: r[0])
    lines = [f"Command: `python benchmarks/search_spectral.py --mesh {args.mesh} --ne {args.ne} "
             f"--epochs {args.epochs} --layer {args.layer} --grid {args.grid}`  ",
             f"Machine: {platform.machine()}, {os.cpu_count()} cores; torch {torch.__version__}; "
             f"date {datetime.date.today().isoformat()}; {len(rows)} configurations, ranked by the worst "
             "ratio to the paper's Table 3 figures (score = max(SR/1.11e-4, ER/2.2e-3, EOR/9.46e-5))", "",
             "| rank | lr | γ1 | γ2 | K | λ | ER | EOR | SR | score | seconds |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for rank, (score, cfg, m, sec) in enumerate(rows[:15], 1):
        lines.append(f"| {rank} | {cfg['lr']:g} | {cfg['gamma1']:g} | {cfg['gamma2']:g} | {cfg['K']} | "
                     f"{cfg['lam']:g} | {m['ER']:.3g} | {m['EOR']:.3g} | {m['SR']:.3g} | {score:.3g} | {sec:.1f} |")
    text = "\n".join(lines) + "\n"
    print(text)
    if args.record:
        from _results import record_section

        tag = "spectral-search" if args.grid == "default" else f"spectral-search-{args.grid}"
        record_section(tag, f"Spectral hyperparameters: grid search '{args.grid}' (Tasks A-B)", text)


if __name__ == "__main__":
    main()

"""The search behind the default ``--sparsity`` of ``ggconv cmodes`` (one default per method).

    python benchmarks/search_cmodes.py [--admm-iters 2000] [--epochs 500] [--record]

On the two Task C meshes (bunny2503 with p = 0.1, horse_quad with p = 0.5, Ne = 50) it runs ADMM
(capped at --admm-iters) and the parametric p-GGC G-GNN (--epochs) over a grid of weights S and
prints EOR, ER, SR, sparsity, ‖Φ - Q‖ and time. Rules (fixed before looking at the numbers):

* ADMM: the S with the sparsest modes (lowest mean sparsity, both meshes averaged) among those
  whose orthonormal Φ stays close to its sparse copy Q on both meshes (‖Φ - Q‖_F / ‖Φ‖_F <= 0.1);
  a larger S that Φ cannot follow is not sparser modes, just a failed split.
* G-GNN: the S with the lowest mean sparsity among those whose EOR is within 10x of the best EOR
  of the grid on both meshes (the loss (59) has no sparsity term; λ must not wreck (59)).
* G-GNN without DEC (the ``--no-decoder`` variant): the same rule among the S that leave no mode
  zero everywhere on either mesh (GST can threshold a whole column away, and a dead column gets
  no gradient back; its "sparsity" of 0 is no merit).

``--record`` writes the table and the choice between ``<!-- cmodes-search:begin -->`` and
``<!-- cmodes-search:end -->`` in benchmarks/RESULTS.md.
"""
from __future__ import annotations

import argparse
import datetime
import os
import platform
import sys
from pathlib import Path

from _results import record_section  # noqa: E402  (benchmarks/ is on sys.path)

ROOT = Path(__file__).resolve().parents[1]
MESHES = ROOT.parent / "shared" / "meshes" / "common"
CASES = [("bunny2503.obj", 0.1), ("horse_quad.obj", 0.5)]
ADMM_GRID = [1e-5, 1e-4, 1e-3, 1e-2]
GGNN_GRID = [1e-3, 1e-2, 1e-1, 1.0]
VARIANT_GRID = [1e-4, 1e-3, 3e-3, 1e-2, 1e-1]
VARIANT = "ggnn-no-decoder"



def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--admm-iters", type=int, default=2000)
    parser.add_argument("--epochs", type=int, default=500)
    parser.add_argument("--ne", type=int, default=50)
    parser.add_argument("--only", choices=("admm", "ggnn", VARIANT), default=None)
    parser.add_argument("--record", action="store_true")
    args = parser.parse_args()
    import numpy as np
    import torch

    from ggconv import build_operators, load_mesh
    from ggconv.tasks.cmodes import CModesConfig, compute_cmodes

    torch.set_num_threads(1)
    rows = {"admm": {}, "ggnn": {}, VARIANT: {}}
    lines = []
    for name, p in CASES:
        path = MESHES / name
        if not path.exists():
            sys.exit(f"error: {path} not found (the shared meshes are needed)")
        mesh = load_mesh(path)
        ops = build_operators(mesh)
        for method, grid in (("admm", ADMM_GRID), ("ggnn", GGNN_GRID), (VARIANT, VARIANT_GRID)):
            if args.only and method != args.only:
                continue
            for s in grid:
                cfg = CModesConfig(ne=args.ne, p=p, method="admm" if method == "admm" else "ggnn",
                                   decoder=method != VARIANT, sparsity=s, epochs=args.epochs,
                                   max_iter=args.admm_iters)
                m = compute_cmodes(mesh, ops, cfg, progress=False).metrics
                rel = m.get("phi_minus_q", float("nan")) / np.sqrt(args.ne) if method == "admm" else float("nan")
                row = {"EOR": m["EOR"]["mean"], "ER": m["ER"]["mean"], "SR": m["SR"]["mean"],
                       "sparsity": m["sparsity"]["mean"], "area": m["support_area"]["mean"],
                       "rel": rel, "it": m["iterations"], "seconds": m["seconds"], "zero": m["zero_modes"],
                       "eig": m["eigenvectors"]["sparsity"]}
                rows[method].setdefault(s, {})[name] = row
                line = (f"| {name} | {p} | {method} | {s:g} | {row['it']} | {row['EOR']:.2e} | {row['ER']:.2e} | "
                        f"{row['SR']:.2e} | {row['sparsity']:.3f} | {row['zero']} | {row['area']:.3f} | "
                        f"{f'{rel:.3f}' if method == 'admm' else ''} | {row['seconds']:.0f} |")
                lines.append(line)
                print(line, flush=True)

    choice = {}
    if rows["admm"]:
        ok = [s for s, r in rows["admm"].items() if all(v["rel"] <= 0.1 for v in r.values())]
        if ok:
            choice["admm"] = min(ok, key=lambda s: np.mean([v["sparsity"] for v in rows["admm"][s].values()]))
    for method in ("ggnn", VARIANT):
        if not rows[method]:
            continue
        best = {n: min(r[n]["EOR"] for r in rows[method].values()) for n, _ in CASES}
        ok = [s for s, r in rows[method].items() if all(v["EOR"] <= 10 * best[n] for n, v in r.items())
              and (method == "ggnn" or all(v["zero"] == 0 for v in r.values()))]
        if ok:
            choice[method] = min(ok, key=lambda s: np.mean([v["sparsity"] for v in rows[method][s].values()]))
    print("chosen defaults:", choice)
    if args.record:
        cmd = "python benchmarks/search_cmodes.py" + (f" --only {args.only}" if args.only else "") + \
              f" --admm-iters {args.admm_iters} --epochs {args.epochs} --record"
        eig = {n: next(iter(rows["admm" if rows["admm"] else "ggnn"].values()))[n]["eig"] for n, _ in CASES}
        from ggconv.tasks.spectral import SpectralConfig as d  # the G-GNN options of cmodes

        text = (f"Command: `{cmd}`  \nMachine: {platform.machine()}, {os.cpu_count()} cores, "
                f"torch {torch.__version__} (1 thread)  \nDate: {datetime.date.today()}  \n"
                f"Ne = {args.ne}; ADMM capped at {args.admm_iters} iterations, G-GNN (parametric p-GGC, "
                f"K = {d.K}, loss (59) with γ1 = {d.gamma1:g}, γ2 = {d.gamma2:g}, Adam lr {d.lr:g}) trained {args.epochs} epochs. "
                "sparsity = mean fraction of entries above 1e-3 of their mode's max |ψ|; the first Ne "
                "Laplacian eigenvectors give " + ", ".join(f"{eig[n]:.3f} ({n})" for n in eig) +
                ". `rel` = ‖Φ - Q‖_F / ‖Φ‖_F (ADMM). SR = ‖M - M^(K)‖_F / n_v.\n\n"
                "| mesh | p | method | S | iterations | EOR | ER | SR | sparsity | zero modes | support area | rel | s |\n"
                "|---|---|---|---|---|---|---|---|---|---|---|---|---|\n" + "\n".join(lines) + "\n\n"
                "Rule (see the script's docstring): ADMM — sparsest S with rel <= 0.1 on both meshes; "
                "G-GNN — sparsest S with EOR within 10x of the grid's best on both meshes; "
                f"{VARIANT} (variant) — the same among the S with no zero mode.  \n"
                f"Chosen: {', '.join(f'{k} S = {v:g}' for k, v in choice.items())} "
                "(DEFAULT_SPARSITY in src/ggconv/tasks/cmodes.py).\n")
        record_section("cmodes-search", "Task C: the --sparsity search", text)


if __name__ == "__main__":
    main()

"""Reproduce the spectral results of the paper (Task A, Tables 3 and 4) on the stand-in meshes.

    python benchmarks/reproduce_spectral.py [--record] [--only A|table3|table4] [--epochs-scale F]

Each run writes its own folder under ``ggconv-out/reproduce-spectral/`` and is skipped when rerun
once finished, so the sweep can be completed over several sittings (delete a folder to redo it).
``--record`` writes the tables, the paper's figures beside ours, into benchmarks/RESULTS.md.
The Task A row doubles as the speed benchmark (ms per epoch, peak memory).
"""
from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import resource
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from _results import record_section  # noqa: E402  (benchmarks/ is on sys.path)

ROOT = Path(__file__).resolve().parents[1]
MESHES = ROOT.parent / "shared" / "meshes" / "common"
OUT = ROOT / "ggconv-out" / "reproduce-spectral"

PAPER_A = {"ER": 3.27e-7, "EOR": 2.83e-5}
# Task A is also run with the best setting of `search_spectral.py --grid large-mesh` (the defaults
# come from a 152-vertex mesh; on 35k vertices L3 outweighs L2 unless γ2 grows with n_v).
LARGE_MESH = {"lr": 0.1, "gamma2": 1e4}
PAPER_TABLE3 = {"sggc": {"SR": 9.84e-5, "ER": 1.94e-3, "EOR": 6.57e-3},
                "sggc-param": {"SR": 1.11e-4, "ER": 2.20e-3, "EOR": 9.46e-5}}
TABLE4 = [("bunny152.obj", ["8", "15", "50%", "100%"]), ("decimated-knight.off", ["8", "15", "50%", "100%"]),
          ("horse_quad.obj", ["8", "15"])]


def _setup(name: str):
    from ggconv import build_operators, load_mesh

    mesh = load_mesh(MESHES / name)
    return mesh, build_operators(mesh)


def _config(ne: int, epochs: int, variant: bool = False, **options):
    from ggconv.tasks.spectral import SpectralConfig

    return replace(SpectralConfig(ne=ne), epochs=epochs, orthonormalize=variant, **options)


def _done(folder: Path) -> dict | None:
    path = folder / "metrics.json"
    if path.exists():
        result = json.loads(path.read_text())
        if not any(r.get("interrupted") for r in result.get("rows", [result])):
            return result
    return None


def task_a(epochs: int, variant: bool = False, large_mesh: bool = False) -> dict:
    from ggconv.tasks.eigen import run_eigen

    folder = OUT / (f"task-a-stanford-bunny-{epochs}{'-orthonormalized' if variant else ''}"
                    f"{'-large-mesh-setting' if large_mesh else ''}")
    result = _done(folder)
    if result is None:
        mesh, ops = _setup("stanford-bunny.obj")
        folder.mkdir(parents=True, exist_ok=True)
        options = LARGE_MESH if large_mesh else {}
        result = run_eigen(mesh, ops, _config(15, epochs, variant, **options), "sggc-param", out=folder,
                           resume=(folder / "checkpoint.pt").exists())
        result["peak_memory_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        from ggconv.tasks._output import write_json

        write_json(folder / "metrics.json", result)
    return result


def table3(epochs: int) -> dict:
    from ggconv.tasks.eigen import run_eigen

    results = {}
    for layer in ("sggc", "sggc-param"):
        folder = OUT / f"table3-bunny152-{layer}-{epochs}"
        result = _done(folder)
        if result is None:
            mesh, ops = _setup("bunny152.obj")
            folder.mkdir(parents=True, exist_ok=True)
            result = run_eigen(mesh, ops, _config(mesh.n_vertices, epochs), layer, out=folder,
                               resume=(folder / "checkpoint.pt").exists())
        results[layer] = result
    return results


def table4(epochs: int, variant: bool = False) -> dict:
    from ggconv.tasks.reconstruct import parse_ne, run_reconstruct

    results = {}
    for name, ne in TABLE4:
        if variant:  # the variant is compared where the paper's claim is: small Ne
            ne = [n for n in ne if not n.endswith("%")]
        folder = OUT / f"table4-{Path(name).stem}-{epochs}{'-orthonormalized' if variant else ''}"
        result = _done(folder)
        if result is None:
            mesh, ops = _setup(name)
            folder.mkdir(parents=True, exist_ok=True)
            result = run_reconstruct(mesh, ops, _config(1, epochs, variant), parse_ne(ne, mesh.n_vertices),
                                     "sggc-param", out=folder, resume=True)
        results[name] = result
    return results


def _verdict(ours: float, paper: float) -> str:
    return "reached" if ours <= paper else f"not reached ({ours / paper:.3g}x the paper's)"


def _a_row(label: str, r: dict) -> str:
    return (f"| {label} | {r['ER']:.3g} | {r['EOR']:.3g} | {r['SR']:.3g} | {r['lanczos']['SR']:.3g} | "
            f"{r['epochs']} | {r['seconds']:.0f} s | {1e3 * r['seconds'] / max(r['epochs'], 1):.1f} | "
            f"{r.get('peak_memory_mb', float('nan')):.0f} MB |")


def markdown(a, t3, t4, epochs: dict, command: str, a_var=None, t4_var=None, a_large=None) -> str:
    lines = [f"Command: `{command}`  ",
             f"Machine: {platform.machine()}, {os.cpu_count()} cores, no GPU  ",
             f"Date: {datetime.date.today().isoformat()}  ",
             "Definitions: ER (57) with the squared norm, EOR (56), "
             "SR = ||M - M^(Ne)||_F / n_v with M^(Ne) = x xᵀ V (26), (27) first form (NOTES.md 11-13); "
             "all in the normalized frame (unit bounding box), float64.", ""]
    if a:
        lines += ["### Task A: stanford-bunny (34,834 vertices, for the 35k cat), Ne = 15, one parametric S-GGC layer", "",
                  "| | ER | EOR | SR | Lanczos SR (first 15) | epochs | time | ms/epoch | peak memory |",
                  "|---|---|---|---|---|---|---|---|---|",
                  f"| paper (cat, V100) | {PAPER_A['ER']:.3g} | {PAPER_A['EOR']:.3g} | | | 10,000 | < 45 min | | |",
                  _a_row("ggconv, defaults (lr 0.03, γ1 1, γ2 100, K 1)", a),
                  *([_a_row(f"ggconv, large-mesh setting (lr {LARGE_MESH['lr']:g}, γ2 {LARGE_MESH['gamma2']:g})", a_large)]
                    if a_large else []),
                  *([_a_row("variant: orthonormalized output (not the paper's method), defaults", a_var)] if a_var else []),
                  "", f"With the defaults — ER: {_verdict(a['ER'], PAPER_A['ER'])}; EOR: {_verdict(a['EOR'], PAPER_A['EOR'])}; "
                  f"speed target (10,000 epochs in at most 3 minutes): "
                  f"{'met' if a['seconds'] <= 180 and a['epochs'] >= 10000 else 'not met'}.",
                  *([f"With the large-mesh setting — ER: {_verdict(a_large['ER'], PAPER_A['ER'])}; "
                     f"EOR: {_verdict(a_large['EOR'], PAPER_A['EOR'])}."] if a_large else []), "",
                  f"Learned Rayleigh quotients: {', '.join(f'{v:.3g}' for v in a['eigenvalues'])}  ",
                  f"First 15 Lanczos eigenvalues: {', '.join(f'{v:.3g}' for v in a['lanczos']['eigenvalues'])}  ",
                  f"Nearest true eigenvalue index of each learned function: {a['nearest_eigen'].get('indices') or a['nearest_eigen'].get('reason')}", ""]
    if t3:
        lines += [f"### Table 3: bunny152, Ne = n_v = 152 ({epochs['table3']} epochs)", "",
                  "| layer | SR (paper) | SR | ER (paper) | ER | EOR (paper) | EOR |", "|---|---|---|---|---|---|---|"]
        for layer, r in t3.items():
            p = PAPER_TABLE3[layer]
            lines.append(f"| {layer} | {p['SR']:.3g} | {r['SR']:.3g} | {p['ER']:.3g} | {r['ER']:.3g} | "
                         f"{p['EOR']:.3g} | {r['EOR']:.3g} |")
        lines.append("")
    if t4:
        lines += [f"### Table 4: SR of the learned basis against the first Ne Lanczos eigenvectors ({epochs['table4']} epochs, parametric S-GGC)", "",
                  "| mesh | Ne | SR G-GNN | SR Lanczos | learned lower? | ER | EOR | SR, orthonormalized variant |",
                  "|---|---|---|---|---|---|---|---|"]
        for name, r in t4.items():
            variant_rows = {row["ne"]: row for row in (t4_var or {}).get(name, {}).get("rows", [])}
            for row in r["rows"]:
                v = variant_rows.get(row["ne"])
                variant_sr = f"{v['SR_ggnn']:.3g}" if v else ""
                lines.append(f"| {name} | {row['ne']} | {row['SR_ggnn']:.3g} | {row['SR_lanczos']:.3g} | "
                             f"{'yes' if row['SR_ggnn'] < row['SR_lanczos'] else 'no'} | {row['ER']:.3g} | {row['EOR']:.3g} | "
                             f"{variant_sr} |")
        lines.append("")
    return "\n".join(lines)



def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", choices=("A", "table3", "table4"), action="append")
    parser.add_argument("--epochs-a", type=int, default=10000)
    parser.add_argument("--epochs-table3", type=int, default=6000)
    parser.add_argument("--epochs-table4", type=int, default=6000)
    parser.add_argument("--no-variants", action="store_true", help="skip the orthonormalized-output variant runs")
    parser.add_argument("--record", action="store_true")
    args = parser.parse_args()
    if not MESHES.exists():
        sys.exit(f"error: {MESHES} not found (the shared meshes are needed)")
    only = set(args.only or ("A", "table3", "table4"))
    a = task_a(args.epochs_a) if "A" in only else None
    t3 = table3(args.epochs_table3) if "table3" in only else None
    t4 = table4(args.epochs_table4) if "table4" in only else None
    variants = not args.no_variants
    a_var = task_a(args.epochs_a, variant=True) if variants and "A" in only else None
    a_large = task_a(args.epochs_a, large_mesh=True) if "A" in only else None
    t4_var = table4(args.epochs_table4, variant=True) if variants and "table4" in only else None
    text = markdown(a, t3, t4, {"table3": args.epochs_table3, "table4": args.epochs_table4},
                    "python " + " ".join(["benchmarks/reproduce_spectral.py", *sys.argv[1:]]), a_var, t4_var, a_large)
    print(text)
    if args.record:
        record_section("spectral", "Tasks A and B: learned eigenfunctions and reconstruction (paper's figures beside ours)", text)


if __name__ == "__main__":
    main()

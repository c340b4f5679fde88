"""The search behind the defaults of ``ggconv cmodes`` (Task C), on a declared tuning set.

    python benchmarks/search/search_cmodes.py [--admm-iters 5000] [--jobs 2] [--record]

Tuning set: fertility.off with p = 0.1 and cheburashka.obj with p = 0.5, Ne = 50 (the evaluation
meshes of Task C, bunny2503 and horse_quad, are never used here). Grids:

* ADMM, S (the weight of ||ψ||_p^p in (24)) in {1e-4, 1e-3, 1e-2}, capped at --admm-iters;
* the G-GNN (parametric p-GGC, ggconv's default training), the p-GGC λ (``--layer-lam``) in
  {0, 1e-6, 1e-5, 1e-4, 1e-3} — one training each — and, on each trained span, the localization
  weight S in {1e-4, 1e-3, 1e-2}. (The first grid, λ in {1e-3, 1e-2, 1e-1}, lost rank at λ = 1e-3
  on fertility: GST zeroed whole channels, and larger λ threshold more; the second, {1e-5, 1e-4,
  1e-3}, lost rank on fertility (p = 0.1) at all three, the learned thresholds αλ|w_l|^p having
  grown with w, hence 0 and 1e-6. A run that loses rank is a row marked failed, never a choice.)

The no-DEC variant's λ keeps its earlier search (RESULTS.md, 2026-12-12: 1e-3).

Rules (fixed before looking at the numbers):

* ADMM: the sparsest S (mean sparsity over both meshes) among those whose run converged and whose
  orthonormal Φ stays close to its sparse copy Q (‖Φ - Q‖_F / ‖Φ‖_F <= 0.1) on both meshes.
* G-GNN: the sparsest (λ, S) among those with an SR below ADMM's (at its chosen S) on both meshes
  — sparse modes bought with a worse reconstruction than the baseline's are not the goal.

sparsity = mean fraction of a mode's entries above 1e-3 of its max |ψ|. Finished runs are kept
under ggconv-out/search-cmodes/<commit>/ and skipped when rerun. ``--record`` writes the table
and the choice into benchmarks/RESULTS.md.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/: the shared helpers
from _results import CMODES_CODE, add_output_arguments, code_commit, finish, header, run_jobs  # noqa: E402  (benchmarks/ is on sys.path)

ROOT = Path(__file__).resolve().parents[2]
MESHES = ROOT.parent / "shared" / "meshes" / "common"
KEEP = ROOT / "ggconv-out" / "search-cmodes"
TUNING = [("fertility.off", 0.1), ("cheburashka.obj", 0.5)]
ADMM_GRID = [1e-4, 1e-3, 1e-2]
LAYER_GRID = [0.0, 1e-6, 1e-5, 1e-4, 1e-3]
LOCALIZE_GRID = [1e-4, 1e-3, 1e-2]


def _summary(m: dict, ne: int) -> dict:
    import numpy as np

    return {
        "EOR": m["EOR"]["mean"],
        "ER": m["ER"]["mean"],
        "SR": m["SR"]["mean"],
        "sparsity": m["sparsity"]["mean"],
        "zero": m["zero_modes"],
        "rel": m.get("phi_minus_q", float("nan")) / np.sqrt(ne),
    }


def _job(job: dict) -> dict:
    """ADMM: one run. G-GNN: one training (dense modes), then one localization per S."""
    import torch

    from ggconv import build_operators, load_mesh
    from ggconv.cmodes import localize_modes, mode_metrics, sort_by_energy
    from ggconv.errors import GGConvError
    from ggconv.spectral import eigenproblem
    from ggconv.tasks.cmodes import CModesConfig, compute_cmodes

    torch.set_num_threads(1)
    mesh = load_mesh(MESHES / job["mesh"])
    ops = build_operators(mesh)
    if job["method"] == "admm":
        cfg = CModesConfig(
            ne=job["ne"], p=job["p"], method="admm", sparsity=job["S"], max_iter=job["admm_iters"]
        )
        m = compute_cmodes(mesh, ops, cfg, progress=False).metrics
        return {
            **job,
            **_summary(m, job["ne"]),
            "iterations": m["iterations"],
            "converged": bool(m["converged"]),
            "seconds": m["seconds"],
            "eigenvectors": m["eigenvectors"]["sparsity"],
        }
    cfg = CModesConfig(
        ne=job["ne"],
        p=job["p"],
        layer_lam=job["lam"],
        localize=False,
        training={"epochs": job["epochs"]} if job["epochs"] else {},
    )
    try:
        dense = compute_cmodes(mesh, ops, cfg, progress=False)
    except GGConvError as exc:  # the trained output lost rank: a failed row, never a choice
        return {**job, "failed": str(exc), "localized": {}}
    problem = eigenproblem(ops, False)
    localized = {}
    for s in LOCALIZE_GRID:
        step = localize_modes(dense.modes, job["p"], s)
        m = mode_metrics(
            sort_by_energy(dense.modes @ step.rotation, problem), problem, mesh.vertices, ops.mass
        )
        localized[str(s)] = {
            **_summary({**m, "phi_minus_q": step.phi_minus_q}, job["ne"]),
            "iterations": step.iterations,
            "converged": step.converged,
            "seconds": step.seconds,
        }
    return {
        **job,
        "epochs": dense.metrics["iterations"],
        "training_seconds": dense.metrics["seconds"],
        "dense": _summary(dense.metrics, job["ne"]),
        "localized": localized,
        "eigenvectors": dense.metrics["eigenvectors"]["sparsity"],
    }


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--admm-iters", type=int, default=5000)
    parser.add_argument("--ne", type=int, default=50)
    parser.add_argument("--epochs", type=int, default=None, help="G-GNN epochs (default: cmodes' own)")
    parser.add_argument("--jobs", type=int, default=2)
    add_output_arguments(parser)
    args = parser.parse_args()
    for name, _ in TUNING:
        if not (MESHES / name).exists():
            sys.exit(f"error: {MESHES / name} not found (the shared meshes are needed)")
    import numpy as np

    commit = code_commit(CMODES_CODE)
    base = {"ne": args.ne, "admm_iters": args.admm_iters, "epochs": args.epochs}
    jobs = []
    for name, p in TUNING:
        common = {**base, "mesh": name, "p": p}
        jobs += [{**common, "method": "admm", "S": s} for s in ADMM_GRID]
        jobs += [{**common, "method": "ggnn", "lam": lam} for lam in LAYER_GRID]

    def key(j):
        return f"{Path(j['mesh']).stem}-{j['method']}-lam{j.get('lam')}-S{j.get('S')}-ne{j['ne']}-it{j['admm_iters']}-e{j['epochs']}"

    runs = run_jobs(_job, jobs, args.jobs, keep=KEEP / commit, key=key)
    rows = [r for r in runs if r["method"] == "admm"]
    for r in runs:  # a G-GNN training gives one row per localization weight (or one failed row)
        if r["method"] == "ggnn":
            rows += (
                [
                    {
                        **r,
                        **r["localized"][str(s)],
                        "S": s,
                        "seconds": r["training_seconds"] + r["localized"][str(s)]["seconds"],
                    }
                    for s in LOCALIZE_GRID
                ]
                if "failed" not in r
                else [{**r, "S": None}]
            )

    def grouped(method, keys):
        out = {}
        for r in rows:
            if r["method"] == method and "failed" not in r:
                out.setdefault(tuple(r.get(k) for k in keys), {})[r["mesh"]] = r
        return out

    def mean_sparsity(per_mesh):
        return float(np.mean([r["sparsity"] for r in per_mesh.values()]))

    admm = grouped("admm", ("S",))
    ok = [
        k
        for k, v in admm.items()
        if len(v) == len(TUNING) and all(r["converged"] and r["rel"] <= 0.1 for r in v.values())
    ]
    choice = {"admm": min(ok, key=lambda k: mean_sparsity(admm[k])) if ok else None, "ggnn": None}
    ggnn = grouped("ggnn", ("lam", "S"))
    if choice["admm"] is not None:
        reference = admm[choice["admm"]]
        ok = [
            k
            for k, v in ggnn.items()
            if len(v) == len(TUNING) and all(v[m]["SR"] < reference[m]["SR"] for m in v)
        ]
        choice["ggnn"] = min(ok, key=lambda k: mean_sparsity(ggnn[k])) if ok else None

    lines = [
        header(
            f"--admm-iters {args.admm_iters} --jobs {args.jobs}"
            f"{f' --epochs {args.epochs}' if args.epochs else ''}"
            f"{' --record' if args.record else ''}",
            commit=commit,
            commit_note="",
            machine_note=f", {args.jobs} job(s) at 1 thread",
        ),
        f"Tuning set (no Task C evaluation mesh): {', '.join(f'{n} (p = {p})' for n, p in TUNING)}; Ne = {args.ne}. "
        "ADMM capped at the iterations given; the G-GNN with ggconv's default training. sparsity = mean fraction "
        "of entries above 1e-3 of their mode's max |ψ| (the first Ne eigenvectors: "
        + ", ".join(
            f"{r['eigenvectors']:.3f} ({r['mesh']})"
            for r in rows[:1] + [x for x in rows if x["mesh"] != rows[0]["mesh"]][:1]
        )
        + "); `rel` = ‖Φ - Q‖_F / ‖Φ‖_F (ADMM); SR = ‖M - M^(K)‖_F / n_v.",
        "",
        "| mesh | p | method | λ (p-GGC) | S | iterations | converged | EOR | ER | SR | sparsity | zero modes | rel | s |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lam = "" if r.get("lam") is None else f"{r['lam']:g}"
        if "failed" in r:
            lines.append(
                f"| {r['mesh']} | {r['p']} | {r['method']} | {lam} | – | {r['failed']} | | | | | | | | |"
            )
            continue
        s = "" if r.get("S") is None else f"{r['S']:g}"
        rel = f"{r['rel']:.3f}" if r["method"] == "admm" else ""
        its = f"{r['iterations']}" if r["method"] == "admm" else f"{r['epochs']} epochs + {r['iterations']}"
        lines.append(
            f"| {r['mesh']} | {r['p']} | {r['method']} | {lam} | {s} | {its} | "
            f"{'yes' if r['converged'] else 'no'} | {r['EOR']:.1e} | {r['ER']:.2e} | {r['SR']:.2e} | "
            f"{r['sparsity']:.3f} | {r['zero']} | {rel} | {r['seconds']:.0f} |"
        )
    lines += [
        "",
        "Rules (the script's docstring): ADMM — the sparsest S that converged with rel <= 0.1 on both meshes; "
        "G-GNN — the sparsest (λ, S) whose SR is below ADMM's on both (the G-GNN's iterations: training "
        "epochs + localization iterations, converged = the localization's).  ",
        f"Chosen: ADMM S = {choice['admm']}, G-GNN (λ, S) = {choice['ggnn']} "
        "(DEFAULT_SPARSITY and DEFAULT_LAYER_LAM in src/ggconv/tasks/cmodes.py).",
    ]
    text = "\n".join(lines) + "\n"
    finish(args, "cmodes-search", "Task C: the search behind the cmodes defaults", text)


if __name__ == "__main__":
    main()

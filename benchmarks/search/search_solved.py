"""Search for ``ggconv eigen``'s solved S-GGC defaults (M layers, epochs, λ) on the tuning set.

    python benchmarks/search/search_solved.py [--jobs 2] [--record]

Each setting trains ``ggconv eigen``'s default network (ENC -> M solved S-GGC layers -> DEC,
n_f = 2 Ne, the trace loss, Ne = 15) on each mesh of the spectral **tuning set** (the one of
search_spectral.py: no evaluation mesh) and scores the basis against the true eigenpairs (dense
``eigh`` below 5,000 vertices, else the Lanczos baseline's): whether the nearest eigenvalue
indices are exactly 1..Ne, the largest relative error of the Ritz values 2..Ne, ER (57), EOR (56)
and the seconds of the whole training.

Rule: among the settings that on every tuning mesh give the indices 1..Ne, a Ritz error at most
1e-4 and an ER at most 3.3e-8 (a tenth of issue 31's targets), the one with the fewest seconds
over the tuning set; it becomes ``EIGEN_LAYERS`` / ``EIGEN_EPOCHS`` / the solved layer's λ
(src/ggconv/spectral_config.py). Finished runs are kept under ggconv-out/search-solved/.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/: the shared helpers
from _results import add_output_arguments, finish, header, run_jobs  # noqa: E402  (benchmarks/ is on sys.path)

ROOT = Path(__file__).resolve().parents[2]
MESHES = ROOT.parent / "shared" / "meshes" / "common"
KEEP = ROOT / "ggconv-out" / "search-solved"
TUNING = ["woody.obj", "bumpy.off", "fertility.off", "cheburashka.obj", "rocker-arm.obj"]
NE = 15
SETTINGS = (
    [(m, e, 1.0) for m in (4, 6, 8) for e in (0, 10, 20)]
    + [(6, 20, lam) for lam in (0.1, 0.3, 3.0, 10.0)]
    + [(8, 3, 1.0), (8, 5, 1.0), (10, 5, 1.0), (10, 10, 1.0), (12, 5, 1.0)]
)
TARGETS = {"ritz": 1e-4, "ER": 3.3e-8}


def _name(setting) -> str:
    m, e, lam = setting
    return f"M{m} e{e} lam{lam:g}"


def score(basis, mesh_ops, reference) -> dict:
    """Indices (``ggconv eigen``'s nearest_eigen), Ritz error, ER, EOR of a basis against the true
    eigenpairs ``reference``."""
    import numpy as np

    from ggconv import metrics
    from ggconv.spectral import eigenproblem
    from ggconv.tasks.eigen import nearest_eigen, order_by_rayleigh, ritz_relative_errors

    basis = order_by_rayleigh(basis, mesh_ops)
    ritz = np.sort(metrics.rayleigh_quotients(mesh_ops.laplacian, basis))
    indices = nearest_eigen(eigenproblem(mesh_ops), ritz, reference)["indices"]
    return {
        "exact_indices": indices == list(range(len(ritz))),
        "ritz_error": max(e for e in ritz_relative_errors(ritz, reference.values) if e is not None),
        "ER": metrics.er(mesh_ops.laplacian, basis),
        "EOR": metrics.eor(basis),
    }


def _job(job: dict) -> dict:
    import time

    import torch

    from ggconv import build_operators, load_mesh
    from ggconv.baselines.lanczos import lanczos_eigenpairs
    from ggconv.spectral import SpectralConfig, train_spectral
    from ggconv.tasks.eigen import sggc_layer

    torch.set_num_threads(job["threads"])
    mesh = load_mesh(MESHES / job["mesh"])
    ops = build_operators(mesh)
    m, e, lam = job["setting"]
    config = SpectralConfig(ne=NE, layers=m, epochs=e, lam=lam, loss="trace")
    t0 = time.perf_counter()
    run = train_spectral(mesh.vertices, ops, config, sggc_layer("sggc-solve"), progress=False)
    seconds = time.perf_counter() - t0
    reference = lanczos_eigenpairs(ops.laplacian, 2 * NE)
    return {**job, **score(run.basis, ops, reference), "seconds": seconds, "n_vertices": mesh.n_vertices}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--threads", type=int, default=1)
    add_output_arguments(parser)
    args = parser.parse_args()
    missing = [m for m in TUNING if not (MESHES / m).exists()]
    if missing:
        sys.exit(f"error: tuning meshes not found in {MESHES}: {', '.join(missing)}")
    jobs = [{"mesh": m, "setting": s, "threads": args.threads} for s in SETTINGS for m in TUNING]
    rows = run_jobs(
        _job, jobs, args.jobs, KEEP, key=lambda j: f"{_name(j['setting'])}-{Path(j['mesh']).stem}"
    )
    table = [
        "| setting (M layers, epochs, λ·n_v) | indices 1..15 | max Ritz error 2..15 | max ER | max EOR | seconds |",
        "|---|---|---|---|---|---|",
    ]
    best = None
    for s in SETTINGS:
        mine = [r for r in rows if tuple(r["setting"]) == s]
        exact = sum(r["exact_indices"] for r in mine)
        ritz = max(r["ritz_error"] for r in mine)
        er = max(r["ER"] for r in mine)
        seconds = sum(r["seconds"] for r in mine)
        table.append(
            f"| {_name(s)} | {exact}/{len(mine)} | {ritz:.2e} | {er:.2e} | "
            f"{max(r['EOR'] for r in mine):.1e} | {seconds:.1f} |"
        )
        if exact == len(mine) and ritz <= TARGETS["ritz"] and er <= TARGETS["ER"]:
            if best is None or seconds < best[1]:
                best = (s, seconds)
    chosen = "none meets the rule" if best is None else f"**{_name(best[0])}**"
    text = "\n".join(
        [
            header(),
            "",
            f"Tuning set (no evaluation mesh): {', '.join(TUNING)}; Ne = {NE}, n_f = 30, the trace loss, "
            f"{args.jobs} jobs of {args.threads} thread(s). Seconds: the whole training, summed over the meshes.",
            "",
            *table,
            "",
            f"Rule: on every tuning mesh indices 1..15, Ritz error <= {TARGETS['ritz']:g} and ER <= "
            f"{TARGETS['ER']:g}; of those the fewest seconds. Chosen: {chosen}.",
        ]
    )
    finish(
        args,
        "eigen-solved-search",
        "ggconv eigen's solved S-GGC defaults: the search on the tuning set",
        text,
    )


if __name__ == "__main__":
    main()

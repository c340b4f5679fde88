"""Choose the defaults of ``ggconv denoise --method ggnn`` (λ, p, K, F) on development data.

    python benchmarks/search/search_denoise.py [--meshes gnf-fandisk0.3 dmp-bumpy ...] [--epochs 2000]
        [--grid default|small] [--jobs 1] [--record]

Runs the single-instance G-GNN (6 non-parametric E-GGC layers, L3 only) for every setting of the
grid on every mesh of the tuning set (benchmarks/_denoise_sets.py; evaluation folders are
refused), and reports MAD against the folder's clean mesh. This is choosing defaults on
development data (docs/paper.md#defaults): each run still trains blind for its full number of epochs —
no run is stopped, selected or tuned by its own ground truth. The setting with the lowest mean
MAD (ties: faster) becomes ``ggconv.denoise.DEFAULTS`` (with the Adam learning rate) (set by hand from the table).
``--record`` writes the table between ``<!-- denoise-search:begin/end -->`` in RESULTS.md.
"""

from __future__ import annotations

import argparse
import itertools
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/: the shared helpers
from _denoise_sets import TUNING  # noqa: E402  (benchmarks/ is on sys.path)
from _results import add_output_arguments, code_commit, finish, header, run_jobs  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
DATA = ROOT.parent / "shared" / "meshes" / "denoise"
GRIDS = {
    # p, lam, K, width, Adam learning rate
    "default": list(
        itertools.product([1.1, 1.5, 1.8], [1.0, 10.0, 30.0, 100.0, 300.0], [3], [8], [1e-3, 1e-2])
    ),
    "small": [
        (1.1, 100.0, 3, 8, 1e-3),
        (1.1, 100.0, 3, 8, 1e-2),
        (1.1, 30.0, 3, 8, 1e-2),
        (1.1, 300.0, 3, 8, 1e-2),
        (1.5, 1.0, 3, 8, 1e-2),
        (1.8, 1.0, 3, 8, 1e-2),
        (1.8, 100.0, 3, 8, 1e-2),
        (1.1, 100.0, 3, 16, 1e-2),
    ],
}


def _one(job) -> dict:
    folder, p, lam, K, width, lr, epochs, threads = job
    import torch

    torch.set_num_threads(threads)
    from ggconv import build_operators, load_mesh, metrics
    from ggconv.denoise import DenoiseConfig, denoise_ggnn
    from ggconv.tasks.denoise import load_reference

    mesh = load_mesh(folder / "noisy.obj")
    reference, _ = load_reference(mesh, folder / "clean.obj")
    # all the epochs, as when this grid was searched (the discrepancy stop came later, chosen by
    # search_stop.py for the setting chosen here)
    config = DenoiseConfig(lam=lam, p=p, K=K, width=width, epochs=epochs, lr=lr, stop="epochs")
    t0 = time.perf_counter()
    run = denoise_ggnn(mesh, build_operators(mesh), config, progress=False)
    return {
        "mesh": folder.name,
        "p": p,
        "lam": lam,
        "K": K,
        "width": width,
        "lr": lr,
        "epochs": epochs,
        "MAD": metrics.mad(run.vertices, reference, mesh.triangles),
        "MAD_noisy": metrics.mad(mesh.vertices, reference, mesh.triangles),
        "seconds": time.perf_counter() - t0,
    }


def _table(rows, args) -> str:
    meshes = list(dict.fromkeys(r["mesh"] for r in rows))
    settings = list(dict.fromkeys((r["p"], r["lam"], r["K"], r["width"], r["lr"]) for r in rows))
    by = {(r["mesh"], r["p"], r["lam"], r["K"], r["width"], r["lr"]): r for r in rows}
    noisy = {r["mesh"]: r["MAD_noisy"] for r in rows}
    head = (
        header(
            f"--meshes {' '.join(meshes)} --epochs {args.epochs} "
            f"--grid {args.grid} --jobs {args.jobs}{' --record' if args.record else ''}",
            machine_note=f", {args.jobs} job(s) at {args.threads} "
            "thread(s) each (the machine was shared; seconds are indicative only)",
        )
        + "\n"
        "Single-instance G-GNN: 6 non-parametric E-GGC layers, L3 only, Adam, seed 0; "
        "MAD (degrees) against clean.obj after the last epoch (never the best epoch)\n\n"
        "| p | λ | K | F | lr | " + " | ".join(meshes) + " | mean MAD | mean s |\n"
        "|---|---|---|---|---|" + "---|" * (len(meshes) + 2) + "\n"
        "| (noisy) | | | | | " + " | ".join(f"{noisy[m]:.2f}" for m in meshes) + " | "
        f"{sum(noisy.values()) / len(noisy):.2f} | |\n"
    )
    lines = []
    scored = []
    for s in settings:
        cells = [by.get((m, *s)) for m in meshes]
        if any(c is None for c in cells):
            continue
        mean = sum(c["MAD"] for c in cells) / len(cells)
        secs = sum(c["seconds"] for c in cells) / len(cells)
        scored.append((mean, secs, s))
        lines.append(
            f"| {s[0]:g} | {s[1]:g} | {s[2]} | {s[3]} | {s[4]:g} | "
            + " | ".join(f"{c['MAD']:.2f}" for c in cells)
            + f" | {mean:.2f} | {secs:.0f} |\n"
        )
    best = min(scored) if scored else None
    tail = (
        f"\nLowest mean MAD: p = {best[2][0]:g}, λ = {best[2][1]:g}, K = {best[2][2]}, F = {best[2][3]} "
        f"lr = {best[2][4]:g} ({best[0]:.2f}°)\n"
        if best
        else ""
    )
    return head + "".join(lines) + tail


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--meshes", nargs="+", default=list(TUNING), help="tuning-set folders (default: all of it)"
    )
    parser.add_argument("--epochs", type=int, default=2000)
    parser.add_argument("--grid", choices=sorted(GRIDS), default="default")
    parser.add_argument("--jobs", type=int, default=1)
    parser.add_argument(
        "--threads", type=int, default=None, help="torch threads per job (default: cores / jobs)"
    )
    parser.add_argument(
        "--keep",
        type=Path,
        default=ROOT / "ggconv-out" / "search-denoise",
        help="finished runs are kept under DIR/<commit of src/>/ and not rerun (default: ggconv-out/search-denoise)",
    )
    add_output_arguments(parser, json_help="also write the raw rows here")
    args = parser.parse_args()
    args.threads = args.threads or max(1, (os.cpu_count() or 1) // args.jobs)
    outside = [m for m in args.meshes if m not in TUNING]
    if outside:
        sys.exit(
            f"error: {', '.join(outside)} not in the tuning set ({', '.join(TUNING)}; benchmarks/_denoise_sets.py)"
        )
    folders = [DATA / m for m in args.meshes]
    missing = [str(f) for f in folders if not (f / "noisy.obj").exists()]
    if missing:
        sys.exit(f"error: not found: {', '.join(missing)} (the shared meshes are needed)")
    jobs = [(f, *s, args.epochs, args.threads) for s in GRIDS[args.grid] for f in folders]
    rows = run_jobs(
        _one,
        jobs,
        args.jobs,
        args.keep / code_commit(),
        key=lambda j: f"{j[0].name}-p{j[1]:g}-lam{j[2]:g}-K{j[3]}-F{j[4]}-lr{j[5]:g}-e{j[6]}",
    )
    text = _table(rows, args)
    finish(args, "denoise-search", "Denoising defaults (Task E): the search", text, rows)


if __name__ == "__main__":
    main()

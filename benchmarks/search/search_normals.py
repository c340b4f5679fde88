"""Defaults of ``ggconv denoise --method eggc-normals`` on the tuning set, then the evaluation set.

    python benchmarks/search/search_normals.py [--grid first|second|final] [--record]

The method (docs/paper.md#normal-filtering): the non-parametric E-GGC layer on the dual graph of
faces, acting on the face normals, then the vertex update, in R rounds. Grid: p = 1.01, λ in
{0.3, 1, 3, 10}, K in {10, 30, 100, 300}, R in {1, 3, 10, 30} (ε factor 1e-3, 20 vertex-update
iterations). Earlier grids on the same tuning set: ``--grid first``, p in {1.01, 1.1}, λ in
{0.1, 0.3, 1}, K in {100, 300, 1000}, R = 1, chose p 1.01, λ 0.3, K 300 (mean tuning MAD 7.91°;
p 1.1's best 8.23°); ``--grid second``, λ in {0.3, 1, 3}, K in {30, 100, 300}, R in {1, 3, 10},
chose λ 3, K 30, R 10 (6.39°), at the grid's edge, hence this one. Rule, fixed before looking: the
setting with the lowest mean MAD over the tuning set (benchmarks/_denoise_sets.py; ties: fewer
iterations K·R). The evaluation folders are then denoised once with that setting and
with Taubin and bilateral filtering at their defaults — their clean meshes are read only to score.
The method is deterministic, so one run per cell. ``--record`` writes the section
``normals-search`` of RESULTS.md.
"""

from __future__ import annotations

import argparse
import itertools
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/: the shared helpers
from _denoise_sets import TUNING, split_of  # noqa: E402  (benchmarks/ is on sys.path)
from _results import add_output_arguments, code_commit, finish, header  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
DATA = ROOT.parent / "shared" / "meshes" / "denoise"
#: (p, λ, K, rounds) of each grid tried, in order; ``--grid`` reruns an earlier one
GRIDS = {
    "first": list(itertools.product([1.01, 1.1], [0.1, 0.3, 1.0], [100, 300, 1000], [1])),
    "second": list(itertools.product([1.01], [0.3, 1.0, 3.0], [30, 100, 300], [1, 3, 10])),
    "final": list(itertools.product([1.01], [0.3, 1.0, 3.0, 10.0], [10, 30, 100, 300], [1, 3, 10, 30])),
}


def _load(folder):
    from ggconv import load_mesh
    from ggconv.tasks.denoise import load_reference

    mesh = load_mesh(folder / "noisy.obj")
    return mesh, load_reference(mesh, folder / "clean.obj")[0]


def _config(setting):
    from ggconv.denoise import NormalFilterConfig

    p, lam, K, rounds = setting
    return NormalFilterConfig(
        p=p, lam=lam, K=K, rounds=rounds, smooth=0
    )  # the filter alone (search_smooth.py adds the rest)


def _timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t0


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "--grid", choices=tuple(GRIDS), default="final", help="the grid to search (default final)"
    )
    add_output_arguments(parser)
    args = parser.parse_args()
    if args.record and args.grid != "final":
        raise SystemExit("error: --record writes the final grid's section; run an earlier grid without it")
    grid = GRIDS[args.grid]
    import numpy as np
    import torch

    from ggconv import metrics
    from ggconv.baselines.denoise import bilateral, taubin
    from ggconv.denoise import NORMAL_DEFAULTS, filter_normals_eggc

    if not DATA.is_dir():
        raise SystemExit(f"skipped: {DATA} is absent (the shared noisy/clean pairs)")
    torch.set_num_threads(1)
    commit = code_commit()  # at the start: the code the figures come from
    folders = sorted(p for p in DATA.iterdir() if (p / "noisy.obj").exists() and (p / "clean.obj").exists())
    tuning = [f for f in folders if split_of(f.name) == "tuning"]

    search = {}
    for folder in tuning:
        mesh, clean = _load(folder)
        for setting in grid:
            out = filter_normals_eggc(mesh.vertices, mesh.triangles, _config(setting))
            search[(folder.name, *setting)] = metrics.mad(out, clean, mesh.triangles)
            print(folder.name, *setting, f"{search[(folder.name, *setting)]:.2f}", flush=True)
    means = {s: float(np.mean([search[(f.name, *s)] for f in tuning])) for s in grid}
    best = min(grid, key=lambda s: (round(means[s], 6), s[2] * s[3]))
    defaults = tuple(NORMAL_DEFAULTS[k] for k in ("p", "lam", "K", "rounds"))

    rows = []
    for folder in folders:
        mesh, clean = _load(folder)
        v, t = mesh.vertices, mesh.triangles
        chosen = _config(best)
        (ours, seconds) = _timed(lambda: filter_normals_eggc(v, t, chosen))
        row = {
            "folder": folder.name,
            "split": split_of(folder.name),
            "n_v": mesh.n_vertices,
            "noisy": metrics.mad(v, clean, t),
            "eggc": metrics.mad(ours, clean, t),
            "eggc_s": seconds,
            "taubin": metrics.mad(taubin(v, t), clean, t),
            "bilateral": metrics.mad(bilateral(v, t), clean, t),
        }
        rows.append(row)
        print(row, flush=True)

    head = [
        "| p | λ | K | rounds | " + " | ".join(f.name for f in tuning) + " | mean |",
        "|---" * (len(tuning) + 5) + "|",
    ]
    for setting in grid:
        mark = "**%.2f**" if setting == best else "%.2f"
        head.append(
            f"| {setting[0]:g} | {setting[1]:g} | {setting[2]} | {setting[3]} | "
            + " | ".join(f"{search[(f.name, *setting)]:.2f}" for f in tuning)
            + f" | {mark % means[setting]} |"
        )
    table = [
        "| folder | split | vertices | noisy | eggc-normals | s | Taubin | bilateral |",
        "|---" * 8 + "|",
    ]
    for r in rows:
        table.append(
            f"| {r['folder']} | {r['split']} | {r['n_v']:,} | {r['noisy']:.2f} | {r['eggc']:.2f} | "
            f"{r['eggc_s']:.1f} | {r['taubin']:.2f} | {r['bilateral']:.2f} |"
        )
    lines = []
    for split in ("tuning", "evaluation"):
        part = [r for r in rows if r["split"] == split]
        mean = {k: float(np.mean([r[k] for r in part])) for k in ("noisy", "eggc", "taubin", "bilateral")}
        wins = sum(r["eggc"] < min(r["taubin"], r["bilateral"]) for r in part)
        table.append(
            f"| **mean, {split} ({len(part)})** | | | {mean['noisy']:.2f} | **{mean['eggc']:.2f}** | | "
            f"{mean['taubin']:.2f} | {mean['bilateral']:.2f} |"
        )
        lines.append(
            f"- {split} set: eggc-normals below both Taubin and bilateral on {wins} of {len(part)} "
            f"folders ({wins / len(part):.0%}); mean MAD {mean['eggc']:.2f}° vs Taubin "
            f"{mean['taubin']:.2f}°, bilateral {mean['bilateral']:.2f}°"
        )
    note = (
        "the defaults in the code are this choice"
        if best == defaults
        else f"**the code's NORMAL_DEFAULTS {defaults} differ from this choice: update them**"
    )
    text = "\n".join(
        [
            header("--record", commit=commit, machine_note=f", torch {torch.__version__} (1 thread)"),
            "",
            "`--method eggc-normals`: the non-parametric E-GGC layer (49) on the dual graph of faces "
            "(unit weights between edge-adjacent faces, the normalized Laplacian (15)), acting on the unit face "
            "normals with fidelity λ to the noisy ones, ε factor 1e-3; the normals renormalized, then 20 "
            "iterations of the vertex update (Sun et al. 2007); R rounds, each from the updated mesh's normals. MAD in degrees against clean.obj.",
            "",
            f"Search on the tuning set ({', '.join(TUNING)}); rule: lowest mean MAD, ties fewer iterations. "
            f"Chosen: p {best[0]:g}, λ {best[1]:g}, K {best[2]}, R {best[3]} — {note}.",
            "",
            *head,
            "",
            "Every folder with the chosen setting (evaluation folders never enter the search); Taubin and "
            "bilateral at their defaults (λ 0.5, μ 0.53, 50 iterations; σ_s 0.35, 20 + 20 iterations):",
            "",
            *table,
            "",
            *lines,
        ]
    )
    finish(args, "normals-search", "Task E: E-GGC on face normals (eggc-normals)", text)


if __name__ == "__main__":
    main()

"""Issue 13's ``eigen`` epoch target on large meshes: a smaller network for the same training time.

    python benchmarks/speed/eigen_budget.py [--meshes rocker-arm.obj cheburashka.obj] [--level 2]
                                      [--epochs 400] [--configs 0 1 ...] [--record]

The default network's epoch cannot reach 0.4 s at 556k vertices (eigen_floor.py): it is about
12 n_v n_f² flops per S-GGC step, forward and back, 48 GFLOP per epoch at K = 8 and n_f = 30, more
than two cores do in 0.4 s at their peak. Only a smaller network (n_f = Ne, fewer steps) has a
cheaper epoch, so the question this script answers is whether one trains a *better* basis than
the default **in the same time** on a large mesh — the only ground on which a size-dependent
default would be honest.

Per mesh of the spectral tuning set (search_spectral.py's: no evaluation mesh), subdivided
``--level`` times (``trimesh.remesh.subdivide``: rocker-arm twice is 160k vertices, above the
float32 threshold, so every configuration trains in float32 as ``--dtype auto`` does there):

* each configuration's Adam epoch (one forward and backward, the mean of 10 after one unmeasured)
  in this process;
* the default network trained by ``eigen``'s defaults (L-BFGS) for ``--epochs`` epochs, every other
  configuration for ``--epochs × (the default's epoch / its epoch)`` epochs — the same training
  time — and each one's ER (57), EOR (56), SR (27) against the first 15 Lanczos eigenvectors' SR.

The process restarts itself once with glibc's huge pages (as the ``ggconv`` command does,
ggconv/_startup.py), so that its large temporaries cost what they cost in the command.
``--record`` writes section ``eigen-budget``.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/: the shared helpers
from _results import (  # noqa: E402
    ROOT,
    SPECTRAL_CODE,
    add_output_arguments,
    code_commit,
    finish,
    header,
    restart_with_huge_pages,
)

MESHES = ROOT.parent / "shared" / "meshes" / "common"
WORK = ROOT / "ggconv-out" / "eigen-budget"
#: (label, SpectralConfig overrides): the default network first (all train in float32 here)
CONFIGS = (
    ("n_f 30, K 8 (the default)", {"width_factor": 2, "K": 8}),
    ("n_f 30, K 4", {"K": 4}),
    ("n_f 15, K 8", {"width_factor": 1}),
    ("n_f 15, K 4", {"width_factor": 1, "K": 4}),
)


def _subdivided(name: str, level: int):
    """The tuning mesh subdivided ``level`` times, written once under ggconv-out/eigen-budget/."""
    import trimesh

    from ggconv.mesh import load_mesh

    path = WORK / f"{Path(name).stem}-sub{level}.ply"
    if not path.exists():
        mesh = load_mesh(MESHES / name)
        v, f = mesh.vertices, mesh.triangles
        for _ in range(level):
            v, f = trimesh.remesh.subdivide(v, f)
        path.parent.mkdir(parents=True, exist_ok=True)
        trimesh.Trimesh(v, f, process=False).export(path)
    return load_mesh(path)


def _adam_epoch(mesh, ops, overrides) -> float:
    from ggconv.spectral import SpectralConfig, train_spectral
    from ggconv.tasks.eigen import sggc_layer

    def seconds(epochs):
        config = SpectralConfig(ne=15, epochs=epochs, optimizer="adam", checkpoint_every=0, **overrides)
        return train_spectral(
            mesh.vertices, ops, config, sggc_layer("sggc-param"), progress=False
        ).result.seconds

    return (seconds(11) - seconds(1)) / 10  # the first epoch (allocations, the heap's growth) left out


def _mesh_rows(name: str, level: int, epochs: int, configs) -> dict:
    from ggconv import metrics
    from ggconv.baselines.lanczos import lanczos_eigenpairs
    from ggconv.operators import build_operators
    from ggconv.spectral import SpectralConfig, basis_metrics, train_spectral, training_dtype
    from ggconv.tasks.eigen import sggc_layer

    mesh = _subdivided(name, level)
    ops = build_operators(mesh, cache=False)
    lanczos = lanczos_eigenpairs(ops.laplacian, 15).vectors
    out = {
        "mesh": name,
        "n_vertices": mesh.n_vertices,
        "dtype": training_dtype("auto", mesh.n_vertices),
        "lanczos_sr": metrics.sr(mesh.vertices, metrics.reconstruct(lanczos, mesh.vertices)),
        "rows": [],
    }
    epoch_seconds = [_adam_epoch(mesh, ops, overrides) for _, overrides in configs]
    for (label, overrides), epoch in zip(configs, epoch_seconds):
        given = max(1, round(epochs * epoch_seconds[0] / epoch))
        config = SpectralConfig(ne=15, epochs=given, checkpoint_every=0, **overrides)
        run = train_spectral(mesh.vertices, ops, config, sggc_layer("sggc-param"), progress=False)
        scores = basis_metrics(run.basis, ops, mesh.vertices)
        out["rows"].append(
            {
                "config": label,
                "adam_epoch": epoch,
                "epochs": given,
                "done": run.result.epochs,
                "float64_from": run.float64_from,
                "seconds": run.result.seconds,
                "ER": scores["ER"],
                "EOR": scores["EOR"],
                "SR": scores["SR"],
            }
        )
        print(out["rows"][-1], flush=True)
    return out


def main() -> None:
    restart_with_huge_pages()
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--meshes", nargs="+", default=["rocker-arm.obj"])
    parser.add_argument("--level", type=int, default=2, help="subdivisions of each mesh (default 2)")
    parser.add_argument(
        "--epochs", type=int, default=400, help="the default network's L-BFGS epochs (default 400)"
    )
    parser.add_argument(
        "--configs",
        type=int,
        nargs="+",
        default=None,
        help=f"indices into CONFIGS, 0 first (default all {len(CONFIGS)}: "
        + "; ".join(f"{i} {label}" for i, (label, _) in enumerate(CONFIGS))
        + ")",
    )
    add_output_arguments(parser)
    args = parser.parse_args()
    missing = [m for m in args.meshes if not (MESHES / m).exists()]
    if missing:
        sys.exit(f"error: tuning meshes not found in {MESHES}: {', '.join(missing)}")
    configs = CONFIGS if args.configs is None else [CONFIGS[i] for i in args.configs]
    if configs[0] is not CONFIGS[0]:
        sys.exit("error: --configs must start with 0, the default network (the time budget is its)")
    import torch

    commit = code_commit(SPECTRAL_CODE)
    load = os.getloadavg()
    results = [_mesh_rows(m, args.level, args.epochs, configs) for m in args.meshes]
    lines = [
        "| mesh | vertices | configuration | Adam epoch s | epochs (same time) | float64 from epoch | training s "
        "| ER | EOR | SR | SR÷SR_L |",
        "|---" * 11 + "|",
    ]
    for r in results:
        for row in r["rows"]:
            done = f"{row['epochs']:,}" + (f" ({row['done']:,} done)" if row["done"] != row["epochs"] else "")
            switch = "–" if row["float64_from"] is None else row["float64_from"]
            lines.append(
                f"| {r['mesh']} x{args.level} | {r['n_vertices']:,} | {row['config']} | {row['adam_epoch']:.3f} | "
                f"{done} | {switch} | {row['seconds']:.0f} | {row['ER']:.3g} | {row['EOR']:.2g} | "
                f"{row['SR']:.3g} | {row['SR'] / r['lanczos_sr']:.2f} |"
            )
    text = "\n".join(
        [
            header(
                f"--meshes {' '.join(args.meshes)} --level {args.level} --epochs {args.epochs}"
                + (f" --configs {' '.join(map(str, args.configs))}" if args.configs else "")
                + f"{' --record' if args.record else ''}",
                commit=commit,
                commit_note="the last commit of the code these runs execute",
                machine_note=f", torch {torch.__version__}, {torch.get_num_threads()} threads; "
                f"load average at the start {load[0]:.2f}, {load[1]:.2f}, {load[2]:.2f}",
            ),
            "",
            f"Tuning meshes subdivided {args.level} times, trained in {results[0]['dtype']} (`--dtype auto`), "
            f"L-BFGS; each configuration gets the default's {args.epochs} epochs' time (the ratio of Adam epochs). "
            "float64 from epoch: where a float32 L-BFGS stalled and `--dtype auto` went on in float64 "
            "(docs/paper.md#precision). SR÷SR_L: SR over the first 15 Lanczos eigenvectors' (< 1: better).",
            "",
            *lines,
        ]
    )
    finish(args, "eigen-budget", "Scale: a smaller network for the same training time (issue 13)", text)


if __name__ == "__main__":
    main()

"""Issue 12's last untried G-GNN ideas, measured on the tuning set against the default G-GNN.

    python benchmarks/studies/search_ggnn_ideas.py [--jobs 1] [--epochs 2000] [--ideas NAME ...] [--tag ggnn-ideas] [--record]

Each idea changes one thing of ``ggconv denoise --method ggnn`` (6 non-parametric E-GGC layers,
p 1.1, λ 100, K 3, F 8, Adam lr 1e-2, L3 only, the discrepancy stop at 1.2, at most 2000 epochs):

* ``mixed p-GGC``: every second E-GGC layer replaced by a non-parametric p-GGC layer (44)
  (sparsity exponent ``p_s``, weight ``λ_s``, K 3) — p-GGC mixed with E-GGC, the paper's future work;
* ``bnc c``: Deep Mesh Prior's bilateral-normal consistency term added to the loss,
  ``β Σ_f (1 - n_fᵀ n̄_f)`` with ``n̄_f`` the bilateral average (range width 0.3, area
  weighted) of the edge-adjacent faces' normals of the current output, held fixed in each step
  (no gradient through it); ``β = c · n_v σ̂² / BNC(Ṽ)`` so that the term starts at ``c`` times
  the residual the stop rule aims at (σ̂ from the noisy mesh, :func:`estimate_noise_level`;
  ``--normal-weight c``);
* ``smoothed input [N]``: Deep Mesh Prior's smoothed copy as the network's input — ``x^0`` = N
  (10 unless named) Taubin iterations of Ṽ, the target still Ṽ (``--input-taubin N``);
* ``smoothed input 30 + bnc c 10``: the two kept options together.

Nothing reads a clean mesh except to score. Rule, fixed before looking: an idea is kept (made an
option of ``ggconv denoise``) if its tuning mean MAD is below the default G-GNN's. (c 10 was added
after c 0.1 and 1 had barely moved the result, and 30 smoothing iterations after 10 had helped.) Finished rows are kept under
``--keep/<commit of src/>/`` and not rerun. ``--record`` writes section ``ggnn-ideas``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/: the shared helpers
from _denoise_sets import TUNING  # noqa: E402  (benchmarks/ is on sys.path)
from _results import add_output_arguments, code_commit, finish, header, run_jobs  # noqa: E402

DATA = Path(__file__).resolve().parents[3] / "shared" / "meshes" / "denoise"
IDEAS = [
    ("default", {}),
    ("mixed p-GGC p_s 1, λ_s 1e-2", {"mixed": (1.0, 1e-2)}),
    ("mixed p-GGC p_s 0.5, λ_s 1e-2", {"mixed": (0.5, 1e-2)}),
    ("mixed p-GGC p_s 1, λ_s 1e-1", {"mixed": (1.0, 1e-1)}),
    ("bnc c 0.1", {"bnc": 0.1}),
    ("bnc c 1", {"bnc": 1.0}),
    ("bnc c 10", {"bnc": 10.0}),
    ("smoothed input", {"smoothed": 10}),
    ("smoothed input 30", {"smoothed": 30}),
    ("smoothed input 30 + bnc c 10", {"smoothed": 30, "bnc": 10.0}),
]


def _one(job) -> dict:
    import numpy as np
    import torch

    torch.set_num_threads(1)
    from ggconv import build_operators, load_mesh, metrics
    from ggconv import denoise as dn
    from ggconv.nn import EGGC, GGNN, PGGC
    from ggconv.tasks import denoise as tasks_denoise

    folder, name, epochs = job
    idea = dict(IDEAS)[name]
    mesh = load_mesh(DATA / folder / "noisy.obj")
    clean, _ = tasks_denoise.load_reference(mesh, DATA / folder / "clean.obj")
    config = dn.DenoiseConfig(
        epochs=epochs, input_taubin=idea.get("smoothed", 0), normal_weight=idea.get("bnc", 0.0)
    )
    model = None
    if "mixed" in idea:  # every second E-GGC layer a p-GGC layer
        p_s, lam_s = idea["mixed"]
        torch.manual_seed(config.seed)
        model = GGNN(
            3,
            config.width,
            3,
            [
                PGGC(config.width, p=p_s, K=config.K, sparsity=lam_s)
                if i % 2
                else EGGC(config.width, p=config.p, K=config.K, fidelity=config.lam, eps=config.eps)
                for i in range(config.layers)
            ],
        )
    run = dn.denoise_ggnn(mesh, build_operators(mesh), config, model=model, progress=False)
    return {
        "folder": folder,
        "idea": name,
        "epochs": run.epochs,
        "seconds": run.seconds,
        "MAD": metrics.mad(run.vertices, clean, mesh.triangles),
        "MAD_noisy": metrics.mad(mesh.vertices, clean, mesh.triangles),
        "finite": bool(np.isfinite(run.vertices).all()),
    }


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--jobs", type=int, default=1)
    parser.add_argument("--epochs", type=int, default=2000, help="the cap on each run (default 2000)")
    parser.add_argument(
        "--keep",
        type=Path,
        default=Path(__file__).resolve().parents[2] / "ggconv-out" / "ggnn-ideas",
        help="finished rows are kept here and not rerun (default: ggconv-out/ggnn-ideas)",
    )
    parser.add_argument(
        "--ideas",
        nargs="+",
        choices=[n for n, _ in IDEAS],
        default=None,
        help="a subset of the ideas (the default G-GNN is always run beside them)",
    )
    parser.add_argument(
        "--tag", default="ggnn-ideas", help="RESULTS.md section to record into (default ggnn-ideas)"
    )
    add_output_arguments(parser)
    args = parser.parse_args()
    import numpy as np
    import torch

    if not DATA.is_dir():
        raise SystemExit(f"skipped: {DATA} is absent (the shared noisy/clean pairs)")
    commit = code_commit()
    names = [n for n, _ in IDEAS if args.ideas is None or n == "default" or n in args.ideas]
    keep = args.keep / commit
    keep.mkdir(parents=True, exist_ok=True)
    rows = run_jobs(
        _one,
        [(f, n, args.epochs) for n in names for f in TUNING],
        args.jobs,
        keep,
        key=lambda job: f"{job[0]}-{job[1]}-e{job[2]}".replace(" ", "_").replace(",", ""),
    )
    cell = {(r["folder"], r["idea"]): r for r in rows}
    mean = {n: float(np.mean([cell[(f, n)]["MAD"] for f in TUNING])) for n in names}
    subset = "" if args.ideas is None else " --ideas " + " ".join(f"'{n}'" for n in args.ideas)
    tag = "" if args.tag == "ggnn-ideas" else f" --tag {args.tag}"
    lines = [
        header(
            f"--jobs {args.jobs}{f' --epochs {args.epochs}' if args.epochs != 2000 else ''}{subset}{tag}"
            f"{' --record' if args.record else ''}",
            commit=commit,
            machine_note=f", torch {torch.__version__} "
            f"({args.jobs} job(s) at 1 thread; the machine was shared, seconds are indicative)",
        )
        + "\n\n"
        + __doc__.split("\n\n", 2)[2].split("Nothing reads")[0].strip()
        + "\n\n"
        "MAD in degrees against clean.obj (epochs in brackets: the stop rule's, at most 2000).\n\n"
        "| idea | " + " | ".join(TUNING) + " | tuning mean |\n|---|" + "---|" * (len(TUNING) + 1) + "\n"
        "| (noisy) | " + " | ".join(f"{cell[(f, 'default')]['MAD_noisy']:.2f}" for f in TUNING) + " | |\n"
    ]
    for n in names:
        lines.append(
            f"| {n} | "
            + " | ".join(f"{cell[(f, n)]['MAD']:.2f} ({cell[(f, n)]['epochs']})" for f in TUNING)
            + f" | {mean[n]:.2f} |\n"
        )
    kept = [n for n in names[1:] if mean[n] < mean["default"]]
    lines.append(
        "\nKept (tuning mean below the default G-GNN's "
        f"{mean['default']:.2f}°): " + (", ".join(kept) if kept else "none") + ".\n"
    )
    text = "".join(lines)
    title = "Task E: the last G-GNN ideas (p-GGC mixed with E-GGC, DMP's tricks)"
    finish(args, args.tag, title if args.tag == "ggnn-ideas" else f"{title}, {args.tag}", text)


if __name__ == "__main__":
    main()

"""Where would the discrepancy principle stop the default single-instance G-GNN? (tuning set only)

    python benchmarks/studies/denoise_residual.py [--meshes gnf-fandisk0.3 ...] [--every 100] [--record]

For each tuning folder (benchmarks/_denoise_sets.py; evaluation folders are refused): the default
``ggconv denoise`` training, and every ``--every`` epochs the residual ``||x̂ - Ṽ||²`` divided by
``n_v σ̂²`` (σ̂ from :func:`ggconv.denoise.estimate_noise_level`, the noisy mesh alone) and
the MAD against clean.obj. ``--stop discrepancy --stop-factor c`` stops at the first epoch whose
ratio is at most c. Also printed: σ̂ beside the RMS of the true displacement (the clean mesh read
only for that comparison and the MAD). ``--record`` writes section ``denoise-residual``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/: the shared helpers
from _denoise_sets import TUNING  # noqa: E402  (benchmarks/ is on sys.path)
from _results import add_output_arguments, code_commit, finish, header  # noqa: E402

DATA = Path(__file__).resolve().parents[3] / "shared" / "meshes" / "denoise"


def _trajectory(folder: Path, every: int) -> dict:
    import numpy as np
    import torch

    from ggconv import GraphOperator, build_operators, load_mesh, losses, metrics
    from ggconv import denoise as dn
    from ggconv.tasks import denoise as tasks_denoise
    from ggconv.training import train

    mesh = load_mesh(folder / "noisy.obj")
    clean, _ = tasks_denoise.load_reference(mesh, folder / "clean.obj")
    sigma = dn.estimate_noise_level(mesh.vertices, mesh.triangles, mesh.edges)["sigma"]
    config = dn.DenoiseConfig()
    op, v = (
        GraphOperator.from_operators(build_operators(mesh)),
        torch.as_tensor(mesh.vertices, dtype=torch.float32),
    )
    model = dn.build_model(config)
    points = []

    def monitor():
        x = model(v, op).double().numpy()
        points.append(
            (
                float(((x - mesh.vertices) ** 2).sum()) / (mesh.n_vertices * sigma**2),
                metrics.mad(x, clean, mesh.triangles),
            )
        )
        return {}

    result = train(
        model,
        lambda: losses.ggnn_loss(model(v, op), op, v, 0.0, 0.0, projection=False),
        epochs=config.epochs,
        lr=config.lr,
        monitor=monitor,
        monitor_every=every,
        progress=False,
    )
    true_rms = float(np.sqrt(((mesh.vertices - clean) ** 2).sum(1).mean()))
    # the monitor runs when an epoch is logged, after its step: the network after ``epoch`` steps
    return {
        "sigma": sigma,
        "true_rms": true_rms,
        "points": points,
        "steps": [h["epoch"] for h in result.history],
    }


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--meshes", nargs="+", default=list(TUNING))
    parser.add_argument("--every", type=int, default=100)
    add_output_arguments(parser)
    args = parser.parse_args()
    import torch

    refused = [m for m in args.meshes if m not in TUNING]
    if refused:
        raise SystemExit(f"error: {', '.join(refused)} not in the tuning set {TUNING}")
    if not DATA.is_dir():
        raise SystemExit(f"skipped: {DATA} is absent (the shared noisy/clean pairs)")
    torch.set_num_threads(1)
    commit = code_commit()  # at the start: the code the trajectories come from
    runs = {m: _trajectory(DATA / m, args.every) for m in args.meshes}
    epochs = next(iter(runs.values()))["steps"]
    lines = [
        "| Adam steps | " + " | ".join(f"{m} ratio | MAD" for m in runs) + " |",
        "|---" * (2 * len(runs) + 1) + "|",
    ]
    for i, epoch in enumerate(epochs):
        lines.append(
            f"| {epoch} | "
            + " | ".join(f"{r['points'][i][0]:.3f} | {r['points'][i][1]:.2f}" for r in runs.values())
            + " |"
        )
    summary = []
    for m, r in runs.items():
        ratios = [p[0] for p in r["points"]]
        best = min(range(len(ratios)), key=lambda i: r["points"][i][1])
        summary.append(
            f"- {m}: σ̂ {r['sigma']:.4g} (RMS of the true displacement {r['true_rms']:.4g}); the ratio's "
            f"minimum {min(ratios):.3f}; MAD at the last epoch {r['points'][-1][1]:.2f}°, lowest "
            f"{r['points'][best][1]:.2f}° after {epochs[best]} steps"
        )
    text = "\n".join(
        [
            header(
                f"--every {args.every} --record",
                commit=commit,
                machine_note=f", torch {torch.__version__} (1 thread)",
            ),
            "",
            "The default `ggconv denoise` G-GNN on the tuning set; ratio = ||x̂ - Ṽ||² / (n_v σ̂²), "
            "`--stop discrepancy --stop-factor c` stops at the first epoch with ratio <= c. Rows every "
            f"{args.every} epochs (the network after that many Adam steps).",
            "",
            *lines,
            "",
            *summary,
        ]
    )
    finish(args, "denoise-residual", "Task E: the residual against the noise energy (stop rule)", text)


if __name__ == "__main__":
    main()

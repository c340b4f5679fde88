"""The loss (59) across mesh sizes (issue 13): do the same γ and learning rate train 2.5k, 35k and
556k vertices alike? And what do the progress bar's metrics cost?

    python benchmarks/studies/loss_scale.py [--epochs 100] [--record]

Meshes: bunny2503.obj and stanford-bunny.obj from ../shared/meshes/common, and stanford-bunny
subdivided twice (556k vertices, built as benchmarks/speed/bench_scale.py builds it, under --work). The
network is the `adam-raw` preset's (the raw output, as printed in the paper, so that EOR measures
what the loss's L2 term achieved; one parametric S-GGC layer, K = 1, n_f = Ne = 15, float32, Adam
with lr 0.03, γ1 = 1, γ2 = 100), trained for --epochs epochs with ``loss_scale="none"`` ((59) as
printed), ``"mesh"`` (γ's relative to the mesh's scales and the raw output trained as
F(x^0)/sqrt(n_v), docs/paper.md#loss-scale) and ``"residual"`` (the same with L1 measured against
the coordinates' eigen residual). Reported
per mesh: the first epoch's loss, and the float64 EOR, ER and SR of the output after training;
the ratio of the largest to the smallest EOR over the three sizes is the issue's measure (target:
within 2x with the same settings). EOR alone cannot tell a trained basis from a collapsed one (15
columns of norm 0 give EOR 1), so the output's singular values above 0.5 are counted too. The monitor (ER and EOR in the progress bar, every 50 epochs)
is timed by wrapping it: its share of the training time is the issue's second measure (≤ 5%).
``--record`` writes section ``loss-scale``.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/: the shared helpers
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "speed"))  # bench_scale's subdivided bunny
from _results import ROOT, add_output_arguments, finish, header  # noqa: E402  (benchmarks/ is on sys.path)

COMMON = ROOT.parent / "shared" / "meshes" / "common"
SCALES = ("none", "mesh", "residual")


def _meshes(work: Path) -> list[tuple[str, Path]]:
    from bench_scale import _mesh_file

    return [
        ("bunny2503", COMMON / "bunny2503.obj"),
        ("stanford-bunny", COMMON / "stanford-bunny.obj"),
        ("stanford-bunny x2 subdivided", _mesh_file(2, work)),
    ]


def _run(path: Path, scale: str, epochs: int) -> dict:
    import ggconv.training as training
    from ggconv.mesh import load_mesh
    from ggconv.operators import build_operators
    from ggconv.spectral import SpectralConfig, basis_metrics, loss_weights, train_spectral, with_preset
    from ggconv.tasks.eigen import sggc_layer

    mesh = load_mesh(path)
    mesh_ops = build_operators(mesh)
    config = replace(with_preset(SpectralConfig(ne=15), "adam-raw"), epochs=epochs, loss_scale=scale)
    monitor_seconds = [0.0]
    plain_train = training.train

    def timed_train(*args, monitor=None, **kwargs):
        def timed_monitor():
            t = time.perf_counter()
            try:
                return monitor()
            finally:
                monitor_seconds[0] += time.perf_counter() - t

        return plain_train(*args, monitor=timed_monitor, **kwargs)

    training.train = timed_train
    try:
        run = train_spectral(mesh.vertices, mesh_ops, config, sggc_layer("sggc-param"), progress=False)
    finally:
        training.train = plain_train
    scores = basis_metrics(run.basis, mesh_ops, mesh.vertices)
    # γ1's two scalings differ by r_ref / λ_ref²: how far the coordinates are from eigenvectors
    roughness = (
        loss_weights(mesh.vertices, mesh_ops, replace(config, loss_scale="mesh"))[0]
        / loss_weights(mesh.vertices, mesh_ops, replace(config, loss_scale="residual"))[0]
    )
    singular_values = np.linalg.svd(run.basis, compute_uv=False)
    return {
        "n_vertices": mesh.n_vertices,
        "first_loss": run.result.history[0]["loss"],
        "EOR": scores["EOR"],
        "ER": scores["ER"],
        "SR": scores["SR"],
        "live": int((singular_values > 0.5).sum()),
        "roughness": roughness,
        "seconds": run.result.seconds,
        "monitor_share": monitor_seconds[0] / run.result.seconds,
    }


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--epochs", type=int, default=100)
    parser.add_argument("--work", type=Path, default=ROOT / "ggconv-out" / "scale")
    add_output_arguments(parser)
    args = parser.parse_args()
    args.work.mkdir(parents=True, exist_ok=True)
    load = os.getloadavg()
    rows = []
    for name, path in _meshes(args.work):
        for scale in SCALES:
            row = {"mesh": name, "scale": scale, **_run(path, scale, args.epochs)}
            print(row, flush=True)
            rows.append(row)
    lines = [
        "| mesh | vertices | r_ref / λ_ref² | loss scale | first loss | EOR | ER | SR | columns with σ > 0.5 | "
        "training s | monitor share |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['mesh']} | {r['n_vertices']:,} | {r['roughness']:.0f} | {r['scale']} | {r['first_loss']:.3g} | {r['EOR']:.3g} | "
            f"{r['ER']:.3g} | {r['SR']:.3g} | {r['live']} of 15 | {r['seconds']:.1f} | {100 * r['monitor_share']:.1f}% |"
        )
    spread = []
    for scale in SCALES:
        eors = [r["EOR"] for r in rows if r["scale"] == scale]
        spread.append(
            f"loss scale `{scale}`: largest / smallest EOR over the sizes **{max(eors) / min(eors):.3g}x**"
        )
    text = "\n".join(
        [
            header(
                f"--epochs {args.epochs} --record",
                machine_note=f"; load average at the start {load[0]:.2f}, {load[1]:.2f}, {load[2]:.2f}",
            ),
            "",
            f"The `adam-raw` network (raw output, one parametric S-GGC layer, K 1, n_f = Ne = 15, float32, Adam lr 0.03, "
            f"γ1 = 1, γ2 = 100), {args.epochs} epochs; EOR, ER, SR of the float64 output; the monitor's share of the "
            "training time (ER and EOR every 50 epochs, the progress bar's metrics); r_ref / λ_ref²: the coordinates' "
            "eigen residual over their squared Rayleigh quotient, the ratio of γ1 under `mesh` to γ1 under `residual`:",
            "",
            *lines,
            "",
            "; ".join(spread) + " (the issue's target: within 2x with the same settings).",
        ]
    )
    finish(args, "loss-scale", "Scale: the loss across mesh sizes (issue 13)", text)


if __name__ == "__main__":
    main()

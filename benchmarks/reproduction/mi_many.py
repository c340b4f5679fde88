"""Task E, multiple instance over many meshes: one G-GNN trained on noisy copies of the tuning
meshes, applied to the evaluation folders it has never seen.

    python benchmarks/reproduction/mi_many.py [--copies 100] [--epochs 50] [--record]

Training meshes: the clean meshes of the tuning folders and the other shapes of
``SYNTHETIC_TUNING`` (benchmarks/_denoise_sets.py; no evaluation shape), through
``ggconv denoise-train`` (``tasks.denoise.run_denoise_train``) with its defaults — noise (58) at
levels uniform in 0.1:0.5, the meshes in turn, only the noisy copies in the loss. Each evaluation
folder is then denoised as ``ggconv denoise noisy.obj --model MODEL.safetensors`` does (its own operators and
frame), beside the default method's figure from the same run, Taubin and bilateral; clean meshes of
the evaluation folders are read only to score. ``--record`` writes the section ``mi-many``.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/: the shared helpers
from _denoise_sets import SYNTHETIC_TUNING, TUNING, split_of  # noqa: E402
from _results import add_output_arguments, code_commit, finish, header  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
MESHES = ROOT.parent / "shared" / "meshes"
DATA = MESHES / "denoise"


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "--copies", type=int, default=100, help="noisy training copies over all meshes (default 100)"
    )
    parser.add_argument(
        "--epochs", type=int, default=50, help="passes over the copies (default 50, denoise-train's)"
    )
    parser.add_argument("--out", type=Path, default=Path("ggconv-out") / "mi-many")
    add_output_arguments(parser)
    args = parser.parse_args()
    import numpy as np
    import torch

    from ggconv import denoise as dn
    from ggconv.baselines.denoise import bilateral, taubin
    from ggconv.mesh import load_mesh
    from ggconv.metrics import mad
    from ggconv.tasks import denoise as tasks_denoise

    if not DATA.is_dir():
        raise SystemExit(f"skipped: {DATA} is absent (the shared noisy/clean pairs)")
    commit = code_commit()
    sources = [DATA / f / "clean.obj" for f in TUNING] + sorted(
        {MESHES / path for path, _ in SYNTHETIC_TUNING if path.startswith("common/")}
    )
    args.out.mkdir(parents=True, exist_ok=True)
    model = args.out / f"many-{args.copies}x{args.epochs}.safetensors"
    trained = tasks_denoise.run_denoise_train(
        [load_mesh(s) for s in sources],
        tasks_denoise.DenoiseTrainConfig(dn.DenoiseConfig(epochs=args.epochs), copies=args.copies),
        model,
        sources=sources,
        progress=True,
    ).record
    print(
        f"trained in {trained['train_seconds']:.0f} s; test copies MAD {trained['MAD_noisy_test_mean']:.2f} -> "
        f"{trained['MAD_test_mean']:.2f}",
        flush=True,
    )
    rows = []
    for folder in sorted(p for p in DATA.iterdir() if split_of(p.name) == "evaluation"):
        mesh = load_mesh(folder / "noisy.obj")
        reference = tasks_denoise.load_reference(mesh, folder / "clean.obj")
        clean = reference[0]
        with tempfile.TemporaryDirectory() as out:
            record = tasks_denoise.run_denoise(
                mesh,
                None,
                tasks_denoise.DenoiseRun("ggnn"),
                Path(out),
                model=tasks_denoise.load_denoiser(model, mesh),
                reference=reference,
                pictures=False,
                progress=False,
            ).record
        with tempfile.TemporaryDirectory() as out:
            default = tasks_denoise.run_denoise(
                mesh,
                None,
                tasks_denoise.DenoiseRun(),
                Path(out),
                reference=reference,
                pictures=False,
                progress=False,
            ).record
        v, t = mesh.vertices, mesh.triangles
        rows.append(
            {
                "folder": folder.name,
                "noisy": record["MAD_noisy"],
                "mi": record["MAD"],
                "mi_s": record["seconds"],
                "default": default["MAD"],
                "taubin": mad(taubin(v, t), clean, t),
                "bilateral": mad(bilateral(v, t), clean, t),
            }
        )
        print(rows[-1], flush=True)
    keys = ("noisy", "mi", "default", "taubin", "bilateral")
    table = [
        "| folder | noisy | G-GNN, many-mesh model | s | eggc-normals (default) | Taubin | bilateral |",
        "|---" * 7 + "|",
    ]
    for r in rows:
        table.append(
            f"| {r['folder']} | {r['noisy']:.2f} | {r['mi']:.2f} | {r['mi_s']:.2f} | {r['default']:.2f} | "
            f"{r['taubin']:.2f} | {r['bilateral']:.2f} |"
        )
    means = {k: float(np.mean([r[k] for r in rows])) for k in keys}
    table.append(
        f"| **mean ({len(rows)})** | {means['noisy']:.2f} | **{means['mi']:.2f}** | | {means['default']:.2f} | "
        f"{means['taubin']:.2f} | {means['bilateral']:.2f} |"
    )
    wins = sum(r["mi"] < min(r["taubin"], r["bilateral"]) for r in rows)
    text = "\n".join(
        [
            header(
                f"--copies {args.copies} --epochs {args.epochs} --record",
                commit=commit,
                machine_note=f", torch {torch.__version__} ({torch.get_num_threads()} threads)",
            ),
            "",
            f"One G-GNN (`ggconv denoise-train`, its defaults: {dn.DenoiseConfig().layers} E-GGC layers, p "
            f"{dn.DenoiseConfig().p:g}) trained on {args.copies} noisy copies (levels 0.1:0.5) of {len(sources)} clean "
            f"meshes, in turn: {', '.join(p.parent.name if p.name == 'clean.obj' else p.stem for p in sources)}; "
            f"{args.epochs} epochs in {trained['train_seconds']:.0f} s; its own test copies: MAD "
            f"{trained['MAD_noisy_test_mean']:.2f}° → {trained['MAD_test_mean']:.2f}°. Then each evaluation folder "
            "(never seen) as `ggconv denoise noisy.obj --model MODEL.safetensors` runs it. MAD in degrees.",
            "",
            *table,
            "",
            f"- the many-mesh model below both Taubin and bilateral on {wins} of {len(rows)} folders; mean MAD "
            f"{means['mi']:.2f}° (default method {means['default']:.2f}°, Taubin {means['taubin']:.2f}°, bilateral "
            f"{means['bilateral']:.2f}°)",
        ]
    )
    finish(args, "mi-many", "Task E: one G-GNN for many meshes (multiple instance, unseen meshes)", text)


if __name__ == "__main__":
    main()

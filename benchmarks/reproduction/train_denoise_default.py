"""Train the learned denoiser shipped in the package (``ggconv denoise NOISY --method learned``).

    python benchmarks/reproduction/train_denoise_default.py [--steps 300] [--target noisy] [--out PATH]
        [--resume] [--check-only]

``ggconv denoise-train``'s learned filter with its defaults (Noise2Noise: each step a pair of
independent noisy copies (58) of one training mesh, levels uniform in 0.1:0.7, 20% impulsive) on
the **training set** of ``benchmarks/_denoise_sets.py`` (``TRAINING_MESHES`` and
``TRAINING_BUILTINS``: no evaluation or published-comparison mesh). Writes
src/ggconv/models/denoise-default.safetensors (or ``--out``) and its record (.json), which names
this command, the commit of src/ it ran on, and the MAD of the tuning folder ``CHECK_FOLDER``
that tests/test_learned_filter.py reproduces. ``--target clean`` trains the supervised variant
(noisy -> clean of the training meshes) for the results' second row.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/: the shared helpers
from _denoise_sets import CHECK_FOLDER, TRAINING_BUILTINS, TRAINING_MESHES  # noqa: E402
from _results import code_commit, command_line, machine  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
MESHES = ROOT.parent / "shared" / "meshes"


def check_mad(model) -> dict:
    """The model's MAD on the tuning folder CHECK_FOLDER, as ``ggconv denoise`` computes it."""
    from ggconv import metrics
    from ggconv.denoise.learned import apply_learned_filter
    from ggconv.mesh import load_mesh
    from ggconv.tasks.denoise import load_reference

    folder = MESHES / "denoise" / CHECK_FOLDER
    noisy = load_mesh(folder / "noisy.obj")
    clean, _ = load_reference(noisy, folder / "clean.obj")
    result = apply_learned_filter(model, noisy.vertices, noisy.triangles)
    return {"folder": CHECK_FOLDER, "MAD": metrics.mad(result, clean, noisy.triangles)}


def main():
    import torch

    from ggconv.denoise.learned import DEFAULT_MODEL, load_filter, save_filter
    from ggconv.denoise.learned_config import FilterTrainConfig
    from ggconv.mesh import load_mesh
    from ggconv.tasks._output import write_json
    from ggconv.tasks.denoise import run_filter_train

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=FilterTrainConfig.steps)
    parser.add_argument("--lr", type=float, default=FilterTrainConfig.lr)
    parser.add_argument("--target", choices=("noisy", "clean"), default="noisy")
    parser.add_argument("--out", type=Path, default=DEFAULT_MODEL)
    parser.add_argument("--resume", action="store_true", help="continue from the checkpoint beside --out")
    parser.add_argument(
        "--check-only",
        action="store_true",
        help="no training: recompute the record's check MAD of the model in --out (after a change of inference)",
    )
    args = parser.parse_args()
    if args.check_only:
        model, record = load_filter(args.out)
        record["check"] = check_mad(model)
        save_filter(args.out, model, record)
        write_json(args.out.with_suffix(".json"), record)
        print(f"{args.out}: {CHECK_FOLDER} MAD {record['check']['MAD']:.4f}")
        return
    missing = [m for m in TRAINING_MESHES if not (MESHES / m).exists()]
    if missing:
        sys.exit(f"error: training meshes not found in {MESHES}: {', '.join(missing)}")
    sources = [str(MESHES / m) for m in TRAINING_MESHES] + list(TRAINING_BUILTINS)
    meshes = [load_mesh(s) for s in sources]
    trained = run_filter_train(
        meshes,
        replace(FilterTrainConfig(), steps=args.steps, lr=args.lr, target=args.target),
        args.out,
        sources=list(TRAINING_MESHES) + list(TRAINING_BUILTINS),
        resume=args.resume,
        record_extra={
            "command": command_line(),
            # the code's commit: src/ without the models folder this script writes into
            "commit": code_commit(("src", ":!src/ggconv/models")),
            "machine": f"{machine()}, torch {torch.__version__} ({torch.get_num_threads()} threads)",
        },
    )
    model, record = load_filter(trained.model_path)
    record["check"] = check_mad(model)
    save_filter(trained.model_path, model, record)
    write_json(trained.record_path, record)
    print(
        f"wrote {trained.model_path}: {record['steps']} steps in {record['seconds']:.0f} s; "
        f"{CHECK_FOLDER} MAD {record['check']['MAD']:.3f}"
    )


if __name__ == "__main__":
    main()

"""Train the eigen model shipped in the package (``ggconv eigen MESH --model default``).

    python benchmarks/reproduction/train_eigen_default.py [--epochs 30]

One G-GNN (ENC -> solved S-GGC layers -> DEC, ggconv.eigen_model) trained with
``ggconv eigen-train``'s defaults on the **training set** below: the spectral tuning meshes and two
built-in shapes — no evaluation mesh (stanford-bunny, camelhead, lion, the subdivided bunnies of
bench_eigen_transfer.py) and not the sphere the tests apply it to. Writes
src/ggconv/models/eigen-default.safetensors and its record (.json), which names this command and
the commit of src/ it ran on.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/: the shared helpers
from _results import code_commit, command_line, machine  # noqa: E402  (benchmarks/ is on sys.path)

ROOT = Path(__file__).resolve().parents[2]
MESHES = ROOT.parent / "shared" / "meshes" / "common"
TRAINING = ["woody.obj", "bumpy.off", "fertility.off", "cheburashka.obj", "rocker-arm.obj"]
BUILTIN = ["builtin:blob", "builtin:torus"]


def main():
    from ggconv import build_operators, load_mesh
    from ggconv.eigen_model import DEFAULT_MODEL
    from ggconv.spectral_config import PretrainedConfig
    from ggconv.tasks.eigen import run_eigen_train

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--epochs", type=int, default=PretrainedConfig.epochs)
    args = parser.parse_args()
    missing = [m for m in TRAINING if not (MESHES / m).exists()]
    if missing:
        sys.exit(f"error: training meshes not found in {MESHES}: {', '.join(missing)}")
    sources = [MESHES / m for m in TRAINING] + BUILTIN
    meshes = [load_mesh(s) for s in sources]
    mesh_ops = [build_operators(m) for m in meshes]
    trained = run_eigen_train(
        meshes,
        mesh_ops,
        PretrainedConfig(epochs=args.epochs),
        DEFAULT_MODEL,
        sources=[Path(s).name if not str(s).startswith("builtin:") else s for s in sources],
        # the code's commit: src/ without the models folder this script writes into
        record_extra={
            "command": command_line(),
            "commit": code_commit(("src", ":!src/ggconv/models")),
            "machine": machine(),
        },
    )
    print(
        f"wrote {trained.model_path}: {trained.record['epochs']} iterations in {trained.record['seconds']:.0f} s"
    )


if __name__ == "__main__":
    main()

"""Task E: learned filters on the tuning set (the set the learned filter's choices were made on).

    python benchmarks/search/search_learned.py [MODEL ...] [--record]

Each MODEL (a file of ``ggconv denoise-train``, ``default`` for the shipped one, ``init`` for the
untrained network: the fixed filter's rule made smooth) on the tuning folders and the noisy copies
(58, seed 1) of ``SYNTHETIC_TUNING`` at levels 0.1, 0.3, 0.6 and 0.8 — never an evaluation folder
— beside the fixed ``eggc-normals`` with ``--eggc-smooth auto`` (whose rules were chosen on the same
set). MAD in degrees. ``--record`` writes the section ``learned-search``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/: the shared helpers
from _denoise_sets import SYNTHETIC_SEED, SYNTHETIC_TUNING, TUNING  # noqa: E402
from _results import add_output_arguments, finish, header  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
MESHES = ROOT.parent / "shared" / "meshes"
LEVELS = (0.1, 0.3, 0.6, 0.8)


def cases():
    """(name, noisy mesh, clean positions in its frame) of the tuning set."""
    from ggconv.denoise.noise import noisy_copy
    from ggconv.mesh import load_mesh
    from ggconv.tasks.denoise import load_reference

    for folder in TUNING:
        noisy = load_mesh(MESHES / "denoise" / folder / "noisy.obj")
        yield folder, noisy, load_reference(noisy, MESHES / "denoise" / folder / "clean.obj")[0]
    for path, level in SYNTHETIC_TUNING:
        if level not in LEVELS:
            continue
        mesh = load_mesh(MESHES / path)
        noisy = noisy_copy(mesh, level, SYNTHETIC_SEED)
        shape = Path(path).parent.name if Path(path).name == "clean.obj" else Path(path).stem
        yield f"{shape}@{level:g}", noisy, noisy.to_normalized_frame(mesh.vertices_input_frame())


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("models", nargs="*", default=["default"], help="model files, 'default' or 'init'")
    add_output_arguments(parser)
    args = parser.parse_args()
    import torch

    from ggconv.denoise.learned import LearnedNormalFilter, apply_learned_filter, load_filter
    from ggconv.denoise.normal_filter import NormalFilterConfig, filter_normals_eggc
    from ggconv.metrics import mad

    models = {m: (LearnedNormalFilter() if m == "init" else load_filter(m)[0]) for m in args.models}
    rows = []
    for name, noisy, clean in cases():
        v, t = noisy.vertices, noisy.triangles
        row = {
            "case": name,
            "noisy": mad(v, clean, t),
            "fixed": mad(filter_normals_eggc(v, t, NormalFilterConfig()), clean, t),
        }
        for label, model in models.items():
            row[label] = mad(apply_learned_filter(model, v, t), clean, t)
        rows.append(row)
        print({k: (round(x, 2) if isinstance(x, float) else x) for k, x in row.items()}, flush=True)
    keys = ["noisy", *models, "fixed"]
    lines = [
        "| case | noisy | " + " | ".join(f"`{Path(m).name}`" for m in models) + " | eggc-normals auto |",
        "|---" * (len(keys) + 1) + "|",
    ]
    lines += [f"| {r['case']} | " + " | ".join(f"{r[k]:.2f}" for k in keys) + " |" for r in rows]
    lines.append(
        f"| **mean ({len(rows)})** | "
        + " | ".join(f"{np.mean([r[k] for r in rows]):.2f}" for k in keys)
        + " |"
    )
    text = "\n".join(
        [
            header(
                " ".join(sys.argv[1:]) or None,
                machine_note=f", torch {torch.__version__} ({torch.get_num_threads()} threads)",
            ),
            "",
            *lines,
        ]
    )
    finish(args, "learned-search", "Task E: learned filters on the tuning set", text)


if __name__ == "__main__":
    main()

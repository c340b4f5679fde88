"""Task B as a user sees it: how smooth the written reconstructions are, and the mass problem.

    python benchmarks/reproduction/reconstruct_smooth.py [--meshes bunny2503 cow decimated-knight] [--record]

Per mesh of ../shared/meshes/common/ (none in a tuning or training set), ``ggconv reconstruct MESH
--ne 8 50`` with the defaults and with ``--mass``, and ``ggconv eigen MESH --ne 8 --mass``. For
each Ne: SR (27) of the learned and the Lanczos basis, and the mean angle between adjacent faces of
the written reconstructions (learned, Lanczos — both through ψ = D^-1/2 x without ``--mass`` — and
the mass-Lanczos one at the same Ne), with the learned one's ratio to the mass-Lanczos angle (issue
31's target: at most 1.5). For ``eigen --mass``: the nearest eigenvalue indices and the largest
relative error of the Ritz values against mass-Lanczos (target: 1e-3). ``--record`` writes the
section ``reconstruct-smooth``.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/: the shared helpers
from _results import add_output_arguments, finish, header  # noqa: E402  (benchmarks/ is on sys.path)

ROOT = Path(__file__).resolve().parents[2]
COMMON = ROOT.parent / "shared" / "meshes" / "common"


def main():
    from ggconv import build_operators, load_mesh
    from ggconv.spectral import SpectralConfig
    from ggconv.tasks.eigen import run_eigen
    from ggconv.tasks.reconstruct import run_reconstruct

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--meshes", nargs="+", default=["bunny2503", "cow", "decimated-knight"])
    add_output_arguments(parser, json_help="write the rows as JSON")
    args = parser.parse_args()
    table = [
        "| mesh | problem | Ne | SR G-GNN | SR Lanczos | angle G-GNN | angle Lanczos | angle mass-Lanczos "
        "| G-GNN ÷ mass-Lanczos | the mesh |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    mass_lines, data = [], []
    for name in args.meshes:
        found = sorted(COMMON.glob(f"{name}.*"))
        if not found:
            sys.exit(f"error: no mesh {name} in {COMMON}")
        mesh = load_mesh(found[0])
        ops = build_operators(mesh)
        for mass in (False, True):
            with tempfile.TemporaryDirectory() as tmp:
                result = run_reconstruct(
                    mesh,
                    ops,
                    SpectralConfig(ne=1, mass=mass),
                    [8, 50],
                    out=Path(tmp),
                    progress=False,
                    pictures=False,
                ).metrics
            data.append(result)
            for row in result["rows"]:
                a = row["face_angle"]
                table.append(
                    f"| {name} | {'(D - W, B)' if mass else 'L'} | {row['ne']} | {row['SR_ggnn']:.3e} | "
                    f"{row['SR_lanczos']:.3e} | {a['ggnn']:.1f}° | {a['lanczos']:.1f}° | {a['mass_lanczos']:.1f}° | "
                    f"{a['ggnn'] / a['mass_lanczos']:.2f} | {result['face_angle_mesh']:.1f}° |"
                )
        with tempfile.TemporaryDirectory() as tmp:
            eig = run_eigen(
                mesh,
                ops,
                replace(SpectralConfig(ne=8), mass=True),
                out=Path(tmp),
                progress=False,
                pictures=False,
            ).metrics
        data.append(eig)
        errors = [e for e in eig["ritz_relative_errors"] if e is not None]
        mass_lines.append(
            f"- {name}, `ggconv eigen --ne 8 --mass`: nearest eigenvalues "
            f"{', '.join(str(i + 1) for i in eig['nearest_eigen']['indices'])}; max relative error against "
            f"mass-Lanczos {max(errors):.2e}; {eig['seconds']:.1f} s"
        )
    text = "\n".join(
        [
            header(),
            "",
            "The written reconstructions: through ψ = D^-1/2 x (metrics.smooth_reconstruct) for L's basis, the "
            "B-orthogonal projection with `--mass`; SR (27) is the paper's x xᵀ V. Angle: the mean angle "
            "between the normals of faces sharing an edge.",
            "",
            *table,
            "",
            *mass_lines,
        ]
    )
    finish(
        args,
        "reconstruct-smooth",
        "Task B: smooth reconstructions, and the Laplace–Beltrami problem",
        text,
        data,
    )


if __name__ == "__main__":
    main()

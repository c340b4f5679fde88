"""Task E speed: ``ggconv denoise --method learned`` on dmp-dragon and on 556k vertices, beside MeshLab.

    python benchmarks/speed/bench_denoise_scale.py [--level 2] [--fixed] [--record]

dmp-dragon's noisy mesh, and stanford-bunny subdivided ``--level`` times (2: 556k vertices,
bench_scale.py's mesh) with noise (58) at 0.3 of the mean edge (seed 0), each denoised by the
command a user runs (a child process: wall time and its peak memory, GNU time's %M), then by
MeshLab's Taubin (50 iterations), TwoStep (its defaults) and HC-Laplacian (twice) through
``pymeshlab`` in the same run (their seconds are the filter calls alone). ``--fixed`` adds the
fixed ``--method eggc-normals``. MAD in degrees against the clean mesh. ``--record`` writes the
section ``learned-denoise-speed``.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/: the shared helpers
from _results import add_output_arguments, finish, header  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
MESHES = ROOT.parent / "shared" / "meshes"


def command(noisy: Path, clean_vertices, method: str, work: Path) -> dict:
    """The command a user runs (no --clean: the scores are computed here, from denoised.obj)."""
    from ggconv.mesh import load_mesh
    from ggconv.metrics import mad

    out = work / f"out-{noisy.stem}-{method}"
    peak = work / "peak.txt"
    cmd = [sys.executable, "-m", "ggconv", "denoise", str(noisy), "--method", method]
    t = time.perf_counter()
    proc = subprocess.run(
        ["/usr/bin/time", "-f", "%M", "-o", str(peak), *cmd, "--no-pictures", "--quiet", "--out", str(out)],
        capture_output=True,
        text=True,
    )
    seconds = time.perf_counter() - t
    if proc.returncode:
        raise SystemExit(f"error: {' '.join(cmd)} failed: {proc.stderr.strip()[-500:]}")
    record = json.loads((out / "metrics.json").read_text())
    result = load_mesh(out / "denoised.obj", normalize=False)
    noisy_v = load_mesh(noisy, normalize=False)
    return {
        "seconds": seconds,
        "method_seconds": record["seconds"],
        "peak_gib": float(peak.read_text().split()[-1]) / 2**20,
        "MAD": mad(result.vertices, clean_vertices, result.triangles),
        "MAD_noisy": mad(noisy_v.vertices, clean_vertices, noisy_v.triangles),
    }


def meshlab(noisy: Path, clean_vertices, triangles) -> dict:
    import pymeshlab

    from ggconv.metrics import mad

    runs = {
        "MeshLab Taubin (50)": lambda ms: ms.apply_coord_taubin_smoothing(stepsmoothnum=50),
        "MeshLab TwoStep": lambda ms: ms.apply_coord_two_steps_smoothing(),
        "MeshLab HC-Laplacian (x2)": lambda ms: [ms.apply_coord_hc_laplacian_smoothing() for _ in range(2)],
    }
    out = {}
    for name, apply in runs.items():
        ms = pymeshlab.MeshSet()
        ms.load_new_mesh(str(noisy))
        t = time.perf_counter()
        apply(ms)
        seconds = time.perf_counter() - t
        out[name] = {
            "seconds": seconds,
            "MAD": mad(ms.current_mesh().vertex_matrix(), clean_vertices, triangles),
        }
    return out


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "--level", type=int, default=2, help="subdivisions of stanford-bunny (default 2: 556k)"
    )
    parser.add_argument("--fixed", action="store_true", help="also time --method eggc-normals")
    add_output_arguments(parser)
    args = parser.parse_args()
    import numpy as np
    import trimesh

    from ggconv.denoise.noise import add_noise
    from ggconv.denoise.normal_filter import triangle_edges
    from ggconv.mesh import load_mesh, write_obj

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        bunny = trimesh.load(MESHES / "common" / "stanford-bunny.obj", process=False, force="mesh")
        v, f = np.asarray(bunny.vertices), np.asarray(bunny.faces)
        for _ in range(args.level):
            v, f = trimesh.remesh.subdivide(v, f)
        clean_path, noisy_path = work / "bunny-clean.obj", work / f"bunny-sub{args.level}-noisy.obj"
        write_obj(clean_path, v, f)
        write_obj(noisy_path, add_noise(v, f, triangle_edges(f), 0.3, 0), f)
        cases = [
            (
                "dmp-dragon",
                MESHES / "denoise" / "dmp-dragon" / "noisy.obj",
                MESHES / "denoise" / "dmp-dragon" / "clean.obj",
            ),
            (f"stanford-bunny sub{args.level}, noise 0.3", noisy_path, clean_path),
        ]
        for name, noisy, clean in cases:
            mesh = load_mesh(noisy, normalize=False)
            clean_v = load_mesh(clean, normalize=False).vertices
            row = {"case": name, "n_v": mesh.n_vertices}
            row["learned"] = command(noisy, clean_v, "learned", work)
            if args.fixed:
                row["fixed"] = command(noisy, clean_v, "eggc-normals", work)
            try:
                row.update(meshlab(noisy, clean_v, mesh.triangles))
            except ImportError:
                pass
            rows.append(row)
            print(row, flush=True)
    lines = ["| case | vertices | noisy | method | seconds | peak GiB | MAD |", "|---" * 7 + "|"]
    for r in rows:
        for key, label in (
            ("learned", "`ggconv denoise --method learned` (whole command)"),
            ("fixed", "`--method eggc-normals` (whole command)"),
        ):
            if key in r:
                x = r[key]
                lines.append(
                    f"| {r['case']} | {r['n_v']:,} | {x['MAD_noisy']:.2f} | {label} | {x['seconds']:.1f} "
                    f"(filter {x['method_seconds']:.1f}) | {x['peak_gib']:.2f} | {x['MAD']:.2f} |"
                )
        for key in [k for k in r if k.startswith("MeshLab")]:
            lines.append(
                f"| {r['case']} | {r['n_v']:,} | | {key} | {r[key]['seconds']:.1f} | | {r[key]['MAD']:.2f} |"
            )
    text = "\n".join([header(" ".join(sys.argv[1:]) or None), "", *lines])
    finish(args, "learned-denoise-speed", "Task E: the learned filter's speed, beside MeshLab", text)


if __name__ == "__main__":
    main()

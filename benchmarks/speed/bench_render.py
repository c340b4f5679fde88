"""Rendering speed: an 800x800 picture of stanford-bunny.obj (target: at most 2 s).

Usage::

    python benchmarks/speed/bench_render.py [--mesh PATH] [--size 800x800] [--repeats 5] [--record]

Times, as the median of ``--repeats`` runs (mesh already loaded): ``render_fields`` of the plain
mesh and of one diverging field, with Embree (embreex) and with the numpy fallback rasterizer,
plus ``save_png``; and, once per repeat, the whole command ``ggconv render MESH --out X.png``
in a fresh process (Python start-up, imports, reading the OBJ, rendering, writing the PNG).
``--record`` rewrites the "Rendering" section of benchmarks/RESULTS.md.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/: the shared helpers
from _results import add_output_arguments, finish, header  # noqa: E402  (benchmarks/ is on sys.path)

ROOT = Path(__file__).resolve().parents[2]
DEFAULT_MESH = ROOT.parent / "shared" / "meshes" / "common" / "stanford-bunny.obj"
TARGET_S = 2.0


def _median_time(fn, repeats: int) -> float:
    fn()  # warm-up (imports, colour tables)
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def run(mesh_path: Path, size: tuple[int, int], repeats: int) -> tuple[list[tuple[str, float]], int]:
    from ggconv.mesh import load_mesh
    from ggconv.render import embree_available, render_fields, save_png

    mesh = load_mesh(mesh_path)
    field = mesh.vertices[:, 1]
    rows = []
    backends = (["embree"] if embree_available() else []) + ["numpy"]
    with tempfile.TemporaryDirectory() as tmp:
        png = Path(tmp) / "bench.png"
        for backend in backends:
            rows.append(
                (
                    f"render_fields, plain mesh ({backend})",
                    _median_time(lambda: render_fields(mesh, size=size, backend=backend), repeats),
                )
            )
            rows.append(
                (
                    f"render_fields, one diverging field ({backend})",
                    _median_time(lambda: render_fields(mesh, field, size=size, backend=backend), repeats),
                )
            )
        image = render_fields(mesh, field, size=size)
        rows.append(("save_png", _median_time(lambda: save_png(png, image), repeats)))
        cli = [
            sys.executable,
            "-m",
            "ggconv",
            "render",
            str(mesh_path),
            "--size",
            f"{size[0]}x{size[1]}",
            "--out",
            str(png),
        ]
        env = dict(os.environ, PYTHONPATH=str(ROOT / "src") + os.pathsep + os.environ.get("PYTHONPATH", ""))

        def whole_command():
            subprocess.run(cli, check=True, capture_output=True, env=env)

        rows.append(
            (
                f"`ggconv render` end to end ({'embree' if embree_available() else 'numpy'}, fresh process)",
                _median_time(whole_command, repeats),
            )
        )
    return rows, mesh.n_vertices


def _table(rows, args, n_vertices, size) -> str:
    import numpy
    import trimesh

    try:
        import embreex

        embree = f"embreex {getattr(embreex, '__version__', '?')}"
    except ImportError:
        embree = "embreex absent"
    head = (
        header(
            f"--size {size[0]}x{size[1]} --repeats {args.repeats}{' --record' if args.record else ''}",
            machine_note=f" (shared with other jobs), Python {platform.python_version()}, numpy {numpy.__version__}, "
            f"trimesh {trimesh.__version__}, {embree}",
        )
        + "\n"
        f"Mesh: {args.mesh.name} ({n_vertices} vertices), one {size[0]}x{size[1]} view, median of "
        f"{args.repeats} runs after a warm-up\n\n"
        "| step | seconds | target (2 s) |\n|---|---|---|\n"
    )
    body = "".join(f"| {name} | {t:.3f} | {'met' if t <= TARGET_S else 'missed'} |\n" for name, t in rows)
    return head + body


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mesh", type=Path, default=DEFAULT_MESH)
    parser.add_argument("--size", default="800x800")
    parser.add_argument("--repeats", type=int, default=5)
    add_output_arguments(parser)
    args = parser.parse_args()
    if not args.mesh.exists():
        sys.exit(f"error: {args.mesh} not found (the shared meshes are needed)")
    from ggconv.render import parse_size

    size = parse_size(args.size)
    rows, n_vertices = run(args.mesh, size, args.repeats)
    text = _table(rows, args, n_vertices, size)
    finish(args, "render", "Rendering: an 800x800 picture of the bunny", text)


if __name__ == "__main__":
    main()

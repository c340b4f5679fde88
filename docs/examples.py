"""Run the worked examples of docs/tasks.md and refresh its pictures (docs/img/).

    python docs/examples.py [--only eigen denoise ...] [--out ggconv-out/docs-examples]

Each example is the command shown in tasks.md, on a built-in shape (Task D on the shared textured
`spot`, skipped with a note when ../shared/meshes is absent). The console output of each is printed;
one picture per command is copied into docs/img/ at most 900 pixels wide. It took 50 minutes on the
2-core machine shared with other jobs.
"""

from __future__ import annotations

import argparse
import shlex
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
IMG = ROOT / "docs" / "img"
SPOT = ROOT.parent / "shared" / "meshes" / "spot"


def examples(out: Path) -> list[tuple[str, str, str | None]]:
    """(name, command line, picture written by it) in the order of tasks.md."""
    o = out.as_posix()
    return [
        ("info", "ggconv info builtin:blob", None),
        ("render", f"ggconv render builtin:blob --views 2 --out {o}/render.png", "render.png"),
        (
            "eigen",
            f"ggconv eigen builtin:blob --out {o}/eigen --overwrite",
            "eigen/eigenfunctions.png",
        ),
        (
            "render-field",
            f"ggconv render builtin:blob --field {o}/eigen/eigenfunctions.npy --columns 1 2 3 "
            f"--colorbar --out {o}/render-field.png",
            "render-field.png",
        ),
        (
            "reconstruct",
            f"ggconv reconstruct builtin:blob --ne 8 50 --epochs 200 --out {o}/reconstruct --overwrite",
            "reconstruct/reconstructions.png",
        ),
        (
            "cmodes",
            f"ggconv cmodes builtin:blob --ne 8 --p 0.5 --epochs 300 --out {o}/cmodes --overwrite",
            "cmodes/modes.png",
        ),
        ("noise", f"ggconv noise builtin:blob --level 0.3 --seed 1 --out {o}/scans/blob.obj", None),
        (
            "denoise",
            f"ggconv denoise {o}/scans/blob.obj --clean builtin:blob --out {o}/denoise --overwrite",
            "denoise/denoise.png",
        ),
        (
            "denoise-ggnn",
            f"ggconv denoise {o}/scans/blob.obj --method ggnn --clean builtin:blob "
            f"--out {o}/denoise-ggnn --overwrite",
            None,
        ),
        (
            "denoise-learned",
            f"ggconv denoise {o}/scans/blob.obj --method learned --clean builtin:blob "
            f"--out {o}/denoise-learned --overwrite",
            None,
        ),
        (
            "denoise-train-learned",
            f"ggconv denoise-train builtin:box builtin:torus --steps 20 --model {o}/filter.safetensors",
            None,
        ),
        (
            "denoise-train",
            f"ggconv denoise-train builtin:sphere builtin:torus --copies 20 --levels 0.1:0.5 "
            f"--epochs 10 --model {o}/denoiser.safetensors",
            None,
        ),
        (
            "denoise-model",
            f"ggconv denoise {o}/scans/blob.obj --model {o}/denoiser.safetensors --clean builtin:blob "
            f"--out {o}/denoise-model --overwrite",
            None,
        ),
        (
            "field-data",
            f"ggconv field-data {SPOT}/spot_triangulated.obj --texture {SPOT}/spot_texture.png "
            f"--split 20:5:5 --size 128x128 --out {o}/spot-views",
            None,
        ),
        (
            "field",
            f"ggconv field {o}/spot-views --embedding ggnn --ne 25 --epochs 20 --out {o}/field --overwrite",
            "field/test_grid.png",
        ),
        ("noise-torus", f"ggconv noise builtin:torus --level 0.3 --seed 2 --out {o}/scans/torus.obj", None),
        ("batch", f"ggconv batch denoise {o}/scans --out {o}/batch", None),
        ("view", f"ggconv view {o}/eigen --out {o}/eigen.html", None),
    ]


def save_picture(source: Path, name: str) -> None:
    from PIL import Image

    image = Image.open(source)
    if image.width > 900:
        image = image.resize((900, round(image.height * 900 / image.width)), Image.LANCZOS)
    IMG.mkdir(parents=True, exist_ok=True)
    image.save(IMG / f"{name}.png", optimize=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", nargs="+", default=None, help="example names (default: all)")
    parser.add_argument("--out", type=Path, default=ROOT / "ggconv-out" / "docs-examples")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    for name, command, picture in examples(args.out):
        if args.only and name not in args.only:
            continue
        if str(SPOT) in command and not SPOT.is_dir():
            print(f"## {name}: skipped ({SPOT} is absent)\n")
            continue
        print(f"## {name}\n$ {command}", flush=True)
        start = time.perf_counter()
        proc = subprocess.run(shlex.split(command), capture_output=True, text=True)
        print(proc.stdout + proc.stderr, end="")
        print(f"[{time.perf_counter() - start:.1f} s, exit {proc.returncode}]\n", flush=True)
        if proc.returncode != 0:
            sys.exit(f"error: example {name} failed")
        if picture:
            save_picture(args.out / picture, name)


if __name__ == "__main__":
    main()

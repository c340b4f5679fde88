"""Do two commits compute the same figures? Quick runs of every task, fingerprinted.

    python benchmarks/robustness/same_figures.py [--src DIR] [--json OUT.json]
    python benchmarks/robustness/same_figures.py --compare A.json B.json [--record]

A reorganization (issue 15's mesh and render packages and renamed parameters, issue 30's layers of
library, workflows and command line) must change no result. This script runs, with the sources in
``--src`` (default: this checkout's src/), the commands whose figures RESULTS.md records, on small
inputs, one thread: ``ggconv denoise`` with its defaults on every shared noisy/clean folder (the
default method's MAD, the figure of the denoising tables), ``eigen`` and ``cmodes`` on the built-in
blob (30 iterations), ``render`` of the blob, Task D's ``lbo`` embedding of spot, and the robust
and clamped-cotangent operators of bunny2503. Each output is reduced to a SHA-256 of its bytes (the
denoised OBJ, the eigenfunctions and modes, the PNG, the arrays) beside its headline figure.
``--compare`` puts two such files side by side; ``--record`` writes the comparison into
RESULTS.md (section same-figures).
"""

from __future__ import annotations

import argparse
import datetime
import hashlib
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/: the shared helpers
from _results import add_output_arguments, code_commit, command_line, finish  # noqa: E402  (benchmarks/ is on sys.path)

ROOT = Path(__file__).resolve().parents[2]
SHARED = ROOT.parent / "shared" / "meshes"


def _sha(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()[:16]


def _ggconv(src: Path, *args: str) -> None:
    env = dict(
        os.environ,
        PYTHONPATH=str(src),
        OMP_NUM_THREADS="1",
        MKL_NUM_THREADS="1",
        GGCONV_CACHE_DIR=tempfile.mkdtemp(),
    )
    proc = subprocess.run([sys.executable, "-m", "ggconv", *args], env=env, capture_output=True, text=True)
    if proc.returncode != 0:
        raise SystemExit(f"error: ggconv {' '.join(args)} failed: {proc.stderr.strip()}")


_PYTHON_PART = r"""
import hashlib, json, sys
import numpy as np
from ggconv import build_operators, load_mesh
from ggconv.operators import WEIGHT_KINDS
from ggconv.tasks.field import lbo_eigenfunctions
def sha(a): return hashlib.sha256(np.ascontiguousarray(a).tobytes()).hexdigest()[:16]
shared = sys.argv[1]
out = {}
mesh = load_mesh(shared + "/common/bunny2503.obj")
clamped = "cotan-clamped" if "cotan-clamped" in WEIGHT_KINDS else "cotan"   # before issue 15: "cotan" clamped
for label, kind in (("operators robust", "robust"), ("operators cotan clamped", clamped)):
    ops = build_operators(mesh, kind, cache=False)
    out[label] = {"sha": sha(ops.laplacian.data) + sha(ops.mass), "figure": f"||L|| <= {ops.norm_bound:.6f}"}
spot = load_mesh(shared + "/spot/spot_triangulated.obj")
values, vectors, _ = lbo_eigenfunctions(spot.vertices, spot.triangles, 25)
out["Task D lbo embedding (spot, 25)"] = {"sha": sha(values) + sha(vectors), "figure": f"lambda_25 {values[-1]:.6g}"}
print(json.dumps(out))
"""


def fingerprints(src: Path) -> dict:
    rows: dict[str, dict] = {}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for folder in sorted(p for p in (SHARED / "denoise").iterdir() if (p / "noisy.obj").exists()):
            out = tmp / f"denoise-{folder.name}"
            _ggconv(
                src,
                "denoise",
                str(folder / "noisy.obj"),
                "--clean",
                str(folder / "clean.obj"),
                "--out",
                str(out),
                "--no-pictures",
                "--quiet",
            )
            mad = json.loads((out / "metrics.json").read_text())["MAD"]
            rows[f"denoise {folder.name}"] = {"sha": _sha(out / "denoised.obj"), "figure": f"MAD {mad:.4f}"}
        _ggconv(
            src,
            "eigen",
            "builtin:blob",
            "--epochs",
            "30",
            "--out",
            str(tmp / "eigen"),
            "--no-pictures",
            "--quiet",
        )
        m = json.loads((tmp / "eigen" / "metrics.json").read_text())
        rows["eigen blob, 30 iterations"] = {
            "sha": _sha(tmp / "eigen" / "eigenfunctions.npy"),
            "figure": f"ER {m['ER']:.4e}",
        }
        _ggconv(
            src,
            "cmodes",
            "builtin:blob",
            "--ne",
            "8",
            "--p",
            "0.5",
            "--epochs",
            "30",
            "--out",
            str(tmp / "cmodes"),
            "--no-pictures",
            "--quiet",
        )
        m = json.loads((tmp / "cmodes" / "metrics.json").read_text())
        rows["cmodes blob p 0.5, 30 epochs"] = {
            "sha": _sha(tmp / "cmodes" / "modes.npy"),
            "figure": f"SR {m['SR']['mean']:.4e}",
        }
        _ggconv(src, "render", "builtin:blob", "--out", str(tmp / "blob.png"))
        rows["render blob"] = {"sha": _sha(tmp / "blob.png"), "figure": ""}
    env = dict(os.environ, PYTHONPATH=str(src), OMP_NUM_THREADS="1", GGCONV_CACHE_DIR=tempfile.mkdtemp())
    proc = subprocess.run(
        [sys.executable, "-c", _PYTHON_PART, str(SHARED)], env=env, capture_output=True, text=True, check=True
    )
    rows.update(json.loads(proc.stdout))
    return rows


def compare(a: dict, b: dict, names: tuple[str, str]) -> str:
    lines = [f"| run | {names[0]} | {names[1]} | same bytes |", "|---|---|---|---|"]
    same = 0
    for key in a["rows"]:
        ra, rb = a["rows"][key], b["rows"].get(key, {})
        equal = ra.get("sha") == rb.get("sha")
        same += equal
        lines.append(
            f"| {key} | {ra['figure']} `{ra['sha']}` | {rb.get('figure', '–')} `{rb.get('sha', '–')}` | "
            f"{'yes' if equal else '**no**'} |"
        )
    lines.append(f"\n{same} of {len(a['rows'])} outputs identical byte for byte.")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--src", type=Path, default=ROOT / "src", help="the sources to run (a src/ folder)")
    parser.add_argument("--compare", nargs=2, type=Path, metavar=("A.json", "B.json"))
    add_output_arguments(parser, json_help="write the fingerprints here")
    args = parser.parse_args()
    if args.compare:
        a, b = (json.loads(p.read_text()) for p in args.compare)
        text = (
            f"Command: `{command_line('--src SRC --json X.json')}` at each commit, then "
            f"`{command_line('--compare A.json B.json' + (' --record' if args.record else ''))}`  \n"
            f"Commits: {a['commit']} (before) and {b['commit']}  \n"
            f"Date: {datetime.date.today().isoformat()}  \n\n"
            + __doc__.split("\n\n")[2].strip()
            + "\n\n"
            + compare(a, b, (a["commit"], b["commit"]))
        )
        finish(args, "same-figures", "The same figures before and after a reorganization", text)
        return
    if not SHARED.is_dir():
        raise SystemExit(f"skipped: {SHARED} is absent (the shared meshes)")
    src = args.src.resolve()
    commit = (
        subprocess.run(
            ["git", "log", "-1", "--format=%h", "--", "."], cwd=src, capture_output=True, text=True
        ).stdout.strip()
        or code_commit()
    )
    result = {"commit": commit, "rows": fingerprints(src)}
    for key, row in result["rows"].items():
        print(f"{key:40s} {row['figure']:24s} {row['sha']}")
    if args.json:
        args.json.write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()

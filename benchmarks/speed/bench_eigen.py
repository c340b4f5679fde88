"""Task A against the solvers a user has: ggconv per mesh, the pretrained model, its refinement,
eigsh shift-invert and LOBPCG + AMG, side by side on meshes in no training or tuning set.

    python benchmarks/speed/bench_eigen.py [--meshes stanford-bunny camelhead lion] [--levels 2]
        [--refine 10] [--record]

Meshes: ``--meshes`` from ../shared/meshes/common/ (none is in the spectral tuning set of
search_spectral.py / search_solved.py or in the training set of train_eigen_default.py), and
``--levels``: stanford-bunny subdivided k times as benchmarks/speed/bench_scale.py builds it
(level 2: 556k vertices, level 3: 2.2M). Each method runs in a fresh process after the mesh and
its operators are loaded (not timed: the same for every method), 2 threads, and reports its seconds
and the process's peak memory:

* command: the whole default ``ggconv eigen MESH --no-pictures`` as a user runs it (loading,
  operators, training, the Lanczos baseline, the outputs): its wall seconds and peak memory (not on
  the subdivided bunnies);
* per-mesh: that command's training alone (``train_spectral`` with eigen's defaults);
* pretrained: ``--model default``, one forward pass and Rayleigh–Ritz;
* pretrained + refine: then ``--refine N`` LOBPCG iterations with the AMG preconditioner;
* eigsh: the Lanczos baseline ``ggconv eigen`` reports (shift-invert, SuperLU);
* LOBPCG + AMG: the same refinement from a random block of n_f = 30 columns, up to 500 iterations,
  tolerance 1e-8 (scipy's lobpcg with pyamg's smoothed aggregation).

Span loss ``1 - ||Φᵀ X||²_F / 15`` and the largest relative error of the eigenvalues 2..15 are
against eigsh's pairs. ``--record`` writes the section ``eigen-transfer``.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/: the shared helpers
sys.path.insert(0, str(Path(__file__).resolve().parent))
from _results import add_output_arguments, finish, header  # noqa: E402  (benchmarks/ is on sys.path)

ROOT = Path(__file__).resolve().parents[2]
COMMON = ROOT.parent / "shared" / "meshes" / "common"
NE = 15
METHODS = ("command", "per-mesh", "pretrained", "pretrained+refine", "eigsh", "lobpcg-amg")


def _mesh_path(name: str, work: Path) -> Path:
    if name.startswith("bunny-sub"):
        from bench_scale import _mesh_file

        return _mesh_file(int(name.removeprefix("bunny-sub")), work)
    matches = sorted(COMMON.glob(f"{name}.*"))
    if not matches:
        sys.exit(f"error: no mesh {name} in {COMMON}")
    return matches[0]


def _worker(path: str, method: str, work: str, refine_n: int) -> dict:
    """One method on one mesh, in this (fresh) process."""
    import numpy as np
    import torch

    from ggconv import build_operators, load_mesh, metrics
    from ggconv.baselines.lanczos import lanczos_eigenpairs
    from ggconv.eigen_model import load_pretrained, predict, refine, span_loss
    from ggconv.spectral import SpectralConfig, train_spectral
    from ggconv.spectral_config import EIGEN_EPOCHS
    from ggconv.tasks.eigen import DEFAULT_LAYER, sggc_layer

    torch.set_num_threads(2)
    mesh = load_mesh(path)
    ops = build_operators(mesh)
    reference = Path(work) / f"{Path(path).stem}-eigsh.npz"
    t0 = time.perf_counter()
    extra: dict = {}
    if method == "eigsh":
        pairs = lanczos_eigenpairs(ops.laplacian, NE)
        seconds = time.perf_counter() - t0
        np.savez(reference, values=pairs.values, vectors=pairs.vectors)
        basis, values = pairs.vectors, pairs.values
    elif method == "per-mesh":
        config = SpectralConfig(ne=NE, loss="trace", epochs=EIGEN_EPOCHS[DEFAULT_LAYER])
        run = train_spectral(mesh.vertices, ops, config, sggc_layer(DEFAULT_LAYER), progress=False)
        seconds = time.perf_counter() - t0
        basis = run.basis
    elif method.startswith("pretrained"):
        model, config, _ = load_pretrained("default")
        _, basis = predict(model, config, mesh.vertices, ops)
        extra["network_seconds"] = time.perf_counter() - t0
        if method == "pretrained+refine":
            refined = refine(basis, ops.laplacian, None, NE, refine_n)
            basis, extra["iterations"] = refined.basis, refined.iterations
        seconds = time.perf_counter() - t0
    else:  # lobpcg-amg from a random block
        start = np.random.default_rng(0).standard_normal((mesh.n_vertices, 2 * NE))
        refined = refine(start, ops.laplacian, None, NE, 500, tol=1e-8)
        basis, extra["iterations"] = refined.basis, refined.iterations
        seconds = time.perf_counter() - t0
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    values = np.sort(np.einsum("ij,ij->j", basis, ops.laplacian @ basis))
    row = {
        "method": method,
        "n_vertices": mesh.n_vertices,
        "seconds": seconds,
        "peak_bytes": peak,
        "ER": metrics.er(ops.laplacian, basis),
        "EOR": metrics.eor(basis),
        **extra,
    }
    if reference.exists():
        true = np.load(reference)
        row["span_loss"] = span_loss(basis, true["vectors"])
        row["max_eigenvalue_error"] = float(
            np.max(np.abs(values[1:] - true["values"][1:]) / true["values"][1:])
        )
    return row


def _command(path: Path, work: Path) -> dict:
    """The whole default ``ggconv eigen`` in a fresh process: wall seconds, peak memory, figures."""
    out = work / f"command-{path.stem}"
    t0 = time.perf_counter()
    # GNU time reports the command's own peak (ggconv restarts itself once: the largest of the two)
    command = [sys.executable, "-m", "ggconv", "--threads", "2", "eigen", str(path), "--out", str(out)]
    done = subprocess.run(
        ["/usr/bin/time", "-f", "peak-kb %M", *command, "--overwrite", "--quiet", "--no-pictures"],
        capture_output=True,
        text=True,
    )
    seconds = time.perf_counter() - t0
    if done.returncode != 0:
        return {
            "method": "command",
            "error": done.stderr.strip().splitlines()[-1] if done.stderr else "failed",
        }
    result = json.loads((out / "metrics.json").read_text())
    errors = [e for e in result["ritz_relative_errors"] if e is not None]
    return {
        "method": "command",
        "n_vertices": result["n_vertices"],
        "seconds": seconds,
        "peak_bytes": int(done.stderr.rsplit("peak-kb", 1)[1].split()[0]) * 1024,
        "ER": result["ER"],
        "EOR": result["EOR"],
        "span_loss": result["span_loss"],
        "max_eigenvalue_error": max(errors),
        "nearest": [i + 1 for i in result["nearest_eigen"]["indices"]],
    }


def _run(path: Path, method: str, work: Path, refine_n: int) -> dict:
    here = str(Path(__file__).parent)
    code = (
        f"import json, sys; sys.path.insert(0, {here!r}); import bench_eigen; "
        f"print(json.dumps(bench_eigen._worker({str(path)!r}, {method!r}, {str(work)!r}, {refine_n})))"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    if done.returncode != 0:
        return {"method": method, "error": done.stderr.strip().splitlines()[-1] if done.stderr else "failed"}
    return json.loads(done.stdout.strip().splitlines()[-1])


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--meshes", nargs="*", default=["stanford-bunny", "camelhead", "lion"])
    parser.add_argument("--levels", nargs="*", type=int, default=[2])
    parser.add_argument("--refine", type=int, default=10)
    parser.add_argument("--methods", nargs="+", choices=METHODS, default=list(METHODS))
    parser.add_argument("--work", type=Path, default=ROOT / "ggconv-out" / "bench-eigen")
    add_output_arguments(parser, json_help="write the rows as JSON")
    args = parser.parse_args()
    args.work.mkdir(parents=True, exist_ok=True)
    names = list(args.meshes) + [f"bunny-sub{k}" for k in args.levels]
    rows = []
    for name in names:
        path = _mesh_path(name, args.work)
        order = ["eigsh"] + [m for m in args.methods if m != "eigsh"]  # the reference first
        for method in order:
            if method not in args.methods and method != "eigsh":
                continue
            if method in ("command", "per-mesh") and name.startswith("bunny-sub"):
                continue  # per-mesh training is not the path at these sizes
            row = (
                _command(path, args.work)
                if method == "command"
                else _run(path, method, args.work, args.refine)
            )
            row["mesh"] = name
            rows.append(row)
            print(json.dumps(row), flush=True)
    eigsh = {r["mesh"]: r["seconds"] for r in rows if r["method"] == "eigsh" and "seconds" in r}
    table = [
        "| mesh | n_v | method | span loss | max eigenvalue error 2..15 | ER | EOR | seconds | ÷ eigsh "
        "| peak memory | bytes/vertex |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        if "error" in r:
            table.append(f"| {r['mesh']} | | {r['method']} | failed: {r['error']} | | | | | | | |")
            continue
        label = r["method"] + (f" ({r['iterations']} it.)" if "iterations" in r else "")
        table.append(
            f"| {r['mesh']} | {r['n_vertices']:,} | {label} | {r.get('span_loss', float('nan')):.2e} | "
            f"{r.get('max_eigenvalue_error', float('nan')):.2e} | {r['ER']:.1e} | {r['EOR']:.1e} | {r['seconds']:.1f} | "
            f"{r['seconds'] / eigsh[r['mesh']]:.2f} | {r['peak_bytes'] / 2**30:.2f} GiB | "
            f"{r['peak_bytes'] / r['n_vertices']:,.0f} |"
        )
    text = "\n".join(
        [
            header(),
            "",
            f"Ne = {NE}; each method in a fresh process on 2 threads, after the mesh and its operators "
            "are loaded (not timed); peak memory is the process's (mesh and operators included). "
            f"Refinement: at most {args.refine} LOBPCG iterations. Span loss and errors against eigsh; the "
            "command's against its own Lanczos baseline, its seconds the whole command's wall time (its "
            "nearest eigenvalue indices below the table).",
            "",
            *table,
            "",
            *(
                f"- {r['mesh']}: `ggconv eigen` nearest eigenvalues {r['nearest']}"
                for r in rows
                if "nearest" in r
            ),
        ]
    )
    finish(
        args,
        "eigen-transfer",
        "Task A: ggconv per mesh, pretrained, refined, eigsh, LOBPCG + AMG",
        text,
        rows,
    )


if __name__ == "__main__":
    main()

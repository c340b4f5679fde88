"""Scale: each stage's time and memory on stanford-bunny subdivided 0, 1, 2 (, 3) times.

    python benchmarks/speed/bench_scale.py [--levels 0 1 2] [--epochs 10] [--record]

Level k is ``../shared/meshes/common/stanford-bunny.obj`` subdivided k times
(``trimesh.remesh.subdivide``: 34,834 · 4^k vertices about), written once to a PLY under
``--work``. For each level, in a fresh process (so its peak memory is its own): loading (with
welding), the robust weights, L, the ‖L‖ bound, the Lanczos baseline (first 15), then the
commands as a user runs them — ``ggconv info --json``, ``ggconv eigen --ne 15 --epochs E (10)
--no-pictures`` (its training time per epoch, and the rest of the command: metrics and outputs),
``ggconv denoise --no-pictures`` (the default method), ``ggconv render`` 800x800 — each timed
with its own peak memory, under ``GGCONV_MAX_MEMORY=16G`` (the issue's budget at 2.2M vertices).
Per-vertex times are divided by level 0's from the same run: the issue's target is within 1.5x.
``--record`` writes the section ``scale``.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import resource
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/: the shared helpers
from _results import add_output_arguments, code_commit, header, record_section  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
BUNNY = ROOT.parent / "shared" / "meshes" / "common" / "stanford-bunny.obj"
STAGES = ("load", "weights", "laplacian", "norm_bound", "lanczos15", "adam_epoch")
#: the commands each level runs as a user would
COMMANDS = ("info", "eigen", "denoise", "render")
ADAM_EPOCHS = 5


def _mesh_file(level: int, work: Path) -> Path:
    import numpy as np
    import trimesh

    path = work / f"bunny-sub{level}.ply"
    if not path.exists():
        mesh = trimesh.load(BUNNY, process=False, force="mesh")
        v, f = np.asarray(mesh.vertices), np.asarray(mesh.faces)
        for _ in range(level):
            v, f = trimesh.remesh.subdivide(v, f)
        path.parent.mkdir(parents=True, exist_ok=True)
        trimesh.Trimesh(v, f, process=False).export(path)
    return path


def _stages(path: str) -> dict:
    """In this (fresh) process, started as the command line starts itself: the operator stages one
    by one, then ``eigen``'s training with Adam (one forward and backward per epoch, so the epochs
    of two meshes compare, unlike L-BFGS's, whose line search evaluates a varying number of times),
    and the peak memory after them."""
    from ggconv.baselines.lanczos import lanczos_eigenpairs
    from ggconv.mesh import load_mesh
    from ggconv.operators import build_operators, laplacian_norm_bound, normalized_laplacian, robust_weights
    from ggconv.spectral import SpectralConfig, train_spectral
    from ggconv.tasks.eigen import sggc_layer

    out = {}
    t = time.perf_counter()
    mesh = load_mesh(path)
    out["load"] = time.perf_counter() - t
    t = time.perf_counter()
    w, _ = robust_weights(mesh.vertices, mesh.triangles)
    out["weights"] = time.perf_counter() - t
    t = time.perf_counter()
    lap = normalized_laplacian(0.5 * (w + w.T))
    out["laplacian"] = time.perf_counter() - t
    t = time.perf_counter()
    laplacian_norm_bound(lap)
    out["norm_bound"] = time.perf_counter() - t
    t = time.perf_counter()
    pairs = lanczos_eigenpairs(lap, 15)
    out["lanczos15"] = time.perf_counter() - t
    out["lu_per_vertex"] = pairs.solver.factor_entries / lap.shape[0]  # the fill ggconv._memory estimates
    ops = build_operators(mesh, cache=False)
    config = SpectralConfig(ne=15, epochs=ADAM_EPOCHS, optimizer="adam")
    run = train_spectral(mesh.vertices, ops, config, sggc_layer("sggc-param"), progress=False)
    out["adam_epoch"] = run.result.seconds / ADAM_EPOCHS
    out["n_vertices"] = mesh.n_vertices
    out["peak_gb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20
    return out


def _timed(cmd: list[str], env: dict, work: Path) -> dict:
    """A command in a child process: wall time, its own peak memory (GB, GNU time's %M), stdout."""
    peak_file = work / "peak.txt"
    t = time.perf_counter()
    proc = subprocess.run(
        ["/usr/bin/time", "-f", "%M", "-o", str(peak_file), *cmd], capture_output=True, text=True, env=env
    )
    seconds = time.perf_counter() - t
    peak_kb = float(peak_file.read_text().split()[-1])
    return {
        "seconds": seconds,
        "peak_gb": peak_kb / 2**20,
        "rc": proc.returncode,
        "stdout": proc.stdout,
        "stderr": proc.stderr.strip().splitlines()[-1:] if proc.returncode else [],
    }


def _level(path: Path, epochs: int, work: Path) -> dict:
    from ggconv._startup import command_environment

    # every command and the stage process held to the 16 GiB, whatever the machine has
    # free (the stage process keeps what its earlier stages freed, which the system's free memory,
    # the default limit, then lacks)
    env = {**os.environ, "GGCONV_CACHE_DIR": str(work / "cache-off"), "GGCONV_MAX_MEMORY": "16G"}
    env = command_environment(env) or env  # the stage process starts as the command does
    ggconv = [sys.executable, "-m", "ggconv"]
    stages = json.loads(
        subprocess.run(
            [sys.executable, __file__, "--stages", str(path)],
            capture_output=True,
            text=True,
            check=True,
            env=env,
        ).stdout.splitlines()[-1]
    )
    row = {"stages": stages}
    row["info"] = _timed([*ggconv, "info", str(path), "--json", "--no-cache"], env, work)
    # --overwrite: the previous run's outputs are this benchmark's own
    eigen = _timed(
        [
            *ggconv,
            "eigen",
            str(path),
            "--ne",
            "15",
            "--epochs",
            str(epochs),
            "--no-pictures",
            "--quiet",
            "--out",
            str(work / f"eigen-{path.stem}"),
            "--overwrite",
        ],
        env,
        work,
    )
    match = re.search(r"(\d+) epochs in ([0-9.]+) s", eigen["stdout"])
    eigen["train_seconds"] = float(match.group(2)) if match else None
    metrics_file = work / f"eigen-{path.stem}" / "metrics.json"
    eigen["lanczos_seconds"] = (
        json.loads(metrics_file.read_text())["lanczos"]["seconds"]
        if eigen["rc"] == 0 and metrics_file.exists()
        else None
    )
    row["eigen"] = eigen
    row["denoise"] = _timed(
        [
            *ggconv,
            "denoise",
            str(path),
            "--no-pictures",
            "--out",
            str(work / f"dn-{path.stem}"),
            "--overwrite",
        ],
        env,
        work,
    )
    row["render"] = _timed([*ggconv, "render", str(path), "--out", str(work / f"{path.stem}.png")], env, work)
    return row


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--levels", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--epochs", type=int, default=10, help="eigen training epochs per level (default 10)")
    parser.add_argument("--work", type=Path, default=Path("ggconv-out") / "bench-scale")
    parser.add_argument("--stages", metavar="MESH", help=argparse.SUPPRESS)  # the child process's entry
    add_output_arguments(parser)
    args = parser.parse_args()
    if args.stages:
        print(json.dumps(_stages(args.stages)))
        return
    if not BUNNY.exists():
        raise SystemExit(f"skipped: {BUNNY} is absent")
    commit = code_commit()
    args.work.mkdir(parents=True, exist_ok=True)
    load = os.getloadavg()
    rows = {}
    for level in args.levels:
        path = _mesh_file(level, args.work)
        rows[level] = _level(path, args.epochs, args.work)
        print(
            level,
            json.dumps(
                {
                    k: (v if k == "stages" else {kk: vv for kk, vv in v.items() if kk != "stdout"})
                    for k, v in rows[level].items()
                }
            ),
            flush=True,
        )
    base = rows[min(rows)]
    n0 = base["stages"]["n_vertices"]

    def per_vertex(level, seconds, base_seconds):
        n = rows[level]["stages"]["n_vertices"]
        return (seconds / n) / (base_seconds / n0) if base_seconds and seconds is not None else float("nan")

    head = [
        "| level | vertices | " + " | ".join(STAGES) + " | LU entries per vertex | stages peak GB |",
        "|---" * (len(STAGES) + 4) + "|",
    ]
    cmds = [
        "| level | vertices | info s (GB) | eigen train s/epoch | eigen Lanczos s | eigen rest s | eigen GB | "
        "denoise s (GB) | render s (GB) |",
        "|---" * 9 + "|",
    ]
    ratios = [
        "| level | " + " | ".join(STAGES) + " | info | eigen epoch | denoise | render |",
        "|---" * (len(STAGES) + 5) + "|",
    ]
    for level, row in rows.items():
        st, e = row["stages"], row["eigen"]
        epoch = e["train_seconds"] / args.epochs if e["train_seconds"] is not None else None
        head.append(
            f"| {level} | {st['n_vertices']:,} | "
            + " | ".join(f"{st[s]:.2f}" for s in STAGES)
            + f" | {st['lu_per_vertex']:.0f} | {st['peak_gb']:.2f} |"
        )
        lanczos = e["lanczos_seconds"] if e["lanczos_seconds"] is not None else float("nan")
        rest = e["seconds"] - e["train_seconds"] - lanczos if e["train_seconds"] is not None else float("nan")
        cmds.append(
            f"| {level} | {st['n_vertices']:,} | {row['info']['seconds']:.1f} ({row['info']['peak_gb']:.2f}) | "
            f"{epoch if epoch is not None else float('nan'):.3f} | {lanczos:.1f} | {rest:.1f} | {e['peak_gb']:.2f} | "
            f"{row['denoise']['seconds']:.1f} ({row['denoise']['peak_gb']:.2f}) | "
            f"{row['render']['seconds']:.1f} ({row['render']['peak_gb']:.2f}) |"
            + (
                ""
                if all(row[c]["rc"] == 0 for c in COMMANDS)
                else " failed: " + "; ".join(f"{c}: {row[c]['stderr']}" for c in COMMANDS if row[c]["rc"])
            )
        )
        b_epoch = base["eigen"]["train_seconds"] / args.epochs if base["eigen"]["train_seconds"] else None
        ratios.append(
            f"| {level} | "
            + " | ".join(f"{per_vertex(level, st[s], base['stages'][s]):.2f}" for s in STAGES)
            + f" | {per_vertex(level, row['info']['seconds'], base['info']['seconds']):.2f} | "
            f"{per_vertex(level, epoch, b_epoch):.2f} | "
            f"{per_vertex(level, row['denoise']['seconds'], base['denoise']['seconds']):.2f} | "
            f"{per_vertex(level, row['render']['seconds'], base['render']['seconds']):.2f} |"
        )
    text = "\n".join(
        [
            header(
                f"--levels {' '.join(map(str, args.levels))} --epochs {args.epochs} --record",
                commit=commit,
                machine_note=f"; load average at the start {load[0]:.2f}, {load[1]:.2f}, {load[2]:.2f}",
            ),
            "",
            "stanford-bunny subdivided `level` times (trimesh.remesh.subdivide). Operator stages in seconds, in one "
            "fresh process per level (its peak memory):",
            "",
            *head,
            "",
            "The commands as a user runs them (wall seconds, peak GB of the child; no operator cache; eigen with "
            f"--ne 15 --epochs {args.epochs} --no-pictures, its training time (L-BFGS) divided by the epochs, its Lanczos "
            "baseline's seconds (metrics.json), 'rest' = the command minus both: start-up, loading, operators, metrics, "
            "files; denoise with its defaults; render 800x800):",
            "",
            *cmds,
            "",
            "Time per vertex relative to level 0 (the issue's target: within 1.5x at 556k):",
            "",
            *ratios,
        ]
    )
    print(text)
    failed = [f"level {level} {c}" for level, row in rows.items() for c in COMMANDS if row[c]["rc"]]
    if args.record and failed:
        raise SystemExit(f"not recorded: {', '.join(failed)} failed (see the table above)")
    if args.record:
        record_section("scale", "Scale: stages and commands on subdivided bunnies (issue 13)", text)


if __name__ == "__main__":
    main()

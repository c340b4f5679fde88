"""Load: two training commands at once, and one batch of many small meshes.

    python benchmarks/speed/bench_load.py [--mesh PATH] [--variants default spin one-thread] [--epochs E]
        [--repeats 3] [--meshes 200] [--record]

Two at once: ``ggconv eigen MESH --no-pictures`` (stanford-bunny by default; ``--epochs E`` where
given) alone, then two copies started together; each copy's wall time over the alone time (the
issue's target: within 2.5x). A cycle runs every variant in turn, alone and then two at once, and
``--repeats`` cycles give each figure as the median of its repeats: this machine's speed drifts
by more than the effects measured over the half hour a run takes (in one run, ``--threads 1``
alone took 232 s and its two copies at once 203 and 211 s right after), so the variants are
interleaved rather than run one after another. The variants are the environment the
commands run under:

* ``default`` — as a user starts them;
* ``spin`` — ``OMP_WAIT_POLICY=ACTIVE``: OpenMP threads spin while they wait for work (before
  ggconv set the passive policy, ``ggconv._startup``, they spun for libgomp's default 300,000
  iterations, which no setting restores once the command sets its policy);
* ``spin-10k``, ``spin-100k`` — a spin of 10,000 or 100,000 iterations, then a sleep
  (``GOMP_SPINCOUNT``);
* ``one-thread`` — ``ggconv --threads 1``.

A batch: ``ggconv batch eigen FOLDER --epochs 50 --no-pictures`` over ``--meshes`` built-in shapes
at several sizes (written to a temporary folder), with ``--jobs 2`` and then on a two-worker Dask
``LocalCluster``: the manifest's rows, the batch parent's peak resident memory (this process runs
``run_batch`` itself: its ``ru_maxrss``) after a quarter of the meshes and after all of them, and
the time of a rerun that skips every mesh (the command line, from its start). ``--record`` writes
section ``load``.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/: the shared helpers
from _results import add_output_arguments, code_commit, finish, header  # noqa: E402  (benchmarks/ is on sys.path)

ROOT = Path(__file__).resolve().parents[2]
BUNNY = ROOT.parent / "shared" / "meshes" / "common" / "stanford-bunny.obj"
VARIANTS = {
    "default": ({}, []),
    "spin": ({"OMP_WAIT_POLICY": "ACTIVE"}, []),
    "spin-10k": ({"OMP_WAIT_POLICY": "ACTIVE", "GOMP_SPINCOUNT": "10000"}, []),
    "spin-100k": ({"OMP_WAIT_POLICY": "ACTIVE", "GOMP_SPINCOUNT": "100000"}, []),
    "one-thread": ({}, ["--threads", "1"]),
}


def _env(extra: dict) -> dict:
    env = {
        k: v
        for k, v in os.environ.items()
        if k not in ("OMP_WAIT_POLICY", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
    }
    return {**env, "PYTHONPATH": str(ROOT / "src") + os.pathsep + env.get("PYTHONPATH", ""), **extra}


def _eigen(mesh: Path, out: Path, variant: str, epochs: int | None) -> subprocess.Popen:
    extra, flags = VARIANTS[variant]
    more = ["--epochs", str(epochs)] if epochs else []
    return subprocess.Popen(
        [
            sys.executable,
            "-m",
            "ggconv",
            *flags,
            "eigen",
            str(mesh),
            *more,
            "--no-pictures",
            "--quiet",
            "--overwrite",
            "--out",
            str(out),
        ],
        env=_env(extra),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )


def _timed(procs: list[subprocess.Popen]) -> list[float]:
    t0, ended = time.perf_counter(), {}
    while len(ended) < len(procs):
        for i, proc in enumerate(procs):
            if i not in ended and proc.poll() is not None:
                ended[i] = time.perf_counter() - t0
                if proc.returncode != 0:
                    raise RuntimeError(f"eigen failed: {proc.stderr.read()}")
        time.sleep(0.05)
    return [ended[i] for i in range(len(procs))]


def two_at_once(mesh: Path, variants: list[str], work: Path, epochs: int | None, repeats: int) -> list[dict]:
    """Per variant: the median alone time, the median of each cycle's slower copy, their ratio."""
    import statistics

    runs: dict[str, dict[str, list]] = {v: {"alone": [], "together": []} for v in variants}
    for cycle in range(repeats):
        for variant in variants:
            (alone,) = _timed([_eigen(mesh, work / f"{variant}-alone", variant, epochs)])
            together = _timed([_eigen(mesh, work / f"{variant}-{i}", variant, epochs) for i in range(2)])
            runs[variant]["alone"].append(alone)
            runs[variant]["together"].append(together)
            print(
                json.dumps({"cycle": cycle, "variant": variant, "alone_s": alone, "together_s": together}),
                flush=True,
            )
    rows = []
    for variant, r in runs.items():
        alone, slower = statistics.median(r["alone"]), statistics.median(max(t) for t in r["together"])
        rows.append(
            {"variant": variant, "alone_s": alone, "together_s": slower, "ratio": slower / alone, **r}
        )
    return rows


def write_meshes(folder: Path, count: int) -> Path:
    """``count`` built-in shapes at several sizes (42 to 2,562 vertices) as OBJ files."""
    from ggconv.mesh import make_blob, make_grid, make_sphere, make_torus, write_obj

    makers = [
        lambda i: make_sphere(1 + i % 3),
        lambda i: make_torus(12 + 2 * (i % 5), 6 + i % 4),
        lambda i: make_grid(6 + i % 7, 6 + i % 5),
        lambda i: make_blob(1 + i % 3),
    ]
    folder.mkdir(parents=True, exist_ok=True)
    for i in range(count):
        mesh = makers[i % len(makers)](i)
        write_obj(folder / f"mesh{i:03d}.obj", mesh.vertices_input_frame(), mesh.polygons)
    return folder


def _peak_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def one_batch(folder: Path, out: Path, where: dict, count: int) -> dict:
    """The batch in this process (a quarter of the meshes, then all): rows, peak memory, times;
    then the command line's rerun, which skips them all."""
    from ggconv.cli.batch import read_manifest, run_batch

    flags = ["--epochs", "50", "--no-pictures", "--quiet"]
    meshes = sorted(folder.glob("*.obj"))
    t0 = time.perf_counter()
    first = run_batch("eigen", meshes[: count // 4], out, flags, progress=False, **where)
    quarter = _peak_mib()
    rest = run_batch("eigen", meshes, out, flags, progress=False, **where)
    seconds = time.perf_counter() - t0
    whole = _peak_mib()
    argv = [sys.executable, "-m", "ggconv", "batch", "eigen", str(folder), "--out", str(out), *flags]
    if "scheduler" in where:
        argv += ["--scheduler", where["scheduler"]]
    t1 = time.perf_counter()
    rerun = subprocess.run(argv, env=_env({}), capture_output=True, text=True)
    rerun_s = time.perf_counter() - t1
    manifest = read_manifest(out)
    return {
        "meshes": count,
        "ok": first["ok"] + rest["ok"],
        "errors": first["error"] + rest["error"],
        "manifest_rows": len(manifest),
        "manifest_ok": sum(r["status"] == "ok" for r in manifest.values()),
        "seconds": seconds,
        "peak_mib_quarter": quarter,
        "peak_mib_all": whole,
        "rerun_s": rerun_s,
        "rerun_skipped": f"{count} already done" in rerun.stdout,
        "rerun_exit": rerun.returncode,
    }


def batches(count: int, work: Path) -> list[dict]:
    folder = write_meshes(work / "meshes", count)
    rows = [{"where": "--jobs 2", **one_batch(folder, work / "local", {"jobs": 2}, count)}]
    print(json.dumps(rows[-1]), flush=True)
    from distributed import LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        rows.append(
            {
                "where": "Dask LocalCluster (2 workers)",
                **one_batch(folder, work / "dask", {"scheduler": cluster.scheduler_address}, count),
            }
        )
    print(json.dumps(rows[-1]), flush=True)
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mesh", type=Path, default=BUNNY)
    parser.add_argument(
        "--variants", nargs="*", choices=tuple(VARIANTS), default=["default", "spin", "one-thread"]
    )
    parser.add_argument("--epochs", type=int, default=None, help="eigen's --epochs (default: eigen's own)")
    parser.add_argument("--repeats", type=int, default=3, help="cycles over the variants (default 3)")
    parser.add_argument(
        "--meshes", type=int, default=200, help="meshes in the batch (default 200; 0: no batch)"
    )
    add_output_arguments(parser)
    args = parser.parse_args()
    commit = code_commit()
    with tempfile.TemporaryDirectory(prefix="ggconv-load-") as tmp:
        work = Path(tmp)
        pairs = (
            two_at_once(args.mesh, args.variants, work, args.epochs, args.repeats) if args.variants else []
        )
        runs = batches(args.meshes, work) if args.meshes else []
    variants = " ".join(args.variants)
    epochs = f" --epochs {args.epochs}" if args.epochs else ""
    text = (
        header(
            f"--mesh {args.mesh.name} --variants {variants}{epochs} --repeats {args.repeats} "
            f"--meshes {args.meshes}{' --record' if args.record else ''}",
            commit=commit,
        )
        + "\n\n"
    )
    if pairs:
        text += (
            f"Two `ggconv eigen {args.mesh.name}{epochs} --no-pictures` started together, against one alone "
            f"(medians of {args.repeats} interleaved cycles; target: each within 2.5x):\n\n"
            "| variant | alone (s) | two at once, the slower (s) | ratio | target | every run: alone; together |\n"
            "|---|---|---|---|---|---|\n"
            + "".join(
                f"| {r['variant']} | {r['alone_s']:.1f} | {r['together_s']:.1f} | {r['ratio']:.2f}x | "
                f"{'met' if r['ratio'] <= 2.5 else 'not met'} | "
                f"{', '.join(f'{a:.0f}' for a in r['alone'])}; "
                f"{', '.join('/'.join(f'{t:.0f}' for t in pair) for pair in r['together'])} |\n"
                for r in pairs
            )
            + "\n"
        )
    if runs:
        text += (
            "`ggconv batch eigen FOLDER --epochs 50 --no-pictures` over the built-in shapes at several sizes "
            "(the batch parent's peak resident memory after a quarter of the meshes and after all):\n\n"
            "| where | meshes | ok | manifest rows | seconds | parent peak, 1/4 (MiB) | parent peak, all (MiB) | "
            "rerun skipping all (s) |\n|---|---|---|---|---|---|---|---|\n"
            + "".join(
                f"| {r['where']} | {r['meshes']} | {r['ok']} | {r['manifest_rows']} | {r['seconds']:.0f} | "
                f"{r['peak_mib_quarter']:.0f} | {r['peak_mib_all']:.0f} | {r['rerun_s']:.1f}"
                f"{'' if r['rerun_skipped'] else ' (did not skip)'} |\n"
                for r in runs
            )
        )
    finish(args, "load", "Load: two training commands at once, and a batch of many meshes (issue 29)", text)


if __name__ == "__main__":
    main()

"""Task E benchmark: MAD of every denoiser on every folder of ../shared/meshes/denoise.

    python benchmarks/reproduction/bench_denoise.py [--meshes NAME ...] [--epochs 2000] [--mi-copies 100]
        [--mi-epochs 50] [--no-mi] [--jobs 1] [--keep DIR] [--record]
    python benchmarks/reproduction/bench_denoise.py --speed [--record]

Per folder: MAD (degrees, against clean.obj, docs/paper.md#frame) of the noisy input and of

* ``ggconv denoise NOISY`` with its defaults (``eggc-normals``: E-GGC on the face normals);
* ``--eggc-smooth 0`` (the E-GGC normal filter alone, without the finish that ``auto`` picks);
* ``--method ggnn`` (the single-instance G-GNN with its defaults, p = 1.1) and ``--preset paper``
  (the paper's literal λ, p and learning rate);
* the multiple-instance G-GNN: ``ggconv denoise-train clean.obj`` (``--mi-copies`` noisy copies
  (58), levels uniform in 0.1:0.5, ``--mi-epochs``), then ``ggconv denoise noisy.obj --model``
  — the same code path (``run_denoise``): operators and frame from the noisy mesh only;
* Taubin, bilateral, and the published results stored in ``peers/``;

each with its time in seconds (single instance: the whole training; multiple instance: the
inference, training time in its own column). No run looks at clean.obj except to be measured
(and, for the multiple instance, to make its training copies, the paper's protocol). The folders
are split once into a tuning set and an evaluation set (benchmarks/_denoise_sets.py): the table
marks each row's set and gives the means of each set apart.
``--record`` writes the table between ``<!-- denoise:begin/end -->`` in RESULTS.md. Each
finished folder is kept under ``--keep/<commit of src/>/`` and skipped when the command is rerun
(the full run takes hours); rows carry that commit, and ``--record`` refuses uncommitted code or
rows of another commit, so a table never mixes code versions. Rows finished so far are committed
under ``benchmarks/kept/bench-denoise/<commit>/`` (a sitting's machine does not outlive it):
``--keep benchmarks/kept/bench-denoise`` in a worktree at that commit continues them.
``--speed``: the speed target, ``ggconv denoise`` on ``dmp-dragon`` with its defaults (the whole
command), timed against 60 s, and the single-instance G-GNN (2000 epochs), all the machine's
cores, the load average beside them (``<!-- denoise-speed:begin/end -->``).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/: the shared helpers
from _denoise_sets import split_of  # noqa: E402  (benchmarks/ is on sys.path)
from _results import add_output_arguments, code_commit, finish, header, run_jobs  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
DATA = ROOT.parent / "shared" / "meshes" / "denoise"
PUBLISHED = {
    ("tgv-fandisk", "tgv"): 2.07,
    ("tgv-block", "tgv"): 2.85,
    ("gcnd-fandisk-n6", "gcn-denoiser"): 3.95,
}


#: the single-instance columns: (row key, header, DenoiseConfig of the run)
SINGLE = [
    ("ggnn", "`--method ggnn` (defaults, p = 1.1)", lambda c: c),
    ("ggnn_paper", "`--preset paper`", lambda c: c.paper(epochs=c.epochs)),
]


def _folder(job) -> dict:
    folder, epochs, mi_copies, mi_epochs, threads, keep, commit = job
    import tempfile

    import torch

    torch.set_num_threads(threads)
    from ggconv import build_operators, load_mesh, metrics
    from ggconv import denoise as dn
    from ggconv.baselines.denoise import bilateral, taubin
    from ggconv.tasks import denoise as tasks_denoise

    mesh = load_mesh(folder / "noisy.obj")
    clean, _ = tasks_denoise.load_reference(mesh, folder / "clean.obj")
    tri = mesh.triangles
    ops = build_operators(mesh)
    row = {
        "mesh": folder.name,
        "set": split_of(folder.name),
        "commit": commit,
        "n_vertices": mesh.n_vertices,
        "noisy": metrics.mad(mesh.vertices, clean, tri),
    }

    def timed(name, fn):
        t0 = time.perf_counter()
        out = fn()
        row[name] = metrics.mad(out, clean, tri)
        row[name + "_s"] = time.perf_counter() - t0

    base = dn.DenoiseConfig(epochs=epochs)
    for key, _, config_of in SINGLE:
        timed(key, lambda: dn.denoise_ggnn(mesh, ops, config_of(base), progress=False).vertices)
    if mi_copies:
        model = Path(keep) / f"{folder.name}-mi{mi_copies}x{mi_epochs}.safetensors"
        trained = tasks_denoise.run_denoise_train(
            [load_mesh(folder / "clean.obj")],
            tasks_denoise.DenoiseTrainConfig(
                replace(base, epochs=mi_epochs), copies=mi_copies, test_copies=0
            ),
            model,
            progress=False,
        ).record
        row["ggnn_mi_train_s"] = trained["train_seconds"]
        with tempfile.TemporaryDirectory() as out:  # what `ggconv denoise noisy.obj --model` runs
            record = tasks_denoise.run_denoise(
                mesh,
                None,
                tasks_denoise.DenoiseRun("ggnn"),
                Path(out),
                model=tasks_denoise.load_denoiser(model, mesh),
                reference=tasks_denoise.load_reference(mesh, folder / "clean.obj"),
                pictures=False,
                progress=False,
            ).record
        row["ggnn_mi"], row["ggnn_mi_s"] = record["MAD"], record["seconds"]
    timed("eggc_normals", lambda: dn.filter_normals_eggc(mesh.vertices, tri, dn.NormalFilterConfig()))
    timed("eggc_filter", lambda: dn.filter_normals_eggc(mesh.vertices, tri, dn.NormalFilterConfig(smooth=0)))
    timed("taubin", lambda: taubin(mesh.vertices, tri))
    timed("bilateral", lambda: bilateral(mesh.vertices, tri))
    peers = {}
    for path in sorted((folder / "peers").glob("*.obj")) if (folder / "peers").is_dir() else []:
        peer = load_mesh(path)
        peers[path.stem] = metrics.mad(mesh.to_normalized_frame(peer.vertices_input_frame()), clean, tri)
    row["peers"] = peers
    return row


def _speed(args) -> str:
    """The issue-12 target: ``ggconv denoise`` on dmp-dragon with its defaults within 60 s (the
    whole command: load, operators, the method, the files), and the single-instance G-GNN."""
    import tempfile

    import torch

    from ggconv import build_operators, load_mesh, metrics
    from ggconv import denoise as dn
    from ggconv.tasks import denoise as tasks_denoise

    folder = DATA / "dmp-dragon"
    load_before = os.getloadavg()
    with tempfile.TemporaryDirectory() as out:
        t0 = time.perf_counter()  # what the command runs: load, the method, the files
        noisy = load_mesh(folder / "noisy.obj")
        record = tasks_denoise.run_denoise(
            noisy,
            None,
            tasks_denoise.DenoiseRun(),
            Path(out),
            reference=tasks_denoise.load_reference(noisy, folder / "clean.obj"),
            progress=False,
        ).record
        command_seconds = time.perf_counter() - t0
    mesh = load_mesh(folder / "noisy.obj")
    ops = build_operators(mesh)
    t0 = time.perf_counter()
    run = dn.denoise_ggnn(mesh, ops, dn.DenoiseConfig(epochs=args.epochs), progress=False)
    seconds = time.perf_counter() - t0
    clean, _ = tasks_denoise.load_reference(mesh, folder / "clean.obj")
    mad, mad_noisy = (
        metrics.mad(run.vertices, clean, mesh.triangles),
        metrics.mad(mesh.vertices, clean, mesh.triangles),
    )
    verdict = "met" if command_seconds <= 60 else f"NOT met ({command_seconds / 60 - 1:.0%} over)"
    budget = f" --epochs {args.epochs}" if args.epochs != 2000 else ""
    return (
        header(
            f"--speed{budget}{' --record' if args.record else ''}",
            machine_note=f", torch {torch.__version__} ({torch.get_num_threads()} threads); "
            f"load average before {load_before[0]:.2f}, after {os.getloadavg()[0]:.2f}",
        )
        + "\n"
        f"dmp-dragon ({mesh.n_vertices:,} vertices), `ggconv denoise NOISY` with its defaults "
        f"({record['method']}, the whole command with a picture): **{command_seconds:.1f} s** (target 60 s: "
        f"{verdict}); MAD {record['MAD_noisy']:.2f}° → {record['MAD']:.2f}°.  \n"
        f"The single-instance G-GNN (`--method ggnn`) with its defaults, {run.epochs} epochs: {seconds:.1f} s "
        f"({seconds / max(run.epochs, 1) * 1e3:.1f} ms/epoch); MAD {mad_noisy:.2f}° → {mad:.2f}°.\n"
    )


def _table(rows, args, commit: str) -> str:
    options = (
        f"--epochs {args.epochs} "
        + (f"--mi-copies {args.mi_copies} --mi-epochs {args.mi_epochs} " if args.mi_copies else "--no-mi ")
        + f"--jobs {args.jobs} --threads {args.threads}"
        + (f" --meshes {' '.join(args.meshes)}" if args.meshes else "")
        + (" --record" if args.record else "")
    )
    from ggconv.denoise import DEFAULTS, PAPER

    methods = (
        [
            ("eggc_normals", "`ggconv denoise` (defaults: eggc-normals, `--eggc-smooth auto`)"),
            ("eggc_filter", "`--eggc-smooth 0` (the filter alone)"),
        ]
        + [(k, h) for k, h, _ in SINGLE]
        + [
            ("ggnn_mi", "multiple instance (`denoise-train`, `--model`)"),
            ("taubin", "Taubin"),
            ("bilateral", "bilateral"),
        ]
    )
    head = (
        header(
            options,
            commit=commit,
            commit_note="every row",
            machine_note=f", {args.jobs} job(s) at {args.threads} thread(s) each",
        )
        + "\n"
        f"G-GNN: 6 non-parametric E-GGC layers, L3 only, {args.epochs} epochs (single instance); defaults "
        f"{DEFAULTS}, `--preset paper` {PAPER}; multiple instance: the defaults, {args.mi_copies} copies, "
        f"{args.mi_epochs} epochs, inference on noisy.obj with its own operators and frame. MAD in degrees "
        "(mean angle between corresponding face normals, against clean.obj); time in seconds "
        "(MI: inference; its training time in brackets). Set: the folder's side of the one "
        "tuning/evaluation split (benchmarks/_denoise_sets.py)\n\n"
        "| mesh | set | n_v | noisy | "
        + " | ".join(h for _, h in methods)
        + " | peers (ours / published) |\n"
        "|---|---|---|---|" + "---|" * len(methods) + "---|\n"
    )
    lines = []
    for r in rows:

        def cell(k):
            if k == "ggnn_mi":
                return f"{r[k]:.2f} ({r[k + '_s']:.2f} s) [{r['ggnn_mi_train_s']:.0f} s]" if k in r else "–"
            return f"{r[k]:.2f} ({r[k + '_s']:.1f} s)" if k in r else "–"

        peers = (
            ", ".join(
                f"{k} {v:.2f}"
                + (f" / {PUBLISHED[(r['mesh'], k)]:.2f}" if (r["mesh"], k) in PUBLISHED else "")
                for k, v in r["peers"].items()
            )
            or "–"
        )
        lines.append(
            f"| {r['mesh']} | {r['set']} | {r['n_vertices']} | {r['noisy']:.2f} | "
            + " | ".join(cell(k) for k, _ in methods)
            + f" | {peers} |\n"
        )
    for split in ("evaluation", "tuning"):
        part = [r for r in rows if r["set"] == split]
        if not part:
            continue

        def mean(k):
            values = [r[k] for r in part if k in r]
            return f"{sum(values) / len(values):.2f}" if values else "–"

        lines.append(
            f"| **mean, {split} set ({len(part)})** | | | {mean('noisy')} | "
            + " | ".join(mean(k) for k, _ in methods)
            + " | |\n"
        )
    return head + "".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--meshes", nargs="+", default=None, help="folder names (default: all)")
    parser.add_argument("--epochs", type=int, default=2000)
    parser.add_argument("--mi-copies", type=int, default=100)
    parser.add_argument("--mi-epochs", type=int, default=50)
    parser.add_argument("--no-mi", action="store_true", help="skip the multiple-instance G-GNN")
    parser.add_argument("--jobs", type=int, default=1)
    parser.add_argument(
        "--threads", type=int, default=None, help="torch threads per job (default: cores / jobs)"
    )
    parser.add_argument(
        "--keep",
        type=Path,
        default=ROOT / "ggconv-out" / "bench-denoise",
        help="finished folders are kept here and not rerun (default: ggconv-out/bench-denoise)",
    )
    parser.add_argument("--speed", action="store_true", help="time the dmp-dragon speed target instead")
    add_output_arguments(parser, json_help="also write the raw rows here")
    args = parser.parse_args()
    if args.speed:
        text = _speed(args)
        finish(args, "denoise-speed", "Mesh denoising (Task E): the speed target", text)
        return
    if args.no_mi:
        args.mi_copies = 0
    args.threads = args.threads or max(1, (os.cpu_count() or 1) // args.jobs)
    if not DATA.is_dir():
        sys.exit(f"error: {DATA} not found (the shared meshes are needed)")
    folders = (
        [DATA / m for m in args.meshes] if args.meshes else sorted(p for p in DATA.iterdir() if p.is_dir())
    )
    commit = code_commit()
    if args.record and commit.endswith("+dirty"):
        sys.exit("error: src/ has uncommitted changes; commit them before --record (rows name their commit)")
    keep = args.keep / commit
    keep.mkdir(parents=True, exist_ok=True)
    jobs = [
        (f, args.epochs, args.mi_copies, args.mi_epochs, args.threads, str(keep), commit) for f in folders
    ]
    # a kept row is reused only for the same code, folder and budget
    rows = run_jobs(_folder, jobs, args.jobs, keep, key=lambda j: f"{j[0].name}-e{j[1]}-mi{j[2]}x{j[3]}")
    others = sorted({r.get("commit") for r in rows} - {commit})
    if args.record and others:
        sys.exit(f"error: kept rows of other commits ({', '.join(map(str, others))}) in {keep}; rerun them")
    text = _table(rows, args, commit)
    finish(args, "denoise", "Mesh denoising (Task E)", text, rows)


if __name__ == "__main__":
    main()

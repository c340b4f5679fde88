"""The stop rule of ``ggconv denoise --method ggnn``, chosen on the tuning set.

    python benchmarks/search/search_stop.py [--jobs 1] [--record]

For each tuning folder (benchmarks/_denoise_sets.py) the default single-instance G-GNN with
``--stop epochs`` (all 2000) and with ``--stop discrepancy --stop-factor c`` for c in FACTORS
(docs/paper.md#stopping: stop at the first epoch whose residual is at most c · n_v σ̂², σ̂ from
the noisy mesh). Rule, fixed before looking: the setting with the lowest mean MAD over the tuning
set (ties: fewer mean epochs). ``--record`` writes section ``stop-search``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/: the shared helpers
from _denoise_sets import TUNING  # noqa: E402  (benchmarks/ is on sys.path)
from _results import add_output_arguments, code_commit, finish, header, run_jobs  # noqa: E402

DATA = Path(__file__).resolve().parents[3] / "shared" / "meshes" / "denoise"
FACTORS = [1.05, 1.1, 1.2, 1.3, 1.5]


def _one(job) -> dict:
    import torch

    torch.set_num_threads(1)
    from ggconv import build_operators, load_mesh, metrics
    from ggconv import denoise as dn
    from ggconv.tasks import denoise as tasks_denoise

    folder, factor = job
    mesh = load_mesh(DATA / folder / "noisy.obj")
    clean, _ = tasks_denoise.load_reference(mesh, DATA / folder / "clean.obj")
    config = (
        dn.DenoiseConfig(stop="epochs")
        if factor is None
        else dn.DenoiseConfig(stop="discrepancy", stop_factor=factor)
    )
    run = dn.denoise_ggnn(mesh, build_operators(mesh), config, progress=False)
    return {
        "folder": folder,
        "factor": factor,
        "epochs": run.epochs,
        "seconds": run.seconds,
        "MAD": metrics.mad(run.vertices, clean, mesh.triangles),
    }


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--jobs", type=int, default=1)
    add_output_arguments(parser)
    args = parser.parse_args()
    import numpy as np

    if not DATA.is_dir():
        raise SystemExit(f"skipped: {DATA} is absent (the shared noisy/clean pairs)")
    commit = code_commit()
    settings = [None, *FACTORS]
    rows = run_jobs(_one, [(f, c) for c in settings for f in TUNING], args.jobs)
    cell = {(r["folder"], r["factor"]): r for r in rows}
    mean = {c: float(np.mean([cell[(f, c)]["MAD"] for f in TUNING])) for c in settings}
    epochs = {c: float(np.mean([cell[(f, c)]["epochs"] for f in TUNING])) for c in settings}
    best = min(settings, key=lambda c: (round(mean[c], 6), epochs[c]))

    def name(c):
        return "`--stop epochs` (2000)" if c is None else f"`--stop discrepancy --stop-factor {c:g}`"

    lines = [
        "| setting | " + " | ".join(f"{f} MAD (epochs)" for f in TUNING) + " | mean MAD | mean epochs |",
        "|---" * (len(TUNING) + 3) + "|",
    ]
    for c in settings:
        mark = "**%.2f**" if c == best else "%.2f"
        lines.append(
            f"| {name(c)} | "
            + " | ".join(f"{cell[(f, c)]['MAD']:.2f} ({cell[(f, c)]['epochs']})" for f in TUNING)
            + f" | {mark % mean[c]} | {epochs[c]:.0f} |"
        )
    text = "\n".join(
        [
            header(
                f"--jobs {args.jobs}{' --record' if args.record else ''}",
                commit=commit,
                machine_note=f", {args.jobs} job(s) at 1 thread",
            ),
            "",
            "The default single-instance G-GNN (`--method ggnn`) on the tuning set, MAD in degrees against "
            "clean.obj (read only to score). Rule: lowest mean MAD, ties fewer epochs.",
            "",
            *lines,
            "",
            f"Chosen: {name(best)}.",
        ]
    )
    finish(args, "stop-search", "Task E: the G-GNN's stop rule, chosen on the tuning set", text)


if __name__ == "__main__":
    main()

"""Search for the spectral training defaults (Tasks A-D) on a declared tuning set.

    python benchmarks/search/search_spectral.py [--ne 15] [--jobs 2] [--settings NAME ...] [--tag spectral-search] [--record]

The paper tunes γ1, γ2 "by a rough grid search"; this script compares named training settings of
``ggconv eigen`` on the **tuning set** below — meshes that are rows of no reported table (the
evaluation meshes bunny152, bunny2503, decimated-knight, horse_quad, stanford-bunny and spot are
never used here). Each setting trains one G-GNN (one parametric S-GGC layer, Ne = 15) per mesh
and is scored by

* ER (57) of the learned basis (geometric mean over the meshes), and
* SR (27) relative to the first Ne Lanczos eigenvectors' SR on the same mesh (the basis should
  reconstruct the shape at least as well as the eigenvectors it replaces; worst mesh).

and timed on a **timing probe**: the built-in blob subdivided six times (40,962 vertices, more
than Task A's 34,834), 2 threads, alone on the machine, 10 epochs after a warm-up, extrapolated
to the setting's epochs (the time of ``ggconv eigen`` on a mesh of that size).

Rule: among the settings with SR ratio < 1 on every tuning mesh and a probe time within Task A's
3 minutes, the lowest geometric-mean ER; the chosen setting becomes SpectralConfig's default
(src/ggconv/spectral.py). Finished runs are kept under ggconv-out/search-spectral/ and
skipped when rerun. ``--record`` writes the table into benchmarks/RESULTS.md.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/: the shared helpers
from _results import SPECTRAL_CODE, add_output_arguments, code_commit, finish, header, run_jobs  # noqa: E402  (benchmarks/ is on sys.path)

ROOT = Path(__file__).resolve().parents[2]
MESHES = ROOT.parent / "shared" / "meshes" / "common"
KEEP = ROOT / "ggconv-out" / "search-spectral"
TUNING = ["woody.obj", "bumpy.off", "fertility.off", "cheburashka.obj", "rocker-arm.obj"]

# Named settings: SpectralConfig fields over BASE (the defaults these settings were searched from,
# spelled out so that a rerun at a later commit trains the same networks).
BASE = {
    "epochs": 3000,
    "K": 1,
    "lam": 1.0,
    "gamma1": 1.0,
    "gamma2": 100.0,
    "lr": 3e-2,
    "output": "orthonormal",
    "post_step": "ritz",
    "optimizer": "adam",
    "lbfgs_iters": 0,
    "dtype": "float32",
    "mass": False,
    "input": "xyz",
    "input_smoothing": 0,
    "width_factor": 1,
    "loss_scale": "mesh",
}
RAW = {"output": "raw", "post_step": "none", "loss_scale": "none"}
LBFGS = {"optimizer": "lbfgs", "dtype": "float64", "epochs": 1000}
SETTINGS = {
    "paper": {**RAW, "lr": 1e-3, "gamma1": 1.0, "gamma2": 1.0},
    "adam-raw": {**RAW, "lr": 3e-2, "gamma1": 1.0, "gamma2": 100.0},
    "orth": {},
    "orth K3": {"K": 3},
    "orth K3 g0.01": {"K": 3, "gamma1": 0.01},
    "orth K3 g100": {"K": 3, "gamma1": 100.0},
    "orth K3 w2": {"K": 3, "width_factor": 2},
    "orth K3 w4": {"K": 3, "width_factor": 4},
    "orth K8 w4": {"K": 8, "width_factor": 4},
    "orth K3 w4 degree": {"K": 3, "width_factor": 4, "input": "degree"},
    "orth K3 w4 smooth": {"K": 3, "width_factor": 4, "input": "degree", "input_smoothing": 100},
    "orth K3 w4 lr0.01": {"K": 3, "width_factor": 4, "lr": 1e-2},
    "lbfgs K3": {"K": 3, **LBFGS},
    "lbfgs K3 w4": {"K": 3, "width_factor": 4, **LBFGS},
    "lbfgs K3 w4 g100": {"K": 3, "width_factor": 4, "gamma1": 100.0, **LBFGS},
    "lbfgs K8 w4": {"K": 8, "width_factor": 4, **LBFGS},
    "lbfgs K3 w4 smooth": {"K": 3, "width_factor": 4, "input": "degree", "input_smoothing": 100, **LBFGS},
    "lbfgs K3 w4 degree": {"K": 3, "width_factor": 4, "input": "degree", **LBFGS},
    "lbfgs K5 w4 degree": {"K": 5, "width_factor": 4, "input": "degree", **LBFGS},
    "lbfgs K8 w4 degree": {"K": 8, "width_factor": 4, "input": "degree", **LBFGS},
    "lbfgs K8 w2 degree": {"K": 8, "width_factor": 2, "input": "degree", **LBFGS},
    "lbfgs K3 w3 degree": {"K": 3, "width_factor": 3, "input": "degree", **LBFGS},
    # within Task A's time: fewer iterations of the wider, deeper settings
    "lbfgs K8 w2 degree 400": {"K": 8, "width_factor": 2, "input": "degree", **LBFGS, "epochs": 400},
    "lbfgs K5 w2 degree 500": {"K": 5, "width_factor": 2, "input": "degree", **LBFGS, "epochs": 500},
    "lbfgs K3 w2 degree 700": {"K": 3, "width_factor": 2, "input": "degree", **LBFGS, "epochs": 700},
    "lbfgs K5 w3 degree 300": {"K": 5, "width_factor": 3, "input": "degree", **LBFGS, "epochs": 300},
    "orth K3 w2 degree": {"K": 3, "width_factor": 2, "input": "degree"},
}
# today's default under the residual loss scale (L1 against the coordinates' eigen residual)
for _gamma1, _suffix in ((1.0, ""), (100.0, " g100"), (1000.0, " g1000")):
    SETTINGS[f"lbfgs K8 w2 degree 400 residual{_suffix}"] = {
        **SETTINGS["lbfgs K8 w2 degree 400"],
        "loss_scale": "residual",
        "gamma1": _gamma1,
    }
# today's default in float32 (issue 13: the epoch at 556k vertices, benchmarks/speed/eigen_floor.py)
SETTINGS["lbfgs K8 w2 degree 400 float32"] = {**SETTINGS["lbfgs K8 w2 degree 400"], "dtype": "float32"}
# the raw output under the two relative loss scales (issue 13: the same γ's at every size, loss_scale.py)
for _scale in ("mesh", "residual"):
    SETTINGS[f"adam-raw {_scale}"] = {**SETTINGS["adam-raw"], "loss_scale": _scale}
#: the time limit of Task A (35k vertices, 2 cores): a setting must fit it on the timing probe
TIME_LIMIT_S = 180.0


def _job(job: dict) -> dict:
    import time

    import torch

    from ggconv import build_operators, load_mesh
    from ggconv.spectral import SpectralConfig, basis_metrics, train_spectral
    from ggconv.tasks.eigen import lanczos_baseline, sggc_layer

    torch.set_num_threads(job["threads"])
    mesh = load_mesh(MESHES / job["mesh"])
    ops = build_operators(mesh)
    config = SpectralConfig(ne=job["ne"], **{**BASE, **SETTINGS[job["setting"]]})
    t0 = time.perf_counter()
    run = train_spectral(mesh.vertices, ops, config, sggc_layer("sggc-param"), progress=False)
    seconds = time.perf_counter() - t0
    m = basis_metrics(run.basis, ops, mesh.vertices)
    lanczos, _ = lanczos_baseline(ops, mesh.vertices, job["ne"])
    return {
        **job,
        "ER": m["ER"],
        "EOR": m["EOR"],
        "SR": m["SR"],
        "SR_lanczos": lanczos["SR"],
        "seconds": seconds,
        "epochs": run.result.epochs,
        "n_vertices": mesh.n_vertices,
    }


def probe_seconds(setting: str, ne: int, epochs: int = 10) -> float:
    """Seconds of ``setting``'s full training on the timing probe, from ``epochs`` timed epochs."""
    import time
    from dataclasses import replace

    import torch

    from ggconv import build_operators
    from ggconv.mesh import make_blob
    from ggconv.spectral import SpectralConfig, train_spectral
    from ggconv.tasks.eigen import sggc_layer

    torch.set_num_threads(2)
    mesh = make_blob(6)
    ops = build_operators(mesh)
    config = SpectralConfig(ne=ne, **{**BASE, **SETTINGS[setting]})
    train_spectral(mesh.vertices, ops, replace(config, epochs=2), sggc_layer("sggc-param"), progress=False)
    t0 = time.perf_counter()
    run = train_spectral(
        mesh.vertices, ops, replace(config, epochs=epochs), sggc_layer("sggc-param"), progress=False
    )
    per_epoch = run.result.seconds / max(run.result.epochs, 1)
    return per_epoch * config.epochs + (time.perf_counter() - t0 - run.result.seconds)


def _probe_job(job: dict) -> dict:
    return {"setting": job["setting"], "seconds": probe_seconds(job["setting"], job["ne"])}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ne", type=int, default=15)
    parser.add_argument("--settings", nargs="+", choices=list(SETTINGS), default=list(SETTINGS))
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--threads", type=int, default=1)
    add_output_arguments(parser)
    parser.add_argument(
        "--tag",
        default="spectral-search",
        help="RESULTS.md section to record into (default spectral-search, the defaults' provenance)",
    )
    args = parser.parse_args()
    missing = [m for m in TUNING if not (MESHES / m).exists()]
    if missing:
        sys.exit(f"error: tuning meshes not found in {MESHES}: {', '.join(missing)}")
    commit = code_commit(SPECTRAL_CODE)
    jobs = [
        {"mesh": m, "setting": s, "ne": args.ne, "threads": args.threads, "commit": commit}
        for s in args.settings
        for m in TUNING
    ]
    rows = run_jobs(
        _job,
        jobs,
        args.jobs,
        keep=KEEP / commit,
        key=lambda j: f"{Path(j['mesh']).stem}-{j['setting'].replace(' ', '_')}-ne{j['ne']}",
    )
    table = {}
    for r in rows:
        table.setdefault(r["setting"], {})[r["mesh"]] = r
    timing = run_jobs(
        _probe_job,
        [{"setting": s, "ne": args.ne} for s in args.settings],
        1,
        keep=KEEP / commit / "probe",
        key=lambda j: j["setting"].replace(" ", "_"),
    )
    probe = {t["setting"]: t["seconds"] for t in timing}
    summary = []
    for setting, per_mesh in table.items():
        ers = [per_mesh[m]["ER"] for m in TUNING]
        ratios = [per_mesh[m]["SR"] / per_mesh[m]["SR_lanczos"] for m in TUNING]
        summary.append(
            (
                setting,
                math.exp(sum(math.log(e) for e in ers) / len(ers)),
                max(ratios),
                max(per_mesh[m]["EOR"] for m in TUNING),
                sum(per_mesh[m]["seconds"] for m in TUNING),
                probe[setting],
            )
        )
    eligible = [s for s in summary if s[2] < 1.0 and s[5] <= TIME_LIMIT_S]
    chosen = min(eligible, key=lambda s: s[1])[0] if eligible else None
    head = (
        "| setting | "
        + " | ".join(f"{Path(m).stem} ER / SR÷SR_L" for m in TUNING)
        + " | ER (geo. mean) | worst SR÷SR_L | worst EOR | seconds (sum) | probe s (41k vertices) |"
    )
    lines = [
        header(
            f"--ne {args.ne} --jobs {args.jobs} --threads {args.threads}"
            f"{' --settings ' + ' '.join(repr(s) for s in args.settings) if args.settings != list(SETTINGS) else ''}"
            f"{' --tag ' + args.tag if args.tag != 'spectral-search' else ''} --record",
            commit=commit,
            commit_note="the last commit of the code these runs execute",
            machine_note=f", {args.jobs} job(s) at {args.threads} thread(s)",
        ),
        f"Tuning set (no evaluation mesh): {', '.join(TUNING)}; Ne = {args.ne}; one parametric S-GGC layer. "
        "SR÷SR_L = SR of the learned basis over SR of the first Ne Lanczos eigenvectors (< 1: the learned "
        "basis reconstructs the shape better). Settings are SpectralConfig fields over `BASE` in the "
        "script; `paper`/`adam-raw` = the raw output as printed / with the earlier Adam setting; `orth` = the "
        "orthonormal output with the Rayleigh-Ritz post-step, γ's relative (docs/paper.md#loss-scale); "
        "`w2`/`w4` = n_f = 2 Ne / 4 Ne; `degree` = sqrt(degree)-weighted input; `smooth` = 100 S-GGC "
        "smoothing steps of it; `lbfgs` = L-BFGS in float64, 1000 iterations unless a count follows (Adam: 3000 epochs).",
        "",
        head,
        "|" + "---|" * (len(TUNING) + 6),
    ]
    for setting, er, worst, eor, sec, probe_s in summary:
        cells = " | ".join(
            f"{table[setting][m]['ER']:.2e} / {table[setting][m]['SR'] / table[setting][m]['SR_lanczos']:.2f}"
            for m in TUNING
        )
        lines.append(
            f"| {setting} | {cells} | {er:.2e} | {worst:.2f} | {eor:.1e} | {sec:.0f} | {probe_s:.0f} |"
        )
    lines += [
        "",
        f"Rule: the lowest geometric-mean ER among the settings with SR÷SR_L < 1 on every tuning mesh and a "
        f"probe time within {TIME_LIMIT_S:.0f} s. "
        f"Chosen: **{chosen}**" + (f" ({SETTINGS[chosen]})" if chosen else " (none eligible)") + ".",
    ]
    text = "\n".join(lines) + "\n"
    title = "Spectral training defaults: the search on the tuning set (Tasks A-D)"
    finish(args, args.tag, title if args.tag == "spectral-search" else f"{title}, {args.tag}", text)


if __name__ == "__main__":
    main()

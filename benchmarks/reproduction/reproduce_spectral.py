"""Reproduce the spectral results of the paper (Task A, Tables 3 and 4) on the stand-in meshes.

    python benchmarks/reproduction/reproduce_spectral.py [--only A table3 table4] [--threads 2] [--record]

Rows, each trained by ``ggconv eigen`` / ``ggconv reconstruct`` with the named setting:

* ``paper``: ``--preset paper`` — the raw output, Adam at its default rate 1e-3, K = 1, γ1 = γ2 = 1
  (the paper's method as printed);
* ``adam-raw``: ``--preset adam-raw`` — the raw output with the earlier searched Adam setting;
* ``default``: ggconv's defaults (the orthonormal output, Rayleigh–Ritz folded into DEC);
* Task A only: further candidate settings for the hard ER target (:data:`TASK_A_CANDIDATES`).

Each run writes its own folder under ``ggconv-out/reproduce-spectral/<commit of src/>/`` and is
skipped when rerun once finished, so the sweep can be completed over several sittings at one
commit; a change to src/ starts a fresh table (every row records its commit, the tables' last column). The Task A default row
doubles as the speed benchmark (ms per epoch, peak memory): run it alone on the machine.
``--record`` writes the tables, the paper's figures beside ours, into benchmarks/RESULTS.md.
"""

from __future__ import annotations

import argparse
import json
import resource
import sys
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/: the shared helpers
from _results import add_output_arguments, code_commit, finish, header  # noqa: E402  (benchmarks/ is on sys.path)

ROOT = Path(__file__).resolve().parents[2]
MESHES = ROOT.parent / "shared" / "meshes" / "common"

PAPER_A = {"ER": 3.27e-7, "EOR": 2.83e-5}
PAPER_TABLE3 = {
    "sggc": {"SR": 9.84e-5, "ER": 1.94e-3, "EOR": 6.57e-3},
    "sggc-param": {"SR": 1.11e-4, "ER": 2.20e-3, "EOR": 9.46e-5},
}
TABLE4 = [
    ("bunny152.obj", ["8", "15", "50%", "100%"]),
    ("decimated-knight.off", ["8", "15", "50%", "100%"]),
    ("horse_quad.obj", ["8", "15"]),
]
#: epochs of the presets (the paper: 10,000 for the 35k-vertex cat, 3,000-6,000 below 10k vertices)
PRESET_EPOCHS = {"A": 10000, "table3": 6000, "table4": 6000}
#: settings tried for Task A's ER target besides the default (SpectralConfig fields)
TASK_A_CANDIDATES = {
    "default with n_f 4 Ne, 1000 iterations": {"width_factor": 4, "epochs": 1000},
    "default with 200 input smoothing steps, 1000 iterations": {"input_smoothing": 200, "epochs": 1000},
}


def _setup(name: str):
    from ggconv import build_operators, load_mesh

    mesh = load_mesh(MESHES / name)
    return mesh, build_operators(mesh)


def _config(ne: int, setting: str, epochs: int | None, options: dict | None = None):
    from ggconv.spectral import SpectralConfig, with_preset

    config = with_preset(SpectralConfig(ne=ne), setting if setting in ("paper", "adam-raw") else None)
    config = replace(config, **(options or {}))
    return (
        replace(config, epochs=epochs) if epochs is not None and setting in ("paper", "adam-raw") else config
    )


def _done(folder: Path) -> dict | None:
    path = folder / "metrics.json"
    if path.exists():
        result = json.loads(path.read_text())
        if not any(r.get("interrupted") for r in result.get("rows", [result])):
            return result
    return None


def _stamp(folder: Path, result: dict) -> dict:
    """Write the row with the commit it is computed at."""
    from ggconv.tasks._output import write_json

    result["commit"] = code_commit()
    write_json(folder / "metrics.json", result)
    return result


def _slug(text: str) -> str:
    return "".join(c if c.isalnum() else "-" for c in text).strip("-")[:60]


def _eigen_folder(out: Path, mesh_name: str, ne: int, layer: str, setting: str) -> Path:
    return out / f"eigen-{Path(mesh_name).stem}-{layer}-ne{ne}-{_slug(setting)}"


def eigen_run(
    out: Path,
    mesh_name: str,
    ne: int,
    layer: str,
    setting: str,
    epochs: int | None,
    options: dict | None = None,
) -> dict:
    from ggconv.tasks.eigen import run_eigen
    from ggconv.training import CHECKPOINT_NAME

    folder = _eigen_folder(out, mesh_name, ne, layer, setting)
    result = _done(folder)
    if result is None:
        mesh, ops = _setup(mesh_name)
        folder.mkdir(parents=True, exist_ok=True)
        result = run_eigen(
            mesh,
            ops,
            _config(ne, setting, epochs, options),
            layer,
            out=folder,
            resume=(folder / CHECKPOINT_NAME).exists(),
            progress=False,
        ).metrics
        result["peak_memory_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        result = _stamp(folder, result)
    return result


def reconstruct_run(out: Path, mesh_name: str, ne: list[str], setting: str, epochs: int | None) -> dict:
    from ggconv.tasks.reconstruct import parse_ne, run_reconstruct

    folder = out / f"reconstruct-{Path(mesh_name).stem}-{_slug(setting)}"
    result = _done(folder)
    if result is None:
        mesh, ops = _setup(mesh_name)
        folder.mkdir(parents=True, exist_ok=True)
        result = run_reconstruct(
            mesh,
            ops,
            _config(1, setting, epochs),
            parse_ne(ne, mesh.n_vertices),
            "sggc-param",
            out=folder,
            resume=True,
            progress=False,
        ).metrics
        result = _stamp(folder, result)
    return result


def _verdict(ours: float, paper: float) -> str:
    return "reached" if ours <= paper else f"not reached ({ours / paper:.3g}x the paper's)"


def _a_row(label: str, r: dict) -> str:
    return (
        f"| {label} | {r['ER']:.3g} | {r['EOR']:.3g} | {r['SR']:.3g} | {r['lanczos']['SR']:.3g} | "
        f"{r['epochs']} | {r['seconds']:.0f} s | {1e3 * r['seconds'] / max(r['epochs'], 1):.1f} | "
        f"{r.get('peak_memory_mb', float('nan')):.0f} MB | {r.get('commit', '?')} |"
    )


def task_a_text(rows: dict) -> list[str]:
    default = rows["default"]
    best_label, best = min(rows.items(), key=lambda kv: kv[1]["ER"])
    lines = [
        "### Task A: stanford-bunny (34,834 vertices, for the 35k cat), Ne = 15, one parametric S-GGC layer",
        "",
        "| setting | ER | EOR | SR | Lanczos SR (first 15) | epochs | time | ms/epoch | peak memory | commit |",
        "|---|---|---|---|---|---|---|---|---|---|",
        f"| paper (cat, V100) | {PAPER_A['ER']:.3g} | {PAPER_A['EOR']:.3g} | | | 10,000 | < 45 min | | | |",
    ]
    lines += [_a_row(label, r) for label, r in rows.items()]
    lines += [
        "",
        f"ggconv default — ER: {_verdict(default['ER'], PAPER_A['ER'])}; EOR: {_verdict(default['EOR'], PAPER_A['EOR'])}; "
        f"time {default['seconds']:.0f} s (target 3 minutes: {'met' if default['seconds'] <= 180 else 'not met'}).",
        f"Lowest ER of the rows: {best['ER']:.3g} ({best_label}), {best['ER'] / PAPER_A['ER']:.3g}x the paper's.",
        "",
    ]
    for label in dict.fromkeys(["default", best_label]):
        r = rows[label]
        near = r["nearest_eigen"]
        lines += [
            f"{label}: learned Rayleigh quotients {', '.join(f'{v:.3g}' for v in r['eigenvalues'])}  ",
            f"nearest true eigenvalue index of each: {near.get('indices') or near.get('reason')}  ",
        ]
    lines += [
        f"First 15 Lanczos eigenvalues: {', '.join(f'{v:.3g}' for v in default['lanczos']['eigenvalues'])}",
        "",
    ]
    return lines


def table3_text(rows: dict) -> list[str]:
    lines = [
        "### Table 3: bunny152, Ne = n_v = 152",
        "",
        "| layer | setting | SR | ER | EOR | paper SR | paper ER | paper EOR | all three at or below the paper's | commit |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for (layer, setting), r in rows.items():
        p = PAPER_TABLE3[layer]
        ok = all(r[k] <= p[k] for k in ("SR", "ER", "EOR"))
        lines.append(
            f"| {layer} | {setting} ({r['epochs']} epochs) | {r['SR']:.3g} | {r['ER']:.3g} | {r['EOR']:.3g} | "
            f"{p['SR']:.3g} | {p['ER']:.3g} | {p['EOR']:.3g} | {'yes' if ok else 'no'} | {r.get('commit', '?')} |"
        )
    lines += [
        "",
        "At Ne = n_v the output spans the whole space: SR and EOR then test the linear algebra of the "
        "output step (see the evidence section), and ER that of the Ritz solve.",
        "",
    ]
    return lines


def table4_text(rows: dict) -> list[str]:
    lines = [
        "### Table 4: the learned basis against the first Ne Lanczos eigenvectors, with held-out signals",
        "",
        "SR (27) of the coordinates; ER (57) of the basis (the eigenvectors' is 0); and the relative projection "
        "error ||f - ΦΦᵀf|| / ||f|| of two signals the loss never sees: |H| (mean-curvature magnitude) and a "
        "smooth random field (diffused white noise). Lower is better everywhere; ‘learned lower’ compares SR.",
        "",
        "| mesh | setting | Ne | SR G-GNN | SR Lanczos | learned lower | ER G-GNN | EOR G-GNN | |H| G-GNN / Lanczos | random field G-GNN / Lanczos | commit |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for (name, setting), r in rows.items():
        for row in r["rows"]:
            h, f = row["heldout"]["mean_curvature"], row["heldout"]["smooth_random_field"]
            lines.append(
                f"| {name} | {setting} | {row['ne']} | {row['SR_ggnn']:.3g} | {row['SR_lanczos']:.3g} | "
                f"{'yes' if row['SR_ggnn'] < row['SR_lanczos'] else 'no'} | {row['ER']:.3g} | {row['EOR']:.2g} | "
                f"{h['ggnn']:.3f} / {h['lanczos']:.3f} | {f['ggnn']:.3f} / {f['lanczos']:.3f} | {r.get('commit', '?')} |"
            )
    lines.append("")
    return lines


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--only", choices=("A", "table3", "table4"), nargs="+", default=["A", "table3", "table4"]
    )
    parser.add_argument(
        "--no-candidates",
        action="store_true",
        help="Task A: compute only the preset and default rows (finished candidate rows are still shown)",
    )
    parser.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's choice)")
    add_output_arguments(parser)
    args = parser.parse_args()
    if not MESHES.exists():
        sys.exit(f"error: {MESHES} not found (the shared meshes are needed)")
    import torch

    if args.threads:
        torch.set_num_threads(args.threads)
    commit = code_commit()
    out = ROOT / "ggconv-out" / "reproduce-spectral" / commit  # one commit of src/ per table
    text = [
        header(
            f"--only {' '.join(args.only)}"
            f"{' --no-candidates' if args.no_candidates else ''}{f' --threads {args.threads}' if args.threads else ''}"
            f"{' --record' if args.record else ''}",
            commit=commit,
            commit_note="the last commit of src/; every row, kept under ggconv-out/reproduce-spectral/<commit>/",
            machine_note=f", torch {torch.__version__} ({torch.get_num_threads()} threads)",
        ),
        "Definitions: ER (57) with the squared norm, EOR (56), SR = ||M - M^(Ne)||_F / n_v with "
        "M^(Ne) = x xᵀ V (26), (27) first form (docs/paper.md#metrics); all in the normalized frame, float64. "
        "Settings: `paper` = `--preset paper`, `adam-raw` = `--preset adam-raw` (both the raw output), "
        "`default` = ggconv's defaults (the orthonormal output with Rayleigh-Ritz folded into DEC).",
        "",
    ]
    if "A" in args.only:
        from ggconv.tasks.eigen import DEFAULT_LAYER

        rows = {
            s: eigen_run(
                out,
                "stanford-bunny.obj",
                15,
                DEFAULT_LAYER if s == "default" else "sggc-param",
                s,
                PRESET_EPOCHS["A"],
            )
            for s in ("paper", "adam-raw", "default")
        }
        for label, options in TASK_A_CANDIDATES.items():
            if not args.no_candidates or _done(
                _eigen_folder(out, "stanford-bunny.obj", 15, "sggc-param", label)
            ):
                rows[label] = eigen_run(out, "stanford-bunny.obj", 15, "sggc-param", label, None, options)
        text += task_a_text(rows)
    if "table3" in args.only:
        rows = {
            (layer, s): eigen_run(out, "bunny152.obj", 152, layer, s, PRESET_EPOCHS["table3"])
            for layer in ("sggc", "sggc-param")
            for s in ("paper", "default")
        }
        text += table3_text(rows)
    if "table4" in args.only:
        rows = {}
        for name, ne in TABLE4:
            rows[(name, "default")] = reconstruct_run(out, name, ne, "default", None)
            rows[(name, "paper")] = reconstruct_run(
                out, name, [n for n in ne if not n.endswith("%")], "paper", PRESET_EPOCHS["table4"]
            )
        text += table4_text(rows)
    text = "\n".join(text)
    finish(
        args,
        "spectral",
        "Tasks A and B: learned eigenfunctions and reconstruction (paper's figures beside ours)",
        text,
    )


if __name__ == "__main__":
    main()

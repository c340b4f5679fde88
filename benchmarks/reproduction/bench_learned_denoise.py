"""Task E: the learned normal filter on every denoise folder, beside the fixed filter, the classical
filters, MeshLab's and the published methods.

    python benchmarks/reproduction/bench_learned_denoise.py [--model default] [--supervised MODEL]
        [--record]

Per folder of ../shared/meshes/denoise (tuning and evaluation split of ``_denoise_sets.py``):
the shipped learned filter (``ggconv denoise noisy.obj --method learned``: trained by
train_denoise_default.py, Noise2Noise, on meshes none of these folders holds), optionally the
supervised variant (``--supervised MODEL``, noisy -> clean of the same training meshes), the
untrained network (its starting weights, the fixed rule's: what training added), the fixed
``eggc-normals`` with ``--eggc-smooth auto``, Taubin (50 iterations) and bilateral at their
defaults, and — when ``pymeshlab`` is installed — MeshLab's TwoStep and HC-Laplacian smoothing at
their best parameters of a small grid **chosen with the clean mesh** (favouring them), and the
published methods' results in the folder's ``peers/``. The clean meshes are read to score only.
MAD in degrees; seconds of one run each. ``--record`` writes the section ``learned-denoise``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/: the shared helpers
from _denoise_sets import split_of  # noqa: E402
from _results import add_output_arguments, finish, header  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
DATA = ROOT.parent / "shared" / "meshes" / "denoise"
#: MeshLab's grids (the best of each per folder, by MAD against the clean mesh)
TWOSTEP_GRID = [
    {"stepsmoothnum": s, "normalthr": a, "stepnormalnum": 20, "stepfitnum": 20}
    for s in (1, 3, 6, 10, 20)
    for a in (30.0, 60.0, 90.0)
]
HC_GRID = (1, 2, 3, 5, 10)


def meshlab_best(vertices, triangles, clean):
    """MeshLab's TwoStep and HC-Laplacian at their best grid point (MAD, seconds, parameters), or None."""
    try:
        import pymeshlab
    except ImportError:
        return None
    from ggconv.metrics import mad

    def run(apply):
        ms = pymeshlab.MeshSet()
        ms.add_mesh(pymeshlab.Mesh(vertex_matrix=vertices, face_matrix=triangles))
        t = time.perf_counter()
        apply(ms)
        seconds = time.perf_counter() - t
        return mad(ms.current_mesh().vertex_matrix(), clean, triangles), seconds

    best = {}
    for params in TWOSTEP_GRID:
        m, s = run(lambda ms, params=params: ms.apply_coord_two_steps_smoothing(**params))
        if "twostep" not in best or m < best["twostep"][0]:
            best["twostep"] = (m, s, params)
    for count in HC_GRID:

        def hc(ms, count=count):
            for _ in range(count):
                ms.apply_coord_hc_laplacian_smoothing()

        m, s = run(hc)
        if "hc" not in best or m < best["hc"][0]:
            best["hc"] = (m, s, {"times": count})
    return best


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--model", default="default", help="the learned filter (default: the shipped one)")
    parser.add_argument("--supervised", default=None, help="a supervised learned filter for a second column")
    parser.add_argument("--folders", nargs="*", default=None, help="only these folders (default: all)")
    add_output_arguments(parser, json_help="also write the rows as JSON to OUT")
    args = parser.parse_args()
    if not DATA.is_dir():
        sys.exit(f"error: {DATA} not found (see ../shared/meshes/README.md)")

    import torch

    from ggconv.baselines.denoise import bilateral, taubin
    from ggconv.denoise.normal_filter import NormalFilterConfig, filter_normals_eggc
    from ggconv.mesh import load_mesh
    from ggconv.metrics import mad
    from ggconv.tasks.denoise import load_learned, load_reference

    learned = load_learned(args.model)
    supervised = load_learned(args.supervised) if args.supervised else None
    from ggconv.denoise.learned import LearnedNormalFilter, apply_learned_filter

    untrained = LearnedNormalFilter()

    rows = []
    folders = sorted(p for p in DATA.iterdir() if (p / "noisy.obj").exists())
    for folder in folders:
        if args.folders and folder.name not in args.folders:
            continue
        noisy = load_mesh(folder / "noisy.obj")
        clean, _ = load_reference(noisy, folder / "clean.obj")
        v, t = noisy.vertices, noisy.triangles

        def timed(fn):
            start = time.perf_counter()
            out = fn()
            return mad(out, clean, t), time.perf_counter() - start

        row = {"folder": folder.name, "split": split_of(folder.name), "n_v": noisy.n_vertices}
        row["noisy"] = mad(v, clean, t)
        row["learned"], row["learned_s"] = timed(lambda: apply_learned_filter(learned.network, v, t))
        if supervised is not None:
            row["supervised"], _ = timed(lambda: apply_learned_filter(supervised.network, v, t))
        row["untrained"], _ = timed(lambda: apply_learned_filter(untrained, v, t))
        row["fixed"], row["fixed_s"] = timed(lambda: filter_normals_eggc(v, t, NormalFilterConfig()))
        row["taubin"], _ = timed(lambda: taubin(v, t))
        row["bilateral"], _ = timed(lambda: bilateral(v, t))
        best = meshlab_best(np.asarray(noisy.vertices_input_frame()), t, noisy.to_input_frame(clean))
        if best is not None:
            row["twostep"], row["twostep_params"] = best["twostep"][0], best["twostep"][2]
            row["hc"], row["hc_params"] = best["hc"][0], best["hc"][2]
        peers = {}
        for peer in sorted((folder / "peers").glob("*.obj")) if (folder / "peers").is_dir() else []:
            result = load_mesh(peer)
            peers[peer.stem] = mad(noisy.to_normalized_frame(result.vertices_input_frame()), clean, t)
        row["peers"] = peers
        rows.append(row)
        print({k: (round(x, 3) if isinstance(x, float) else x) for k, x in row.items()}, flush=True)

    cols = [("learned", "learned (N2N)")]
    if supervised is not None:
        cols.append(("supervised", "learned (supervised)"))
    cols += [
        ("untrained", "untrained (starting weights)"),
        ("fixed", "eggc-normals auto"),
        ("taubin", "Taubin"),
        ("bilateral", "bilateral"),
    ]
    if rows and "twostep" in rows[0]:
        cols += [
            ("twostep", "MeshLab TwoStep (best, clean-chosen)"),
            ("hc", "MeshLab HC (best, clean-chosen)"),
        ]
    lines = [
        "| folder | set | vertices | noisy | "
        + " | ".join(c[1] for c in cols)
        + " | published (ours / theirs) | learned s |",
        "|---" * (6 + len(cols)) + "|",
    ]
    for r in rows:
        peer = ", ".join(f"{k} {x:.2f}" for k, x in r["peers"].items()) or ""
        lines.append(
            f"| {r['folder']} | {r['split']} | {r['n_v']:,} | {r['noisy']:.2f} | "
            + " | ".join(f"{r[k]:.2f}" for k, _ in cols)
            + f" | {peer} | {r['learned_s']:.1f} |"
        )
    summary = []
    for split in ("tuning", "evaluation"):
        sel = [r for r in rows if r["split"] == split]
        if not sel:
            continue
        means = {k: float(np.mean([r[k] for r in sel])) for k, _ in cols}
        lines.append(
            f"| **mean, {split} ({len(sel)})** | | | {np.mean([r['noisy'] for r in sel]):.2f} | "
            + " | ".join(f"{means[k]:.2f}" for k, _ in cols)
            + " | | |"
        )
        below_both = sum(r["learned"] < min(r["taubin"], r["bilateral"]) for r in sel)
        below_fixed = {k: sum(r[k] < r["fixed"] for r in sel) for k in ("learned", "untrained")}
        summary.append(
            f"- {split}: the learned filter below Taubin and bilateral on {below_both} of {len(sel)}, below "
            f"the fixed eggc-normals auto on {below_fixed['learned']} of {len(sel)} (untrained "
            f"{below_fixed['untrained']}); mean MAD {means['learned']:.2f}° (untrained "
            f"{means['untrained']:.2f}°, fixed {means['fixed']:.2f}°)"
        )
    record = learned.record
    text = "\n".join(
        [
            header(
                " ".join(sys.argv[1:]) or None,
                machine_note=f", torch {torch.__version__} ({torch.get_num_threads()} threads)",
            ),
            "",
            f"The learned filter: `{learned.path.name}`, trained by `{record.get('command', '?')}` at commit "
            f"{record.get('commit', '?')} ({record.get('steps', '?')} steps, {record.get('seconds', 0):.0f} s, "
            f"target {record.get('train', {}).get('target', '?')}) on {', '.join(record.get('meshes', []))}. "
            + (
                f"The supervised column: `{supervised.path.name}`, trained by `{supervised.record.get('command', '?')}` "
                f"({supervised.record.get('steps', '?')} steps, {supervised.record.get('seconds', 0):.0f} s). "
                if supervised is not None
                else ""
            )
            + "MeshLab's columns are the best of a grid by MAD against the clean mesh (TwoStep: smoothing steps "
            "1/3/6/10/20 x normal threshold 30°/60°/90°; HC-Laplacian applied 1/2/3/5/10 times): they favour MeshLab. "
            "MAD in degrees.",
            "",
            *lines,
            "",
            *summary,
        ]
    )
    finish(args, "learned-denoise", "Task E: the learned normal filter, per folder", text, data=rows)


if __name__ == "__main__":
    main()

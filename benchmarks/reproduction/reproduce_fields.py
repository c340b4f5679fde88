"""Task D (Section 8.4, Table 6): intrinsic neural fields on spot, G-GNN embedding against LBO.

    python benchmarks/reproduction/reproduce_fields.py [--ne 5 15 25 35] [--embeddings ggnn lbo rff] [--seeds 0 1 2]
                                          [--epochs E] [--size 256x256] [--split 40:5:20] [--record]
    python benchmarks/reproduction/reproduce_fields.py --speed [--record]

Renders ``../shared/meshes/spot`` (spot_triangulated.obj with spot_texture.png) into a field data
set once (``ggconv field-data``: 40 train, 5 val, 20 test views of 256 x 256 by default), then
trains, for every N, embedding and seed, what

    ggconv field DATA --embedding EMB --ne N --seed S --epochs E

computes: the same MLP, epoch budget and seeds for every embedding. Each run has its own folder
``--out/<commit of src/>/<data>/<emb>-n<N>-s<S>-e<E>/`` (the data in ``--out/<commit>/data/<data>/``; runs of
another commit are never reused); a finished run (metrics.json, not interrupted) is
skipped when the script is rerun, an interrupted one resumes from its checkpoint, so the sweep
(hours at the full settings) can be completed over several sittings. Ctrl-C stops the sweep
after writing the current run's results so far.

``--record`` writes the table (PSNR and DSSIM on the test views, mean ± standard deviation over
the seeds, the SR of each basis), the check of the paper's claim, the setup differences from
INF and the grid picture's path between ``<!-- fields:begin -->`` and ``<!-- fields:end -->``
in benchmarks/RESULTS.md (``--tag T``: between ``<!-- T:begin -->`` and ``<!-- T:end -->``
instead); runs with other than the full settings are labelled as such.
``--speed``: one ggnn run at N = 35 on the default data (G-GNN embedding trained, not cached),
timed against the 10-minute target, rays per second and the machine's load recorded
(``<!-- fields-speed:begin -->``).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/: the shared helpers
from _results import add_output_arguments, code_commit, finish, header, record_section  # noqa: E402  (benchmarks/ is on sys.path)

ROOT = Path(__file__).resolve().parents[2]
SPOT = ROOT.parent / "shared" / "meshes" / "spot"
FULL = {
    "ne": [5, 15, 25, 35],
    "embeddings": ["ggnn", "lbo", "rff"],
    "seeds": [0, 1, 2],
    "size": "256x256",
    "split": "40:5:20",
}
LABELS = {
    "ggnn": "G-GNN (learned, ggconv default)",
    "lbo": "LBO first N (INF)",
    "rff": "RFF of xyz",
    "xyz": "xyz",
    "ggnn-paper": "G-GNN (learned, the paper's training)",
}
SPEED_TARGET_S = 600.0


def _load() -> str:
    try:
        return (
            "load average " + ", ".join(f"{x:.2f}" for x in os.getloadavg()) + f" on {os.cpu_count()} cores"
        )
    except OSError:
        return "load average unavailable"


def _data(args):
    from ggconv.tasks.field_data import load_field_data, make_field_data

    name = f"spot-{args.size}-{args.split.replace(':', '-')}-s{args.data_seed}"
    folder = args.out / "data" / name
    if (folder / "field_data.json").exists():
        return load_field_data(folder), name
    print(f"rendering the field data into {folder} ...", flush=True)
    return make_field_data(
        SPOT / "spot_triangulated.obj",
        SPOT / "spot_texture.png",
        folder,
        split=args.split,
        size=args.size,
        seed=args.data_seed,
        progress=False,
    ), name


def _run_name(emb: str, ne: int, seed: int, args) -> str:
    name = f"{emb}-n{ne}-s{seed}-e{args.epochs}"
    return name + (f"-g{args.ggnn_epochs}" if args.ggnn_epochs is not None and emb.startswith("ggnn") else "")


def _finished(folder: Path, epochs: int) -> dict | None:
    path = folder / "metrics.json"
    if not path.exists():
        return None
    m = json.loads(path.read_text())
    return m if not m.get("interrupted") and m.get("epochs") == epochs else None


def _mean_std(values):
    import numpy as np

    v = np.asarray([x for x in values if x is not None], dtype=float)
    if v.size == 0:
        return None, None
    return float(v.mean()), float(v.std(ddof=1)) if v.size > 1 else 0.0


def _fmt(mean, std, digits):
    if mean is None:
        return "–"
    return f"{mean:.{digits}f} ± {std:.{digits}f}" if std else f"{mean:.{digits}f}"


def _grid(results: dict, data, args, path: Path, view: int = 0):
    """Rows: N; columns: ground truth, then each embedding (seed = the first); test view ``view``."""
    import numpy as np
    from PIL import Image

    from ggconv.render import save_png
    from ggconv.render.layout import draw_text_centered

    truth = np.asarray(data.split("test")[view].image)
    h, w = truth.shape[:2]
    cap = max(14, h // 12)
    seed = args.seeds[0]

    def cell(image, text):
        out = np.full((h + cap, w, 3), 255, np.uint8)
        out[cap:] = image
        return draw_text_centered(out, text, 0, cap)

    rows = []
    for ne in args.ne:
        cells = [cell(truth, f"N={ne} truth")]
        for emb in args.embeddings:
            folder = args.out / args.data_name / _run_name(emb, ne, seed, args)
            png = folder / f"test_{view:02d}.png"
            m = results.get((emb, ne, seed))
            if m is None or not png.exists():
                cells.append(cell(np.full_like(truth, 230), f"{emb}: not run"))
                continue
            cells.append(
                cell(
                    np.asarray(Image.open(png).convert("RGB")), f"{emb} {m['psnr']['per_view'][view]:.2f} dB"
                )
            )
        rows.append(np.concatenate(cells, axis=1))
    return save_png(path, np.concatenate(rows, axis=0))


def _speed(args) -> None:
    import torch

    from ggconv.tasks.field import FieldConfig, train_field

    if args.threads is not None:
        torch.set_num_threads(args.threads)
    data, name = _data(args)
    before = _load()
    config = FieldConfig(embedding="ggnn", ne=35, epochs=args.epochs, seed=0, ggnn_epochs=args.ggnn_epochs)
    folder = args.out / name / "speed-ggnn-n35"
    t0 = time.perf_counter()
    m = train_field(data, config, folder, progress=not args.quiet, cache=False)
    wall = time.perf_counter() - t0
    after = _load()
    verdict = "met" if wall <= SPEED_TARGET_S else "NOT met"
    lines = [
        header(
            f"--speed{' --epochs ' + str(args.epochs) if args.epochs != FieldConfig.epochs else ''}"
            f"{' --threads ' + str(args.threads) if args.threads else ''} --record",
            machine_note=f", torch {torch.__version__} ({torch.get_num_threads()} threads); "
            f"before: {before}; after: {after}",
        ),
        "",
        f"One `ggconv field` run, --embedding ggnn --ne 35, {m['epochs']} epochs, on spot with "
        f"{m['n_views']['train']} training views of {m['image_size'][0]}x{m['image_size'][1]} "
        f"({m['n_train_rays']:,} training rays), the G-GNN embedding trained in the run (not cached):",
        "",
        "| step | seconds |",
        "|---|---|",
        f"| G-GNN embedding ({m['embedding_info'].get('epochs', '?')} epochs) | {m['embedding_seconds']:.1f} |",
        f"| MLP training ({m['epochs']} epochs, validation after each) | {m['train_seconds']:.1f} |",
        f"| rendering and scoring {m['n_views']['test']} test views | {m['render_seconds']:.1f} |",
        f"| **total (wall, incl. loading)** | **{wall:.1f}** |",
        "",
        f"Training rays per second (batches of 4096: forward, backward, Adam; over the whole epoch loop, "
        f"validation and checkpoints included): {m['rays_per_second']:,.0f}.  ",
        f"Target (one N = 35 run on 40 views of 256x256 in at most 10 minutes): {verdict}.  ",
        f"Test PSNR {m['psnr']['mean']:.2f} dB, DSSIM {m['dssim']['mean']:.4f} (seed 0).",
    ]
    text = "\n".join(lines)
    finish(args, "fields-speed", "Task D: intrinsic neural field speed", text)


def main():
    from ggconv.tasks.field import FieldConfig

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ne", type=int, nargs="+", default=FULL["ne"])
    parser.add_argument("--embeddings", nargs="+", default=FULL["embeddings"], choices=tuple(LABELS))
    parser.add_argument("--seeds", type=int, nargs="+", default=FULL["seeds"])
    parser.add_argument("--epochs", type=int, default=FieldConfig.epochs)
    parser.add_argument(
        "--ggnn-epochs", type=int, default=None, help="G-GNN epochs (default: ggconv eigen's)"
    )
    parser.add_argument("--size", default=FULL["size"])
    parser.add_argument("--split", default=FULL["split"])
    parser.add_argument("--data-seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's choice)")
    parser.add_argument("--out", type=Path, default=Path("ggconv-out") / "reproduce-fields")
    parser.add_argument("--speed", action="store_true", help="time one N = 35 ggnn run instead of the sweep")
    parser.add_argument("--quiet", action="store_true")
    add_output_arguments(parser)
    parser.add_argument(
        "--tag",
        default="fields",
        help="RESULTS.md section to record into (default fields; "
        "another tag keeps a partial sweep beside the main table)",
    )
    args = parser.parse_args()
    args.out = args.out / code_commit()  # runs of one commit of src/ only: a table never mixes code versions
    if not (SPOT / "spot_triangulated.obj").exists():
        sys.exit(f"error: {SPOT} not found (the shared meshes are needed)")
    if args.speed:
        return _speed(args)
    import numpy as np
    import torch

    from ggconv.tasks.field import CHECKPOINT_NAME, train_field

    if args.threads is not None:
        torch.set_num_threads(args.threads)
    data, args.data_name = _data(args)
    results, stopped = {}, False
    for ne in args.ne:
        for seed in args.seeds:
            for emb in args.embeddings:
                folder = args.out / args.data_name / _run_name(emb, ne, seed, args)
                done = _finished(folder, args.epochs)
                if done is None and not stopped:
                    resume = (folder / CHECKPOINT_NAME).exists()
                    print(
                        f"{emb} N={ne} seed {seed}: {'resuming' if resume else 'running'} ({_load()}) ...",
                        flush=True,
                    )
                    config = FieldConfig(
                        embedding=emb, ne=ne, epochs=args.epochs, seed=seed, ggnn_epochs=args.ggnn_epochs
                    )
                    try:
                        done = train_field(data, config, folder, progress=not args.quiet, resume=resume)
                    except KeyboardInterrupt:  # during the G-GNN embedding: nothing of this run kept
                        stopped = True
                        print("interrupted", file=sys.stderr)
                        continue
                    if done["interrupted"]:
                        stopped = True
                        print(f"interrupted: rerun the same command to resume {folder}", file=sys.stderr)
                        done = None
                        continue
                if done is not None:
                    results[(emb, ne, seed)] = done
                    print(
                        f"  {emb:5s} N={ne:2d} seed {seed}: PSNR {done['psnr']['mean']:.2f} dB  DSSIM "
                        f"{done['dssim']['mean']:.4f}  SR {done['sr'] if done['sr'] is None else format(done['sr'], '.3e')}  "
                        f"best epoch {done['best_epoch']}/{done['epochs']}  {done['seconds']:.0f} s",
                        flush=True,
                    )

    # ------------------------------------------------------------------ the table
    columns = (
        "| N | "
        + " | ".join(f"{LABELS[e]} PSNR (dB) | DSSIM" for e in args.embeddings)
        + " | SR ggnn / lbo |"
    )
    rows = [columns, "|---|" + "---|---|" * len(args.embeddings) + "---|"]
    checks, summary = [], {}
    for ne in args.ne:
        cells = []
        for emb in args.embeddings:
            runs = [results.get((emb, ne, s)) for s in args.seeds]
            runs = [r for r in runs if r is not None]
            p = _mean_std([r["psnr"]["mean"] for r in runs])
            d = _mean_std([r["dssim"]["mean"] for r in runs])
            summary[(emb, ne)] = (p, runs)
            n = f" (n={len(runs)})" if len(runs) != len(args.seeds) else ""
            cells += [_fmt(*p, 2) + n, _fmt(*d, 4)]
        srs = []
        for emb in ("ggnn", "lbo"):
            runs = [results.get((emb, ne, s)) for s in args.seeds]
            vals = [r["sr"] for r in runs if r is not None and r.get("sr") is not None]
            srs.append(f"{np.mean(vals):.2e}" if vals else "–")
        rows.append(f"| {ne} | " + " | ".join(cells) + f" | {srs[0]} / {srs[1]} |")
        if "ggnn" in args.embeddings and "lbo" in args.embeddings:
            (pg, _), (pl, _) = summary[("ggnn", ne)], summary[("lbo", ne)]
            if pg[0] is None or pl[0] is None:
                checks.append(f"- N = {ne}: not all runs done")
                continue
            paired = [
                (results[("ggnn", ne, s)]["psnr"]["mean"], results[("lbo", ne, s)]["psnr"]["mean"])
                for s in args.seeds
                if ("ggnn", ne, s) in results and ("lbo", ne, s) in results
            ]
            wins = sum(g > other for g, other in paired)
            checks.append(
                f"- N = {ne}: ggnn {pg[0]:.2f} vs lbo {pl[0]:.2f} dB (difference "
                f"{pg[0] - pl[0]:+.2f} dB; ggnn higher in {wins} of {len(paired)} seeds) — "
                f"{'ggnn higher' if pg[0] > pl[0] else 'ggnn NOT higher'}"
            )
    claim = None
    if checks and all("ggnn higher" in c and "NOT" not in c for c in checks):
        claim = "holds here: ggnn's mean PSNR is above lbo's at every N"
    elif checks:
        claim = "does NOT hold here at every N (see the lines above)"
    grid = (
        _grid(results, data, args, args.out / args.data_name / f"table6_grid-e{args.epochs}.png")
        if results
        else None
    )
    for line in rows + checks:
        print(line)
    if claim:
        print(f"paper's claim (ggnn PSNR above lbo at every N): {claim}")
    if grid:
        print(f"grid: {grid}")
    if not args.record:
        return
    full = (
        sorted(args.ne) == FULL["ne"]
        and set(args.embeddings) >= set(FULL["embeddings"])
        and len(args.seeds) >= 3
        and args.size == FULL["size"]
        and args.split == FULL["split"]
        and args.epochs >= FieldConfig.epochs
        and args.ggnn_epochs is None
    )
    options = (
        f"--ne {' '.join(map(str, args.ne))}"
        f" --embeddings {' '.join(args.embeddings)} --seeds {' '.join(map(str, args.seeds))}"
        f" --epochs {args.epochs} --size {args.size} --split {args.split}"
        + (f" --ggnn-epochs {args.ggnn_epochs}" if args.ggnn_epochs is not None else "")
        + (f" --threads {args.threads}" if args.threads else "")
        + (f" --tag {args.tag}" if args.tag != "fields" else "")
        + " --record"
    )
    m0 = next(iter(results.values())) if results else None
    short = [
        what
        for what, cut in (
            (f"{args.epochs} epochs instead of {FieldConfig.epochs}", args.epochs < FieldConfig.epochs),
            (
                f"N in {{{', '.join(map(str, args.ne))}}} instead of {{5, 15, 25, 35}}",
                sorted(args.ne) != FULL["ne"],
            ),
            (f"embeddings {', '.join(args.embeddings)}", not set(args.embeddings) >= set(FULL["embeddings"])),
            (f"{len(args.seeds)} seed(s) instead of 3", len(args.seeds) < 3),
            (f"views of {args.size} instead of {FULL['size']}", args.size != FULL["size"]),
            (f"split {args.split} instead of {FULL['split']}", args.split != FULL["split"]),
            (f"{args.ggnn_epochs} G-GNN epochs instead of ggconv eigen's", args.ggnn_epochs is not None),
        )
        if cut
    ]
    label = (
        "Full settings."
        if full
        else "**SHORT SETTINGS — a first part of the sweep, not the reproduction**: "
        + "; ".join(short)
        + ". Run the script without options for the full sweep."
    )
    still = sum(r["best_epoch"] == r["epochs"] for r in results.values())
    eor = {
        ne: [
            results[("ggnn", ne, s)]["embedding_info"].get("EOR")
            for s in args.seeds
            if ("ggnn", ne, s) in results
        ]
        for ne in args.ne
    }
    means = {
        ne: float(np.mean([e for e in v if e is not None]))
        for ne, v in eor.items()
        if any(e is not None for e in v)
    }
    eor_text = ", ".join(f"N = {ne}: {m:.2g}" for ne, m in means.items())
    worst_eor = max(means.values(), default=0.0)
    text = "\n".join(
        [
            header(
                options,
                commit_note="the last commit of src/; every run of the table, kept under --out/<commit>/",
                machine_note=f" (shared with other jobs), torch {torch.__version__} ({torch.get_num_threads()} threads)",
            ),
            "",
            label,
            "",
            f"spot (2,930 computational vertices), `ggconv field-data --split {args.split} --size {args.size}` "
            f"(pinhole cameras on a Fibonacci sphere, test views between the training views), then "
            f"`ggconv field --embedding EMB --ne N --seed S --epochs {args.epochs}` for every cell: the INF MLP "
            f"(6 x 128, ReLU, input re-injected at layer 3, sigmoid), L1 loss, Adam lr "
            f"{FieldConfig.lr:g}, batch 4096, the epoch with the best validation loss kept; the same MLP, "
            f"budget and seeds ({', '.join(map(str, args.seeds))}) for every embedding. ggnn: one parametric "
            f"S-GGC layer trained with (59) as `ggconv eigen` does "
            f"({'its default epochs' if args.ggnn_epochs is None else f'{args.ggnn_epochs} epochs'}); "
            "lbo: first N eigenfunctions of the cotangent stiffness with the lumped mass, constant dropped; both "
            "divided by their range. rff: 2k + 3 = N features [cos 2πxB, sin 2πxB, x], B ~ N(0, 8²). "
            "PSNR over the object pixels of each test view, DSSIM = (1 - SSIM)/2 over the whole image; "
            "mean ± standard deviation over the seeds of the per-run means over the test views. "
            "SR = ‖M - M^(K)‖_F / n_v (27): ggnn with the raw output x xᵀ M (26), lbo with the projection "
            "onto the span of its N functions.",
            "",
            *rows,
            "",
            "Checks (the paper: the learned embedding gives higher PSNR than the first N eigenfunctions at every N):",
            *checks,
            f"- paper's claim: {claim or 'not checked (ggnn and lbo both needed)'}",
            f"- convergence: the best validation epoch is the last one in {still} of {len(results)} runs "
            "(still improving when the budget ended)",
            *(
                [
                    f"- the learned φ's EOR (56) (before ψ = D^-1/2 φ) averages {eor_text}"
                    + (
                        " — far from orthonormal, so its N columns span fewer independent directions"
                        if worst_eor > 1e-3
                        else ""
                    )
                ]
                if eor_text
                else []
            ),
            "",
            "The paper's Table 6 prints its PSNR values under the pictures, which the text of the paper "
            "available here does not contain; only its claim (above) can be compared. Its setup: the "
            "35,290-vertex cat, 200 novel test views.",
            "",
            "Where this setup differs from INF (Koestler et al. 2022) and the paper:",
            f"- mesh spot (2,930 vertices) for their cat; {m0['n_views']['train'] if m0 else '?'} training / "
            f"{m0['n_views']['val'] if m0 else '?'} validation / {m0['n_views']['test'] if m0 else '?'} test views of "
            f"{args.size} rendered here, unlit texture colours, one ray per pixel (INF: 512x512 views of their "
            "data sets; the paper: 200 test views);",
            f"- {args.epochs} epochs with Adam lr {FieldConfig.lr:g} (INF: 1000 epochs at lr 1e-4; our budget is "
            "set by the 10-minute target on 2 CPU cores, and 1e-4 was measured to be far from converged within it);",
            "- N in {5, 15, 25, 35} functions (INF: 1,023 hand-picked of 4,096); lbo with our clamped cotangent "
            "weights and the lumped mass (INF: libigl's cotangent matrix, Voronoi mass);",
            "- SSIM with the Gaussian 11x11 window (INF: scikit-image's 7x7 uniform default); no LPIPS (no network weights here).",
            "",
            f"Grid: `{grid}` (rows: N; columns: ground truth, then {', '.join(args.embeddings)}, seed "
            f"{args.seeds[0]}, test view 0, its PSNR in the caption). Run time of the {len(results)} runs "
            f"(their metrics.json `seconds`, summed): {sum(r['seconds'] for r in results.values()) / 60:.0f} min.",
        ]
    )
    title = "Task D: intrinsic neural fields (Section 8.4, Table 6)"
    record_section(args.tag, title if args.tag == "fields" else f"{title}, {args.tag}", text)


if __name__ == "__main__":
    main()

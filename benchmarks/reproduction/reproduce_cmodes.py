"""Task C (Section 8.3): Lp compressed modes, G-GNN with one p-GGC layer against ADMM.

    python benchmarks/reproduction/reproduce_cmodes.py [--epochs E] [--admm-iters 10000] [--record]
    python benchmarks/reproduction/reproduce_cmodes.py --speed [--threads 2] [--record]

bunny2503 (the paper's "bunny2") with p = 0.1 and horse_quad (stand-in for the 2,500-vertex
"hand", docs/paper.md#stand-ins) with p = 0.5, Ne = 50: the parametric p-GGC G-GNN (Prop. 5.4), the
non-parametric one (Prop. 5.3), both trained with the loss (59) and localized within their span
(ggconv's defaults), the parametric one as the paper prints it (``--preset paper``: the raw output,
no localization), the ADMM baseline on (24), and the variant without DEC, each with the default
--sparsity / --layer-lam of ``ggconv cmodes``. Each run is what

    ggconv cmodes MESH --ne 50 --p P --layer pggc-param|pggc [--no-decoder] [--preset paper --no-localize]
    ggconv cmodes MESH --ne 50 --p P --method admm --max-iter N

computes; the outputs (modes.npy, modes.ply, metrics.json) go to --out (default
ggconv-out/reproduce-cmodes/). The first Ne Laplacian eigenvectors are listed for reference.
``--record`` writes the table, the checks and everything printed between
``<!-- cmodes:begin -->`` and ``<!-- cmodes:end -->`` in benchmarks/RESULTS.md. ``--speed`` times
only the speed target's two runs (bunny2503, p = 0.1: the parametric G-GNN for --epochs, ADMM to
convergence or its cap) with the machine's load recorded (section ``cmodes-speed``).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/: the shared helpers
from _results import add_output_arguments, finish, header, record_section  # noqa: E402  (benchmarks/ is on sys.path)

ROOT = Path(__file__).resolve().parents[2]
MESHES = ROOT.parent / "shared" / "meshes" / "common"
CASES = [("bunny2503.obj", 0.1, "bunny2"), ("horse_quad.obj", 0.5, "hand")]
PAPER = {  # Section 8.3
    ("bunny2503.obj", "pggc-param"): "EOR 8.93e-5",
    ("horse_quad.obj", "pggc-param"): "EOR 8.93e-5",
    ("bunny2503.obj", "pggc"): "EOR 1.12e-3",
    ("horse_quad.obj", "pggc"): "EOR 1.12e-3",
    ("bunny2503.obj", "admm"): "SR 2e-3",
    ("horse_quad.obj", "admm"): "SR 3e-2",
}
# (key, label, CModesConfig options); the last row is our variant, not the paper's method
METHODS = [
    ("pggc-param", "G-GNN, parametric p-GGC (default)", {"layer": "pggc-param"}),
    ("pggc", "G-GNN, non-parametric p-GGC (default)", {"layer": "pggc"}),
    (
        "paper",
        "G-GNN, parametric p-GGC, as printed (--preset paper --no-localize)",
        {"layer": "pggc-param", "localize": False, "preset": "paper"},
    ),
    ("admm", "ADMM (24)", {"method": "admm"}),
    (
        "no-decoder",
        "variant: parametric p-GGC, no DEC (--no-decoder)",
        {"layer": "pggc-param", "decoder": False},
    ),
]


def _config(ne: int, p: float, options: dict, epochs: int | None, admm_iters: int):
    from ggconv.spectral import PRESETS
    from ggconv.tasks.cmodes import CModesConfig

    options = dict(options)
    training = dict(PRESETS[options.pop("preset")]) if "preset" in options else {}
    if epochs is not None:
        training["epochs"] = epochs
    return CModesConfig(ne=ne, p=p, max_iter=admm_iters, training=training, **options)


def _speed(args) -> str:
    import torch

    from ggconv import build_operators, load_mesh
    from ggconv.tasks.cmodes import compute_cmodes

    name, p, _ = CASES[0]
    load_before = os.getloadavg()
    mesh = load_mesh(MESHES / name)
    ops = build_operators(mesh)
    lines = []
    for method in ("ggnn", "admm"):
        cfg = _config(args.ne, p, {"method": method}, args.epochs, args.admm_iters)
        t0 = time.perf_counter()
        m = compute_cmodes(mesh, ops, cfg, progress=False).metrics
        seconds = time.perf_counter() - t0
        if method == "admm":
            stop = f"{m['iterations']} iterations ({'converged' if m['converged'] else 'its cap'})"
            label = "ADMM (24)"
        else:
            stop = f"{m['iterations']} epochs (a fixed budget) + localization"
            label = "G-GNN, parametric p-GGC"
        lines.append(
            f"| {label} | {stop} | {seconds:.1f} | {m['seconds']:.1f} | {m['SR']['mean']:.2e} | "
            f"{m['sparsity']['mean']:.3f} |"
        )
    return (
        header(
            f"--speed --epochs {args.epochs} --admm-iters {args.admm_iters} "
            f"--threads {args.threads}{' --record' if args.record else ''}",
            machine_note=f", torch {torch.__version__} ({torch.get_num_threads()} threads); "
            f"load average before {load_before[0]:.2f}, after {os.getloadavg()[0]:.2f}",
        )
        + "\n"
        f"{name} ({mesh.n_vertices:,} vertices), p = {p}, Ne = {args.ne}, default --sparsity of each method. "
        "Wall = the whole run (operators built once before; pictures not drawn); solver = the run's own "
        "`seconds` (training or iterations only).\n\n"
        "| method | stopped after | wall s | solver s | SR | sparsity |\n|---|---|---|---|---|---|\n"
        + "\n".join(lines)
        + "\n"
    )


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--epochs", type=int, default=None, help="G-GNN epochs (default: cmodes' own)")
    parser.add_argument("--admm-iters", type=int, default=10000)
    parser.add_argument("--ne", type=int, default=50)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--out", type=Path, default=Path("ggconv-out") / "reproduce-cmodes")
    parser.add_argument("--speed", action="store_true", help="time the speed target's two runs instead")
    add_output_arguments(parser)
    args = parser.parse_args()
    import numpy as np
    import torch

    torch.set_num_threads(args.threads)
    if args.speed:
        text = _speed(args)
        finish(args, "cmodes-speed", "Task C: the speed target", text)
        return

    from ggconv import build_operators, load_mesh, metrics
    from ggconv.tasks.cmodes import TRAINING, compute_cmodes, write_outputs

    printed: list[str] = []

    def say(line: str = "") -> None:
        print(line, flush=True)
        printed.append(line)

    rows, results, pictures = [], {}, set()
    t_all = time.perf_counter()
    for name, p, paper_name in CASES:
        path = MESHES / name
        if not path.exists():
            sys.exit(f"error: {path} not found (the shared meshes are needed)")
        mesh = load_mesh(path)
        ops = build_operators(mesh)
        for key, label, options in METHODS:
            cfg = _config(args.ne, p, options, args.epochs, args.admm_iters)
            say(f"{name} p={p} {label}: running ...")
            res = compute_cmodes(mesh, ops, cfg, progress=False)
            out = args.out / f"{Path(name).stem}-{key}"
            out.mkdir(parents=True, exist_ok=True)
            write_outputs(mesh, ops, res, out)
            m = res.metrics
            pictures.add(str(m["pictures"]) if not isinstance(m["pictures"], Path) else "written")
            results[(name, key)] = m
            if cfg.method == "admm":
                its = f"{m['iterations']} ({'converged' if m['converged'] else 'cap'}), ‖Φ-Q‖ {m['phi_minus_q']:.2g}"
            else:
                its = f"{m['iterations']} epochs (fixed)"
                if "localization" in m:
                    loc = m["localization"]
                    its += (
                        f" + {loc['iterations']} localization ({'converged' if loc['converged'] else 'cap'})"
                    )
            lam = "–" if m["config"]["layer_lam"] is None else f"{m['config']['layer_lam']:g}"
            sparsity = f"{m['config']['sparsity']:g}" if cfg.method == "admm" or cfg.localizes else "–"
            say(
                f"  λ = {lam}, S = {sparsity}, {its}, {m['seconds']:.0f} s: EOR {m['EOR']['mean']:.3e} "
                f"ER {m['ER']['mean']:.3e} SR {m['SR']['mean']:.3e} sparsity {m['sparsity']['mean']:.3f} "
                f"support area {m['support_area']['mean']:.3f} zero modes {m['zero_modes']}"
            )
            rows.append(
                f"| {name} ({paper_name}) | {p} | {label} | {lam} | {sparsity} | {its} | "
                f"{m['EOR']['mean']:.2e} | {m['ER']['mean']:.2e} | {m['SR']['mean']:.2e} | "
                f"{m['sparsity']['mean']:.3f} | {m['zero_modes']} | {m['support_area']['mean']:.3f} | "
                f"{m['seconds']:.0f} | {PAPER.get((name, key), '–')} |"
            )
        eig = m["eigenvectors"]
        from ggconv.baselines.admm import initial_modes

        vecs = initial_modes(ops.laplacian, args.ne, np.ones(ops.n_vertices))
        sr_eig = metrics.sr(mesh.vertices, metrics.reconstruct(vecs, mesh.vertices))
        rows.append(
            f"| {name} ({paper_name}) | – | first {args.ne} eigenvectors of L (reference) | – | – | – | "
            f"0 | 0 | {sr_eig:.2e} | {eig['sparsity']:.3f} | 0 | {eig['support_area']:.3f} | – | – |"
        )
        results[(name, "eig")] = {"SR": sr_eig, **eig}
        say(f"  first {args.ne} eigenvectors: SR {sr_eig:.3e} sparsity {eig['sparsity']:.3f}")

    checks = []
    for name, _, _ in CASES:
        admm, eig = results[(name, "admm")], results[(name, "eig")]
        for key in ("pggc-param", "pggc", "paper"):
            m = results[(name, key)]
            eor, sr, sparsity = m["EOR"]["mean"], m["SR"]["mean"], m["sparsity"]["mean"]
            met = eor <= 1e-4 and sr < admm["SR"]["mean"] and sparsity < 0.9
            checks.append(
                f"- {name}, {key}: EOR {eor:.2e} (<= 1e-4: {'yes' if eor <= 1e-4 else 'no'}), SR {sr:.2e} "
                f"vs ADMM {admm['SR']['mean']:.2e} (lower: {'yes' if sr < admm['SR']['mean'] else 'no'}), "
                f"sparsity {sparsity:.3f} (< 0.9: {'yes' if sparsity < 0.9 else 'no'}; eigenvectors "
                f"{eig['sparsity']:.3f}): target {'met' if met else 'NOT met'}"
            )
        checks.append(
            f"- {name}, ADMM: {'converged to its tolerances' if admm['converged'] else 'stopped at the cap'} "
            f"after {admm['iterations']} iterations; sparsity {admm['sparsity']['mean']:.3f}"
        )
    for line in checks:
        say(line)
    say(f"total {time.perf_counter() - t_all:.0f} s")
    if args.record:
        text = (
            header(
                f"{f'--epochs {args.epochs} ' if args.epochs else ''}--admm-iters {args.admm_iters} --record",
                commit_note="",
                machine_note=f" (shared with other jobs), torch {torch.__version__} "
                f"({args.threads} thread{'s' if args.threads > 1 else ''})",
            )
            + "\n"
            f"Ne = {args.ne}; G-GNN = GGNN(3, Ne, Ne, [p-GGC]) (28) trained with the loss (59), "
            f"training {TRAINING}{f' but {args.epochs} epochs' if args.epochs else ''} (a fixed budget) through the "
            "orthonormal output, then localized within the span (ADMM on (24) over rotations, weight S); the "
            "`paper` row trains `--preset paper` (raw output, Adam lr 1e-3) and is not localized. ADMM from the "
            f"first Ne eigenvectors, ρ0 = 1, stops on the residuals or at {args.admm_iters} iterations "
            "(which one is given). λ = --layer-lam (the p-GGC energy (44)/(47)), S = --sparsity (1/μ of "
            "(24), ADMM's and the localization's); defaults from the search (section cmodes-search). sparsity = mean fraction of entries above 1e-3 of "
            "their mode's max |ψ|; support area likewise, by lumped vertex area; zero modes = modes that "
            "vanish everywhere (they count as sparsity 0). The last row per mesh is our variant without DEC, "
            "not the paper's method. "
            "SR = ‖M - M^(K)‖_F / n_v, M^(K) = x xᵀ M (26). Time = training / solver seconds.\n\n"
            "| mesh | p | method | λ | S | iterations | EOR | ER | SR | sparsity | zero modes | support area | s | paper |\n"
            "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n" + "\n".join(rows) + "\n\n"
            "Checks:\n" + "\n".join(checks) + "\n\n"
            f"Pictures: {', '.join(sorted(pictures))}.\n\nPrinted:\n\n```\n" + "\n".join(printed) + "\n```\n"
        )
        record_section("cmodes", "Task C: Lp compressed modes (Section 8.3)", text)


if __name__ == "__main__":
    main()

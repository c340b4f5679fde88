"""``ggconv denoise --eggc-smooth auto``: when to smooth after the E-GGC normal filter, and how much.

    python benchmarks/search/search_smooth.py [--jobs 2] [--record]

The TV flow of ``eggc-normals`` (p 1.01) keeps the creases of piecewise-flat shapes and leaves
false creases on curved ones; Taubin smoothing after it removes those and rounds the real ones.
Where the filtered mesh's Gauss-map spread (``ggconv.denoise.gauss_map_spread``: the share of
2,000 sphere cells that holds 80% of the area by normal) exceeds τ — a statistic of the noisy run
alone — the rule filters the noisy mesh again at exponent p_c for R_c rounds (a curved shape may
want less than a total variation) and smooths it by Taubin iterations, their count either
"white" — the first even count at which the residual against the noisy mesh is uncorrelated
across edges (``ggconv.denoise.whitest_taubin``) — or N = c × level² (even), with level the noise
level σ̂/h estimated from the noisy mesh (:func:`noise_level_of`: Taubin's N iterations smooth over
about sqrt(N) edges, so noise σ wants N ∝ (σ/h)²); elsewhere it runs F more filter rounds with
range weights of width σ_r on the dual graph (more rounds straighten a flat shape's creases and
flatten curved ones into facets; σ_r = 0: no range weight).

Search set: the three tuning folders and the noisy copies (58) of ``SYNTHETIC_TUNING``
(benchmarks/_denoise_sets.py: common shapes that are no evaluation shape, and the tuning folders'
clean meshes at other levels, curved ones at 0.1 and 0.2 too; the three folders alone hold one
curved shape). Grid: the dual graph's weights (``ggconv.denoise.DUAL_WEIGHTS``: unit, or each pair of
faces by the length of the edge they share; every filter round of the row uses them); the count
in ``SCALES`` (c 250-2000, or white); (p_c, R_c) in
``CURVED_FILTERS`` (p 1.01-2, 5 or 10 rounds); F in {0, 10, 20, 30, 45, 60}; σ_r in {0, 0.2, 0.3,
0.5}; τ at every midpoint between consecutive spreads of the search set (and below and above
all). Rule, fixed before looking: the setting with the lowest mean MAD over the search set, ties
to unit weights, then the filter's own p and rounds, then smaller c (white last), fewer F,
smaller σ_r. F stops at
60 for cost (60 rounds are 6x the filter's own): the grid was first {0, ..., 30} (chose 30, its
edge), then up to 120, which chose F 120, σ_r 0.2 for a mean of 6.99° against 7.01° at F 60 — one
mesh (gnf-twelve0.5imp) gaining, the others flat or worse — not worth twice the time. The curved
branch's count was first a fixed N in {10, ..., 160} (chose 80 after p 1.5; section smooth-search
before 2026-12-18's seventh session), which oversmoothed low noise and undersmoothed heavy noise;
then c × level² (c 1000 chosen, section smooth-search at d0a5e4e); the whiteness count and the
length weights were added in the eighth session. The evaluation folders are then denoised once with the filter alone (the
previous default), with the rule, with Taubin and with bilateral filtering at their defaults;
their clean meshes are read only to score. ``--record`` writes the section ``smooth-search``.
"""

from __future__ import annotations

import argparse
import sys
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/: the shared helpers
from _denoise_sets import SYNTHETIC_SEED, SYNTHETIC_TUNING, TUNING, split_of  # noqa: E402
from _results import add_output_arguments, code_commit, finish, header  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
MESHES = ROOT.parent / "shared" / "meshes"
DATA = MESHES / "denoise"
#: the curved branch's Taubin count: N = c × level² (even), level the noise level estimated from the noisy
#: mesh; or "white": the first even count whose residual is white (``ggconv.denoise.whitest_taubin``)
SCALES = (250, 500, 700, 1000, 1400, 2000, "white")
#: the curved branch's filter (p, rounds), the first the filter's defaults (no rerun)
CURVED_FILTERS = (
    (1.01, 10),
    (1.01, 5),
    (1.3, 10),
    (1.3, 5),
    (1.5, 10),
    (1.5, 5),
    (1.8, 10),
    (1.8, 5),
    (2.0, 10),
    (2.0, 5),
)
#: for comparison: the previous rule's curved finish (p, rounds, a fixed Taubin count)
PREVIOUS_CURVED = (1.5, 10, 80)
EXTRA_ROUNDS = (0, 10, 20, 30, 45, 60)
RANGE_SIGMAS = (0.0, 0.2, 0.3, 0.5)


def noise_level_of(vertices, triangles) -> float:
    """σ̂/h of ``ggconv.denoise.estimate_noise_level`` over the triangles' edges, read as at most 1."""
    import numpy as np

    from ggconv.denoise import estimate_noise_level, triangle_edges

    level = estimate_noise_level(vertices, triangles, triangle_edges(triangles))["level"]
    return min(float(level), 1.0) if np.isfinite(level) else 1.0


def curved_smoothing_iterations(level: float, scale: float) -> int:
    """``scale × level²`` Taubin iterations, rounded to an even count. N iterations of Taubin's
    filter smooth over about sqrt(N) edges, so noise of standard deviation σ wants N ∝ (σ/h)².
    Even: trimesh counts the λ and the μ step as one iteration each, so an even count ends on μ
    (no leftover shrinking step) and two even counts compose (N after M is N + M)."""
    return 2 * int(round(scale * level**2 / 2))


def _flat_key(extra, sigma):
    return "R+0" if extra == 0 else f"R+{extra} σ{sigma:g}"


def _curved_key(p, rounds, scale):
    return f"p{p:g} R{rounds} " + ("white" if scale == "white" else f"×{scale:g}")


def _case(spec):
    """(name, noisy vertices, triangles, clean vertices) of a folder name or a synthetic spec."""
    from ggconv import load_mesh
    from ggconv.denoise import add_noise
    from ggconv.tasks.denoise import load_reference

    if isinstance(spec, str):
        mesh = load_mesh(DATA / spec / "noisy.obj")
        return spec, mesh.vertices, mesh.triangles, load_reference(mesh, DATA / spec / "clean.obj")[0]
    path, level = spec
    mesh = load_mesh(MESHES / path)
    name = f"{Path(path).parent.name if path.startswith('denoise/') else Path(path).stem}@{level:g}"
    noisy = add_noise(mesh.vertices, mesh.triangles, mesh.edges, level, rng=SYNTHETIC_SEED)
    return name, noisy, mesh.triangles, mesh.vertices


def _search_row(job):
    import numpy as np
    import torch

    from ggconv import metrics
    from ggconv.baselines.denoise import taubin
    from ggconv.denoise import (
        NormalFilterConfig,
        gauss_map_spread,
        normal_filter_rounds,
        whitest_taubin,
    )

    torch.set_num_threads(1)
    spec, weights = job
    name, v, t, clean = _case(spec)
    config = NormalFilterConfig(smooth=0, dual_weights=weights)
    level = noise_level_of(v, t)
    count = {c: curved_smoothing_iterations(level, c) for c in SCALES if c != "white"}
    white, white_count, _ = whitest_taubin(v, v, t)
    row = {
        "case": name,
        "n_v": len(v),
        "noisy": metrics.mad(v, clean, t),
        "level": level,
        "taubin": metrics.mad(taubin(v, t), clean, t),
        "taubin white": metrics.mad(white, clean, t),
        "white counts": {"taubin": white_count},
    }
    counts = sorted({*count.values(), PREVIOUS_CURVED[2]})
    filtered = {}  # (p, rounds) -> the noisy mesh filtered; the filter's own is CURVED_FILTERS[0]
    for p in sorted({p for p, _ in CURVED_FILTERS}):
        x, done = np.asarray(v, dtype=np.float64), 0
        for rounds in sorted(r for q, r in CURVED_FILTERS if q == p):
            x, done = normal_filter_rounds(x, t, replace(config, p=p), rounds - done), rounds
            filtered[p, rounds] = x
            smoothed, mads, at = x, {}, 0
            for n in counts:  # even counts compose: N after M is N + M (curved_smoothing_iterations)
                smoothed, at = taubin(smoothed, t, iterations=n - at), n
                mads[n] = metrics.mad(smoothed, clean, t)
            row.update({_curved_key(p, rounds, c): mads[count[c]] for c in count})
            white, row["white counts"][p, rounds], _ = whitest_taubin(x, v, t)
            row[_curved_key(p, rounds, "white")] = metrics.mad(white, clean, t)
            if (p, rounds) == PREVIOUS_CURVED[:2]:
                row["previous"] = mads[PREVIOUS_CURVED[2]]
    filtered = filtered[config.p, config.rounds]
    row["spread"] = gauss_map_spread(filtered, t)
    row["R+0"] = metrics.mad(filtered, clean, t)
    for sigma in RANGE_SIGMAS:
        more, done = filtered, 0
        for extra in EXTRA_ROUNDS[1:]:
            more, done = normal_filter_rounds(more, t, config, extra - done, sigma), extra
            row[_flat_key(extra, sigma)] = metrics.mad(more, clean, t)
    return row


def _evaluation_row(folder):
    import torch

    from ggconv import metrics
    from ggconv.baselines.denoise import bilateral, taubin
    from ggconv.denoise import NormalFilterConfig, filter_normals_eggc

    torch.set_num_threads(1)
    name, v, t, clean = _case(folder)
    info: dict = {}
    auto = filter_normals_eggc(v, t, NormalFilterConfig(), info)
    return {
        "case": name,
        "split": split_of(name),
        "n_v": len(v),
        "noisy": metrics.mad(v, clean, t),
        "filter": metrics.mad(filter_normals_eggc(v, t, NormalFilterConfig(smooth=0)), clean, t),
        "auto": metrics.mad(auto, clean, t),
        "spread": info["gauss_map_spread"],
        "finish": (
            f"p {info.get('refiltered_p', NormalFilterConfig.p):g}, Taubin {info['smooth_iterations']} "
            f"(ρ {info['residual_whiteness']:+.3f})"
            if "residual_whiteness" in info
            else f"{info['extra_rounds']} more rounds"
        ),
        "taubin": metrics.mad(taubin(v, t), clean, t),
        "bilateral": metrics.mad(bilateral(v, t), clean, t),
    }


def choose(rows):
    """(p_c, R_c, c, F, σ_r, τ, mean) of the rule: lowest mean MAD of 'where spread > τ, the filter
    at p_c, R_c rounds then c × level² (even) Taubin iterations; else F more rounds at σ_r'; ties go
    to the earlier of CURVED_FILTERS, then smaller c, then fewer F, then smaller σ_r."""
    import numpy as np

    spreads = sorted({r["spread"] for r in rows})
    taus = [spreads[0] / 2] + [(a + b) / 2 for a, b in zip(spreads, spreads[1:])] + [spreads[-1] + 1.0]
    best = None
    for p, rounds in CURVED_FILTERS:
        for n in SCALES:
            curved = _curved_key(p, rounds, n)
            for extra in EXTRA_ROUNDS:
                for sigma in RANGE_SIGMAS if extra else RANGE_SIGMAS[:1]:
                    flat = _flat_key(extra, sigma)
                    for tau in taus:
                        mean = float(np.mean([r[curved] if r["spread"] > tau else r[flat] for r in rows]))
                        if best is None or round(mean, 9) < round(best[-1], 9):
                            best = (p, rounds, n, extra, sigma, tau, mean)
    return best


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--jobs", type=int, default=2, help="worker processes, one thread each (default 2)")
    add_output_arguments(parser)
    args = parser.parse_args()
    import numpy as np
    import torch

    from ggconv.denoise import AUTO_SMOOTH, DUAL_WEIGHTS, NORMAL_DEFAULTS

    if not DATA.is_dir():
        raise SystemExit(f"skipped: {DATA} is absent (the shared noisy/clean pairs)")
    commit = code_commit()  # at the start: the code the figures come from
    folders = sorted(
        p.name for p in DATA.iterdir() if (p / "noisy.obj").exists() and (p / "clean.obj").exists()
    )
    with ProcessPoolExecutor(args.jobs) as pool:
        specs = [*TUNING, *SYNTHETIC_TUNING]
        rows = list(pool.map(_search_row, [(spec, w) for w in DUAL_WEIGHTS for spec in specs]))
        for r in rows:
            print(r, flush=True)
        by_weights = {w: rows[i * len(specs) : (i + 1) * len(specs)] for i, w in enumerate(DUAL_WEIGHTS)}
        choices = {w: choose(group) for w, group in by_weights.items()}
        weights = min(DUAL_WEIGHTS, key=lambda w: round(choices[w][-1], 9))  # ties: the earlier (unit)
        search = by_weights[weights]
        p_c, r_c, n, extra, sigma, tau, mean = choices[weights]
        # the code's curved count is the whiteness rule (ggconv.denoise.whitest_taubin)
        chosen = (weights, p_c, r_c, n, extra, sigma, round(tau, 3)) == (
            NORMAL_DEFAULTS["dual_weights"],
            *(AUTO_SMOOTH[k] for k in ("curved_p", "curved_rounds")),
            "white",
            *(AUTO_SMOOTH[k] for k in ("flat_rounds", "range_sigma", "spread")),
        )
        evaluation = list(pool.map(_evaluation_row, [f for f in folders if split_of(f) == "evaluation"]))
    columns = (
        ["R+0"]
        + [_flat_key(k, g) for g in RANGE_SIGMAS for k in EXTRA_ROUNDS[1:]]
        + [_curved_key(q, rounds, n) for q, rounds in CURVED_FILTERS]
        + [_curved_key(p_c, r_c, k) for k in SCALES if k != n]
        + ["previous", "taubin", "taubin white"]
    )
    head = [
        "| case | vertices | noisy | level | spread | " + " | ".join(columns) + " | white N | rule |",
        "|---" * (len(columns) + 7) + "|",
    ]
    for r in sorted(search, key=lambda r: r["spread"]):
        rule = r[_curved_key(p_c, r_c, n)] if r["spread"] > tau else r[_flat_key(extra, sigma)]
        head.append(
            f"| {r['case']} | {r['n_v']:,} | {r['noisy']:.2f} | {r['level']:.3f} | {r['spread']:.3f} | "
            + " | ".join(f"{r[k]:.2f}" for k in columns)
            + f" | {r['white counts'][p_c, r_c]} | {rule:.2f} |"
        )
    head.append(
        f"| **mean ({len(search)})** | | {np.mean([r['noisy'] for r in search]):.2f} | | | "
        + " | ".join(f"{np.mean([r[k] for r in search]):.2f}" for k in columns)
        + f" | | **{mean:.2f}** |"
    )
    table = [
        "| folder | vertices | noisy | spread | auto's finish | eggc-normals, filter alone | eggc-normals, --eggc-smooth auto | Taubin | bilateral |",
        "|---" * 9 + "|",
    ]
    for r in evaluation:
        table.append(
            f"| {r['case']} | {r['n_v']:,} | {r['noisy']:.2f} | {r['spread']:.3f} | {r['finish']} | "
            f"{r['filter']:.2f} | {r['auto']:.2f} | {r['taubin']:.2f} | {r['bilateral']:.2f} |"
        )
    means = {
        k: float(np.mean([r[k] for r in evaluation]))
        for k in ("noisy", "filter", "auto", "taubin", "bilateral")
    }
    table.append(
        f"| **mean ({len(evaluation)})** | | {means['noisy']:.2f} | | | {means['filter']:.2f} | "
        f"**{means['auto']:.2f}** | {means['taubin']:.2f} | {means['bilateral']:.2f} |"
    )
    lines = [
        f"- {label}: below both Taubin and bilateral on {wins} of {len(evaluation)} folders "
        f"({wins / len(evaluation):.0%}); mean MAD {means[key]:.2f}°"
        for key, label in (("filter", "filter alone"), ("auto", "--eggc-smooth auto"))
        for wins in [sum(r[key] < min(r["taubin"], r["bilateral"]) for r in evaluation)]
    ]
    note = (
        "the code's AUTO_SMOOTH is this choice"
        if chosen
        else f"**the code's AUTO_SMOOTH {AUTO_SMOOTH} and dual weights {NORMAL_DEFAULTS['dual_weights']!r} differ "
        "from this choice: update them**"
    )
    others = "; ".join(
        f"{w}: mean {c[-1]:.2f}° (p_c {c[0]:g}, R_c {c[1]}, c {c[2]}, F {c[3]}, σ_r {c[4]:g}, τ {c[5]:.3f})"
        for w, c in choices.items()
    )
    text = "\n".join(
        [
            header(
                "--record",
                commit=commit,
                machine_note=f", torch {torch.__version__} ({args.jobs} jobs at 1 thread)",
            ),
            "",
            "`--eggc-smooth auto`: after the E-GGC normal filter (its defaults from normals-search), where the "
            "filtered mesh's Gauss-map spread exceeds τ the noisy mesh filtered again at p_c for R_c rounds, then "
            "Taubin iterations (λ 0.5, μ 0.53): c = white, until the residual against the noisy mesh is white (the first even "
            "count whose correlation across edges ρ reaches 0, `whitest_taubin`), or N = c × level², rounded to an even count "
            "(level: the noise level σ̂/h estimated from the noisy mesh); elsewhere F more filter rounds with range weights σ_r. "
            "MAD in degrees.",
            "",
            f"Search set: the tuning folders ({', '.join(TUNING)}) and noisy copies (58, seed {SYNTHETIC_SEED}) of "
            "clean meshes no evaluation folder holds (`SYNTHETIC_TUNING`, named shape@level). Rule: lowest mean "
            f"MAD, ties to the filter's own p and rounds, then smaller c (white last), fewer F, smaller σ_r, over each "
            f"weighting of the dual graph (`--eggc-weights`: unit, or by the shared edge's length), ties to unit. Best per "
            f"weighting: {others}. Chosen: weights {weights}, p_c {p_c:g}, "
            f"R_c {r_c}, c {n if n == 'white' else format(n, 'g')}, F {extra}, σ_r {sigma:g}, τ {tau:.3f} — {note}. Columns R+F σ: the filter with F more "
            "rounds at range width σ (σ0: no range weight; R+0: the filter alone, its default 10 rounds); p R ×c: the "
            "noisy mesh filtered at p for R rounds, then c × level² Taubin iterations (even) or (white) Taubin until the "
            "residual is white; previous: an earlier rule's curved finish "
            f"(p {PREVIOUS_CURVED[0]:g}, {PREVIOUS_CURVED[1]} rounds, then a fixed {PREVIOUS_CURVED[2]} iterations); "
            "taubin: Taubin alone at its defaults (50 iterations); taubin white: Taubin alone until the residual is white; "
            "white N: the count of the chosen filter's white column; rule: the chosen values.",
            "",
            *head,
            "",
            "The evaluation folders (never in the search), once each:",
            "",
            *table,
            "",
            *lines,
        ]
    )
    finish(args, "smooth-search", "Task E: smoothing after the normal filter (--eggc-smooth)", text)


if __name__ == "__main__":
    main()

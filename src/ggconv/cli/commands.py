"""The commands that take their inputs and write their results: each an ``_add_<name>(sub)`` that
declares its options and a handler that loads the inputs, calls its task and prints."""

from __future__ import annotations

import argparse
import json
import sys

from .._choices import WEIGHT_KINDS
from ..errors import GGConvError
from ._common import Parser, exit_status, finite_float, warn


def _info(args) -> int:
    from ..mesh import load_mesh, mesh_report

    mesh = load_mesh(args.mesh)
    from ..operators import build_operators  # torch loads only once the mesh is known to be good

    report = mesh_report(mesh)
    mesh_ops = build_operators(mesh, args.weights, cache=not args.no_cache)
    report["weights"] = mesh_ops.weight_stats()
    report["laplacian_norm_bound"] = mesh_ops.norm_bound
    report["warnings"] = list(mesh.warnings)
    if args.json:
        print(json.dumps(report))
        return 0
    warn(mesh)
    w = report["weights"]
    lines = [
        f"mesh            {args.mesh}",
        f"vertices        {report['n_vertices']} computational ({report['n_vertices_input']} in the file)",
        f"faces           {report['n_faces']} ({report['n_triangles']} triangles), {report['n_edges']} edges",
        f"components      {report['n_components']}",
        f"boundary loops  {report['n_boundary_loops']}",
        f"genus           {report['genus'] if report['genus'] is not None else 'n/a'}",
        f"weights         {w['kind']}: {w['n_negative']} negative"
        f"{' clamped to 0' if w['kind'] == 'cotan-clamped' else ''}, "
        f"{w['n_zero_degree']} vertices of zero degree",
        f"||L||_2         <= {mesh_ops.norm_bound:.6f}",
    ]
    print("\n".join(lines))
    return 0


def _add_weights_flag(parser) -> None:
    """``--weights``: the edge weights of the Laplacian, for every command that builds it from a mesh."""
    parser.add_argument(
        "--weights",
        choices=WEIGHT_KINDS,
        default="robust",
        help="edge weights of the Laplacian (default: robust)",
    )


def _add_info(sub) -> None:
    info = sub.add_parser("info", help="counts, topology and operator statistics of a mesh")
    info.add_argument("mesh", metavar="MESH", help="OBJ/PLY/OFF/STL/GLB file, or builtin:NAME")
    info.add_argument("--json", action="store_true", help="print one JSON object")
    _add_weights_flag(info)
    info.add_argument("--no-cache", action="store_true", help="do not read or write the operator cache")
    info.set_defaults(run=_info)


def _render(args) -> int:
    from ..render import render_to_file

    path, mesh = render_to_file(
        args.mesh,
        args.out,
        field=args.field,
        columns=args.columns,
        colormap=args.colormap,
        texture=args.texture,
        views=args.views,
        size=args.size,
        threshold=args.threshold,
        up=args.up,
        shading="flat" if args.flat else "smooth",
        colorbar=args.colorbar,
    )
    warn(mesh)
    print(f"wrote {path}")
    return 0


def _add_render(sub) -> None:
    p = sub.add_parser(
        "render", help="render a mesh, per-vertex fields or a texture to a PNG (CPU, headless)"
    )
    p.add_argument("mesh", metavar="MESH", help="OBJ/PLY/OFF/STL/GLB file, or builtin:NAME")
    p.add_argument(
        "--field",
        metavar="FILE",
        help="per-vertex values: .npy (n,) or (n, k), or a .ply with "
        "vertex scalar properties; n = computational or file vertices",
    )
    p.add_argument(
        "--columns", type=int, nargs="+", metavar="C", help="columns of the field to show (default: all)"
    )
    p.add_argument(
        "--colormap",
        default="diverging",
        help="diverging (blue-white-red, symmetric; default), "
        "thresholded (gray near zero) or sequential (viridis)",
    )
    p.add_argument(
        "--threshold",
        type=finite_float,
        help="thresholded: |value| below this is gray (default 1e-3 * max |column|)",
    )
    p.add_argument("--texture", metavar="IMAGE", help="texture image sampled with the mesh's UVs")
    p.add_argument(
        "--views", type=int, default=1, help="views turned around the up axis, side by side (default 1)"
    )
    p.add_argument("--size", default="800x800", metavar="WxH", help="pixels of one view (default 800x800)")
    p.add_argument("--up", default="y", help="up axis: x, y or z, optionally signed (default y)")
    p.add_argument("--flat", action="store_true", help="flat shading (face normals)")
    p.add_argument("--colorbar", action="store_true", help="a colour bar with its range under each panel")
    p.add_argument("--out", required=True, metavar="IMAGE.png", help="the PNG to write")
    p.set_defaults(run=_render)


def _view(args) -> int:
    from ..view import write_view

    path = write_view(args.source, args.out)
    print(f"wrote {path}")
    return 0


def _add_view(sub) -> None:
    p = sub.add_parser("view", help="a self-contained interactive HTML viewer of a mesh or an output folder")
    p.add_argument(
        "source",
        metavar="DIR_OR_MESH",
        help="an output folder of a command (its PLY/OBJ files and their per-vertex fields) or a mesh file",
    )
    p.add_argument(
        "--out",
        metavar="PAGE.html",
        help="the page to write (default: DIR/view.html, or <mesh name>-view.html in the current folder)",
    )
    p.set_defaults(run=_view)


def _add_run_folder_flags(parser, default_checkpoints: int) -> None:
    """--checkpoint-every and --overwrite, for the commands that train into a run folder."""
    parser.add_argument(
        "--checkpoint-every",
        type=int,
        default=None,
        metavar="N",
        help=f"epochs between checkpoints in the output folder, which --resume continues from "
        f"(default {default_checkpoints}; 0: only at the end or on Ctrl-C)",
    )
    _add_overwrite_flag(parser)


def _add_overwrite_flag(parser) -> None:
    parser.add_argument(
        "--overwrite",
        action="store_true",
        help="replace the outputs of an earlier run in the output folder (without it, such a folder "
        "is refused)",
    )


def _add_training_flags(parser, layer_name: str, default_k: str, epochs_note: str = "") -> None:
    """Flags of every command that trains a spectral G-GNN (eigen, reconstruct, cmodes).

    Options that a ``--preset`` sets default to None here, so that an explicit flag overrides the
    preset and the preset overrides SpectralConfig's default (:func:`_spectral_config`).
    """
    from ..spectral_config import (
        DEFAULT_EPOCHS,
        DTYPES,
        FLOAT32_FROM_VERTICES,
        INPUTS,
        LOSS_SCALES,
        OUTPUTS,
        POST_STEPS,
        PRESETS,
    )
    from ..spectral_config import SpectralConfig as d
    from ..training import OPTIMIZERS

    parser.add_argument(
        "mesh", metavar="MESH", help="OBJ/PLY/OFF/STL/GLB file, or builtin:NAME (e.g. builtin:blob)"
    )
    parser.add_argument(
        "--preset",
        choices=tuple(PRESETS),
        default=None,
        help="paper: the paper's method as printed (raw output, Adam lr 1e-3, K 1, γ1 = γ2 = 1); "
        "adam-raw: the raw output with the earlier Adam defaults (lr 0.03, γ2 100)",
    )
    parser.add_argument(
        "--epochs",
        type=int,
        default=None,
        help=f"Adam epochs or L-BFGS iterations (default: {DEFAULT_EPOCHS}{epochs_note})",
    )
    parser.add_argument(
        "--iters",
        type=int,
        default=None,
        help=f"iterations K of the {layer_name} layer (default: {default_k})",
    )
    parser.add_argument(
        "--gamma1",
        type=finite_float,
        default=None,
        help=f"weight of L1 in (59), the eigen-residual (default: {d.gamma1:g})",
    )
    parser.add_argument(
        "--gamma2",
        type=finite_float,
        default=None,
        help=f"weight of L2 in (59), orthonormality (default: {d.gamma2:g}; "
        "no effect with --output orthonormal, where L2 vanishes)",
    )
    parser.add_argument(
        "--loss-scale",
        choices=LOSS_SCALES,
        default=None,
        help=f"mesh / residual: γ1 and γ2 relative to the mesh's scales, L1 measured against the "
        f"coordinates' squared Rayleigh quotient / eigen residual (docs/paper.md#loss-scale); "
        f"none: (59) as printed (default: {d.loss_scale})",
    )
    parser.add_argument(
        "--lr",
        type=finite_float,
        default=None,
        help=f"Adam learning rate (default: {d.lr:g}; L-BFGS has a line search instead)",
    )
    parser.add_argument(
        "--output",
        choices=OUTPUTS,
        default=None,
        help=f"orthonormal: train through x (xᵀx)^-1/2, folded into DEC at the end; raw: the paper's "
        f"output (default: {d.output})",
    )
    parser.add_argument(
        "--post-step",
        choices=POST_STEPS,
        default=None,
        help=f"closed-form step folded into DEC after training: ritz (Rayleigh-Ritz in the output's "
        f"span), lowdin (nearest orthonormal basis) or none (default: {d.post_step})",
    )
    parser.add_argument(
        "--optimizer",
        choices=OPTIMIZERS,
        default=None,
        help=f"adam, lbfgs (strong-Wolfe line search; --epochs counts its iterations) or adam+lbfgs "
        f"(--epochs of Adam, then --lbfgs-iters) (default: {d.optimizer})",
    )
    parser.add_argument(
        "--lbfgs-iters", type=int, default=None, help="L-BFGS iterations after Adam (adam+lbfgs)"
    )
    parser.add_argument(
        "--dtype",
        choices=DTYPES,
        default=None,
        help=f"training precision; auto: float64 below {FLOAT32_FROM_VERTICES:,} vertices, float32 from "
        f"there on, going on in float64 where float32's L-BFGS stalls (default: {d.dtype}; metrics are "
        "always float64)",
    )
    parser.add_argument(
        "--mass",
        action="store_true",
        default=None,
        help="B-orthonormal Laplace-Beltrami eigenfunctions, (D - W) phi = lambda B phi with the lumped "
        "mass B, instead of the normalized L's",
    )
    parser.add_argument(
        "--input",
        choices=INPUTS,
        default=None,
        help=f"ENC input: xyz, or degree (coordinates weighted by sqrt(degree)) (default: {d.input})",
    )
    parser.add_argument(
        "--input-smoothing",
        type=int,
        default=None,
        metavar="M",
        help=f"S-GGC smoothing steps applied to the input once (default: {d.input_smoothing})",
    )
    parser.add_argument(
        "--width-factor",
        type=int,
        default=None,
        metavar="F",
        help=f"n_f = F x Ne, the width of ENC and the GGC layer (default: {d.width_factor}; the paper's: 1)",
    )
    parser.add_argument("--seed", type=int, default=d.seed, help=f"random seed (default: {d.seed})")
    _add_weights_flag(parser)
    parser.add_argument(
        "--device", choices=("cpu", "cuda"), default="cpu", help="where to train (default: cpu)"
    )
    parser.add_argument("--out", metavar="DIR", help="output folder (default: ggconv-out/<command>-<mesh>/)")
    parser.add_argument(
        "--resume", metavar="DIR", help="continue the run whose checkpoint is in DIR (same options)"
    )
    _add_run_folder_flags(parser, d.checkpoint_every)
    parser.add_argument("--no-pictures", action="store_true", help="do not write PNG figures")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


_TRAINING_FLAGS = {
    "epochs": "epochs",
    "iters": "K",
    "gamma1": "gamma1",
    "gamma2": "gamma2",
    "lr": "lr",
    "output": "output",
    "post_step": "post_step",
    "optimizer": "optimizer",
    "lbfgs_iters": "lbfgs_iters",
    "dtype": "dtype",
    "mass": "mass",
    "input": "input",
    "input_smoothing": "input_smoothing",
    "width_factor": "width_factor",
    "lam": "lam",
    "layers": "layers",
    "loss": "loss",
    "loss_scale": "loss_scale",
    "seed": "seed",
    "checkpoint_every": "checkpoint_every",
}


def _given_training_flags(args) -> dict:
    """The SpectralConfig fields set by flags given explicitly."""
    return {
        field: getattr(args, flag)
        for flag, field in _TRAINING_FLAGS.items()
        if getattr(args, flag, None) is not None
    }


def _spectral_config(args, ne: int):
    """SpectralConfig defaults, then ``--preset``, then the flags given explicitly."""
    from dataclasses import replace

    from ..spectral_config import SpectralConfig, with_preset

    return replace(with_preset(SpectralConfig(ne=ne), args.preset), **_given_training_flags(args))


def _add_spectral_flags(parser, eigen: bool = False) -> None:
    """The training flags plus the S-GGC ones (eigen, reconstruct); ``eigen`` adds the solved layer
    and the trace loss."""
    from ..spectral_config import EIGEN_EPOCHS, EIGEN_LAYERS, LOSSES
    from ..spectral_config import SpectralConfig as d

    note = f"; eigen's sggc-solve: {EIGEN_EPOCHS['sggc-solve']}" if eigen else ""
    _add_training_flags(parser, "S-GGC", "8 for sggc-param, 1 for sggc", note)
    layers = ("sggc-solve", "sggc-param", "sggc") if eigen else ("sggc-param", "sggc")
    parser.add_argument(
        "--layer",
        choices=layers,
        default=None if eigen else "sggc-param",
        help=(
            "sggc-solve: S-GGC solved to convergence, one sparse solve per layer (default; "
            "--preset: sggc-param), "
            if eigen
            else ""
        )
        + "sggc-param: parametric S-GGC (Prop. 5.2"
        + (")" if eigen else ", default)")
        + ", sggc: non-parametric (Prop. 5.1)",
    )
    parser.add_argument(
        "--layers",
        type=int,
        default=None,
        metavar="M",
        help=f"number M of GGC layers (default: {EIGEN_LAYERS['sggc-solve']} for sggc-solve, 1 otherwise)"
        if eigen
        else "number M of GGC layers (default: 1)",
    )
    parser.add_argument(
        "--loss",
        choices=LOSSES,
        default=None,
        help="trace: tr(xᵀLx) of the orthonormal output, minimal only on the lowest eigenspace; "
        "paper: (59) (default: " + ("trace for sggc-solve, paper otherwise" if eigen else "paper") + ")",
    )
    parser.add_argument(
        "--lam",
        type=finite_float,
        default=None,
        help=f"λ of the S-GGC energy (default: {d.lam}; sggc-solve: λ = LAM / n_v)",
    )


def _spectral_setup(args, command: str, ne_of):
    """Load the mesh and operators, build the config, choose the output folder.

    ``ne_of(n_vertices)`` gives Ne (or the largest of several) once the mesh is known.
    """
    from ..mesh import load_mesh
    from ..tasks._output import output_dir

    mesh = load_mesh(args.mesh)
    warn(mesh)
    from ..operators import build_operators

    mesh_ops = build_operators(mesh, args.weights)
    config = _spectral_config(args, ne_of(mesh.n_vertices))
    config.validate(mesh.n_vertices)
    out = output_dir(
        args.resume or args.out, command, mesh.name, resume=bool(args.resume), overwrite=args.overwrite
    )
    return mesh, mesh_ops, config, out


def _eigen(args) -> int:
    from ..eigen_model import check_refine
    from ..tasks.eigen import DEFAULT_LAYER, load_model, nearest_summary, run_eigen

    if args.refine is not None:
        check_refine(args.refine)
    pretrained = None if args.model is None else load_model(args.model)
    if pretrained is not None and args.ne != pretrained.config.ne:
        raise GGConvError(f"the model gives Ne = {pretrained.config.ne}, not --ne {args.ne}")
    mesh, mesh_ops, config, out = _spectral_setup(args, "eigen", lambda n: args.ne)
    result = run_eigen(
        mesh,
        mesh_ops,
        config,
        args.layer or ("sggc-param" if args.preset else DEFAULT_LAYER),
        out=out,
        resume=bool(args.resume),
        device=args.device,
        progress=not args.quiet,
        pictures=not args.no_pictures,
        pretrained=pretrained,
        refine_iterations=args.refine or 0,
        baseline=not args.no_baseline,
    ).metrics
    how = (
        f"{result['epochs']} epochs in {result['seconds']:.1f} s"
        if pretrained is None
        else f"model {args.model}, one forward pass in {result['seconds']:.1f} s"
    )
    if "refine" in result:
        how += f", {result['refine']['iterations']} LOBPCG iterations in {result['refine']['seconds']:.1f} s"
    lines = [
        f"{mesh.name}: {mesh.n_vertices} vertices, Ne = {config.ne}, {how}",
        f"  G-GNN    ER {result['ER']:.3e}  EOR {result['EOR']:.3e}  SR {result['SR']:.3e}",
    ]
    lz = result["lanczos"]
    if lz is not None:
        lines.append(f"           {nearest_summary(result)}; span loss {result['span_loss']:.2e}")
        lines.append(f"  Lanczos  SR {lz['SR']:.3e} ({lz['seconds']:.2f} s)")
    print("\n".join(lines))
    print(f"wrote {out}/")
    return exit_status(result["interrupted"], out)


def _add_eigen(sub) -> None:
    p = sub.add_parser("eigen", help="Task A: learned Laplacian eigenfunctions (Shape-DNA), the lowest Ne")
    _add_spectral_flags(p, eigen=True)
    p.add_argument("--ne", type=int, default=15, help="number of eigenfunctions Ne (default: 15)")
    p.add_argument(
        "--model",
        metavar="M",
        help="apply a model of 'ggconv eigen-train' (or 'default', the one shipped) instead of "
        "training: one forward pass and Rayleigh-Ritz; the training flags are the model's",
    )
    p.add_argument(
        "--refine",
        type=int,
        default=None,
        metavar="N",
        help="then at most N LOBPCG iterations preconditioned by algebraic multigrid (sparse "
        "products only, memory linear in the vertices); reported apart",
    )
    p.add_argument(
        "--no-baseline",
        action="store_true",
        help="skip the Lanczos baseline and what compares with it (span loss, nearest eigenvalues)",
    )
    p.set_defaults(run=_eigen)


def _eigen_train(args) -> int:
    from ..operators import build_operators
    from ..spectral_config import PretrainedConfig
    from ..tasks._output import check_model_path, clean_sources
    from ..tasks.eigen import run_eigen_train

    given = {
        "ne": args.ne,
        "layers": args.layers,
        "width_factor": args.width_factor,
        "lam": args.lam,
        "epochs": args.epochs,
        "seed": args.seed,
        "checkpoint_every": args.checkpoint_every,
    }
    config = PretrainedConfig(**{k: v for k, v in given.items() if v is not None})
    config.validate()  # before any mesh is read
    check_model_path(args.model)
    sources = clean_sources(args.meshes)
    meshes = [_surface(source, "a point cloud; eigen-train needs meshes with faces") for source in sources]
    mesh_ops = [build_operators(mesh, args.weights) for mesh in meshes]
    trained = run_eigen_train(
        meshes, mesh_ops, config, args.model, sources=sources, resume=args.resume, progress=not args.quiet
    )
    record = trained.record
    print(
        f"trained on {len(meshes)} meshes ({min(record['n_vertices']):,}-{max(record['n_vertices']):,} "
        f"vertices), {record['epochs']} L-BFGS iterations in {record['seconds']:.1f} s"
    )
    print(f"wrote {args.model} and {trained.record_path}")
    return exit_status(bool(record["interrupted"]))


def _add_eigen_train(sub) -> None:
    from ..spectral_config import PretrainedConfig as d

    p = sub.add_parser(
        "eigen-train",
        help="Task A: one G-GNN trained on many meshes that gives any mesh's lowest eigenpairs "
        "(apply it with 'ggconv eigen MESH --model M')",
    )
    p.add_argument(
        "meshes", metavar="MESHES", nargs="+", help="mesh files, builtin:NAME, or folders of mesh files"
    )
    p.add_argument("--model", required=True, metavar="M", help="the model file to write (.safetensors)")
    p.add_argument("--ne", type=int, default=None, help=f"eigenpairs the model gives (default: {d.ne})")
    p.add_argument("--layers", type=int, default=None, metavar="M", help=f"solved S-GGC layers ({d.layers})")
    p.add_argument(
        "--width-factor", type=int, default=None, metavar="F", help=f"n_f = F Ne (default: {d.width_factor})"
    )
    p.add_argument("--lam", type=finite_float, default=None, help=f"λ·n_v of the layers (default: {d.lam:g})")
    p.add_argument("--epochs", type=int, default=None, help=f"L-BFGS iterations (default: {d.epochs})")
    p.add_argument("--seed", type=int, default=None, help=f"random seed (default: {d.seed})")
    p.add_argument(
        "--checkpoint-every",
        type=int,
        default=None,
        metavar="N",
        help=f"iterations between checkpoints beside the model (default: {d.checkpoint_every})",
    )
    p.add_argument("--resume", action="store_true", help="continue from the model's checkpoint")
    _add_weights_flag(p)
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(run=_eigen_train)


def _reconstruct(args) -> int:
    from dataclasses import replace

    from ..tasks.reconstruct import format_table, parse_ne, run_reconstruct

    mesh, mesh_ops, config, out = _spectral_setup(args, "reconstruct", lambda n: max(parse_ne(args.ne, n)))
    ne_values = parse_ne(args.ne, mesh.n_vertices)
    result = run_reconstruct(
        mesh,
        mesh_ops,
        replace(config, ne=1),
        ne_values,
        args.layer,
        out=out,
        resume=bool(args.resume),
        device=args.device,
        progress=not args.quiet,
        pictures=not args.no_pictures,
    ).metrics
    print(f"{mesh.name}: {mesh.n_vertices} vertices; SR = ||M - M^(Ne)||_F / n_v")
    print(format_table(result))
    print(f"wrote {out}/")
    return exit_status(any(row["interrupted"] for row in result["rows"]), out)


def _add_reconstruct(sub) -> None:
    p = sub.add_parser(
        "reconstruct", help="Task B: shape reconstruction from Ne learned eigenfunctions vs. Lanczos"
    )
    _add_spectral_flags(p)
    p.add_argument(
        "--ne",
        nargs="+",
        default=["8", "15", "50%", "100%"],
        help="numbers of eigenfunctions, counts or percentages of n_v (default: 8 15 50%% 100%%)",
    )
    p.set_defaults(run=_reconstruct)


_DENOISE_NEEDS_FACES = "a point cloud; denoising needs a mesh with faces"


def _surface(source, refusal: str):
    """The mesh of ``source``; a point cloud is refused with ``SOURCE: refusal``."""
    from ..mesh import load_mesh

    mesh = load_mesh(source)
    if mesh.is_point_cloud:
        raise GGConvError(f"{source}: {refusal}")
    return mesh


def _cmodes(args) -> int:
    from ..operators import build_operators
    from ..spectral_config import PRESETS
    from ..tasks._output import output_dir
    from ..tasks.cmodes import CModesConfig, run_cmodes

    training = {**PRESETS.get(args.preset, {}), **_given_training_flags(args)}
    config = CModesConfig(
        ne=args.ne,
        p=args.p,
        method=args.method,
        layer=args.layer,
        sparsity=args.sparsity,
        layer_lam=args.layer_lam,
        localize=not args.no_localize,
        seed=args.seed,
        max_iter=args.max_iter,
        mass=bool(args.mass),
        decoder=not args.no_decoder,
        training=training,
    )
    config.validate()  # before the mesh is read
    mesh = _surface(args.mesh, "cmodes needs a surface mesh, not a point cloud")  # before the operators
    config.validate(mesh.n_vertices)
    mesh_ops = build_operators(mesh, args.weights)
    out = output_dir(
        args.resume or args.out, "cmodes", mesh.name, resume=bool(args.resume), overwrite=args.overwrite
    )
    result = run_cmodes(
        mesh,
        mesh_ops,
        config,
        out=out,
        resume=bool(args.resume),
        device=args.device,
        progress=not args.quiet,
        pictures=not args.no_pictures,
    )
    m = result.metrics
    how = f"{m['iterations']} {m['iterations_meaning']}"
    if args.method == "admm":
        how += f", stopped by {m['stopped_by']}, ||Phi - Q||_F = {m['phi_minus_q']:.3g}"
    kind = (
        args.layer + (", no DEC (variant)" if args.no_decoder else "")
        if args.method == "ggnn"
        else "variational"
    )
    weights = f"S {m['config']['sparsity']:g}" + (
        f", p-GGC lambda {m['config']['layer_lam']:g}" if args.method == "ggnn" else ""
    )
    if "localization" in m:
        how += f", localized in {m['localization']['iterations']} iterations"
    print(f"{args.method} ({kind}), Ne = {args.ne}, p = {args.p}, {weights}: {how}, {m['seconds']:.1f} s")
    print(
        f"EOR {m['EOR']['mean']:.3e}  ER {m['ER']['mean']:.3e}  SR {m['SR']['mean']:.3e}  "
        f"sparsity {m['sparsity']['mean']:.3f} (eigenvectors {m['eigenvectors']['sparsity']:.3f})  "
        f"support area {m['support_area']['mean']:.3f}  zero modes {m['zero_modes']}"
    )
    if isinstance(m.get("pictures"), str):
        print(f"pictures: {m['pictures']}")
    print(f"wrote {result.out_dir}/ (modes.npy, modes.ply, metrics.json)")
    return exit_status(bool(m.get("interrupted")), result.out_dir)


def _add_cmodes(sub) -> None:
    cm = sub.add_parser("cmodes", help="Lp compressed modes (Task C): G-GNN with a p-GGC layer, or ADMM")
    _add_training_flags(cm, "p-GGC", "1")
    cm.add_argument("--ne", type=int, required=True, help="number of modes Ne")
    cm.add_argument("--p", type=finite_float, required=True, help="exponent of the sparsity term, 0 < p <= 1")
    cm.add_argument(
        "--method",
        choices=("ggnn", "admm"),
        default="ggnn",
        help="ggnn: G-GNN with one p-GGC layer, loss (59) (default); admm: variational (24)",
    )
    cm.add_argument(
        "--layer",
        choices=("pggc-param", "pggc"),
        default="pggc-param",
        help="parametric (Prop. 5.4, default) or non-parametric (Prop. 5.3) p-GGC",
    )
    cm.add_argument(
        "--sparsity",
        type=finite_float,
        default=None,
        help="weight S of ||psi||_p^p in (24) (1/mu) on the normalized mesh: ADMM's, and the G-GNN's "
        "localization step's (default from benchmarks/search/search_cmodes.py)",
    )
    cm.add_argument(
        "--layer-lam",
        type=finite_float,
        default=None,
        help="lambda of the p-GGC energy (44)/(47) (default from benchmarks/search/search_cmodes.py)",
    )
    cm.add_argument(
        "--no-localize",
        action="store_true",
        help="G-GNN: keep the learned modes as trained, without rotating them to the sparsest "
        "orthonormal basis of their span",
    )
    cm.add_argument(
        "--no-decoder",
        action="store_true",
        help="variant, not the paper's method: drop DEC (and use the raw output) so the modes are "
        "the p-GGC output itself and GST's zeros survive (its own default --layer-lam)",
    )
    cm.add_argument("--max-iter", type=int, default=10000, help="ADMM iteration cap (default 10000)")
    cm.set_defaults(run=_cmodes)


def _parse_levels(text: str) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in text.split(":"))
    except ValueError:
        raise GGConvError(f"--levels must be LO:HI (e.g. 0.1:0.5), got {text!r}") from None
    return lo, hi  # their range is the task's to check


def _noise(args) -> int:
    from ..mesh import load_mesh
    from ..tasks.denoise import check_noise_options, run_noise

    check_noise_options(args.level, args.out)  # before the mesh is read
    path = run_noise(load_mesh(args.clean), args.level, args.out, seed=args.seed)
    print(f"noise level {args.level:g} x mean edge length along vertex normals (seed {args.seed})")
    print(f"wrote {path}")
    return 0


def _add_noise(sub) -> None:
    p = sub.add_parser("noise", help="Task E: add Gaussian noise along vertex normals, model (58)")
    p.add_argument("clean", metavar="CLEAN", help="mesh file (OBJ/PLY/OFF/STL/GLB) or builtin:NAME")
    p.add_argument(
        "--level",
        type=finite_float,
        required=True,
        help="noise level G >= 0: sigma = G x the mean edge length",
    )
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument(
        "--out", required=True, metavar="NOISY.obj", help="output OBJ (same vertex order and faces)"
    )
    p.set_defaults(run=_noise)


def _denoise_config(args, epochs_default: int):
    from dataclasses import replace

    from ..denoise import DenoiseConfig

    base = DenoiseConfig.paper() if args.preset == "paper" else DenoiseConfig()
    values = {
        "lam": args.lam,
        "p": args.p,
        "layers": args.layers,
        "K": args.iters,
        "width": args.width,
        "epochs": args.epochs if args.epochs is not None else epochs_default,
        "lr": args.lr,
        "seed": args.seed,
        "stop": getattr(args, "stop", None),
        "stop_factor": getattr(args, "stop_factor", None),
        "checkpoint_every": getattr(args, "checkpoint_every", None),
        "input_taubin": getattr(args, "input_taubin", None),
        "normal_weight": getattr(args, "normal_weight", None),
    }
    config = replace(base, **{k: v for k, v in values.items() if v is not None})
    config.validate()
    return config


def _add_ggnn_flags(p) -> None:
    from ..denoise import DEFAULTS as d
    from ..denoise import DenoiseConfig

    searched = "from benchmarks/search/search_denoise.py"
    p.add_argument(
        "--p",
        type=finite_float,
        default=None,
        help=f"E-GGC exponent, 1 < p <= 2 (default {d['p']:g}, {searched})",
    )
    p.add_argument(
        "--lam",
        type=finite_float,
        default=None,
        help=f"E-GGC fidelity weight lambda > 0 (default {d['lam']:g}, {searched})",
    )
    p.add_argument(
        "--layers", type=int, default=None, help=f"number M of E-GGC layers (default {DenoiseConfig.layers})"
    )
    p.add_argument(
        "--iters", type=int, default=None, help=f"E-GGC iterations K per layer (default {d['K']}, {searched})"
    )
    p.add_argument(
        "--width",
        type=int,
        default=None,
        help=f"feature width F of ENC/E-GGC (default {d['width']}, {searched})",
    )
    p.add_argument(
        "--lr", type=finite_float, default=None, help=f"Adam learning rate (default {d['lr']:g}, {searched})"
    )
    p.add_argument(
        "--preset",
        choices=("paper",),
        default=None,
        help="paper: the literal setting of Section 8.5 (lambda = 100, p = 1.8)",
    )
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def _denoise(args) -> int:
    from ..tasks._output import output_dir
    from ..tasks.denoise import (
        DenoiseRun,
        load_denoiser,
        load_learned,
        load_reference,
        resolve_method,
        run_denoise,
    )

    ggnn_only = [
        f"--{k.replace('_', '-')}"
        for k in (
            "lam",
            "p",
            "iters",
            "width",
            "layers",
            "lr",
            "epochs",
            "stop",
            "stop_factor",
            "checkpoint_every",
            "input_taubin",
            "normal_weight",
        )
        if getattr(args, k) is not None
    ] + (["--preset"] if args.preset else [])
    method = resolve_method(args.method, ggnn_options=bool(ggnn_only or args.model or args.resume))
    if method != "ggnn" and (ggnn_only or (args.model and method != "learned")):
        named = ggnn_only + (["--model"] if args.model and method != "learned" else [])
        raise GGConvError(
            f"{', '.join(named)} appl{'ies' if len(named) == 1 else 'y'} to --method ggnn only"
            + (" (--model also to --method learned)" if "--model" in named else "")
        )
    if method != "taubin" and any(
        v is not None for v in (args.taubin_lambda, args.taubin_mu, args.taubin_iters)
    ):
        raise GGConvError("--taubin-* options apply to --method taubin only")
    if method != "bilateral" and any(v is not None for v in (args.sigma_s, args.normal_iters)):
        raise GGConvError("--sigma-s and --normal-iters apply to --method bilateral only")
    if method != "eggc-normals" and any(
        v is not None
        for v in (
            args.eggc_p,
            args.eggc_lam,
            args.eggc_iters,
            args.eggc_rounds,
            args.eggc_eps,
            args.eggc_smooth,
            args.eggc_weights,
        )
    ):
        raise GGConvError(
            "--eggc-p, --eggc-lam, --eggc-iters, --eggc-rounds, --eggc-eps, --eggc-smooth and "
            "--eggc-weights apply to --method eggc-normals only"
        )
    if method not in ("bilateral", "eggc-normals") and args.vertex_iters is not None:
        raise GGConvError("--vertex-iters applies to --method bilateral or eggc-normals only")
    params = {
        "lamb": args.taubin_lambda,
        "nu": args.taubin_mu,
        "iterations": args.taubin_iters,
        "sigma_s": args.sigma_s,
        "normal_iterations": args.normal_iters,
        "vertex_iterations": args.vertex_iters,
        "p": args.eggc_p,
        "lam": args.eggc_lam,
        "K": args.eggc_iters,
        "rounds": args.eggc_rounds,
        "eps": args.eggc_eps,
        "smooth": args.eggc_smooth,
        "dual_weights": args.eggc_weights,
    }
    config = DenoiseRun(method, params=params)
    if method == "ggnn":
        config.ggnn = _denoise_config(args, 2000)
    config.validate()  # before the mesh is read
    learned = load_learned(args.model or "default") if method == "learned" else None
    mesh = _surface(args.noisy, _DENOISE_NEEDS_FACES)
    reference = load_reference(mesh, args.clean) if args.clean is not None else None
    out = output_dir(
        args.resume or args.out, "denoise", mesh.name, resume=bool(args.resume), overwrite=args.overwrite
    )
    result = run_denoise(
        mesh,
        None,  # the single-instance G-GNN builds the operators it needs
        config,
        out,
        source=str(args.noisy),
        model=learned or (load_denoiser(args.model, mesh) if args.model is not None else None),
        reference=reference,
        pictures=not args.no_pictures,
        progress=not args.quiet,
        resume=bool(args.resume),
    )
    record = result.record
    line = f"{method}: {record['n_vertices']} vertices, {record['seconds']:.1f} s"
    if method == "ggnn":
        c = record["config"]
        line += (
            f" ({record['mode']}; p = {c['p']:g}, lambda = {c['lam']:g}, K = {c['K']}, F = {c['width']}, "
            f"{c['layers']} layers, {record['epochs']} epochs)"
        )
    print(line)
    if "MAD" in record:
        print(
            f"MAD {record['MAD_noisy']:.2f} -> {record['MAD']:.2f} deg  SR {record['SR']:.3e}  "
            f"chamfer {record['chamfer']:.3e}  hausdorff {record['hausdorff']:.3e}"
        )
    if isinstance(record.get("picture"), str) and record["picture"].startswith("not written"):
        print(f"picture {record['picture']}", file=sys.stderr)
    picture = record.get("picture") and not str(record["picture"]).startswith("not")
    print(f"wrote {out}/ (denoised.obj, metrics.json{', denoise.png' if picture else ''})")
    return exit_status(bool(record.get("interrupted")), out)


def _auto_or_count(text: str):
    if text == "auto":
        return text
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected 'auto' or an integer, got {text!r}") from None


def _add_denoise(sub) -> None:
    from .._choices import DENOISE_METHODS
    from ..denoise import AUTO_SMOOTH, DUAL_WEIGHTS, NORMAL_DEFAULTS, STOP_RULES, DenoiseConfig

    p = sub.add_parser("denoise", help="Task E: denoise a mesh (G-GNN of E-GGC layers, Taubin, bilateral)")
    p.add_argument("noisy", metavar="NOISY", help="noisy mesh file (OBJ/PLY/OFF/STL/GLB)")
    p.add_argument(
        "--method",
        choices=DENOISE_METHODS,
        default=None,
        help="learned: the learned normal filter (parametric E-GGC rounds on the dual graph + vertex "
        "update, trained once on many meshes; --model, default the shipped one); eggc-normals: the "
        "fixed E-GGC layer on the face normals (dual graph) + vertex update "
        "(the default); ggnn: the single-instance G-GNN of the paper (the default when a "
        "G-GNN option such as --epochs, --model or --resume is given); taubin: lambda|mu "
        "smoothing; bilateral: bilateral normal filtering + vertex update",
    )
    _add_ggnn_flags(p)
    p.add_argument("--epochs", type=int, default=None, help="G-GNN training epochs, at most (default 2000)")
    p.add_argument(
        "--stop",
        choices=STOP_RULES,
        default=None,
        help="discrepancy (default; --preset paper: epochs): stop at the first epoch whose residual "
        "||x - noisy||^2 reaches stop-factor x n sigma^2, sigma the noise estimated from the noisy "
        "mesh, --epochs being a cap; epochs: train all of them",
    )
    p.add_argument(
        "--stop-factor",
        type=finite_float,
        default=None,
        help="discrepancy: stop at stop-factor x n sigma^2 (default 1.2, from "
        "benchmarks/search/search_stop.py)",
    )
    p.add_argument(
        "--model",
        metavar="MODEL.safetensors",
        default=None,
        help="ggnn: infer with a model from 'ggconv denoise-train --method ggnn' instead of training; "
        "learned: the filter from 'ggconv denoise-train' to apply (default: the shipped one)",
    )
    p.add_argument("--taubin-lambda", type=finite_float, default=None, help="Taubin lambda (default 0.5)")
    p.add_argument("--taubin-mu", type=finite_float, default=None, help="Taubin mu, positive (default 0.53)")
    p.add_argument("--taubin-iters", type=int, default=None, help="Taubin iterations (default 50)")
    p.add_argument(
        "--sigma-s", type=finite_float, default=None, help="bilateral normal-range sigma (default 0.35)"
    )
    p.add_argument(
        "--normal-iters", type=int, default=None, help="bilateral normal-filter iterations (default 20)"
    )
    p.add_argument(
        "--vertex-iters",
        type=int,
        default=None,
        help="bilateral / eggc-normals vertex-update iterations (default 20)",
    )
    n = NORMAL_DEFAULTS
    p.add_argument(
        "--eggc-p",
        type=finite_float,
        default=None,
        help=f"eggc-normals: E-GGC exponent, 1 < p <= 2 (default {n['p']:g})",
    )
    p.add_argument(
        "--eggc-lam",
        type=finite_float,
        default=None,
        help=f"eggc-normals: fidelity weight (default {n['lam']:g})",
    )
    p.add_argument(
        "--eggc-iters", type=int, default=None, help=f"eggc-normals: E-GGC iterations (default {n['K']})"
    )
    p.add_argument(
        "--eggc-rounds",
        type=int,
        default=None,
        help=f"eggc-normals: filter-then-update rounds (default {n['rounds']})",
    )
    p.add_argument(
        "--eggc-eps",
        type=finite_float,
        default=None,
        help=f"eggc-normals: E-GGC guard factor (default {n['eps']:g})",
    )
    p.add_argument(
        "--eggc-weights",
        choices=DUAL_WEIGHTS,
        default=None,
        help="eggc-normals: weights of the dual graph, unit or by the length of the edge two faces share "
        f"(the discrete total variation on the surface) (default {n['dual_weights']})",
    )
    p.add_argument(
        "--eggc-smooth",
        type=_auto_or_count,
        default=None,
        metavar="auto|N",
        help=f"eggc-normals: Taubin iterations after the filter; auto: where the filtered normals' Gauss-map "
        f"spread exceeds {AUTO_SMOOTH['spread']:g} (curved shapes), the filter again at p "
        f"{AUTO_SMOOTH['curved_p']:g}, then Taubin iterations until the residual against the noisy "
        f"mesh is white (uncorrelated across edges), "
        f"else {AUTO_SMOOTH['flat_rounds']} more filter rounds with range weights (sigma_r "
        f"{AUTO_SMOOTH['range_sigma']:g}) (default {n['smooth']})",
    )
    p.add_argument(
        "--clean",
        metavar="CLEAN",
        default=None,
        help="ground truth (same vertices and faces) for MAD, SR, Chamfer, Hausdorff; "
        "only measured, never used to stop or tune the run",
    )
    p.add_argument(
        "--input-taubin",
        type=int,
        default=None,
        metavar="N",
        help="G-GNN: its input is N Taubin iterations of the noisy mesh (Deep Mesh Prior's smoothed input; "
        "the loss still fits the noisy mesh); default 0, the paper's input",
    )
    p.add_argument(
        "--normal-weight",
        type=finite_float,
        default=None,
        metavar="C",
        help="G-GNN: add Deep Mesh Prior's bilateral-normal consistency term to the loss, "
        "starting at C times the residual the stop rule aims at; default 0, the paper's loss",
    )
    p.add_argument("--resume", metavar="DIR", help="continue the G-GNN run whose checkpoint is in DIR")
    _add_run_folder_flags(p, DenoiseConfig.checkpoint_every)
    p.add_argument("--no-pictures", action="store_true", help="do not write denoise.png")
    p.add_argument(
        "--out", metavar="DIR", default=None, help="output folder (default ggconv-out/denoise-<mesh name>/)"
    )
    p.set_defaults(run=_denoise)


_GGNN_TRAIN_FLAGS = ("copies", "test_copies", "epochs", "p", "lam", "layers", "iters", "width", "preset")


def _denoise_train(args) -> int:
    ggnn_only = [f"--{k.replace('_', '-')}" for k in _GGNN_TRAIN_FLAGS if getattr(args, k) is not None]
    method = args.method or ("ggnn" if ggnn_only else "learned")
    if method == "learned":
        if ggnn_only:
            raise GGConvError(f"{', '.join(ggnn_only)} apply to --method ggnn only")
        return _filter_train(args)
    if args.steps is not None or args.impulsive is not None or args.target is not None or args.resume:
        raise GGConvError("--steps, --impulsive, --target and --resume apply to --method learned only")
    return _ggnn_train(args)


def _training_meshes(args) -> tuple[list, list]:
    """``denoise-train``'s inputs: MODEL checked writable, then the CLEAN sources and their meshes."""
    from ..tasks._output import check_model_path, clean_sources

    check_model_path(args.model)
    sources = clean_sources(args.clean)
    return sources, [_surface(source, _DENOISE_NEEDS_FACES) for source in sources]


def _filter_train(args) -> int:
    from dataclasses import replace

    from ..denoise.learned_config import FilterTrainConfig
    from ..tasks.denoise import run_filter_train

    given = {"steps": args.steps, "lr": args.lr, "impulsive": args.impulsive, "target": args.target}
    if args.levels is not None:
        given["levels"] = _parse_levels(args.levels)
    config = replace(FilterTrainConfig(seed=args.seed), **{k: v for k, v in given.items() if v is not None})
    config.validate()  # before any mesh is read
    sources, meshes = _training_meshes(args)
    trained = run_filter_train(
        meshes, config, args.model, sources=sources, resume=args.resume, progress=not args.quiet
    )
    record = trained.record
    lo, hi = config.levels
    print(
        f"trained the learned filter on {len(meshes)} mesh(es), {record['steps']} steps "
        f"(noisy pairs, levels {lo:g}:{hi:g}, target {config.target}), {record['seconds']:.1f} s"
    )
    print(
        f"{len(record['test'])} test copies (level {record['test_level']:g}): MAD "
        f"{record['MAD_noisy_test_mean']:.2f} -> {record['MAD_test_mean']:.2f} deg"
    )
    print(f"wrote {args.model} and {trained.record_path}")
    return exit_status(bool(record.get("interrupted")))


def _ggnn_train(args) -> int:
    from dataclasses import replace

    from ..tasks.denoise import DenoiseTrainConfig, run_denoise_train

    given = {"copies": args.copies, "test_copies": args.test_copies}
    if args.levels is not None:
        given["levels"] = _parse_levels(args.levels)
    config = replace(
        DenoiseTrainConfig(),
        ggnn=_denoise_config(args, DenoiseTrainConfig().ggnn.epochs),
        seed=args.seed,
        **{k: v for k, v in given.items() if v is not None},
    )
    config.validate()  # before any mesh is read
    sources, meshes = _training_meshes(args)
    trained = run_denoise_train(meshes, config, args.model, sources=sources, progress=not args.quiet)
    path, record = trained.record_path, trained.record
    lo, hi = config.levels
    print(
        f"trained on {config.copies} noisy copies (levels {lo:g}:{hi:g}), "
        f"{record['epochs']} epochs, "
        f"{record['train_seconds']:.1f} s"
    )
    if record["test"]:
        print(
            f"{len(record['test'])} test copies: MAD {record['MAD_noisy_test_mean']:.2f} -> "
            f"{record['MAD_test_mean']:.2f} deg, inference {record['inference_seconds_mean']:.3f} s each"
        )
    print(f"wrote {args.model} and {path}")
    return exit_status(bool(record.get("interrupted")))


def _add_denoise_train(sub) -> None:
    from .._choices import DENOISE_TRAIN_METHODS
    from ..denoise.learned_config import FilterTrainConfig

    f = FilterTrainConfig()

    p = sub.add_parser(
        "denoise-train",
        help="Task E: train a denoiser once on noisy copies of many meshes (the learned normal filter, "
        "or the multiple-instance G-GNN)",
    )
    p.add_argument(
        "clean",
        metavar="CLEAN",
        nargs="+",
        help="the mesh(es) the noisy copies are made from: files, or folders of mesh files (or of "
        "noisy/clean pairs, their */clean.obj); a model of several meshes applies to any mesh",
    )
    p.add_argument(
        "--method",
        choices=DENOISE_TRAIN_METHODS,
        default=None,
        help="learned: the learned normal filter, trained on pairs of independent noisy copies "
        "(Noise2Noise: no clean mesh in the loss; the default); ggnn: the multiple-instance G-GNN "
        "of Section 8.5 (the default when a G-GNN option such as --copies or --epochs is given)",
    )
    p.add_argument(
        "--steps",
        type=int,
        default=None,
        help=f"learned: Adam steps, one noisy pair each (default {f.steps})",
    )
    p.add_argument(
        "--impulsive",
        type=finite_float,
        default=None,
        help=f"learned: the share of pairs with impulsive noise (default {f.impulsive:g})",
    )
    p.add_argument(
        "--target",
        choices=("noisy", "clean"),
        default=None,
        help="learned: noisy (Noise2Noise, the default) or clean (supervised on the training meshes)",
    )
    p.add_argument(
        "--resume", action="store_true", help="learned: continue from MODEL's checkpoint (bit for bit)"
    )
    p.add_argument("--copies", type=int, default=None, help="ggnn: noisy training copies (default 100)")
    p.add_argument(
        "--levels",
        default=None,
        help="noise levels LO:HI, drawn uniformly (default learned 0.1:0.7, ggnn 0.1:0.5)",
    )
    p.add_argument(
        "--test-copies",
        type=int,
        default=None,
        help="ggnn: further noisy draws to measure MAD on (default 20)",
    )
    p.add_argument("--epochs", type=int, default=None, help="ggnn: passes over the copies (default 50)")
    _add_ggnn_flags(p)
    p.add_argument(
        "--model",
        required=True,
        metavar="MODEL.safetensors",
        help="where to write the model (MODEL.json beside it)",
    )
    p.set_defaults(run=_denoise_train)


def _field_data(args) -> int:
    from ..tasks.field_data import make_field_data

    data = make_field_data(
        args.mesh,
        args.texture,
        args.out,
        split=args.split,
        size=args.size,
        seed=args.seed,
        fov_degrees=args.fov,
        progress=not args.quiet,
    )
    for message in data.meta.get("warnings", []):
        print(f"warning: {message}", file=sys.stderr)
    counts = data.meta["split"]
    print(
        f"{len(data.views)} views ({counts['train']} train, {counts['val']} val, {counts['test']} test), "
        f"{data.size[0]}x{data.size[1]}, {data.meta['n_vertices']} vertices, "
        f"{data.meta['n_triangles']} triangles"
    )
    print(f"wrote {data.path}/ (field_data.json, mesh.npz, views/, images/)")
    return 0


def _add_field_data(sub) -> None:
    p = sub.add_parser(
        "field-data",
        help="Task D: render a textured mesh into posed views with per-pixel "
        "faces and barycentrics (intrinsic neural field training data)",
    )
    p.add_argument("mesh", metavar="MESH", help="OBJ/PLY/OFF/STL/GLB file with UVs, or builtin:NAME")
    p.add_argument("--texture", required=True, metavar="TEX.png", help="the texture image")
    p.add_argument(
        "--split",
        default="40:5:20",
        metavar="TRAIN:VAL:TEST",
        help="views per split, interleaved on a Fibonacci sphere (default 40:5:20)",
    )
    p.add_argument("--size", default="256x256", metavar="WxH", help="pixels of each view (default 256x256)")
    p.add_argument("--seed", type=int, default=0, help="turns the sphere of cameras (default 0)")
    p.add_argument(
        "--fov", type=finite_float, default=40.0, help="vertical field of view in degrees (default 40)"
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--out", required=True, metavar="DATA", help="the folder to write")
    p.set_defaults(run=_field_data)


def _field(args) -> int:
    from ..tasks._output import output_dir
    from ..tasks.field import FieldConfig, check_field_data, field_mesh, field_operators, run_field
    from ..tasks.field_data import load_field_data

    config = FieldConfig(
        embedding=args.embedding,
        ne=args.ne,
        epochs=args.epochs,
        lr=args.lr,
        seed=args.seed,
        ggnn_epochs=args.ggnn_epochs,
    )
    config.validate()  # before the data is read
    data = load_field_data(args.data)
    config.validate(len(data.vertices))
    check_field_data(data)
    mesh = field_mesh(data.vertices, data.triangles)
    mesh_ops = field_operators(mesh, config.embedding)
    out = output_dir(
        args.resume or args.out,
        "field",
        f"{data.path.name}-{config.embedding}-{config.ne}",
        resume=bool(args.resume),
        overwrite=args.overwrite,
    )
    result = run_field(
        mesh,
        mesh_ops,
        config,
        data=data,
        out=out,
        resume=bool(args.resume),
        device=args.device,
        progress=not args.quiet,
        pictures=not args.no_pictures,
    )
    m = result.metrics
    sr = "n/a" if m["sr"] is None else f"{m['sr']:.3e}"
    print(
        f"{args.embedding}, N = {args.ne} (input width {m['input_dim']}): "
        f"{m['epochs']} epochs (best {m['best_epoch']}), "
        f"{m['n_train_rays']} training rays, {m['seconds']:.1f} s ({m['rays_per_second'] or 0:.0f} rays/s)"
    )
    print(
        f"test views: PSNR {m['psnr']['mean']:.2f} dB (object pixels)  "
        f"DSSIM {m['dssim']['mean']:.4f}  SR {sr}"
    )
    print(f"wrote {out}/ (metrics.json, model.safetensors, test_grid.png)")
    return exit_status(m["interrupted"], out)


def _add_field(sub) -> None:
    from ..tasks.field import EMBEDDINGS
    from ..tasks.field import FieldConfig as d

    p = sub.add_parser(
        "field", help="Task D: fit an intrinsic neural field (INF MLP) to the views of 'ggconv field-data'"
    )
    p.add_argument("data", metavar="DATA", help="a folder written by 'ggconv field-data'")
    p.add_argument(
        "--embedding",
        choices=EMBEDDINGS,
        default=d.embedding,
        help="ggnn: G-GNN learned eigenfunctions (default); lbo: first N Laplace-Beltrami "
        "eigenfunctions; rff: random Fourier features of xyz; xyz: coordinates",
    )
    p.add_argument("--ne", type=int, default=d.ne, help=f"number N of embedding functions (default {d.ne})")
    p.add_argument(
        "--epochs", type=int, default=d.epochs, help=f"passes over the training rays (default {d.epochs})"
    )
    p.add_argument("--lr", type=finite_float, default=d.lr, help=f"Adam learning rate (default {d.lr:g})")
    p.add_argument(
        "--seed",
        type=int,
        default=d.seed,
        help=f"seed of the MLP, the batches and the embedding (default {d.seed})",
    )
    p.add_argument(
        "--ggnn-epochs",
        type=int,
        default=None,
        help="epochs of the G-GNN behind --embedding ggnn (default: ggconv eigen's)",
    )
    p.add_argument(
        "--threads",
        type=int,
        default=argparse.SUPPRESS,
        metavar="N",
        help="torch CPU threads (the same as 'ggconv --threads N field ...')",
    )
    p.add_argument("--device", choices=("cpu", "cuda"), default="cpu", help="where to train (default: cpu)")
    p.add_argument(
        "--out", metavar="DIR", help="output folder (default: ggconv-out/field-<data>-<embedding>-<N>/)"
    )
    p.add_argument(
        "--resume", metavar="DIR", help="continue the run whose checkpoint is in DIR (same options)"
    )
    _add_overwrite_flag(p)
    p.add_argument("--no-pictures", action="store_true", help="do not write the test-view PNGs")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(run=_field)


# Each command contributes one ``_add_<name>(sub)`` function; they are listed here in help order.
COMMANDS = [
    _add_info,
    _add_eigen,
    _add_eigen_train,
    _add_reconstruct,
    _add_cmodes,
    _add_render,
    _add_view,
    _add_noise,
    _add_denoise,
    _add_denoise_train,
    _add_field_data,
    _add_field,
]


def add_commands(sub) -> None:
    """Add every command but ``batch`` to ``sub`` (an argparse subparsers object)."""
    for add in COMMANDS:
        add(sub)


def command_parser() -> Parser:
    """A parser of the commands alone (no global options), as ``batch`` runs each mesh."""
    parser = Parser(prog="ggconv")
    add_commands(parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=Parser))
    return parser

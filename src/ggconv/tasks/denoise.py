"""Task E's workflows (Section 8.5): ``ggconv noise``, ``denoise`` and ``denoise-train``.

The algorithms are library code in :mod:`ggconv.denoise` (the noise model, the E-GGC normal filter,
the G-GNN denoiser) and :mod:`ggconv.baselines.denoise` (Taubin, bilateral); this module loads the
inputs, picks the method, scores against a clean mesh when one is given (:func:`evaluate`: MAD, SR
(27), Chamfer and Hausdorff in the noisy input's normalized frame, docs/paper.md#frame) and writes
the outputs.
"""

from __future__ import annotations

import time
from dataclasses import asdict
from pathlib import Path

import numpy as np

from .. import metrics
from ..denoise.ggnn import (
    DenoiseConfig,
    apply_model,
    check_multiple_options,
    denoise_ggnn,
    load_model,
    save_model,
    train_multiple,
)
from ..denoise.noise import noise_mesh
from ..denoise.normal_filter import NORMAL_DEFAULTS, NormalFilterConfig, filter_normals_eggc
from ..errors import GGConvError

METHODS = ("ggnn", "eggc-normals", "taubin", "bilateral")
#: what ``ggconv denoise`` runs when neither --method nor a G-GNN option is given: the method with
#: the lowest mean MAD on the tuning set (benchmarks/results/normals-search.md, stop-search.md)
DEFAULT_METHOD = "eggc-normals"


def _threads() -> int:
    import torch

    return torch.get_num_threads()


# ----------------------------------------------------------------------------- comparison
def load_reference(noisy, clean_source) -> tuple[np.ndarray, dict]:
    """The clean mesh's vertices in the noisy input's normalized frame (docs/paper.md#frame).

    The clean mesh must have the same vertices and faces (connectivity) as the noisy one. When
    its centroid is offset from the noisy one's by more than 1e-3 of the bounding-box diagonal
    (dmp-dragon: about 8.7 units in z), it is first translated onto it.

    Args:
        noisy (ggconv.mesh.Mesh): the loaded noisy mesh.
        clean_source (Any): what :func:`~ggconv.mesh.load_mesh` takes (a path, ``"builtin:NAME"``).

    Returns:
        The clean mesh's (n_v, 3) vertices in the noisy mesh's normalized frame, and
        ``{"clean_translated", "clean_offset"}`` (the translation applied, in the file's frame).

    Raises:
        GGConvError: the clean mesh's vertex counts, triangles or vertex map differ from the noisy
            one's.
        MeshError: the clean mesh cannot be loaded.
    """
    from ..mesh import load_mesh

    clean = load_mesh(clean_source, normalize=False)
    if clean.n_vertices != noisy.n_vertices or clean.n_input_vertices != noisy.n_input_vertices:
        raise GGConvError(
            f"the clean mesh has {clean.n_input_vertices} vertices, the noisy one "
            f"{noisy.n_input_vertices}: they must have the same vertices and faces"
        )
    if (
        clean.triangles.shape != noisy.triangles.shape
        or not np.array_equal(clean.triangles, noisy.triangles)
        or not np.array_equal(clean.vertex_map, noisy.vertex_map)
    ):
        raise GGConvError(
            "the clean mesh's faces differ from the noisy mesh's: MAD needs the same connectivity"
        )
    positions = clean.vertices  # file frame (normalize=False)
    offset = noisy.vertices_input_frame().mean(0) - positions.mean(0)
    diagonal = float(np.linalg.norm(np.ptp(positions, axis=0))) or 1.0
    translated = bool(np.linalg.norm(offset) > 1e-3 * diagonal)
    if translated:
        positions = positions + offset
    info = {
        "clean_translated": translated,
        "clean_offset": offset.tolist() if translated else [0.0, 0.0, 0.0],
    }
    return noisy.to_normalized_frame(positions), info


def evaluate(
    result: np.ndarray, clean: np.ndarray, noisy: np.ndarray, triangles: np.ndarray, n_samples: int = 50_000
) -> dict:
    """MAD (degrees) of the result and of the noisy input, SR (27), Chamfer and Hausdorff.

    Chamfer and Hausdorff are divided by the clean bounding-box diagonal; all in the noisy input's
    normalized frame (docs/paper.md#frame, docs/paper.md#metrics).

    Args:
        result: (n_v, 3) the denoised positions.
        clean: (n_v, 3) the clean positions (:func:`load_reference`).
        noisy: (n_v, 3) the noisy positions.
        triangles: (n_t, 3) the shared triangles.
        n_samples: surface samples per mesh for Chamfer and Hausdorff (default 50,000).

    Returns:
        ``{"MAD", "MAD_noisy", "SR", "chamfer", "hausdorff"}`` with the definitions of SR and of the
        distances.
    """
    return {
        "MAD": metrics.mad(result, clean, triangles),
        "MAD_noisy": metrics.mad(noisy, clean, triangles),
        "SR": metrics.sr(clean, result),
        "chamfer": metrics.chamfer(result, triangles, clean, n_samples=n_samples),
        "hausdorff": metrics.hausdorff(result, triangles, clean, n_samples=n_samples),
        "SR_definition": metrics.SR_DEFINITION,
        "distance_definition": "chamfer: mean of the two directions' mean closest-point distances; "
        "hausdorff: larger of the two maxima; between 50,000 area-weighted surface "
        "samples per mesh, divided by the clean mesh's bounding-box diagonal",
    }


# ----------------------------------------------------------------------------- workflows (CLI)
def run_noise(clean_source, level: float, out, seed: int = 0) -> Path:
    """``ggconv noise``: write a noisy copy (58) in the input's frame, vertex order and faces.

    The noise model is docs/paper.md#noise; the copy is of the computational mesh (its polygons
    kept).

    Args:
        clean_source (Any): what :func:`~ggconv.mesh.load_mesh` takes (a path, ``"builtin:NAME"``).
        level: the noise level G >= 0.
        out (str | os.PathLike): the ``.obj`` file to write.
        seed: the seed of the noise (default 0).

    Returns:
        The path written.

    Raises:
        GGConvError: ``level`` is negative (or NaN), ``out`` is not an ``.obj`` file, or the mesh
            is a point cloud.
        MeshError: the mesh cannot be loaded.
    """
    from ..mesh import load_mesh, write_obj

    if not level >= 0:
        raise GGConvError(f"--level must be >= 0, got {level}")
    out = Path(out)
    if out.suffix.lower() != ".obj":
        raise GGConvError(f"--out must be an .obj file, got {out}")
    mesh = load_mesh(clean_source)
    noisy = noise_mesh(mesh, level, seed)
    return write_obj(out, mesh.to_input_frame(noisy), mesh.polygons)


def _method_params(method: str, args: dict) -> dict:
    from ..baselines.denoise import BILATERAL_DEFAULTS, TAUBIN_DEFAULTS

    if method == "taubin":
        params = {
            **TAUBIN_DEFAULTS,
            **{k: v for k, v in args.items() if k in TAUBIN_DEFAULTS and v is not None},
        }
    elif method == "bilateral":
        params = {
            **BILATERAL_DEFAULTS,
            **{k: v for k, v in args.items() if k in BILATERAL_DEFAULTS and v is not None},
        }
    elif method == "eggc-normals":
        params = asdict(
            NormalFilterConfig(**{k: v for k, v in args.items() if k in NORMAL_DEFAULTS and v is not None})
        )
    else:
        params = {}
    return params


def resolve_method(method: str | None, *, ggnn_options: bool) -> str:
    """The method to run: ``method``, or when None the G-GNN or the default method.

    ``method``, or, when None, ``ggnn`` where G-GNN options (a model, a config) were given and
    :data:`DEFAULT_METHOD` otherwise.

    Args:
        method: one of :data:`METHODS`, or None.
        ggnn_options: whether G-GNN options (a model, a config) were given.

    Returns:
        The method's name.

    Raises:
        GGConvError: ``method`` is not one of :data:`METHODS`.
    """
    if method is None:
        return "ggnn" if ggnn_options else DEFAULT_METHOD
    if method not in METHODS:
        raise GGConvError(f"unknown --method {method!r}; choose one of {', '.join(METHODS)}")
    return method


def run_denoise(
    noisy_source,
    *,
    method: str | None = None,
    config: DenoiseConfig | None = None,
    model_path=None,
    clean=None,
    out=None,
    params: dict | None = None,
    pictures: bool = True,
    progress: bool = True,
    resume: bool = False,
    overwrite: bool = False,
) -> tuple[Path, dict]:
    """``ggconv denoise``: denoise one mesh, write ``denoised.obj`` and ``metrics.json``.

    ``method`` None: :func:`resolve_method` (the G-GNN where ``model_path`` or ``config`` is given).
    Where the computational mesh differs from the file's vertices, ``vertex_map.npy`` is written
    too; with ``pictures``, ``denoise.png``; with ``clean``, the scores of :func:`evaluate`.

    Args:
        noisy_source (Any): what :func:`~ggconv.mesh.load_mesh` takes (a path, ``"builtin:NAME"``).
        method: ``"ggnn"``, ``"eggc-normals"``, ``"taubin"``, ``"bilateral"``, or None (the
            default: :func:`resolve_method`).
        config: the G-GNN's options (single instance); None (the default): ``DenoiseConfig()``.
        model_path (str | os.PathLike | None): a model of ``ggconv denoise-train`` to apply (G-GNN
            only); None (the default): train a single-instance G-GNN.
        clean (Any): the clean mesh to score against (:func:`load_reference`); None (the default):
            no scores.
        out (str | os.PathLike | None): the output folder; None (the default):
            ``ggconv-out/denoise-<mesh name>/``.
        params: the classical methods' parameters by name (keys of their defaults; None values
            keep the default); None (the default): the defaults.
        pictures: write ``denoise.png`` (default True).
        progress: show a progress bar (default True).
        resume: continue the single-instance training in ``out`` (default False).
        overwrite: replace an earlier run's outputs in ``out`` (default False).

    Returns:
        The output folder and the record written to metrics.json.

    Raises:
        GGConvError: an unknown method, ``model_path`` with another method, an invalid option, a
            point cloud, a clean mesh that does not match, an unusable output folder, or an error of
            the method (a model file that does not fit the mesh, a training that cannot resume).
        MeshError: a mesh cannot be loaded.
    """
    from ..baselines import denoise as classical
    from ..mesh import load_mesh, write_obj
    from ..operators import build_operators
    from ._output import output_dir, save_array, write_json

    method = resolve_method(method, ggnn_options=model_path is not None or config is not None)
    if method != "ggnn" and model_path is not None:
        raise GGConvError("--model applies to --method ggnn only")
    config = config or DenoiseConfig()
    if method == "ggnn":
        config.validate()
    mesh = load_mesh(noisy_source)
    if mesh.is_point_cloud:
        raise GGConvError(f"{noisy_source}: a point cloud; denoising needs a mesh with faces")
    reference, ref_info = load_reference(mesh, clean) if clean is not None else (None, {})
    out_dir = output_dir(out, "denoise", mesh.name, resume=resume, overwrite=overwrite)
    record: dict = {
        "input": str(noisy_source),
        "method": method,
        "n_vertices": mesh.n_vertices,
        "n_triangles": mesh.n_triangles,
    }
    t0 = time.perf_counter()
    if method == "ggnn":
        if model_path is not None:
            model, config = load_model(model_path, mesh)
            t0 = time.perf_counter()
            result = apply_model(model, mesh)
            record.update(mode="multiple instance (inference)", model=str(model_path), epochs=0)
        else:
            mesh_ops = build_operators(mesh)
            run = denoise_ggnn(mesh, mesh_ops, config, out_dir=out_dir, resume=resume, progress=progress)
            result = run.vertices
            record.update(
                mode="single instance",
                epochs=run.epochs,
                interrupted=run.interrupted,
                final_loss=run.final_loss,
                stopped_early=run.stopped_early,
            )
            if run.noise is not None:
                record["noise_estimate"] = run.noise
        record["config"] = asdict(config)
        record["torch_threads"] = _threads()
    else:
        params = _method_params(method, params or {})
        if method == "taubin":
            result = classical.taubin(mesh.vertices, mesh.triangles, **params)
        elif method == "eggc-normals":
            info: dict = {}
            result = filter_normals_eggc(mesh.vertices, mesh.triangles, NormalFilterConfig(**params), info)
            record.update(info)
        else:
            result = classical.bilateral(mesh.vertices, mesh.triangles, **params)
        record.update(params=params, epochs=0)
    record["seconds"] = time.perf_counter() - t0
    if reference is not None:
        record.update(evaluate(result, reference, mesh.vertices, mesh.triangles))
        record.update(ref_info, clean=str(clean))
    write_obj(out_dir / "denoised.obj", mesh.to_input_frame(result), mesh.polygons)
    if not np.array_equal(mesh.vertex_map, np.arange(mesh.n_input_vertices)):
        save_array(out_dir / "vertex_map.npy", mesh.vertex_map)
        record["vertex_map"] = (
            "denoised.obj holds the computational mesh; vertex_map.npy maps the "
            "file's vertices to its rows (-1: dropped)"
        )
    if pictures:
        record["picture"] = _picture(out_dir / "denoise.png", mesh, result, reference, record)
    write_json(out_dir / "metrics.json", record)
    return out_dir, record


def _picture(path: Path, mesh, result, reference, record) -> str | None:
    try:
        from ..render import render_meshes, save_png
    except ImportError:
        return None
    sets, captions = [mesh.vertices, result], ["noisy", f"denoised ({record['method']})"]
    if reference is not None:
        captions = [f"noisy, MAD {record['MAD_noisy']:.2f}°", f"{record['method']}, MAD {record['MAD']:.2f}°"]
        sets.append(reference)
        captions.append("clean")
    try:
        image = render_meshes(sets, mesh.triangles, captions=captions)
        save_png(path, image)
    except GGConvError:
        raise
    except Exception as exc:  # noqa: BLE001 - a picture must never cost the result
        return f"not written: {exc.__class__.__name__}: {exc}"
    return str(path)


def clean_sources(sources) -> list[Path | str]:
    """The mesh files of ``sources``: files as given, folders expanded to their mesh files.

    Files (and ``builtin:NAME``) are kept as given; a folder is expanded to the mesh files directly
    inside it (sorted), and to ``*/clean.obj`` for a folder of noisy/clean pairs.

    Args:
        sources (str | pathlib.Path | Sequence[str | pathlib.Path]): one source or several.

    Returns:
        The mesh files, in the order of ``sources``.

    Raises:
        GGConvError: a folder holds no mesh files (and no ``*/clean.obj``).
    """
    from ..mesh import SUPPORTED_EXTENSIONS

    files: list[Path | str] = []
    for source in [sources] if isinstance(sources, (str, Path)) else sources:
        if str(source).startswith("builtin:"):
            files.append(str(source))  # a shape generated in code, as load_mesh takes it
            continue
        source = Path(source)
        if source.is_dir():
            found = sorted(
                p for p in source.iterdir() if p.is_file() and p.suffix.lower() in SUPPORTED_EXTENSIONS
            )
            found = found or sorted(source.glob("*/clean.obj"))
            if not found:
                raise GGConvError(f"{source}: no mesh files in this folder")
            files.extend(found)
        else:
            files.append(source)
    return files


def run_denoise_train(
    clean_source,
    *,
    model_path,
    copies: int = 100,
    levels=(0.1, 0.5),
    config: DenoiseConfig | None = None,
    test_copies: int = 20,
    seed: int = 0,
    progress: bool = True,
) -> tuple[Path, dict]:
    """``ggconv denoise-train``: multiple-instance training on one clean mesh or several.

    The clean meshes are :func:`clean_sources` of ``clean_source`` (files and folders); writes MODEL
    and MODEL.json (the record, beside the model with the suffix ``.json``).

    Args:
        clean_source (str | pathlib.Path | Sequence[str | pathlib.Path]): the clean meshes.
        model_path (str | os.PathLike): MODEL, the file to write, ending in ``.safetensors``.
        copies: the number of noisy training copies (default 100).
        levels (tuple[float, float]): ``(LO, HI)``, the range of the noise levels (default 0.1 to
            0.5).
        config: the network's and the training's options; None (the default):
            ``DenoiseConfig(epochs=50)``.
        test_copies: the number of test copies (default 20).
        seed: the seed of the training copies, of their order and of the test copies (default 0).
        progress: show progress bars (default True).

    Returns:
        The path of MODEL.json and the record written to it.

    Raises:
        GGConvError: an invalid option (checked before any mesh is read), ``model_path`` not ending
            in ``.safetensors``, a folder without mesh files, or a point cloud.
        MeshError: a mesh cannot be loaded.
    """
    from ..mesh import load_mesh
    from ._output import write_json

    config = config or DenoiseConfig(epochs=50)
    check_multiple_options(config, copies, levels, test_copies)  # before any mesh is read
    model_path = Path(model_path)
    if model_path.suffix != ".safetensors":
        raise GGConvError(
            f"--model must end in .safetensors (a model file holds data only, not a pickle), got {model_path}"
        )
    sources = clean_sources(clean_source)
    meshes = []
    for source in sources:
        mesh = load_mesh(source)
        if mesh.is_point_cloud:
            raise GGConvError(f"{source}: a point cloud; denoising needs a mesh with faces")
        meshes.append(mesh)
    out = train_multiple(
        meshes, config, copies=copies, levels=levels, test_copies=test_copies, seed=seed, progress=progress
    )
    model = out.pop("model")
    save_model(model_path, model, config, meshes, {"levels": list(levels), "copies": copies})
    tests = out["test"]
    record = {
        "clean": [str(p) for p in sources] if len(sources) > 1 else str(sources[0]),
        "copies": copies,
        "levels": list(levels),
        "config": asdict(config),
        **out,
        "seconds": out["train_seconds"],
        "MAD_test_mean": float(np.mean([t["MAD"] for t in tests])) if tests else None,
        "MAD_noisy_test_mean": float(np.mean([t["MAD_noisy"] for t in tests])) if tests else None,
        "inference_seconds_mean": float(np.mean([t["seconds"] for t in tests])) if tests else None,
        "torch_threads": _threads(),
    }
    json_path = write_json(model_path.with_suffix(".json"), record)
    return json_path, record

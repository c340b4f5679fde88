"""Task E's workflows (Section 8.5): ``ggconv noise``, ``denoise`` and ``denoise-train``.

The algorithms are library code in :mod:`ggconv.denoise` (the noise model, the E-GGC normal filter,
the G-GNN denoiser) and :mod:`ggconv.baselines.denoise` (Taubin, bilateral); this module loads the
inputs, picks the method, scores against a clean mesh when one is given (:func:`evaluate`: MAD, SR
(27), Chamfer and Hausdorff in the noisy input's normalized frame, docs/paper.md#frame) and writes
the outputs.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from .. import metrics
from .._choices import DENOISE_METHODS
from ..baselines import denoise as classical
from ..denoise.ggnn import (
    DenoiseConfig,
    apply_model,
    check_multiple_options,
    denoise_ggnn,
    load_model,
    save_model,
    train_multiple,
)
from ..denoise.learned import (
    DEFAULT_MODEL,
    FilterTrainConfig,
    LearnedFilterConfig,
    LearnedNormalFilter,
    apply_learned_filter,
    load_filter,
    save_filter,
    train_learned_filter,
)
from ..denoise.noise import noise_mesh
from ..denoise.normal_filter import NORMAL_DEFAULTS, NormalFilterConfig, filter_normals_eggc
from ..errors import GGConvError
from ..mesh import Mesh, load_mesh, write_obj
from ..operators import Operators, build_operators
from ..render import render_meshes, save_png
from ._output import check_model_path, save_array, write_json

#: what ``ggconv denoise`` runs when neither --method nor a G-GNN option is given: the method with
#: the lowest mean MAD on the tuning set (benchmarks/results/normals-search.md, stop-search.md)
DEFAULT_METHOD = "eggc-normals"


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
        ``{"clean_translated", "clean_offset", "clean"}`` (the translation applied, in the file's
        frame, and ``clean_source`` as a string).

    Raises:
        GGConvError: the clean mesh's vertex counts, triangles or vertex map differ from the noisy
            one's.
        MeshError: the clean mesh cannot be loaded.
    """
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
        "clean": str(clean_source),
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
def run_noise(mesh: Mesh, level: float, out, seed: int = 0) -> Path:
    """``ggconv noise``: write a noisy copy (58) in the input's frame, vertex order and faces.

    The noise model is docs/paper.md#noise; the copy is of the computational mesh (its polygons
    kept).

    Args:
        mesh: the loaded clean mesh.
        level: the noise level G >= 0.
        out (str | os.PathLike): the ``.obj`` file to write.
        seed: the seed of the noise (default 0).

    Returns:
        The path written.

    Raises:
        GGConvError: ``level`` is negative (or NaN) or ``out`` is not an ``.obj`` file.
    """
    check_noise_options(level, out)
    noisy = noise_mesh(mesh, level, seed)
    return write_obj(Path(out), mesh.to_input_frame(noisy), mesh.polygons)


def check_noise_options(level: float, out) -> None:
    """Check ``ggconv noise``'s options before the mesh is read.

    Args:
        level: the noise level G.
        out (str | os.PathLike): the file to write.

    Raises:
        GGConvError: ``level`` is negative (or NaN) or ``out`` is not an ``.obj`` file.
    """
    if not level >= 0:
        raise GGConvError(f"--level must be >= 0, got {level}")
    if Path(out).suffix.lower() != ".obj":
        raise GGConvError(f"--out must be an .obj file, got {out}")


def _method_params(method: str, args: dict) -> dict:
    if method == "taubin":
        params = {
            **classical.TAUBIN_DEFAULTS,
            **{k: v for k, v in args.items() if k in classical.TAUBIN_DEFAULTS and v is not None},
        }
    elif method == "bilateral":
        params = {
            **classical.BILATERAL_DEFAULTS,
            **{k: v for k, v in args.items() if k in classical.BILATERAL_DEFAULTS and v is not None},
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
        method: one of ``DENOISE_METHODS``, or None.
        ggnn_options: whether G-GNN options (a model, a config) were given.

    Returns:
        The method's name.

    Raises:
        GGConvError: ``method`` is not one of ``DENOISE_METHODS``.
    """
    if method is None:
        return "ggnn" if ggnn_options else DEFAULT_METHOD
    if method not in DENOISE_METHODS:
        raise GGConvError(f"unknown --method {method!r}; choose one of {', '.join(DENOISE_METHODS)}")
    return method


@dataclass
class TrainedDenoiser:
    """A model of ``ggconv denoise-train``, loaded for one mesh (:func:`load_denoiser`).

    Attributes:
        network: the trained G-GNN.
        config: its options.
        path: the file it was read from.
    """

    network: torch.nn.Module
    config: DenoiseConfig
    path: Path


def load_denoiser(path, mesh: Mesh) -> TrainedDenoiser:
    """Read a model of ``ggconv denoise-train`` for ``mesh`` (:func:`~ggconv.denoise.ggnn.load_model`).

    Args:
        path (str | os.PathLike): MODEL, a ``.safetensors`` file.
        mesh: the mesh it will denoise.

    Returns:
        The :class:`TrainedDenoiser`.

    Raises:
        GGConvError: the file is not a model of ``denoise-train`` or does not fit the mesh.
    """
    network, config = load_model(path, mesh)
    return TrainedDenoiser(network, config, Path(path))


@dataclass
class LearnedDenoiser:
    """A learned normal filter (``--method learned``), loaded (:func:`load_learned`).

    Attributes:
        network: the trained filter.
        record: what trained it (meshes, options, command, commit).
        path: the file it was read from.
    """

    network: LearnedNormalFilter
    record: dict
    path: Path


def load_learned(path="default") -> LearnedDenoiser:
    """Read a learned filter of ``ggconv denoise-train`` (:func:`~ggconv.denoise.learned.load_filter`).

    Args:
        path (str | os.PathLike): MODEL, a ``.safetensors`` file, or "default" (the shipped model).

    Returns:
        The :class:`LearnedDenoiser`.

    Raises:
        GGConvError: the file is not a learned filter of ``denoise-train``.
    """
    network, record = load_filter(path)
    return LearnedDenoiser(network, record, DEFAULT_MODEL if str(path) == "default" else Path(path))


@dataclass
class DenoiseRun:
    """The options of one ``ggconv denoise`` run: the method and its parameters.

    Attributes:
        method: one of ``DENOISE_METHODS`` (default :data:`DEFAULT_METHOD`; :func:`resolve_method`
            picks it from the command line's options).
        ggnn: the G-GNN's options (single instance; ``method="ggnn"`` only).
        params: the classical methods' parameters by name (keys of their defaults; None values keep
            the default).
    """

    method: str = DEFAULT_METHOD
    ggnn: DenoiseConfig = field(default_factory=DenoiseConfig)
    params: dict = field(default_factory=dict)

    def validate(self) -> None:
        """Check the options before the mesh is read.

        Raises:
            GGConvError: an unknown method or an invalid G-GNN option.
        """
        resolve_method(self.method, ggnn_options=False)
        if self.method == "ggnn":
            self.ggnn.validate()


@dataclass
class DenoiseResult:
    """What :func:`run_denoise` returns.

    Attributes:
        vertices: (n_v, 3) the denoised positions, in the normalized frame (docs/paper.md#frame).
        record: what metrics.json holds.
        out_dir: the output folder.
    """

    vertices: np.ndarray
    record: dict
    out_dir: Path


def run_denoise(
    mesh: Mesh,
    mesh_ops: Operators | None,
    config: DenoiseRun,
    out: Path,
    *,
    source: str | None = None,
    model: TrainedDenoiser | LearnedDenoiser | None = None,
    reference: tuple[np.ndarray, dict] | None = None,
    pictures: bool = True,
    progress: bool = True,
    resume: bool = False,
) -> DenoiseResult:
    """``ggconv denoise``: denoise one mesh, write ``denoised.obj`` and ``metrics.json``.

    Where the computational mesh differs from the file's vertices, ``vertex_map.npy`` is written
    too; with ``pictures``, ``denoise.png``; with ``reference``, the scores of :func:`evaluate`.

    Args:
        mesh: the loaded noisy mesh (not a point cloud).
        mesh_ops: its operators, or None: built here where the method needs them (the
            single-instance G-GNN).
        config: the method and its options.
        out: the output folder (:func:`~ggconv.tasks._output.output_dir`).
        source: the input as the user named it, for metrics.json; None (the default): the mesh's
            name.
        model: a model of ``ggconv denoise-train`` to apply: a G-GNN loaded for this mesh
            (:func:`load_denoiser`, ``method="ggnn"``; None: train a single-instance G-GNN) or a
            learned filter (:func:`load_learned`, ``method="learned"``; None: the shipped one).
        reference: the clean positions and their description (:func:`load_reference`) to score
            against; None (the default): no scores.
        pictures: write ``denoise.png`` (default True).
        progress: show a progress bar (default True).
        resume: continue the single-instance training in ``out`` (default False).

    Returns:
        The :class:`DenoiseResult`.

    Raises:
        GGConvError: an unknown method, ``model`` with another method, an invalid option, or an
            error of the method (a training that cannot resume).
    """
    method = config.method
    if model is not None and (method, type(model)) not in (
        ("ggnn", TrainedDenoiser),
        ("learned", LearnedDenoiser),
    ):
        raise GGConvError(f"this --model is not a model of --method {method}")
    config.validate()
    record: dict = {
        "input": mesh.name if source is None else source,
        "method": method,
        "n_vertices": mesh.n_vertices,
        "n_triangles": mesh.n_triangles,
    }
    t0 = time.perf_counter()
    if method == "ggnn":
        ggnn = config.ggnn
        if isinstance(model, TrainedDenoiser):
            ggnn = model.config
            result = apply_model(model.network, mesh)
            record.update(mode="multiple instance (inference)", model=str(model.path), epochs=0)
        else:
            mesh_ops = mesh_ops if mesh_ops is not None else build_operators(mesh)
            run = denoise_ggnn(mesh, mesh_ops, ggnn, out_dir=out, resume=resume, progress=progress)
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
        record["config"] = asdict(ggnn)
        record["torch_threads"] = torch.get_num_threads()
    elif method == "learned":
        learned = model if isinstance(model, LearnedDenoiser) else load_learned()
        result = apply_learned_filter(learned.network, mesh.vertices, mesh.triangles)
        record.update(
            model=str(learned.path),
            config=asdict(learned.network.config),
            trained=learned.record,
            epochs=0,
            torch_threads=torch.get_num_threads(),
        )
    else:
        params = _method_params(method, config.params)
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
        clean, ref_info = reference
        record.update(evaluate(result, clean, mesh.vertices, mesh.triangles))
        record.update(ref_info)
    write_obj(out / "denoised.obj", mesh.to_input_frame(result), mesh.polygons)
    if not np.array_equal(mesh.vertex_map, np.arange(mesh.n_input_vertices)):
        save_array(out / "vertex_map.npy", mesh.vertex_map)
        record["vertex_map"] = (
            "denoised.obj holds the computational mesh; vertex_map.npy maps the "
            "file's vertices to its rows (-1: dropped)"
        )
    if pictures:
        shown = None if reference is None else reference[0]
        record["picture"] = _picture(out / "denoise.png", mesh, result, shown, record)
    write_json(out / "metrics.json", record)
    return DenoiseResult(result, record, out)


def _picture(path: Path, mesh, result, reference, record) -> str:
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


@dataclass
class DenoiseTrainConfig:
    """The options of ``ggconv denoise-train`` (multiple-instance training, Section 8.5).

    Attributes:
        ggnn: the network's and the training's options (default: ``DenoiseConfig(epochs=50)``).
        copies: the number of noisy training copies (default 100).
        levels: ``(LO, HI)``, the range of the noise levels (default 0.1 to 0.5).
        test_copies: the number of test copies (default 20).
        seed: the seed of the training copies, of their order and of the test copies (default 0).
    """

    ggnn: DenoiseConfig = field(default_factory=lambda: DenoiseConfig(epochs=50))
    copies: int = 100
    levels: tuple[float, float] = (0.1, 0.5)
    test_copies: int = 20
    seed: int = 0

    def validate(self) -> None:
        """Check the options before any mesh is read (:func:`~ggconv.denoise.ggnn.check_multiple_options`).

        Raises:
            GGConvError: an option is out of range.
        """
        check_multiple_options(self.ggnn, self.copies, self.levels, self.test_copies)


@dataclass
class DenoiseTrainResult:
    """What :func:`run_denoise_train` returns.

    Attributes:
        model_path: MODEL, the model file written.
        record_path: MODEL.json, the record beside it.
        record: what MODEL.json holds.
    """

    model_path: Path
    record_path: Path
    record: dict


def run_denoise_train(
    meshes: list[Mesh],
    config: DenoiseTrainConfig,
    model_path,
    *,
    sources: list | None = None,
    progress: bool = True,
) -> DenoiseTrainResult:
    """``ggconv denoise-train``: multiple-instance training on one clean mesh or several.

    Writes MODEL and MODEL.json (the record, beside the model with the suffix ``.json``).

    Args:
        meshes: the loaded clean meshes (:func:`clean_sources` names the files of folders).
        config: the options.
        model_path (str | os.PathLike): MODEL, the file to write, ending in ``.safetensors``.
        sources (list[str | os.PathLike] | None): the meshes as the user named them, for the record;
            None (the default): their names.
        progress: show progress bars (default True).

    Returns:
        The :class:`DenoiseTrainResult`.

    Raises:
        GGConvError: an invalid option or ``model_path`` not ending in ``.safetensors``.
    """
    config.validate()
    model_path = check_model_path(model_path)
    sources = [m.name for m in meshes] if sources is None else [str(s) for s in sources]
    ggnn = config.ggnn
    out = train_multiple(
        meshes,
        ggnn,
        copies=config.copies,
        levels=config.levels,
        test_copies=config.test_copies,
        seed=config.seed,
        progress=progress,
    )
    model = out.pop("model")
    save_model(model_path, model, ggnn, meshes, {"levels": list(config.levels), "copies": config.copies})
    tests = out["test"]
    record = {
        "clean": sources if len(sources) > 1 else sources[0],
        "copies": config.copies,
        "levels": list(config.levels),
        "config": asdict(ggnn),
        **out,
        "seconds": out["train_seconds"],
        "MAD_test_mean": float(np.mean([t["MAD"] for t in tests])) if tests else None,
        "MAD_noisy_test_mean": float(np.mean([t["MAD_noisy"] for t in tests])) if tests else None,
        "inference_seconds_mean": float(np.mean([t["seconds"] for t in tests])) if tests else None,
        "torch_threads": torch.get_num_threads(),
    }
    json_path = write_json(model_path.with_suffix(".json"), record)
    return DenoiseTrainResult(model_path, json_path, record)


#: the test copies' noise level and seed in :func:`run_filter_train`'s record (one per mesh)
TEST_LEVEL, TEST_SEED = 0.3, 12345


def run_filter_train(
    meshes: list[Mesh],
    train: FilterTrainConfig,
    model_path,
    *,
    network: LearnedFilterConfig | None = None,
    sources: list | None = None,
    resume: bool = False,
    progress: bool = True,
    record_extra: dict | None = None,
) -> DenoiseTrainResult:
    """``ggconv denoise-train`` (``--method learned``): train the learned normal filter on many meshes.

    Noise2Noise by default (``train.target`` "noisy": each step a pair of independent noisy copies
    (58), no clean mesh in the loss; :func:`~ggconv.denoise.learned.train_learned_filter`). Writes
    MODEL (data only, with its record), MODEL.json and, while training, MODEL's checkpoint
    (``<stem>-checkpoint.safetensors`` beside it, removed at the end). The record scores one test
    copy per training mesh (level :data:`TEST_LEVEL`, its own seed) against that mesh.

    Args:
        meshes: the loaded clean training meshes.
        train: the training's options.
        model_path (str | os.PathLike): MODEL, ending in ``.safetensors``.
        network: the filter's shape (default None: :class:`LearnedFilterConfig`'s defaults).
        sources (list[str | os.PathLike] | None): the meshes as the user named them, for the record.
        resume: continue from MODEL's checkpoint (default False).
        progress: show a progress bar (default True).
        record_extra: more entries for the record (the command and commit of a shipped model).

    Returns:
        The :class:`DenoiseTrainResult`.

    Raises:
        GGConvError: an invalid option, ``model_path`` not ending in ``.safetensors``, or a
            checkpoint that cannot be resumed.
    """
    network = network or LearnedFilterConfig()
    train.validate()
    network.validate()
    model_path = check_model_path(model_path)
    sources = [m.name for m in meshes] if sources is None else [str(s) for s in sources]
    checkpoint = model_path.stem + "-checkpoint.safetensors"
    out = train_learned_filter(
        meshes,
        network,
        train,
        out_dir=model_path.parent,
        checkpoint_name=checkpoint,
        resume=resume,
        progress=progress,
    )
    tests: list[dict[str, Any]] = []
    rng = np.random.default_rng(TEST_SEED)
    for mesh in meshes:
        noisy = noise_mesh(mesh, TEST_LEVEL, rng)
        start = time.perf_counter()
        result = apply_learned_filter(out["model"], noisy, mesh.triangles)
        tests.append(
            {
                "mesh": mesh.name,
                "MAD_noisy": metrics.mad(noisy, mesh.vertices, mesh.triangles),
                "MAD": metrics.mad(result, mesh.vertices, mesh.triangles),
                "seconds": time.perf_counter() - start,
            }
        )
    record = {
        "method": "learned",
        "meshes": sources,
        "n_vertices": [m.n_vertices for m in meshes],
        "train": asdict(train),
        "config": asdict(network),
        "steps": out["steps"],
        "seconds": out["seconds"],
        "interrupted": out["interrupted"],
        "final_loss": out["history"][-1]["loss"] if out["history"] else None,
        "test_level": TEST_LEVEL,
        "test": tests,
        "MAD_test_mean": float(np.mean([float(test["MAD"]) for test in tests])),
        "MAD_noisy_test_mean": float(np.mean([float(test["MAD_noisy"]) for test in tests])),
        "torch_threads": torch.get_num_threads(),
        **(record_extra or {}),
    }
    save_filter(model_path, out["model"], record)
    json_path = write_json(model_path.with_suffix(".json"), record)
    if not out["interrupted"] and (model_path.parent / checkpoint).exists():
        (model_path.parent / checkpoint).unlink()
    return DenoiseTrainResult(model_path, json_path, record)

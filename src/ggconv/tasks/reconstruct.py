"""Task B (Section 8.2, Tables 3-4): shape reconstruction from few learned eigenfunctions.

For each Ne a G-GNN with one S-GGC layer (n_f = Ne) is trained as in Task A; the shape is
rebuilt as ``M^(Ne) = x xᵀ V`` (26) from the learned basis and from the first Ne Lanczos
eigenvectors, and compared by SR (27).
"""

from __future__ import annotations

import re
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .. import metrics
from ..errors import GGConvError
from ..mesh import Mesh, write_obj
from ..operators import Operators
from ..render import render_meshes, save_png
from ..spectral import SpectralConfig, basis_metrics, eigenproblem, train_spectral
from ..training import CHECKPOINT_NAME, LEGACY_CHECKPOINTS
from ._output import write_json
from .eigen import lanczos_baseline, sggc_layer


def parse_ne(values: list[str], n_vertices: int) -> list[int]:
    """``8 15 50% 100%`` -> counts of eigenfunctions (percentages of n_v, rounded, at least 1).

    Args:
        values: the ``--ne`` values: counts, or percentages of the vertex count.
        n_vertices: the mesh's vertex count n_v.

    Returns:
        The counts, in the order given.

    Raises:
        GGConvError: a value does not parse, or gives a count outside 1..n_v.
    """
    result = []
    for value in values:
        match = re.fullmatch(r"(\d+(?:\.\d+)?)%", value)
        try:
            ne = max(1, round(float(match.group(1)) / 100 * n_vertices)) if match else int(value)
        except ValueError:
            raise GGConvError(
                f"--ne takes counts or percentages of the vertices (8, 15, 50%), got {value!r}"
            ) from None
        if not 1 <= ne <= n_vertices:
            raise GGConvError(f"--ne {value} gives {ne}; it must lie in 1..{n_vertices} (the vertex count)")
        result.append(ne)
    return result


#: diffusion time of the smooth random field, in the unit-box frame (correlation length ~ sqrt(t))
RANDOM_FIELD_TIME = 1e-2


def heldout_signals(mesh: Mesh, mesh_ops: Operators, seed: int = 0) -> dict[str, np.ndarray]:
    """Functions on the mesh that the loss (59) never sees, to test a basis on beyond SR:

    * ``mean_curvature``: ``|H| = ½ ||(B⁻¹ (D - W) V)_i||``, the magnitude of the mean-curvature
      normal (the Laplace–Beltrami operator of the coordinates, with the mesh's own weights);
    * ``smooth_random_field``: ``(B + t (D - W))⁻¹ B ξ`` with ``ξ ~ N(0, 1)`` per vertex: white
      noise diffused for a time ``t = 1e-2`` (a correlation length of about 0.1 of the bounding box).

    Args:
        mesh: the mesh (its normalized coordinates V).
        mesh_ops: its operators (the stiffness D - W and the lumped mass B).
        seed: the seed of the white noise ξ (default 0).

    Returns:
        ``{"mean_curvature", "smooth_random_field"}``, each (n_v,).
    """
    stiffness = mesh_ops.stiffness
    curvature = 0.5 * np.linalg.norm((stiffness @ mesh.vertices) / mesh_ops.mass[:, None], axis=1)
    noise = np.random.default_rng(seed).standard_normal(mesh.n_vertices)
    b = sp.diags(mesh_ops.mass)
    field = spla.spsolve((b + RANDOM_FIELD_TIME * stiffness).tocsc(), mesh_ops.mass * noise)
    return {"mean_curvature": curvature, "smooth_random_field": field}


def projection_error(basis: np.ndarray, signal: np.ndarray, mass: np.ndarray | None = None) -> float:
    """``||f - Φ Φᵀ f|| / ||f||``: how much of a signal the span of an orthonormal basis misses.

    With ``mass``, the norm and the projection are B's.

    Args:
        basis: (n_v, k) the orthonormal (B-orthonormal with ``mass``) basis Φ.
        signal: (n_v,) the signal f.
        mass: the lumped mass B, or None (the default).

    Returns:
        The relative error.
    """
    f = np.asarray(signal, dtype=np.float64)[:, None]
    residual = f - metrics.reconstruct(basis, f, mass)
    weight = 1.0 if mass is None else mass[:, None]
    return float(np.sqrt(np.sum(weight * residual**2) / np.sum(weight * f**2)))


@dataclass
class ReconstructResult:
    """What :func:`run_reconstruct` returns.

    Attributes:
        metrics: what metrics.json holds: the mesh, one row per Ne (:func:`format_table`), the
            configuration.
        out_dir: the output folder.
    """

    metrics: dict
    out_dir: Path


def run_reconstruct(
    mesh: Mesh,
    mesh_ops: Operators,
    base: SpectralConfig,
    ne_values: list[int],
    layer: str = "sggc-param",
    *,
    out: Path,
    resume: bool = False,
    device: str | None = "cpu",
    progress: bool = True,
    pictures: bool = True,
) -> ReconstructResult:
    """Train one G-GNN per Ne; write reconstructions (OBJ, input frame), metrics.json, a grid picture.

    Each Ne keeps its own checkpoint folder ``ne<N>/`` so an interrupted sweep resumes where it
    stopped. Per Ne the learned and the Lanczos reconstructions (26) are written as
    ``reconstruction-ggnn-ne<N>.obj`` and ``reconstruction-lanczos-ne<N>.obj`` and compared by SR
    (27) and on :func:`heldout_signals`; an interrupted training ends the sweep. The picture is
    ``reconstructions.png``.

    Args:
        mesh: the mesh.
        mesh_ops: its operators.
        base: the options shared by every Ne (``ne`` is replaced).
        ne_values: the Ne values, in the order run (see :func:`parse_ne`).
        layer: ``"sggc-param"`` (the default) or ``"sggc"``.
        out: the output folder.
        resume: continue each Ne from its checkpoint, where it has one (default False).
        device: ``"cpu"`` (the default), ``"cuda"``, or None (CUDA where available).
        progress: show progress bars (default True).
        pictures: write the picture (default True).

    Returns:
        The :class:`ReconstructResult`: the metrics written to metrics.json (one row per Ne
        trained) and the folder.

    Raises:
        GGConvError: an unknown layer, or an error of the training or of the Lanczos baseline.
    """
    factory = sggc_layer(layer)
    signals = heldout_signals(mesh, mesh_ops)
    rows, shapes, captions = [], [], []
    mass_lanczos = None  # the face angle's reference without --mass: the first mass-Lanczos pairs
    for ne in ne_values:
        config = replace(base, ne=ne)
        sub = out / f"ne{ne}"
        sub.mkdir(exist_ok=True)
        resume_this = resume and any((sub / name).exists() for name in (CHECKPOINT_NAME, *LEGACY_CHECKPOINTS))
        run = train_spectral(
            mesh.vertices,
            mesh_ops,
            config,
            factory,
            out_dir=sub,
            resume=resume_this,
            device=device,
            progress=progress,
            description=f"reconstruct Ne={ne}",
            extra_config={"layer": layer, "weights": mesh_ops.weights_kind},
        )
        found = basis_metrics(run.basis, mesh_ops, mesh.vertices, config.mass)
        lanczos, pairs = lanczos_baseline(mesh_ops, mesh.vertices, ne, config.mass)
        mass = eigenproblem(mesh_ops, config.mass).mass
        learned_shape = written_shape(run.basis, mesh, mesh_ops, mass)
        lanczos_shape = written_shape(pairs.vectors, mesh, mesh_ops, mass)
        if mass is not None:
            reference = pairs.vectors
        else:
            if mass_lanczos is None:  # the first max(Ne) pairs serve every Ne
                mass_lanczos = lanczos_baseline(mesh_ops, mesh.vertices, max(ne_values), True)[1]
            reference = mass_lanczos.vectors[:, :ne]
        mass_shape = metrics.reconstruct(reference, mesh.vertices, mesh_ops.mass)
        write_obj(out / f"reconstruction-ggnn-ne{ne}.obj", mesh.to_input_frame(learned_shape), mesh.polygons)
        write_obj(
            out / f"reconstruction-lanczos-ne{ne}.obj", mesh.to_input_frame(lanczos_shape), mesh.polygons
        )
        heldout = {
            name: {
                "ggnn": projection_error(run.basis, f, mass),
                "lanczos": projection_error(pairs.vectors, f, mass),
            }
            for name, f in signals.items()
        }
        rows.append(
            {
                "ne": ne,
                "SR_ggnn": found["SR"],
                "SR_lanczos": lanczos["SR"],
                "ER": found["ER"],
                "EOR": found["EOR"],
                "face_angle": {
                    "ggnn": metrics.adjacent_face_angle(learned_shape, mesh.triangles),
                    "lanczos": metrics.adjacent_face_angle(lanczos_shape, mesh.triangles),
                    "mass_lanczos": metrics.adjacent_face_angle(mass_shape, mesh.triangles),
                },
                "heldout": heldout,
                "epochs": run.result.epochs,
                "seconds": run.result.seconds,
                "lanczos_seconds": lanczos["seconds"],
                "interrupted": run.result.interrupted,
            }
        )
        shapes += [learned_shape, lanczos_shape]
        drawn = "" if mass is not None else " psi"  # drawn through psi = D^-1/2 x (written_shape)
        captions += [
            f"G-GNN Ne={ne}{drawn} SR={found['SR']:.1e}",
            f"Lanczos Ne={ne}{drawn} SR={lanczos['SR']:.1e}",
        ]
        if run.result.interrupted:
            break
    result = {
        "mesh": mesh.name,
        "n_vertices": mesh.n_vertices,
        "layer": layer,
        "rows": rows,
        "SR_definition": metrics.SR_DEFINITION,
        "config": {**asdict(base), "ne": ne_values},
        "heldout_definition": "||f - Phi Phi^T f|| / ||f|| for signals the loss never sees: the mean "
        "curvature magnitude and a smooth random field (heldout_signals)",
        "weights": mesh_ops.weights_kind,
        "face_angle_mesh": metrics.adjacent_face_angle(mesh.vertices, mesh.triangles),
        "face_angle_definition": "mean angle in degrees between the normals of faces sharing an edge, "
        "of the written reconstructions (through psi = D^-1/2 x without --mass, smooth_reconstruct) "
        "and of the mass-Lanczos reconstruction at the same Ne",
    }
    write_json(out / "metrics.json", result)
    if pictures:
        _reconstruction_grid(out / "reconstructions.png", mesh, shapes, captions)
    return ReconstructResult(result, out)


def written_shape(basis: np.ndarray, mesh: Mesh, mesh_ops: Operators, mass: np.ndarray | None) -> np.ndarray:
    """The reconstruction ``reconstruct`` writes and draws: through ψ = D^-1/2 x for L's basis.

    Without a mass, :func:`~ggconv.metrics.smooth_reconstruct` (the D-weighted projection onto
    ψ = D^-1/2 x: the smooth low-pass shape, where the paper's ``x xᵀ V`` weights every vertex by
    its degree and comes out spiky); with it, the B-orthogonal projection (26). SR stays the paper's.

    Args:
        basis: (n_v, Ne) the orthonormal (B-orthonormal) basis.
        mesh: the mesh.
        mesh_ops: its operators (the degrees).
        mass: the diagonal of B, or None.

    Returns:
        (n_v, 3) the reconstructed coordinates.
    """
    if mass is not None:
        return metrics.reconstruct(basis, mesh.vertices, mass)
    return metrics.smooth_reconstruct(basis, mesh.vertices, mesh_ops.degrees)


def _reconstruction_grid(path: Path, mesh: Mesh, shapes: list[np.ndarray], captions: list[str]) -> bool:
    """Table 4: learned and Lanczos reconstructions side by side with their SR."""
    save_png(path, render_meshes(shapes, mesh.triangles, captions=captions, size=(256, 256)))
    return True


def format_table(result: dict) -> str:
    """The table ``ggconv reconstruct`` prints: per Ne, SR of both bases, ER, EOR and the |H| error.

    Args:
        result: the metrics of :func:`run_reconstruct`.

    Returns:
        The table's lines, joined by newlines (a header, then one line per row).
    """
    lines = [
        f"{'Ne':>6} {'SR G-GNN':>11} {'SR Lanczos':>11} {'ER':>10} {'EOR':>10} "
        f"{'|H| G-GNN':>10} {'|H| Lanczos':>11} {'angle G-GNN':>11} {'Lanczos':>8} {'mass-L.':>8}"
    ]
    for row in result["rows"]:
        h = row["heldout"]["mean_curvature"]
        a = row["face_angle"]
        lines.append(
            f"{row['ne']:>6} {row['SR_ggnn']:>11.3e} {row['SR_lanczos']:>11.3e} "
            f"{row['ER']:>10.3e} {row['EOR']:>10.3e} {h['ggnn']:>10.3f} {h['lanczos']:>11.3f} "
            f"{a['ggnn']:>10.1f}° {a['lanczos']:>7.1f}° {a['mass_lanczos']:>7.1f}°"
        )
    lines.append(
        f"angle: mean angle between adjacent faces of the written reconstructions "
        f"(the mesh: {result['face_angle_mesh']:.1f}°)"
    )
    return "\n".join(lines)

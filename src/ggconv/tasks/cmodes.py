"""Task C: Lp compressed modes (Section 8.3), by a G-GNN with one p-GGC layer or by ADMM.

``run_cmodes`` is ``ggconv cmodes``: it computes Ne modes of (24) on one mesh and writes
``modes.npy`` (n_v x Ne, computational vertices, sorted by Rayleigh quotient), ``modes.ply`` (the
mesh with one ``mode_<j>`` field per mode), ``metrics.json`` and, where :mod:`ggconv.render` is
available, ``modes.png``.

* ``method="ggnn"`` (the paper's): ``GGNN(3, Ne, Ne, [PGGC(Ne, p, λ)])`` (28) trained with the
  loss (59), x^0 = the normalized vertices; parametric p-GGC (Prop. 5.4) by default,
  non-parametric (Prop. 5.3) with ``layer="pggc"``; ``layer_lam`` is λ of (44)/(47). With the
  default (orthonormal) output, DEC's mixing makes the modes dense; the ``localize`` step (on by
  default) then rotates them within their span to the sparsest orthonormal basis of it
  (:func:`localize_modes`: (24) restricted to the span, with the weight S = ``sparsity``) and folds
  the rotation into DEC, leaving the span, hence SR, and the orthonormality unchanged.
* ``decoder=False`` (``--no-decoder``, a variant, not the paper's method): the same G-GNN without
  DEC and with the raw output, so the modes are the p-GGC layer's output and the zeros GST makes
  are kept. Its λ has its own default.
* ``method="admm"``: :func:`ggconv.baselines.admm.admm_compressed_modes` on (24) with S = 1/μ;
  the modes are its orthonormal copy Φ, and ``phi_minus_q`` = ‖Φ - Q‖_F says how far Φ is from
  its sparse copy Q.

Sparsity of a mode ψ_l: the fraction of its entries with ``|ψ_il| > 1e-3 max_i |ψ_il|``; its
support area: the fraction of the surface area (lumped mass) on those vertices. A mode that is
zero everywhere counts in ``zero_modes`` (its sparsity is 0, which is no merit).
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .. import metrics
from ..baselines.admm import admm_compressed_modes
from ..cmodes import eigenvector_sparsity, localize_modes, mode_metrics, sort_by_energy
from ..errors import GGConvError, RankDeficientError
from ..nn import PGGC
from ..render import render_fields, render_meshes, save_png
from ..spectral import train_spectral
from ..spectral_config import SpectralConfig, eigenproblem
from ._output import save_array, write_json

if TYPE_CHECKING:
    from ..mesh import Mesh
    from ..operators import Operators

METHODS = ("ggnn", "admm")
LAYERS = ("pggc-param", "pggc")

# Defaults chosen by benchmarks/search/search_cmodes.py on its tuning set
# (benchmarks/results/cmodes-search.md):
# S, the weight of ||ψ||_p^p in (24), for ADMM and for the G-GNN's localization step; and λ of the
# p-GGC layer (the no-DEC variant keeps GST's zeros, so its λ is its sparsity).
DEFAULT_SPARSITY = {"admm": 1e-2, "ggnn": 1e-4}
DEFAULT_LAYER_LAM = {"ggnn": 1e-6, "ggnn-no-decoder": 1e-3}
#: the G-GNN training of Task C, over SpectralConfig's defaults: Adam in float32 — GST makes the
#: loss piecewise discontinuous, where L-BFGS's line search stops at once
TRAINING: dict[str, Any] = {
    "optimizer": "adam",
    "dtype": "float32",
    "epochs": 3000,
    "K": 1,
    "width_factor": 1,
    "input": "xyz",
}


@dataclass
class CModesConfig:
    """Options of one ``ggconv cmodes`` run (see the module docstring).

    Attributes:
        ne: Ne, the number of modes.
        p: the p of the Lp norm in (24), in (0, 1].
        method: ``"ggnn"`` (the default, the paper's) or ``"admm"``.
        layer: the G-GNN's layer: ``"pggc-param"`` (the default, Prop. 5.4) or ``"pggc"``
            (Prop. 5.3).
        sparsity: S of (24): ADMM's weight, and that of the G-GNN's localization step (None, the
            default: :data:`DEFAULT_SPARSITY` of the method).
        layer_lam: λ of the p-GGC energy (44)/(47) (None, the default: :data:`DEFAULT_LAYER_LAM` of
            the variant).
        localize: G-GNN with DEC: rotate the learned modes within their span to the sparsest basis
            (default True).
        seed: the seed of the G-GNN's training or of ADMM's start (default 0).
        max_iter: ADMM's iteration cap (default 10000).
        mass: B-orthonormal modes of (D - W) with the lumped mass (ADMM's Φᵀ B Φ = I; the G-GNN's
            SpectralConfig.mass; docs/paper.md#mass); default False.
        decoder: False: the no-DEC variant (G-GNN only); default True.
        training: the G-GNN's training options: SpectralConfig fields over :data:`TRAINING` (ne,
            seed, mass and λ are set from this config); empty by default.
    """

    ne: int
    p: float
    method: str = "ggnn"
    layer: str = "pggc-param"
    #: S of (24): ADMM's weight, and that of the G-GNN's localization step (None: DEFAULT_SPARSITY
    #: of the method)
    sparsity: float | None = None
    #: λ of the p-GGC energy (44)/(47) (None: DEFAULT_LAYER_LAM of the variant)
    layer_lam: float | None = None
    #: G-GNN with DEC: rotate the learned modes within their span to the sparsest basis
    localize: bool = True
    seed: int = 0
    max_iter: int = 10000  # ADMM iteration cap
    #: B-orthonormal modes of (D - W) with the lumped mass (ADMM's Φᵀ B Φ = I; the G-GNN's
    #: SpectralConfig.mass)
    mass: bool = False
    decoder: bool = True  # False: the no-DEC variant (G-GNN only)
    #: the G-GNN's training options: SpectralConfig fields over TRAINING (ne, seed, mass and λ are
    #: set from this config)
    training: dict = field(default_factory=dict)

    @property
    def variant(self) -> str:
        """``ggnn``, ``admm`` or ``ggnn-no-decoder``."""
        return "ggnn-no-decoder" if self.method == "ggnn" and not self.decoder else self.method

    def resolved_sparsity(self) -> float:
        """S of (24): ``sparsity``, or where None the method's :data:`DEFAULT_SPARSITY`.

        Returns:
            The weight S.
        """
        return DEFAULT_SPARSITY[self.method] if self.sparsity is None else float(self.sparsity)

    def resolved_layer_lam(self) -> float:
        """λ of the p-GGC layer: ``layer_lam``, or where None the variant's :data:`DEFAULT_LAYER_LAM`.

        Returns:
            The weight λ.

        Raises:
            KeyError: ``layer_lam`` is None and the variant has no default (``method="admm"``).
        """
        return DEFAULT_LAYER_LAM[self.variant] if self.layer_lam is None else float(self.layer_lam)

    @property
    def localizes(self) -> bool:
        """Whether the localization step runs: the G-GNN with DEC and ``localize``."""
        return self.method == "ggnn" and self.decoder and self.localize

    def spectral(self) -> SpectralConfig:
        """The SpectralConfig the G-GNN trains with.

        :data:`TRAINING` over SpectralConfig's defaults, then the ``training`` options, then Ne,
        the seed, the mass and λ (:meth:`resolved_layer_lam`) from this config. The no-DEC variant
        has no linear output map to orthonormalize or fold, so it keeps the raw output unless told
        otherwise.

        Returns:
            The G-GNN's training options.

        Raises:
            GGConvError: ``training`` names a field SpectralConfig does not have.
        """
        base = SpectralConfig(ne=self.ne, **TRAINING)
        if not self.decoder:
            base = replace(base, output="raw", post_step="none")
        unknown = set(self.training) - {f.name for f in fields(SpectralConfig)}
        if unknown:
            raise GGConvError(f"unknown G-GNN training options: {', '.join(sorted(unknown))}")
        options = {k: v for k, v in self.training.items() if k not in ("ne", "seed", "mass", "lam")}
        return replace(
            base, **options, ne=self.ne, seed=self.seed, mass=self.mass, lam=self.resolved_layer_lam()
        )

    def validate(self, n_vertices: int | None = None) -> None:
        """Check the options alone, and with ``n_vertices`` their fit to the mesh.

        Args:
            n_vertices: the mesh's vertex count (Ne may not exceed it); None (the default) checks
                the options alone.

        Raises:
            GGConvError: an unknown method or layer, p outside (0, 1], Ne below 1 or above
                ``n_vertices``, a negative sparsity or (G-GNN) λ, ``max_iter`` below 1,
                ``decoder=False`` with ADMM, or (G-GNN) invalid training options
                (:meth:`SpectralConfig.validate`).
        """
        if self.method not in METHODS:
            raise GGConvError(f"unknown --method {self.method!r}; choose {' or '.join(METHODS)}")
        if self.layer not in LAYERS:
            raise GGConvError(f"unknown --layer {self.layer!r}; choose {' or '.join(LAYERS)}")
        if not 0 < self.p <= 1:
            raise GGConvError(f"--p must be in (0, 1], got {self.p}")
        if self.ne < 1:
            raise GGConvError(f"--ne must be at least 1, got {self.ne}")
        if n_vertices is not None and self.ne > n_vertices:
            raise GGConvError(f"--ne {self.ne} exceeds the {n_vertices} vertices of the mesh")
        if not self.resolved_sparsity() >= 0:
            raise GGConvError(f"--sparsity must be >= 0, got {self.sparsity}")
        if self.method == "ggnn" and not self.resolved_layer_lam() >= 0:
            raise GGConvError(f"--layer-lam must be >= 0, got {self.layer_lam}")
        if self.max_iter < 1:
            raise GGConvError(f"--max-iter must be >= 1, got {self.max_iter}")
        if self.method == "admm" and not self.decoder:
            raise GGConvError("--no-decoder applies to --method ggnn only")
        if self.method == "ggnn":
            self.spectral().validate(n_vertices)


@dataclass
class CModesResult:
    """What :func:`compute_cmodes` and :func:`run_cmodes` return.

    Attributes:
        modes: n_v x Ne, sorted by Rayleigh quotient.
        metrics: the metrics (:func:`mode_metrics`) with the method's details and the config.
        out_dir: the output folder, or None.
    """

    modes: np.ndarray  # n_v x Ne, sorted by Rayleigh quotient
    metrics: dict
    out_dir: Path | None


# ----------------------------------------------------------------------------- the two methods
def _run_ggnn(mesh, mesh_ops, config: CModesConfig, out_dir, resume, device, progress):
    spectral = config.spectral()
    parametric = config.layer == "pggc-param"
    try:
        run = train_spectral(
            mesh.vertices,
            mesh_ops,
            spectral,
            lambda c: PGGC(c.hidden, p=config.p, sparsity=c.lam, parametric=parametric, K=c.K),  # type: ignore[arg-type]  # TRAINING sets K
            out_dir=out_dir,
            resume=resume,
            device=device,
            progress=progress,
            description=f"cmodes {config.layer}",
            decoder=config.decoder,
            extra_config={"task": "cmodes", "p": config.p, "layer": config.layer},
        )
    except RankDeficientError as exc:
        raise GGConvError(
            f"{exc}: GST in the p-GGC layer zeroed whole channels; try a smaller --layer-lam "
            f"(now {config.resolved_layer_lam():g})"
        ) from None
    info = {
        "iterations": run.result.epochs,
        "iterations_meaning": "epochs",
        "seconds": run.result.seconds,
        "interrupted": run.result.interrupted,
        "converged": run.result.converged,
        "history": run.result.history,
        "training": asdict(spectral),
        "loss_weights": run.loss_weights,
    }
    basis = run.basis
    if config.localizes:
        step = localize_modes(
            basis, config.p, config.resolved_sparsity(), eigenproblem(mesh_ops, config.mass).mass
        )
        run.model.fold_output(step.rotation)
        basis = basis @ step.rotation
        info["localization"] = {
            "iterations": step.iterations,
            "converged": step.converged,
            "phi_minus_q": step.phi_minus_q,
            "seconds": step.seconds,
        }
    return basis, info


def _run_admm(mesh, mesh_ops, config: CModesConfig):
    sparsity = config.resolved_sparsity()
    h = mesh_ops.stiffness if config.mass else mesh_ops.laplacian
    res = admm_compressed_modes(
        h,
        config.ne,
        config.p,
        sparsity,
        mass=mesh_ops.mass if config.mass else None,
        max_iter=config.max_iter,
        seed=config.seed,
    )
    info = {
        "iterations": res.iterations,
        "iterations_meaning": "ADMM iterations",
        "converged": res.converged,
        "stopped_by": "residuals" if res.converged else f"iteration cap ({config.max_iter})",
        "seconds": res.seconds,
        "phi_minus_q": res.phi_minus_q,
        "rho_final": res.rho,
        "objective_start": res.objective_start,
        "objective_q": res.objective,
        "objective_phi": res.objective_phi,
        "history": res.history,
    }
    return res.phi, info


def compute_cmodes(
    mesh,
    mesh_ops,
    config: CModesConfig,
    *,
    out_dir: Path | None = None,
    resume: bool = False,
    device: str | None = "cpu",
    progress: bool = True,
) -> CModesResult:
    """Compute the modes and their metrics (no files written besides the training checkpoint).

    The modes are sorted by energy (:func:`sort_by_energy`) and measured by :func:`mode_metrics`,
    beside the first Ne eigenvectors (:func:`eigenvector_sparsity`).

    Args:
        mesh (ggconv.mesh.Mesh): the mesh.
        mesh_ops (ggconv.operators.Operators): its operators.
        config: the options (validated against the mesh here).
        out_dir: the folder for the G-GNN's checkpoints; None (the default): none.
        resume: continue the G-GNN's training from its checkpoint (default False; G-GNN only).
        device: ``"cpu"`` (the default), ``"cuda"``, or None (CUDA where available).
        progress: show a progress bar (default True).

    Returns:
        The :class:`CModesResult` (``out_dir`` as given).

    Raises:
        GGConvError: an invalid option, ``resume`` with ADMM, GST zeroing whole channels of the
            p-GGC layer (the output loses rank: try a smaller ``layer_lam``), or an error of the
            training.
    """
    config.validate(mesh_ops.n_vertices)
    t0 = time.perf_counter()
    if config.method == "ggnn":
        modes, info = _run_ggnn(mesh, mesh_ops, config, out_dir, resume, device, progress)
    else:
        if resume:
            raise GGConvError("--resume applies to --method ggnn only")
        modes, info = _run_admm(mesh, mesh_ops, config)
    problem = eigenproblem(mesh_ops, config.mass)
    modes = sort_by_energy(modes, problem)
    result = mode_metrics(modes, problem, mesh.vertices, mesh_ops.mass)
    result.update(info)
    result["eigenvectors"] = eigenvector_sparsity(mesh_ops.laplacian, config.ne, mesh_ops.mass)
    result["config"] = {
        **asdict(config),
        "sparsity": config.resolved_sparsity(),
        "layer_lam": config.resolved_layer_lam() if config.method == "ggnn" else None,
    }
    result["mesh"] = {"name": mesh.name, "n_vertices": mesh.n_vertices}
    result["wall_seconds"] = time.perf_counter() - t0
    return CModesResult(modes, result, out_dir)


def write_outputs(mesh, mesh_ops, result: CModesResult, out_dir: Path, pictures: bool = True) -> list[Path]:
    """Write ``modes.npy``, ``modes.ply``, ``modes.png`` and ``metrics.json`` into ``out_dir``.

    ``modes.ply`` is the mesh with one ``mode_<j>`` field per mode. ``result.metrics["pictures"]``
    records the picture's path, or why none was made (also when rendering fails: a picture never
    loses the computed modes).

    Args:
        mesh (ggconv.mesh.Mesh): the mesh.
        mesh_ops (ggconv.operators.Operators): its operators (unused).
        result: the computed modes and metrics.
        out_dir: the output folder.
        pictures: make ``modes.png`` (default True).

    Returns:
        The paths written.
    """
    paths = [
        save_array(out_dir / "modes.npy", result.modes),
        mesh.write(out_dir / "modes.ply", {"mode": result.modes}),
    ]
    result.metrics["pictures"] = _pictures(mesh, result, out_dir) if pictures else "off (--no-pictures)"
    if isinstance(result.metrics["pictures"], Path):
        paths.append(result.metrics["pictures"])
    paths.append(write_json(out_dir / "metrics.json", result.metrics))
    return paths


def _pictures(mesh, result: CModesResult, out_dir: Path):
    """``modes.png``: four modes in the thresholded colormap and the reconstruction (Table 5)."""
    try:
        modes = result.modes
        picks = np.unique(np.linspace(0, modes.shape[1] - 1, min(4, modes.shape[1])).round().astype(int))
        recon = metrics.reconstruct(modes, mesh.vertices)
        size = (300, 300)
        recon_img = render_meshes(
            [mesh.vertices, recon],
            mesh.triangles,
            size=size,
            captions=["original", f"M^({modes.shape[1]}) (26)"],
        )
        fields_img = render_fields(
            mesh, modes[:, picks], captions=[f"mode {j}" for j in picks], colormap="thresholded", size=size
        )
        h = max(recon_img.shape[0], fields_img.shape[0])

        def pad(img):
            out = np.full((h, img.shape[1], img.shape[2]), 255, dtype=np.uint8)
            out[: img.shape[0]] = img
            return out

        path = out_dir / "modes.png"
        save_png(path, np.concatenate([pad(recon_img), pad(fields_img)], axis=1))
        return path
    except Exception as exc:  # a picture must never lose the computed modes
        return f"skipped: rendering failed ({type(exc).__name__}: {exc})"


def run_cmodes(
    mesh: Mesh,
    mesh_ops: Operators,
    config: CModesConfig,
    *,
    out: Path,
    resume: bool = False,
    device: str | None = "cpu",
    progress: bool = True,
    pictures: bool = True,
) -> CModesResult:
    """``ggconv cmodes``: compute the modes of a loaded mesh and write them into ``out``.

    The same shape as :func:`~ggconv.tasks.eigen.run_eigen`: the command line loads the mesh,
    builds its operators and chooses the folder.

    Args:
        mesh: the surface mesh (``ggconv cmodes`` refuses a point cloud before it gets here).
        mesh_ops: its operators (:func:`~ggconv.operators.build_operators`;
            docs/paper.md#normalization).
        config: the options.
        out: the output folder (:func:`~ggconv.tasks._output.output_dir` chose it).
        resume: continue the G-GNN's training in ``out`` (default False).
        device: ``"cpu"`` (the default), ``"cuda"``, or None (CUDA where available).
        progress: show a progress bar (default True).
        pictures: make ``modes.png`` (default True).

    Returns:
        The :class:`CModesResult`, ``out_dir`` set.

    Raises:
        GGConvError: an invalid option, or an error of :func:`compute_cmodes`.
    """
    result = compute_cmodes(
        mesh, mesh_ops, config, out_dir=out, resume=resume, device=device, progress=progress
    )
    result.out_dir = out
    write_outputs(mesh, mesh_ops, result, out, pictures)
    return result

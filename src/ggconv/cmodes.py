"""Lp compressed modes' library code (Section 8.3): their metrics, order and localization.

The workflow of ``ggconv cmodes`` (training the G-GNN or running ADMM, the output files) is
:mod:`ggconv.tasks.cmodes`; this module holds what it computes with: the support of a mode,
:func:`mode_metrics`, :func:`sort_by_energy`, the eigenvectors' sparsity for comparison and
:func:`localize_modes`, the sparsest orthonormal basis of a span (its thresholding:
docs/paper.md#gst).

Sparsity of a mode ψ_l: the fraction of its entries with ``|ψ_il| > 1e-3 max_i |ψ_il|``; its
support area: the fraction of the surface area (lumped mass) on those vertices. A mode that is
zero everywhere counts in ``zero_modes`` (its sparsity is 0, which is no merit).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from . import metrics
from .baselines.admm import gst, initial_modes, soft_threshold
from .linalg import polar_factor
from .spectral_config import Eigenproblem

SUPPORT_THRESHOLD = 1e-3  # relative to each mode's max |ψ|


# ----------------------------------------------------------------------------- metrics
def support_mask(modes: np.ndarray, threshold: float = SUPPORT_THRESHOLD) -> np.ndarray:
    """``|ψ_il| > threshold · max_i |ψ_il|`` per column.

    Args:
        modes: (n_v, Ne) the modes ψ.
        threshold: relative to each column's largest magnitude (default
            :data:`SUPPORT_THRESHOLD`, 1e-3).

    Returns:
        The (n_v, Ne) boolean support; all False for a zero column.
    """
    a = np.abs(np.asarray(modes, dtype=np.float64))
    return a > threshold * a.max(axis=0, keepdims=True)


def _summary(per_mode) -> dict:
    per_mode = np.asarray(per_mode, dtype=np.float64)
    return {"mean": float(per_mode.mean()) if per_mode.size else float("nan"), "per_mode": per_mode}


def mode_metrics(modes: np.ndarray, problem: Eigenproblem, vertices: np.ndarray, area: np.ndarray) -> dict:
    """EOR (56), ER (57), SR (27), sparsity and support area, each as ``{mean, per_mode}``.

    Per mode: EOR's row ``||(xᵀx - I)_l||²`` (their mean is EOR), ER's term
    ``||L x_l - R x_l||²`` (mean: ER), sparsity and support area (``area``: the lumped vertex
    areas). SR is a property of the whole basis: its ``mean`` is SR of all Ne modes and
    ``per_mode[j]`` the SR with modes ``0..j`` (cumulative, in the output order). With a mass
    problem, every inner product is B's.

    Args:
        modes: (n_v, Ne) the modes, in output order.
        problem: the eigenproblem (L, or (D - W, B)).
        vertices: (n_v, 3) the normalized coordinates V.
        area: (n_v,) the lumped vertex areas.

    Returns:
        ``{"EOR", "ER", "SR", "sparsity", "support_area"}`` as above, with ``zero_modes`` (the
        number of modes zero everywhere), ``eigenvalues`` (the Rayleigh quotients) and
        ``problem`` (its description).
    """
    x = np.asarray(modes, dtype=np.float64)
    b = problem.mass
    mask = support_mask(x)
    area = np.asarray(area, dtype=np.float64)
    sr_cum = metrics.cumulative_sr(x, vertices, b)
    return {
        "EOR": _summary(metrics.orthonormality_errors(x, b)),
        "ER": _summary(metrics.eigen_residuals(problem.matrix, x, b)),
        "SR": {
            "mean": float(sr_cum[-1]) if sr_cum.size else float("nan"),
            "per_mode": sr_cum,
            "definition": metrics.SR_DEFINITION,
            "per_mode_meaning": "SR of the projection (26) onto modes 0..j",
        },
        "sparsity": _summary(mask.mean(axis=0)),
        "support_area": _summary((area[:, None] * mask).sum(axis=0) / area.sum()),
        "zero_modes": int(np.sum(~mask.any(axis=0))),
        "eigenvalues": metrics.rayleigh_quotients(problem.matrix, x, b),
        "problem": problem.description,
    }


def sort_by_energy(modes: np.ndarray, problem: Eigenproblem) -> np.ndarray:
    """Columns in ascending Rayleigh quotient (20), each signed so its largest-|ψ| entry is > 0.

    Args:
        modes: (n_v, Ne) the modes.
        problem: the eigenproblem whose Rayleigh quotients order them.

    Returns:
        The (n_v, Ne) float64 modes, reordered (a stable sort) and signed.
    """
    order = np.argsort(metrics.rayleigh_quotients(problem.matrix, modes, problem.mass), kind="stable")
    x = np.asarray(modes, dtype=np.float64)[:, order]
    idx = np.abs(x).argmax(axis=0)
    signs = np.sign(x[idx, np.arange(x.shape[1])])
    signs[signs == 0] = 1.0
    return x * signs


def eigenvector_sparsity(laplacian, ne: int, mass: np.ndarray) -> dict:
    """Sparsity and support area of the first Ne eigenvectors of L, for comparison.

    Args:
        laplacian (scipy.sparse.csr_matrix): the (n_v, n_v) sparse normalized Laplacian L.
        ne: Ne, the number of eigenvectors.
        mass: (n_v,) the lumped vertex areas (for the support area).

    Returns:
        ``{"sparsity", "support_area"}``, each the mean over the eigenvectors.
    """
    vecs = initial_modes(laplacian, ne, np.ones(laplacian.shape[0]))
    mask = support_mask(vecs)
    area = np.asarray(mass, dtype=np.float64)
    return {
        "sparsity": float(mask.mean()),
        "support_area": float(((area[:, None] * mask).sum(axis=0) / area.sum()).mean()),
    }


@dataclass
class Localization:
    """What :func:`localize_modes` returns.

    Attributes:
        rotation: Ne x Ne orthogonal: the localized modes are basis @ rotation.
        iterations: the ADMM iterations run.
        converged: whether the stopping test was met before ``max_iter``.
        phi_minus_q: ‖Φ - Q‖_F at the end (Q: the exactly sparse copy).
        seconds: the wall time.
    """

    rotation: np.ndarray  # Ne x Ne orthogonal: the localized modes are basis @ rotation
    iterations: int
    converged: bool
    phi_minus_q: float  # ‖Φ - Q‖_F at the end (Q: the exactly sparse copy)
    seconds: float


def localize_modes(
    basis: np.ndarray,
    p: float,
    sparsity: float,
    mass: np.ndarray | None = None,
    *,
    max_iter: int = 5000,
    rho: float = 1.0,
    growth: float = 1.005,
    tol: float = 1e-6,
) -> Localization:
    """The sparsest orthonormal basis of ``span(basis)``: (24) restricted to the span.

    For ``Ψ = X R`` with ``X`` (B-)orthonormal and ``R`` orthogonal, ``tr(ΨᵀLΨ) = tr(XᵀLX)`` does not
    depend on ``R``, so (24) on the span is ``min_R S Σ|(XR)_il|^p``. ADMM over ``Φ = X R`` and a
    sparse copy ``Q``: ``R = polar(Xᵀ B (Q - U))`` (the nearest rotation, by the SVD), ``Q = GST(Φ + U;
    S/ρ)``, ``U += Φ - Q``, with ρ growing by ``growth`` per iteration (ρ-continuation: for p < 1 the
    iteration is not convex, and the growing penalty forces Φ = Q). Stops when
    ``‖Φ - Q‖ <= tol ‖Φ‖`` and the rotation moved less than ``tol``. The span — hence SR (27) — and
    the orthonormality are unchanged; ``R`` folds into DEC like the other output steps.

    Args:
        basis: (n_v, Ne) the (B-)orthonormal basis X.
        p: the p of (24), in (0, 1] (p = 1: soft thresholding).
        sparsity: S, the weight of ``Σ|ψ_il|^p``.
        mass: the lumped mass B, or None (the default: the Euclidean inner product).
        max_iter: the iteration cap (default 5000).
        rho: the starting penalty ρ (default 1).
        growth: ρ's factor per iteration (default 1.005).
        tol: the relative tolerance of the stopping test (default 1e-6).

    Returns:
        The :class:`Localization`: the rotation R, the iterations, whether it converged, the final
        ‖Φ - Q‖_F and the time.
    """
    x = np.asarray(basis, dtype=np.float64)
    b = np.ones(x.shape[0]) if mass is None else np.asarray(mass, dtype=np.float64)
    t0 = time.perf_counter()
    rotation = np.eye(x.shape[1])
    phi, q, u = x.copy(), x.copy(), np.zeros_like(x)
    converged, it = False, 0
    for it in range(1, max_iter + 1):  # noqa: B007 - the count is returned
        previous = rotation
        rotation = polar_factor(x.T @ (b[:, None] * (q - u)))
        phi = x @ rotation
        z = phi + u
        q = soft_threshold(z, sparsity / rho) if p == 1 else gst(z, sparsity / rho, p)
        u += phi - q
        if (
            np.linalg.norm(phi - q) <= tol * np.linalg.norm(phi)
            and np.linalg.norm(rotation - previous) <= tol
        ):
            converged = True
            break
        rho *= growth
        u /= growth
    return Localization(rotation, it, converged, float(np.linalg.norm(phi - q)), time.perf_counter() - t0)

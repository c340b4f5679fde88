"""Dense linear algebra on bases of mesh functions (float64, numpy): the orthonormalizing map of a
basis and Rayleigh–Ritz, both by the SVD, never through the Gram matrix (which squares the
condition number). Used by the G-GNN's closed-form output steps (:mod:`ggconv.nn.orthonormal`)
and by the ADMM baseline's polar step. See docs/paper.md#orthonormal-output.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from .errors import RankDeficientError

#: singular values below this fraction of the largest count as zero (rank deficiency)
RANK_TOLERANCE = 1e-12


def _scaled(x: np.ndarray, mass: np.ndarray | None) -> tuple[np.ndarray, np.ndarray | None]:
    x = np.asarray(x, dtype=np.float64)
    if mass is None:
        return x, None
    root = np.sqrt(np.asarray(mass, dtype=np.float64))[:, None]
    return root * x, root


def _svd(x: np.ndarray):
    u, s, vh = np.linalg.svd(x, full_matrices=False)
    if s.size == 0 or not s[-1] > RANK_TOLERANCE * s[0]:
        rank = int(np.sum(s > RANK_TOLERANCE * s[0])) if s.size else 0
        raise RankDeficientError(
            f"the output has rank {rank} < {x.shape[1]}: its columns cannot be "
            "orthonormalized (a column is zero or repeats others)"
        )
    return u, s, vh


def polar_factor(x: np.ndarray, mass: np.ndarray | None = None) -> np.ndarray:
    """``x (xᵀx)^-1/2`` (``x (xᵀBx)^-1/2`` with ``mass``), in float64.

    ``U Vᵀ`` from the SVD of ``x`` (``B^-1/2 U Vᵀ`` from that of ``B^1/2 x``); see
    docs/paper.md#orthonormal-output (docs/paper.md#mass with ``mass``).

    Args:
        x: the basis (n x k, n >= k).
        mass: the diagonal of B (n); ``None`` (the default) for ``B = I``.

    Returns:
        The polar factor (n x k, float64), orthonormal (B-orthonormal with ``mass``).

    Raises:
        RankDeficientError: ``x`` (``B^1/2 x``) has no columns or rows, or its smallest singular
            value is at most ``RANK_TOLERANCE`` times its largest: the columns are not independent.
    """
    scaled, root = _scaled(x, mass)
    u, _, vh = _svd(scaled)
    p = u @ vh
    return p if root is None else p / root


def orthonormalizing_map(x: np.ndarray, mass: np.ndarray | None = None) -> np.ndarray:
    """``S = (xᵀx)^-1/2`` (or ``(xᵀBx)^-1/2``) in float64 by the SVD of ``x`` (of ``B^1/2 x``).

    ``S = V Σ⁻¹ Vᵀ``, so that ``x S`` is the polar factor; the G-GNN folds it into DEC
    (:meth:`ggconv.nn.GGNN.fold_output`, docs/paper.md#orthonormal-output).

    Args:
        x: the basis (n x k, n >= k).
        mass: the diagonal of B (n); ``None`` (the default) for ``B = I``.

    Returns:
        ``S`` (k x k, float64, symmetric).

    Raises:
        RankDeficientError: ``x`` (``B^1/2 x``) has no columns or rows, or its smallest singular
            value is at most ``RANK_TOLERANCE`` times its largest: the columns are not independent.
    """
    scaled, _ = _scaled(x, mass)
    _, s, vh = _svd(scaled)
    return (vh.T / s) @ vh


@dataclass
class RitzPairs:
    """The result of :func:`rayleigh_ritz`.

    Args:
        values: the k Ritz values ``θ``, ascending.
        coefficients: the k x k matrix ``C = V Σ⁻¹ Y``: ``x @ coefficients`` are the Ritz vectors,
            in the order of ``values`` (docs/paper.md#orthonormal-output).
    """

    values: np.ndarray  # (k,) ascending Ritz values
    coefficients: np.ndarray  # (k, k): x @ coefficients are the Ritz vectors


def rayleigh_ritz(x: np.ndarray, laplacian: sp.spmatrix, mass: np.ndarray | None = None) -> RitzPairs:
    """Rayleigh–Ritz for ``L`` (``mass=None``) or ``L φ = λ B φ`` on the span of ``x`` (float64).

    With the SVD ``B^1/2 x = U Σ Vᵀ`` (``B = I`` without mass), the projected matrix
    ``T = Uᵀ B^-1/2 L B^-1/2 U`` has eigenpairs ``(θ, Y)``; the Ritz vectors are
    ``X = B^-1/2 U Y = x V Σ⁻¹ Y`` with ``Xᵀ B X = I`` and ``Xᵀ L X = diag(θ)``. If the span holds
    exact eigenvectors, they are returned exactly (up to round-off). See
    docs/paper.md#orthonormal-output (docs/paper.md#mass with ``mass``).

    Args:
        x: the basis (n x k, n >= k) whose span is searched.
        laplacian: ``L`` (with ``mass``, the stiffness of (21)), n x n.
        mass: the diagonal of B (n); ``None`` (the default) for ``B = I``.

    Returns:
        The Ritz values and the coefficients ``C = V Σ⁻¹ Y`` with ``X = x C``.

    Raises:
        RankDeficientError: ``x`` (``B^1/2 x``) has no columns or rows, or its smallest singular
            value is at most ``RANK_TOLERANCE`` times its largest: the columns are not independent.
    """
    scaled, root = _scaled(x, mass)
    u, s, vh = _svd(scaled)
    basis = u if root is None else u / root  # B^-1/2 U, B-orthonormal
    projected = basis.T @ (laplacian @ basis)
    values, y = np.linalg.eigh(0.5 * (projected + projected.T))
    return RitzPairs(values, (vh.T / s) @ y)

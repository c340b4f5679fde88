"""Metrics of Sections 3 and 6, in float64: Rayleigh quotients (20), EOR (56), ER (57), SR (27)."""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp


def _as_f64(x) -> np.ndarray:
    if hasattr(x, "detach"):
        x = x.detach().cpu().numpy()
    x = np.asarray(x, dtype=np.float64)
    return x[:, None] if x.ndim == 1 else x


def rayleigh_quotients(laplacian: sp.spmatrix, x) -> np.ndarray:
    """``R(L, x^j) = <L x^j, x^j> / <x^j, x^j>`` (20) per column (0 for a zero column)."""
    x = _as_f64(x)
    num = np.einsum("ij,ij->j", laplacian @ x, x)
    den = np.einsum("ij,ij->j", x, x)
    return np.divide(num, den, out=np.zeros_like(num), where=den > 0)


def eor(x) -> float:
    """Eigenfunctions Orthogonality Recovery error (56): ``(1/Ne) ||xᵀx - I||_F²``."""
    x = _as_f64(x)
    gram = x.T @ x
    return float(np.sum((gram - np.eye(gram.shape[0])) ** 2) / x.shape[1])


def er(laplacian: sp.spmatrix, x) -> float:
    """Eigenvalues Recovery error (57) with the squared norm (NOTES.md item 12):

    ``ER = (1/Ne) sum_j ||L x^j - R(L, x^j) x^j||²``.
    """
    x = _as_f64(x)
    residual = laplacian @ x - x * rayleigh_quotients(laplacian, x)
    return float(np.sum(residual**2) / x.shape[1])


def reconstruct(basis, coordinates) -> np.ndarray:
    """``M^(K) = Φ Φᵀ M`` (26): the projection of the coordinates onto the basis' span."""
    basis = _as_f64(basis)
    coordinates = _as_f64(coordinates)
    return basis @ (basis.T @ coordinates)


def sr(coordinates, reconstruction) -> float:
    """Shape Recovery error (27), first form (NOTES.md item 13): ``||M - M^(K)||_F / n_v``."""
    m = _as_f64(coordinates)
    return float(np.linalg.norm(m - _as_f64(reconstruction)) / m.shape[0])


SR_DEFINITION = "SR = ||M - M^(K)||_F / n_v  (eq. 27, first form; NOTES.md item 13)"

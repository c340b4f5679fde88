"""The Lanczos baseline: the first eigenpairs of ``L`` (or of ``(L, B)``) by scipy.

Shift-invert ``eigsh`` with a small negative shift (the normalized L is singular: a shift of 0
would factor a singular matrix); where the factorization fails, a diagonal shift growing 10x from
1e-8 is added, up to 4 times (as DiffusionNet does). Dense ``eigh`` where ``eigsh`` cannot return
what is asked (``k >= n - 1``) or the mesh is small (n <= 2,000), where it is also faster.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import scipy.linalg
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..errors import GGConvError

DENSE_LIMIT = 2000


@dataclass
class Eigenpairs:
    values: np.ndarray   # (k,) ascending
    vectors: np.ndarray  # (n, k): orthonormal (B-orthonormal for the generalized problem)
    seconds: float
    method: str          # "dense" or "eigsh"


def _fix_signs(vectors: np.ndarray) -> np.ndarray:
    # Eigenvectors are defined up to sign: make each one's largest-magnitude entry positive.
    idx = np.abs(vectors).argmax(axis=0)
    signs = np.sign(vectors[idx, np.arange(vectors.shape[1])])
    signs[signs == 0] = 1.0
    return vectors * signs


def lanczos_eigenpairs(laplacian: sp.spmatrix, k: int, mass: np.ndarray | None = None,
                       sigma: float = -1e-3, method: str = "auto") -> Eigenpairs:
    """The ``k`` smallest eigenpairs of ``L`` (``mass=None``) or of ``L φ = λ B φ``.

    ``method``: ``auto`` (dense for ``k >= n - 1`` or ``n <= 2000``, else eigsh), ``dense`` or
    ``eigsh``. Vectors are orthonormal (``ΦᵀBΦ = I`` for the generalized problem), signs fixed.
    """
    n = laplacian.shape[0]
    if not 1 <= k <= n:
        raise GGConvError(f"cannot compute {k} eigenpairs of a {n}-vertex operator")
    if method == "auto":
        method = "dense" if (k >= n - 1 or n <= DENSE_LIMIT) else "eigsh"
    if method == "eigsh" and k >= n - 1:
        raise GGConvError(f"eigsh returns at most n - 2 = {n - 2} pairs; use the dense solver")
    t0 = time.perf_counter()
    if method == "dense":
        b = None if mass is None else np.diag(mass)
        values, vectors = scipy.linalg.eigh(laplacian.toarray(), b, subset_by_index=[0, k - 1])
    elif method == "eigsh":
        values, vectors = _shift_invert(sp.csc_matrix(laplacian), k, mass, sigma)
    else:
        raise GGConvError(f"unknown eigensolver {method!r}; choose auto, dense or eigsh")
    order = np.argsort(values)
    return Eigenpairs(values[order], _fix_signs(vectors[:, order]), time.perf_counter() - t0, method)


def _shift_invert(lap: sp.csc_matrix, k: int, mass, sigma: float):
    m = None if mass is None else sp.diags(mass).tocsc()
    n = lap.shape[0]
    v0 = np.random.default_rng(0).standard_normal(n)  # deterministic start
    shift = 0.0
    for attempt in range(5):
        try:
            matrix = lap if shift == 0 else lap + shift * (sp.identity(n, format="csc") if m is None else m)
            values, vectors = spla.eigsh(matrix, k=k, M=m, sigma=sigma, which="LM", v0=v0)
            return values - shift, vectors
        except RuntimeError:  # the factorization of L - σB failed
            shift = 1e-8 if shift == 0 else shift * 10
    raise GGConvError("eigsh failed to factor the shifted Laplacian even with a diagonal shift of 1e-4")

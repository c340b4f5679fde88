"""The Lanczos baseline: the first eigenpairs of ``L`` (or of ``(L, B)``) by scipy.

Shift-invert ``eigsh`` with a small negative shift σ (the normalized L is singular: a shift of 0
would factor a singular matrix). σ is relative to the spectrum's scale, ``-1e-6 tr(L) / tr(B)``:
shift-invert converges by the ratios ``(λ_j - σ) / (λ_k - σ)``, and a fixed σ = -1e-3 sat far
below the low eigenvalues of a large mesh (they shrink like 1/n_v), which cost 262 solves on 556k
vertices against 65 (a one-off count; benchmarks/speed/bench_scale.py times the baseline). Where the
factorization fails, a diagonal shift growing 10x from 1e-8 is added, up to 4 times (as DiffusionNet
does). The factorization is kept
(:class:`ShiftInvert`) so later eigenvalue queries on the same operator reuse it. Dense ``eigh``
where ``eigsh`` cannot return what is asked (``k >= n - 1``) or the mesh is small (n <= 2,000),
where it is also faster.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import scipy.linalg
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .._memory import factorization_estimate, require
from ..errors import GGConvError

DENSE_LIMIT = 2000


@dataclass
class Eigenpairs:
    """What :func:`lanczos_eigenpairs` returns.

    Attributes:
        values: (k,) ascending eigenvalues.
        vectors: (n, k) eigenvectors, orthonormal (B-orthonormal for the generalized problem), each
            with its largest-magnitude entry positive.
        seconds: wall time of the solve.
        method: ``"dense"`` or ``"eigsh"``.
        solver: the factorization eigsh used (None for dense), for later queries on the same operator.
    """

    values: np.ndarray  # (k,) ascending
    vectors: np.ndarray  # (n, k): orthonormal (B-orthonormal for the generalized problem)
    seconds: float
    method: str  # "dense" or "eigsh"
    solver: ShiftInvert | None = None  # the factorization eigsh used (None for dense)


def _fix_signs(vectors: np.ndarray) -> np.ndarray:
    # Eigenvectors are defined up to sign: make each one's largest-magnitude entry positive.
    idx = np.abs(vectors).argmax(axis=0)
    signs = np.sign(vectors[idx, np.arange(vectors.shape[1])])
    signs[signs == 0] = 1.0
    return vectors * signs


def lanczos_eigenpairs(
    laplacian: sp.spmatrix,
    k: int,
    mass: np.ndarray | None = None,
    sigma: float | None = None,
    method: str = "auto",
) -> Eigenpairs:
    """The ``k`` smallest eigenpairs of ``L`` (``mass=None``) or of ``L φ = λ B φ``.

    Vectors are orthonormal (``ΦᵀBΦ = I`` for the generalized problem, docs/paper.md#mass), signs
    fixed (each vector's largest-magnitude entry positive).

    Args:
        laplacian: the symmetric (n, n) sparse operator ``L`` (or the stiffness, with ``mass``).
        k: the number of eigenpairs, 1 <= k <= n.
        mass: the (n,) diagonal of ``B`` (default None: the standard problem).
        sigma: the shift of shift-invert ``eigsh`` (default None: :func:`default_shift`); the dense
            solver ignores it.
        method: ``auto`` (the default: dense for ``k >= n - 1`` or ``n <= 2000``, else eigsh),
            ``dense`` or ``eigsh``.

    Returns:
        The :class:`Eigenpairs`, in ascending order.

    Raises:
        GGConvError: ``k`` is out of range, ``eigsh`` is asked for ``k >= n - 1`` pairs, ``method`` is
            unknown, or (eigsh) the factorization needs more memory than is available or fails
            (:class:`ShiftInvert`).
    """
    n = laplacian.shape[0]
    if not 1 <= k <= n:
        raise GGConvError(f"cannot compute {k} eigenpairs of a {n}-vertex operator")
    if method == "auto":
        method = "dense" if (k >= n - 1 or n <= DENSE_LIMIT) else "eigsh"
    if method == "eigsh" and k >= n - 1:
        raise GGConvError(f"eigsh returns at most n - 2 = {n - 2} pairs; use the dense solver")
    t0 = time.perf_counter()
    solver = None
    if method == "dense":
        b = None if mass is None else np.diag(mass)
        values, vectors = scipy.linalg.eigh(laplacian.toarray(), b, subset_by_index=[0, k - 1])
    elif method == "eigsh":
        solver = ShiftInvert(laplacian, mass, sigma)
        values, vectors = solver.eigsh(k)
    else:
        raise GGConvError(f"unknown eigensolver {method!r}; choose auto, dense or eigsh")
    order = np.argsort(values)
    return Eigenpairs(values[order], _fix_signs(vectors[:, order]), time.perf_counter() - t0, method, solver)


def default_shift(laplacian: sp.spmatrix, mass: np.ndarray | None = None) -> float:
    """``-1e-6 tr(L) / tr(B)`` (``tr(B) = n`` without a mass).

    Below the spectrum by a millionth of its mean, whatever the mesh's size and the operator's scaling.

    Args:
        laplacian: the (n, n) sparse operator ``L``.
        mass: the (n,) diagonal of ``B`` (default None: ``B = I``).

    Returns:
        The (negative) shift σ; ``-1e-6`` where ``tr(L) / tr(B)`` is not positive.
    """
    n = laplacian.shape[0]
    scale = float(laplacian.diagonal().sum()) / (n if mass is None else float(np.sum(mass)))
    return -1e-6 * (scale if scale > 0 else 1.0)


class ShiftInvert:
    """``(L - σB)^-1`` factored once (SuperLU), for any number of ``eigsh`` calls on ``(L, B)``.

    Where the factorization fails, a diagonal shift ``shift · I`` (``shift · B`` with a mass; 1e-8,
    then 10x larger, up to 4 times) is added to ``L`` and later subtracted from the eigenvalues
    (module docstring).

    Args:
        laplacian: the symmetric (n, n) sparse operator ``L``.
        mass: the (n,) diagonal of ``B`` (default None: ``B = I``).
        sigma: the shift σ (default None: :func:`default_shift`).

    Attributes:
        laplacian (scipy.sparse.csc_matrix): ``L``.
        mass (scipy.sparse.csc_matrix | None): ``B`` as a sparse diagonal matrix, or None.
        sigma (float): the shift σ.
        shift (float): the diagonal shift that made the factorization succeed (0.0: none).
        inverse (scipy.sparse.linalg.LinearOperator): applies the factored inverse.

    Raises:
        GGConvError: the factorization needs more memory than is available, or fails with every
            diagonal shift tried.
    """

    def __init__(self, laplacian: sp.spmatrix, mass: np.ndarray | None = None, sigma: float | None = None):
        self.laplacian = sp.csc_matrix(laplacian)
        self.mass = None if mass is None else sp.diags(mass).tocsc()
        self.sigma = default_shift(laplacian, mass) if sigma is None else float(sigma)
        n = self.laplacian.shape[0]
        require(factorization_estimate(n), f"the Lanczos baseline's factorization of {n:,} vertices")
        self._diagonal = sp.identity(n, format="csc") if self.mass is None else self.mass  # I or B
        self.shift = 0.0
        for _ in range(5):
            try:
                self._lu = spla.splu((self.laplacian + (self.shift - self.sigma) * self._diagonal).tocsc())
                break
            except RuntimeError:  # the factorization of L - σB failed: shift the diagonal
                self.shift = 1e-8 if self.shift == 0 else self.shift * 10
        else:
            raise GGConvError(
                "eigsh failed to factor the shifted Laplacian even with a diagonal shift of 1e-4"
            )
        self.inverse = spla.LinearOperator((n, n), matvec=self._lu.solve, dtype=np.float64)

    @property
    def factor_entries(self) -> int:
        """Nonzeros of the LU factors (their fill, which ggconv._memory's estimate follows)."""
        return int(self._lu.L.nnz + self._lu.U.nnz)

    def eigsh(self, k: int, vectors: bool = True):
        """The ``k`` eigenvalues nearest σ (the smallest), and their vectors if asked.

        Args:
            k: the number of eigenpairs.
            vectors: return the eigenvectors too (default True).

        Returns:
            (tuple | np.ndarray): With ``vectors``, ``(values, vectors)``: the (k,) eigenvalues (the
                diagonal shift subtracted) in eigsh's order and the (n, k) eigenvectors; without, the
                (k,) eigenvalues in ascending order.
        """
        matrix = self.laplacian if self.shift == 0 else self.laplacian + self.shift * self._diagonal
        v0 = np.random.default_rng(0).standard_normal(matrix.shape[0])  # deterministic start
        result = spla.eigsh(
            matrix,
            k=k,
            M=self.mass,
            sigma=self.sigma,
            which="LM",
            OPinv=self.inverse,
            v0=v0,
            return_eigenvectors=vectors,
        )
        if vectors:
            return result[0] - self.shift, result[1]
        return np.sort(result) - self.shift

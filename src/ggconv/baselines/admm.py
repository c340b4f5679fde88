"""ADMM for Lp compressed modes, the variational baseline of Task C.

Solves (24) of the paper,

.. math:: \\min_\\Psi \\; \\operatorname{tr}(\\Psi^T H \\Psi) + S \\sum_{i,l} |\\psi_{il}|^p
          \\quad \\text{s.t.} \\quad \\Psi^T D^2 \\Psi = I, \\qquad 0 < p \\le 1,

(``S`` is the paper's ``1/μ``) with the orthogonality constraint split off, as Neumann et al. 2014
("Compressed manifold modes for mesh processing", p = 1) and Huska, Lazzaro, Morigi ("Shape
partitioning via Lp compressed modes", the paper's [22], 0 < p < 1) do: three copies of the modes,
``Φ`` (orthonormal), ``Q`` (sparse) and ``P`` (smooth), scaled duals ``U0``, ``U1`` and the
augmented Lagrangian

    tr(PᵀHP) + S‖Q‖_p^p + ρ/2 ‖Φ - Q + U0‖² + ρ/2 ‖Φ - P + U1‖²,   ΦᵀD²Φ = I.

One iteration (notes/BASELINES.md, "ADMM for compressed modes"):

* Φ-step: ``Φ = D⁻¹ polar(D (Q - U0 + P - U1))``, the polar factor from the eigendecomposition of
  the Ne x Ne matrix ``AᵀA`` (an SVD of A without ever factoring the n_v x Ne matrix);
* Q-step: ``Q = prox_{(S/ρ)|.|^p}(Φ + U0)``: soft thresholding for p = 1, generalized soft
  thresholding (39)-(41) for p < 1;
* P-step: ``(2H + ρI) P = ρ (Φ + U1)``, one sparse LU factorization reused until ρ changes;
* ``U0 += Φ - Q``, ``U1 += Φ - P``.

Every ``check_every`` iterations the primal residual ``r = ‖[Φ-Q; Φ-P]‖`` and the dual residual
``s = ρ‖[Q-Q_old; P-P_old]‖`` are compared: ``r > 5s`` doubles ρ (duals halved), ``s > 5r`` halves it
(duals doubled), and the run stops when ``r < sqrt(2 Ne) ε_abs + ε_rel max(‖Φ‖, ‖[Q;P]‖)`` and
``s < sqrt(Ne) ε_abs + ε_rel ‖ρU‖``. For p < 1 the problem is not convex and with a fixed ρ the
iteration can cycle between supports for ever (r ≈ s, no balancing step fires): there ρ is never
lowered, and it doubles whenever r has not halved within 100 iterations (a
large enough fixed penalty makes nonconvex ADMM converge; the doubling finds one), and the run
stops when r and the change of the iterates ``‖[Q-Q_old; P-P_old]‖`` (the unscaled dual residual:
with ρ unbounded, ρ times it measures ρ, not stationarity) are both below the primal tolerance.
``max_iter`` still caps the run;
:class:`ADMMResult` says which of the two ended it.

``H`` is the normalized Laplacian ``L`` with ``D = I`` (the paper's setting), or, with
``mass=True``, the cotangent stiffness ``diag(d) - W`` with ``D = B^{1/2}`` (B the lumped mass), so
the modes are B-orthonormal (the generalized problem (21)).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..errors import GGConvError

#: p < 1: when the primal residual has not halved within this many iterations (since the last
#: halving or change of ρ), the iteration is cycling between supports, and ρ doubles
STAGNATION_WINDOW = 100


@dataclass
class ADMMResult:
    """What :func:`admm_compressed_modes` returns.

    Attributes:
        phi: n_v x Ne, orthonormal (B-orthonormal with ``mass``): the modes Φ.
        q: n_v x Ne, the sparse copy Q.
        iterations: the iterations run.
        converged: stopped on the residuals (False: stopped by ``max_iter``).
        seconds: wall time of the run.
        rho: the final penalty ρ.
        objective_start: ``tr(ΦᵀHΦ) + S‖Φ‖_p^p`` of the initial Φ.
        objective: the same of the final Q (the sparse copy).
        objective_phi: the same of the final Φ.
        phi_minus_q: ``‖Φ - Q‖_F``.
        history: every check: ``{"iteration", "r", "s", "rho", "objective"}`` (the objective of Q).
    """

    phi: np.ndarray  # n_v x Ne, orthonormal (B-orthonormal with mass=True): the modes
    q: np.ndarray  # n_v x Ne, the sparse copy
    iterations: int
    converged: bool  # stopped on the residuals (False: stopped by max_iter)
    seconds: float
    rho: float  # the final penalty
    objective_start: float  # tr(ΦᵀHΦ) + S‖Φ‖_p^p of the initial Φ
    objective: float  # the same of the final Q (the sparse copy)
    objective_phi: float  # the same of the final Φ
    phi_minus_q: float  # ‖Φ - Q‖_F
    history: list[dict] = field(default_factory=list)  # every check: iteration, r, s, rho, objective


def soft_threshold(z: np.ndarray, beta: float) -> np.ndarray:
    """The prox of ``β|.|``: ``sign(z) max(|z| - β, 0)``.

    Args:
        z: the array to threshold.
        beta: the threshold β.

    Returns:
        The thresholded array, of the shape of ``z``.
    """
    return np.sign(z) * np.maximum(np.abs(z) - beta, 0.0)


def gst_threshold(beta: float, p: float) -> float:
    """``τ(β)`` of (40): GST returns 0 for ``|z| <= τ`` (``τ = β`` at p = 1).

    For p < 1, ``τ = (2β(1-p))^(1/(2-p)) + βp (2β(1-p))^((p-1)/(2-p))`` (docs/paper.md#gst).

    Args:
        beta: the weight β of ``β|.|^p``.
        p: the exponent, in (0, 1].

    Returns:
        The threshold τ.
    """
    if p == 1:
        return float(beta)
    base = 2.0 * beta * (1.0 - p)
    return float(base ** (1.0 / (2.0 - p)) + beta * p * base ** ((p - 1.0) / (2.0 - p)))


def gst(z: np.ndarray, beta: float, p: float, iters: int = 8) -> np.ndarray:
    """Generalized soft thresholding (39)-(41), the prox of ``β|.|^p`` (numpy, float64).

    0 where ``|z| <= τ(β)``; elsewhere ``sign(z) s`` with ``s`` the fixed point of
    ``s <- |z| - βp s^(p-1)`` started at ``|z|`` (docs/paper.md#gst). Soft thresholding at p = 1.

    Args:
        z: the array to threshold.
        beta: the weight β; for p < 1, ``β <= 0`` returns a copy of ``z``.
        p: the exponent, 0 < p <= 1.
        iters: the fixed-point iterations (default 8).

    Returns:
        The thresholded array, of the shape of ``z``.

    Raises:
        GGConvError: ``p`` is not in (0, 1].
    """
    if not 0 < p <= 1:
        raise GGConvError(f"GST needs 0 < p <= 1, got p={p}")
    if p == 1:
        return soft_threshold(z, beta)
    if beta <= 0:
        return z.copy()
    magnitude = np.abs(z)
    support = magnitude > gst_threshold(beta, p)
    out = np.zeros_like(z)
    zs = magnitude[support]
    s = zs.copy()
    for _ in range(iters):
        s = zs - beta * p * s ** (p - 1.0)
    out[support] = np.sign(z[support]) * s
    return out


def gst_local(z: np.ndarray, beta: float, p: float, previous: np.ndarray, iters: int = 8) -> np.ndarray:
    """GST with hysteresis: the local minimizer of ``½(s - z)² + β|s|^p`` on the side of 0 of ``previous``.

    It takes the side of 0 that ``previous`` is on wherever that side has a local minimizer. For
    ``z_min <= |z| <= τ(β)`` the scalar problem has two local minimizers, 0 and ``s* > 0``
    (``z_min = s₀ + βp s₀^(p-1)``, ``s₀ = (βp(1-p))^(1/(2-p))``, where ``s*`` appears); GST takes
    the global one, so an entry near the threshold flips between 0 and ``s* ≥ (2β(1-p))^(1/(2-p))``
    from one iteration to the next. Keeping the previous side there stops the flipping; both
    answers are minimizers, and the global GST is kept wherever only one exists
    (docs/paper.md#gst).

    Args:
        z: the array to threshold.
        beta: the weight β; ``β <= 0`` is :func:`gst`'s case.
        p: the exponent, 0 < p <= 1; at p = 1 this is :func:`gst` (soft thresholding).
        previous: the previous iterate, of the shape of ``z``: where it is nonzero an entry stays
            nonzero down to ``z_min``, elsewhere the threshold is GST's τ.
        iters: the fixed-point iterations, ``s`` kept at or above ``s₀`` (default 8).

    Returns:
        The thresholded array, of the shape of ``z``.
    """
    if p == 1 or beta <= 0:
        return gst(z, beta, p, iters)
    magnitude = np.abs(z)
    s0 = (beta * p * (1.0 - p)) ** (1.0 / (2.0 - p))
    z_min = s0 + beta * p * s0 ** (p - 1.0)
    support = np.where(previous != 0, magnitude >= z_min, magnitude > gst_threshold(beta, p))
    out = np.zeros_like(z)
    zs = magnitude[support]
    s = zs.copy()
    for _ in range(iters):
        s = zs - beta * p * np.maximum(s, s0) ** (p - 1.0)
    out[support] = np.sign(z[support]) * np.maximum(s, s0)
    return out


def lp_norm_p(x: np.ndarray, p: float) -> float:
    """``Σ |x_ij|^p`` (``0^p = 0``).

    Args:
        x: the array.
        p: the exponent.

    Returns:
        The sum.
    """
    a = np.abs(x)
    return float(np.sum(a[a > 0] ** p))


def objective(h: sp.spmatrix, x: np.ndarray, sparsity: float, p: float) -> float:
    """``tr(xᵀHx) + S Σ|x|^p``, the functional of (24).

    Args:
        h: the sparse (n, n) matrix ``H``.
        x: the (n, Ne) modes.
        sparsity: the weight ``S`` (the paper's ``1/μ``).
        p: the exponent p.

    Returns:
        The value of the functional.
    """
    return float(np.sum(x * (h @ x)) + sparsity * lp_norm_p(x, p))


def _polar(a: np.ndarray) -> np.ndarray:
    """The orthonormal polar factor ``A (AᵀA)^{-1/2}`` of a tall matrix, from the Ne x Ne ``AᵀA``."""
    gram = a.T @ a
    vals, vecs = np.linalg.eigh(gram)
    floor = max(vals.max(), 1e-300) * 1e-14
    inv_sqrt = 1.0 / np.sqrt(np.maximum(vals, floor))
    return a @ ((vecs * inv_sqrt) @ vecs.T)


def _orthonormalize(x: np.ndarray, d: np.ndarray) -> np.ndarray:
    q, _ = np.linalg.qr(d[:, None] * x)
    return q / d[:, None]


def initial_modes(h: sp.spmatrix, ne: int, d: np.ndarray, init: str = "eigen", seed: int = 0) -> np.ndarray:
    """The starting Φ: the first ``ne`` eigenvectors of ``(H, D²)``, or a random orthonormal matrix.

    ``init="eigen"`` solves densely up to 2,000 vertices (or for ``ne >= n - 1``), elsewhere by
    shift-invert ``eigsh`` (then orthonormalized exactly); ``init="random"`` orthonormalizes a
    Gaussian matrix. Either way ``ΦᵀD²Φ = I``.

    Args:
        h: the sparse (n, n) matrix ``H``.
        ne: the number of modes Ne.
        d: the (n,) diagonal of ``D`` (ones, or the square roots of the lumped mass).
        init: ``"eigen"`` (default) or ``"random"``.
        seed: the seed of the Gaussian matrix (``random``) or of ``eigsh``'s start vector (default 0).

    Returns:
        The (n, Ne) modes Φ.

    Raises:
        GGConvError: ``init`` is neither ``"eigen"`` nor ``"random"``.
    """
    n = h.shape[0]
    if init == "random":
        rng = np.random.default_rng(seed)
        return _orthonormalize(rng.standard_normal((n, ne)), d)
    if init != "eigen":
        raise GGConvError(f"unknown ADMM initialization {init!r}; choose eigen or random")
    if n <= 2000 or ne >= n - 1:
        dinv = 1.0 / d
        dense = (dinv[:, None] * h.toarray()) * dinv[None, :]
        _, vecs = scipy.linalg.eigh(dense, subset_by_index=(0, ne - 1))
        return vecs * dinv[:, None]
    m = sp.diags(d**2).tocsc()
    scale = float(abs(h).sum(axis=1).max())
    rng = np.random.default_rng(seed)
    _, vecs = spla.eigsh(h.tocsc(), k=ne, M=m, sigma=-1e-3 * scale, which="LM", v0=rng.standard_normal(n))
    return _orthonormalize(vecs, d)  # exact (B-)orthonormality for the Φ-step's start


def admm_compressed_modes(
    laplacian: sp.spmatrix,
    ne: int,
    p: float,
    sparsity: float,
    *,
    mass: np.ndarray | None = None,
    rho: float = 1.0,
    max_iter: int = 10000,
    eps_abs: float = 1e-8,
    eps_rel: float = 1e-6,
    check_every: int = 10,
    init: str | np.ndarray = "eigen",
    seed: int = 0,
    gst_iters: int = 8,
    adapt_rho: bool = True,
    callback=None,
) -> ADMMResult:
    """Lp compressed modes by ADMM: the iteration, penalty updates and stopping rule of the module docstring.

    ``laplacian`` is ``H``; ``mass`` (the lumped vertex areas) switches on B-orthonormality
    ``ΦᵀBΦ = I`` (then pass the stiffness as ``H``). ``sparsity`` is ``S`` (the paper's ``1/μ`` in
    (24)). Returns the orthonormal Φ and its sparse copy Q; ``converged`` is False when ``max_iter``
    ended the run.

    Args:
        laplacian: ``H``, the (n, n) normalized Laplacian ``L`` or, with ``mass``, the stiffness
            ``diag(d) - W`` (any scipy sparse format; taken as float64).
        ne: the number of modes Ne, 1 <= Ne <= n.
        p: the exponent, 0 < p <= 1 (soft thresholding at p = 1, :func:`gst_local` below).
        sparsity: ``S`` >= 0, the weight of ``Σ|ψ|^p``.
        mass: one positive lumped mass per vertex: ``D = B^{1/2}`` (default None: ``D = I``, the
            paper's setting).
        rho: the initial penalty ρ > 0 (default 1.0).
        max_iter: the most iterations (default 10000).
        eps_abs: the absolute tolerance ``ε_abs`` of the stopping rule (default 1e-8).
        eps_rel: the relative tolerance ``ε_rel`` of the stopping rule (default 1e-6).
        check_every: iterations between the residual checks (and changes of ρ), >= 1 (default 10);
            the last iteration is checked too.
        init: the starting Φ: ``"eigen"`` (default) or ``"random"`` (:func:`initial_modes`), or an
            (n, Ne) array, (B-)orthonormalized first.
        seed: the seed of :func:`initial_modes` (default 0).
        gst_iters: the fixed-point iterations of GST for p < 1 (default 8).
        adapt_rho: change ρ by the residual balancing (p = 1) or the stagnation doubling (p < 1,
            :data:`STAGNATION_WINDOW`) of the module docstring (default True; False keeps ρ fixed).
        callback (Callable[[dict], object] | None): called with each check's record, the entry of
            ``history`` (default None).

    Returns:
        The :class:`ADMMResult`.

    Raises:
        GGConvError: ``p``, ``ne``, ``sparsity``, ``rho``, ``max_iter``, ``check_every`` or ``mass``
            is out of range, or ``init`` is unknown.
    """
    h = sp.csr_matrix(laplacian, dtype=np.float64)
    n = h.shape[0]
    if not 0 < p <= 1:
        raise GGConvError(f"p must be in (0, 1], got {p}")
    if not 1 <= ne <= n:
        raise GGConvError(f"Ne = {ne} must be between 1 and the {n} vertices of the mesh")
    if sparsity < 0:
        raise GGConvError(f"the sparsity weight must be >= 0, got {sparsity}")
    if not rho > 0 or max_iter < 0 or check_every < 1:
        raise GGConvError("ADMM needs rho > 0, max_iter >= 0, check_every >= 1")
    if mass is None:
        d = np.ones(n)
    else:
        mass = np.asarray(mass, dtype=np.float64)
        if mass.shape != (n,) or not np.all(mass > 0):
            raise GGConvError("the mass must be one positive value per vertex")
        d = np.sqrt(mass)
    t0 = time.perf_counter()
    if isinstance(init, np.ndarray):
        phi = _orthonormalize(np.asarray(init, dtype=np.float64), d)
    else:
        phi = initial_modes(h, ne, d, init, seed)

    def prox(z, beta, previous):
        return soft_threshold(z, beta) if p == 1 else gst_local(z, beta, p, previous, gst_iters)

    identity = sp.identity(n, format="csc")
    h2 = (2.0 * h).tocsc()

    def factor(r):
        # symmetric positive definite: a symmetric ordering and no pivoting (half the fill of the
        # default COLAMD, a several times faster solve of the Ne right-hand sides)
        return spla.splu(
            (h2 + r * identity).tocsc(),
            permc_spec="MMD_AT_PLUS_A",
            diag_pivot_thresh=0.0,
            options={"SymmetricMode": True},
        )

    objective_start = objective(h, phi, sparsity, p)
    q, pp = phi.copy(), phi.copy()
    u0, u1 = np.zeros_like(phi), np.zeros_like(phi)
    lu = factor(rho)
    converged, history, it = False, [], 0
    r_reference, reference_it = np.inf, 0  # p < 1: the residual a window started from, and when
    for it in range(1, max_iter + 1):
        a = q - u0 + pp - u1
        phi = _polar(d[:, None] * a) / d[:, None]
        q_old, p_old = q, pp
        q = prox(phi + u0, sparsity / rho, q_old)
        pp = lu.solve(rho * (phi + u1))
        u0 += phi - q
        u1 += phi - pp
        if it % check_every and it != max_iter:
            continue
        r = np.sqrt(np.sum((phi - q) ** 2) + np.sum((phi - pp) ** 2))
        s = rho * np.sqrt(np.sum((q - q_old) ** 2) + np.sum((pp - p_old) ** 2))
        eps_pri = np.sqrt(2 * ne) * eps_abs + eps_rel * max(
            np.linalg.norm(phi), np.sqrt(np.sum(q**2) + np.sum(pp**2))
        )
        eps_dual = np.sqrt(ne) * eps_abs + eps_rel * rho * np.sqrt(np.sum(u0**2) + np.sum(u1**2))
        record = {
            "iteration": it,
            "r": float(r),
            "s": float(s),
            "rho": rho,
            "objective": objective(h, q, sparsity, p),
        }
        history.append(record)
        if callback is not None:
            callback(record)
        # p < 1: ρ grows without bound, so ρ‖ΔQ‖ measures the penalty rather than stationarity;
        # there the iterates' own change ‖Δ‖ = s/ρ is held to the primal tolerance instead
        if r < eps_pri and (s < eps_dual if p == 1 else s / rho < eps_pri):
            converged = True
            break
        factor_change = 1.0
        if adapt_rho:
            if r > 5 * s:
                factor_change = 2.0
            elif s > 5 * r and p == 1:
                factor_change = 0.5
            elif p < 1:
                if r <= 0.5 * r_reference:  # progress: a new window starts here
                    r_reference, reference_it = r, it
                elif it - reference_it >= STAGNATION_WINDOW:
                    factor_change = 2.0
        if factor_change != 1.0:
            r_reference, reference_it = r, it
            rho *= factor_change
            u0 /= factor_change
            u1 /= factor_change
            lu = factor(rho)
    seconds = time.perf_counter() - t0
    return ADMMResult(
        phi=phi,
        q=q,
        iterations=it,
        converged=converged,
        seconds=seconds,
        rho=rho,
        objective_start=objective_start,
        objective=objective(h, q, sparsity, p),
        objective_phi=objective(h, phi, sparsity, p),
        phi_minus_q=float(np.linalg.norm(phi - q)),
        history=history,
    )

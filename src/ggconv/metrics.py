"""Metrics of Sections 3 and 6, in float64: Rayleigh quotients (20), EOR (56), ER (57), SR (27)
(docs/paper.md#metrics); mesh denoising errors (Task E); PSNR and DSSIM of rendered views (Task D).

The loss (59) computes L1 = Ne·ER and L2 = Ne·EOR on torch tensors: :mod:`ggconv.losses` holds
their differentiable twins, in the training dtype; everything reported comes from here."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from .mesh.geometry import cross3, face_areas, face_normals
from .operators import edge_adjacent_faces


def _as_f64(x) -> np.ndarray:
    if hasattr(x, "detach"):
        x = x.detach().cpu().numpy()
    x = np.asarray(x, dtype=np.float64)
    return x[:, None] if x.ndim == 1 else x


def _weighted(x: np.ndarray, mass) -> np.ndarray:
    return x if mass is None else np.asarray(mass, dtype=np.float64)[:, None] * x


def rayleigh_quotients(laplacian: sp.spmatrix, x, mass=None) -> np.ndarray:
    """``R(L, x^j) = <L x^j, x^j> / <x^j, x^j>`` (20) per column (0 for a zero column), in float64.

    With ``mass`` (diag B) the generalized quotient ``<L x^j, x^j> / <B x^j, x^j>`` (22)
    (docs/paper.md#mass).

    Args:
        laplacian: ``L`` (with ``mass``, the stiffness of (21)), n_v x n_v.
        x (numpy.ndarray | torch.Tensor): the basis (n_v x Ne, or one function of n_v values);
            a torch tensor is detached and copied to the CPU.
        mass (numpy.ndarray | None): the diagonal of B (n_v); ``None`` (the default) for ``B = I``.

    Returns:
        The Ne quotients (float64).
    """
    x = _as_f64(x)
    num = np.einsum("ij,ij->j", laplacian @ x, x)
    den = np.einsum("ij,ij->j", _weighted(x, mass), x)
    return np.divide(num, den, out=np.zeros_like(num), where=den > 0)


def orthonormality_errors(x, mass=None) -> np.ndarray:
    """Per column l, ``||(xᵀx - I)_l||²`` (``xᵀBx`` with ``mass``): the terms of EOR (56).

    See docs/paper.md#metrics.

    Args:
        x (numpy.ndarray | torch.Tensor): the basis (n_v x Ne, or one function of n_v values),
            taken in float64.
        mass (numpy.ndarray | None): the diagonal of B (n_v); ``None`` (the default) for ``B = I``.

    Returns:
        The Ne terms (float64).
    """
    x = _as_f64(x)
    gram = x.T @ _weighted(x, mass)
    return np.sum((gram - np.eye(gram.shape[0])) ** 2, axis=1)


def eor(x, mass=None) -> float:
    """Eigenfunctions Orthogonality Recovery error (56): ``(1/Ne) ||xᵀx - I||_F²`` (``xᵀBx`` with ``mass``).

    See docs/paper.md#metrics.

    Args:
        x (numpy.ndarray | torch.Tensor): the basis (n_v x Ne), taken in float64.
        mass (numpy.ndarray | None): the diagonal of B (n_v); ``None`` (the default) for ``B = I``.

    Returns:
        EOR.
    """
    return float(np.mean(orthonormality_errors(x, mass)))


def eigen_residuals(laplacian: sp.spmatrix, x, mass=None) -> np.ndarray:
    """Per column j, ``||L x^j - R(L, x^j) x^j||²``, the terms of ER (57).

    With ``mass``: ``||B^-1/2 (L x^j - R_j B x^j)||²`` (docs/paper.md#mass). See
    docs/paper.md#metrics.

    Args:
        laplacian: ``L`` (with ``mass``, the stiffness of (21)), n_v x n_v.
        x (numpy.ndarray | torch.Tensor): the basis (n_v x Ne, or one function of n_v values),
            taken in float64.
        mass (numpy.ndarray | None): the diagonal of B (n_v); ``None`` (the default) for ``B = I``.

    Returns:
        The Ne squared residuals (float64).
    """
    x = _as_f64(x)
    residual = laplacian @ x - _weighted(x, mass) * rayleigh_quotients(laplacian, x, mass)
    if mass is not None:
        residual = residual / np.sqrt(np.asarray(mass, dtype=np.float64))[:, None]
    return np.sum(residual**2, axis=0)


def er(laplacian: sp.spmatrix, x, mass=None) -> float:
    """Eigenvalues Recovery error (57) with the squared norm (docs/paper.md#metrics):

    ``ER = (1/Ne) sum_j ||L x^j - R(L, x^j) x^j||²``; with ``mass``, the generalized residual in
    the B^-1 norm, ``(1/Ne) sum_j ||B^-1/2 (L x^j - R_j B x^j)||²``.

    Args:
        laplacian: ``L`` (with ``mass``, the stiffness of (21)), n_v x n_v.
        x (numpy.ndarray | torch.Tensor): the basis (n_v x Ne), taken in float64.
        mass (numpy.ndarray | None): the diagonal of B (n_v); ``None`` (the default) for ``B = I``.

    Returns:
        ER.
    """
    return float(np.mean(eigen_residuals(laplacian, x, mass)))


def reconstruct(basis, coordinates, mass=None) -> np.ndarray:
    """``M^(K) = Φ Φᵀ M`` (26): the projection of the coordinates onto the basis' span, in float64.

    With ``mass``, ``Φ Φᵀ B M``, the B-orthogonal one, for a B-orthonormal basis. See
    docs/paper.md#metrics.

    Args:
        basis (numpy.ndarray | torch.Tensor): ``Φ`` (n_v x Ne), orthonormal (B-orthonormal with
            ``mass``); the projection formula assumes it.
        coordinates (numpy.ndarray | torch.Tensor): ``M`` (n_v x 3).
        mass (numpy.ndarray | None): the diagonal of B (n_v); ``None`` (the default) for ``B = I``.

    Returns:
        ``M^(K)`` (n_v x 3, float64).
    """
    basis = _as_f64(basis)
    coordinates = _as_f64(coordinates)
    return basis @ (basis.T @ _weighted(coordinates, mass))


def smooth_reconstruct(basis, coordinates, degrees) -> np.ndarray:
    """The shape of a basis of the normalized L drawn as a user expects: through ``ψ = D^-1/2 x``.

    The low eigenvectors of the normalized L carry a ``D^1/2`` factor, so the projection (26)
    ``x xᵀ V`` weights each vertex by its degree and comes out spiky; projecting instead onto the
    span of ``ψ = D^-1/2 x`` in D's inner product (``ψᵀDψ = xᵀx = I``) gives
    ``D^-1/2 x xᵀ D^1/2 V``, the smooth low-pass shape (docs/paper.md#degree-factor). SR (27) keeps
    the paper's (26).

    Args:
        basis (numpy.ndarray | torch.Tensor): ``x`` (n_v x Ne), orthonormal.
        coordinates (numpy.ndarray | torch.Tensor): ``V`` (n_v x 3).
        degrees (numpy.ndarray): the weighted degrees ``d`` (n_v), positive.

    Returns:
        ``D^-1/2 x xᵀ D^1/2 V`` (n_v x 3, float64).
    """
    root = np.sqrt(np.asarray(degrees, dtype=np.float64))[:, None]
    return reconstruct(_as_f64(basis) / root, coordinates, root[:, 0] ** 2)


def adjacent_face_angle(vertices, triangles) -> float:
    """The mean angle in degrees between the normals of faces that share an edge: how spiky a shape is.

    Args:
        vertices (numpy.ndarray): (n_v, 3) positions.
        triangles (numpy.ndarray): (n_f, 3) vertex indices.

    Returns:
        The mean over the interior edges (0 for a plane).
    """
    normals = face_normals(_as_f64(vertices), triangles)
    pairs = edge_adjacent_faces(np.asarray(triangles))
    cosines = np.clip(np.einsum("ij,ij->i", normals[pairs[:, 0]], normals[pairs[:, 1]]), -1.0, 1.0)
    return float(np.degrees(np.arccos(cosines)).mean())


def sr(coordinates, reconstruction) -> float:
    """Shape Recovery error (27), first form (docs/paper.md#metrics): ``||M - M^(K)||_F / n_v``.

    Args:
        coordinates (numpy.ndarray | torch.Tensor): ``M`` (n_v x 3).
        reconstruction (numpy.ndarray | torch.Tensor): ``M^(K)`` (n_v x 3), e.g. :func:`reconstruct`.

    Returns:
        SR.
    """
    m = _as_f64(coordinates)
    return float(np.linalg.norm(m - _as_f64(reconstruction)) / m.shape[0])


def cumulative_sr(basis, coordinates, mass=None) -> np.ndarray:
    """SR (27) of the projection (26) onto the first ``j + 1`` columns of ``basis``, for every j.

    B-orthogonal with ``mass``: how the shape recovery improves mode by mode
    (docs/paper.md#metrics).

    Args:
        basis (numpy.ndarray | torch.Tensor): ``Φ`` (n_v x Ne), orthonormal (B-orthonormal with
            ``mass``).
        coordinates (numpy.ndarray | torch.Tensor): ``M`` (n_v x 3).
        mass (numpy.ndarray | None): the diagonal of B (n_v); ``None`` (the default) for ``B = I``.

    Returns:
        The Ne values of SR (float64), entry j with the first ``j + 1`` columns.
    """
    x = _as_f64(basis)
    v = _as_f64(coordinates)
    coeff = x.T @ _weighted(v, mass)  # (Ne, 3)
    partial = np.cumsum(x[:, :, None] * coeff[None, :, :], axis=1)  # (n_v, Ne, 3): M^(1), ..., M^(Ne)
    return np.linalg.norm(v[:, None, :] - partial, axis=(0, 2)) / v.shape[0]


SR_DEFINITION = "SR = ||M - M^(K)||_F / n_v  (eq. 27, first form; docs/paper.md#metrics)"


# ----------------------------------------------------------------------------- mesh denoising
def mad(vertices, reference, triangles) -> float:
    """Mean angular difference (degrees): the mean over faces of the angle between the normal of
    a face of ``vertices`` and that of the same face of ``reference`` (same connectivity).

    The angle is ``atan2(|n_a x n_b|, n_a · n_b)``, accurate near 0 (unlike ``acos``). MAD is the
    error docs/paper.md#normal-filtering reports.

    Args:
        vertices (numpy.ndarray): the result's positions (n_v x 3).
        reference (numpy.ndarray): the reference's positions (n_v x 3), e.g. the clean mesh.
        triangles (numpy.ndarray): the faces both share (F x 3).

    Returns:
        MAD in degrees (0.0 for a mesh without faces).
    """
    a = face_normals(vertices, triangles, unit=False)
    b = face_normals(reference, triangles, unit=False)
    angles = np.arctan2(np.linalg.norm(cross3(a, b), axis=1), np.einsum("ij,ij->i", a, b))
    return float(np.degrees(angles).mean()) if angles.size else 0.0


def surface_samples(vertices, triangles, n_samples: int = 50_000, seed: int = 0) -> np.ndarray:
    """``n_samples`` points on the surface, area-weighted, deterministic for a given ``seed``.

    The triangle of each sample is drawn from the triangle *areas*; two meshes with the same
    connectivity and areas (e.g. a translated copy) get the same barycentric samples. Where every
    area is 0, the triangles are drawn uniformly.

    Args:
        vertices (numpy.ndarray): the positions (n_v x 3).
        triangles (numpy.ndarray): the faces (F x 3).
        n_samples: the number of points (default 50,000).
        seed: the seed of the random generator (default 0).

    Returns:
        The points (n_samples x 3, float64); without faces, a copy of ``vertices`` instead.
    """
    v = np.asarray(vertices, dtype=np.float64)
    t = np.asarray(triangles, dtype=np.int64)
    if t.shape[0] == 0:
        return v.copy()
    area = face_areas(v, t)
    total = area.sum()
    rng = np.random.default_rng(seed)
    cdf = np.cumsum(area / total) if total > 0 else np.linspace(0, 1, t.shape[0] + 1)[1:]
    face = np.minimum(np.searchsorted(cdf, rng.random(n_samples), side="right"), t.shape[0] - 1)
    r1, r2 = rng.random(n_samples), rng.random(n_samples)
    s = np.sqrt(r1)
    w = np.stack([1.0 - s, s * (1.0 - r2), s * r2], axis=1)
    return np.einsum("kj,kjd->kd", w, v[t[face]])


def _directed_distances(va, ta, vb, tb, n_samples: int, seed: int):
    a = surface_samples(va, ta, n_samples, seed)
    b = surface_samples(vb, tb, n_samples, seed)
    d_ab, d_ba = _nearest_distances(a, b), _nearest_distances(b, a)
    diagonal = float(np.linalg.norm(np.ptp(np.asarray(vb, dtype=np.float64), axis=0)))
    return d_ab, d_ba, diagonal if diagonal > 0 else 1.0


def _nearest_distances(queries: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Each query's distance to the nearest of ``points`` (a k-d tree), over distinct queries and
    distinct points (the same distances): a collapsed surface (a diverged network's output) puts
    its samples on a few points, which a k-d tree cannot split (every query scans them), and a
    query nearly equidistant from all points (the centre of a sphere) prunes nothing: 50,000 such
    samples took 9 s per metric on a 642-vertex sphere collapsed to its centre, 0.2 s this way."""
    from scipy.spatial import cKDTree  # lazy: +0.15 s on every command's start (the parser imports metrics)

    distinct, inverse = np.unique(queries, axis=0, return_inverse=True)
    return cKDTree(np.unique(points, axis=0)).query(distinct, workers=1)[0][inverse.reshape(-1)]


def chamfer(
    vertices, triangles, reference, reference_triangles=None, n_samples: int = 50_000, seed: int = 0
) -> float:
    """Chamfer distance between two surfaces, not squared, relative to the reference's size.

    The mean of the two directions' mean closest-point distances between ``n_samples`` surface
    samples of each (:func:`surface_samples`), divided by the bounding-box diagonal of
    ``reference`` (the clean mesh; 1 where it is 0).

    Args:
        vertices (numpy.ndarray): the result's positions (n_v x 3).
        triangles (numpy.ndarray): its faces (F x 3).
        reference (numpy.ndarray): the reference's positions.
        reference_triangles (numpy.ndarray | None): the reference's faces; ``None`` (the default)
            for ``triangles``.
        n_samples: the samples per surface (default 50,000).
        seed: the sampling seed, the same for both surfaces (default 0).

    Returns:
        The Chamfer distance over the diagonal.
    """
    ref_t = triangles if reference_triangles is None else reference_triangles
    d_ab, d_ba, diagonal = _directed_distances(vertices, triangles, reference, ref_t, n_samples, seed)
    return float(0.5 * (d_ab.mean() + d_ba.mean()) / diagonal)


def hausdorff(
    vertices, triangles, reference, reference_triangles=None, n_samples: int = 50_000, seed: int = 0
) -> float:
    """Symmetric Hausdorff distance between surface samples, relative to the reference's size.

    The larger of the two directions' maxima of the closest-point distances between
    ``n_samples`` surface samples of each (:func:`surface_samples`), divided by the bounding-box
    diagonal of ``reference`` (1 where it is 0).

    Args:
        vertices (numpy.ndarray): the result's positions (n_v x 3).
        triangles (numpy.ndarray): its faces (F x 3).
        reference (numpy.ndarray): the reference's positions.
        reference_triangles (numpy.ndarray | None): the reference's faces; ``None`` (the default)
            for ``triangles``.
        n_samples: the samples per surface (default 50,000).
        seed: the sampling seed, the same for both surfaces (default 0).

    Returns:
        The Hausdorff distance over the diagonal.
    """
    ref_t = triangles if reference_triangles is None else reference_triangles
    d_ab, d_ba, diagonal = _directed_distances(vertices, triangles, reference, ref_t, n_samples, seed)
    return float(max(d_ab.max(), d_ba.max()) / diagonal)


# ----------------------------------------------------------------------------- images (Task D)
def _as_unit_image(image) -> np.ndarray:
    a = np.asarray(image)
    if a.dtype == np.uint8:
        return a.astype(np.float64) / 255.0
    return a.astype(np.float64)


def psnr(prediction, target, mask=None) -> float:
    """Peak signal-to-noise ratio in dB, ``10 log10(1 / MSE)``, for colours in [0, 1].

    ``prediction`` and ``target`` are images (H, W, 3) or colour lists (m, 3), uint8 (divided by
    255) or float in [0, 1]; ``mask`` (H, W) bool keeps the object pixels only, as INF reports it
    (background pixels are not counted). The MSE is over every kept pixel and channel; a perfect
    match gives ``inf``.

    Args:
        prediction (numpy.ndarray): the rendered image or colours.
        target (numpy.ndarray): the reference, of the same shape.
        mask (numpy.ndarray | None): the (H, W) pixels to keep; ``None`` (the default) keeps all.

    Returns:
        PSNR in dB.

    Raises:
        ValueError: the shapes differ, or no pixel is left to compare.
    """
    p, t = _as_unit_image(prediction), _as_unit_image(target)
    if p.shape != t.shape:
        raise ValueError(f"psnr: shapes differ, {p.shape} and {t.shape}")
    if mask is not None:
        mask = np.asarray(mask, dtype=bool)
        p, t = p[mask], t[mask]
    if p.size == 0:
        raise ValueError("psnr: no pixels to compare")
    mse = float(np.mean((p - t) ** 2))
    return float("inf") if mse == 0 else float(10.0 * np.log10(1.0 / mse))


def ssim(
    prediction, target, sigma: float = 1.5, k1: float = 0.01, k2: float = 0.03, truncate: float = 3.5
) -> float:
    """Structural similarity (Wang et al. 2004) of two (H, W, 3) images in [0, 1] (or uint8).

    The standard Gaussian-window form: local means, variances and covariance by a Gaussian of
    ``sigma = 1.5`` px (truncated at ``truncate`` sigma, i.e. an 11 x 11 window), ``C1 = (k1)^2``,
    ``C2 = (k2)^2`` for a data range of 1, Gaussian-weighted (not sample-corrected) variances as in
    Wang et al., the SSIM map averaged over the pixels at least half a window (5 px) from the
    border, then over channels (scikit-image's ``gaussian_weights=True,
    use_sample_covariance=False``). (INF called
    scikit-image's default, a 7 x 7 uniform window; the values differ slightly.) Where no pixel
    is that far from the border, the whole map is averaged.

    Args:
        prediction (numpy.ndarray): the rendered image (H, W, C).
        target (numpy.ndarray): the reference image, of the same shape.
        sigma: the Gaussian's standard deviation in pixels (default 1.5).
        k1: the constant of ``C1 = (k1)^2`` (default 0.01).
        k2: the constant of ``C2 = (k2)^2`` (default 0.03).
        truncate: the window's half-width in sigmas (default 3.5).

    Returns:
        The mean SSIM (1 for identical images).

    Raises:
        ValueError: the images are not 3-D or differ in shape.
    """
    from scipy.ndimage import gaussian_filter  # lazy: +0.1 s on every command's start (as cKDTree)

    p, t = _as_unit_image(prediction), _as_unit_image(target)
    if p.shape != t.shape or p.ndim != 3:
        raise ValueError(f"ssim needs two (H, W, C) images of one shape, got {p.shape} and {t.shape}")
    radius = int(truncate * sigma + 0.5)
    cov_norm = 1.0
    c1, c2 = k1**2, k2**2
    values = []
    for c in range(p.shape[2]):
        x, y = p[..., c], t[..., c]

        def blur(a):
            return gaussian_filter(a, sigma, truncate=truncate, mode="reflect")

        ux, uy = blur(x), blur(y)
        vx = cov_norm * (blur(x * x) - ux * ux)
        vy = cov_norm * (blur(y * y) - uy * uy)
        vxy = cov_norm * (blur(x * y) - ux * uy)
        s = ((2 * ux * uy + c1) * (2 * vxy + c2)) / ((ux**2 + uy**2 + c1) * (vx + vy + c2))
        inner = s[radius : s.shape[0] - radius, radius : s.shape[1] - radius]
        values.append(float((inner if inner.size else s).mean()))
    return float(np.mean(values))


def dssim(prediction, target, **kwargs) -> float:
    """Structural dissimilarity ``(1 - SSIM) / 2`` on the whole image (background included).

    As INF reports it; 0 for identical images.

    Args:
        prediction (numpy.ndarray): the rendered image (H, W, C).
        target (numpy.ndarray): the reference image, of the same shape.
        **kwargs (float): passed to :func:`ssim` (``sigma``, ``k1``, ``k2``, ``truncate``).

    Returns:
        DSSIM.

    Raises:
        ValueError: as :func:`ssim`: the images are not 3-D or differ in shape.
    """
    return float((1.0 - ssim(prediction, target, **kwargs)) / 2.0)

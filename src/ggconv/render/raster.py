"""Visibility without Embree: a vectorized numpy z-buffer, and :class:`Hits`, the per-pixel
visibility both backends return."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .camera import Camera


@dataclass
class Hits:
    """Per-pixel visibility: the triangle seen and the barycentric weights of the hit point.

    The weights are with respect to the triangle's three corners; only the hit pixels have rows
    (background pixels, triangle -1 in the z-buffer, are left out).

    Attributes:
        pixel: (m,) flat pixel index (``row * W + col``) of each hit.
        triangle: (m,) int64 index of the triangle seen at each hit pixel.
        weights: (m, 3) float64 barycentric weights of the hit point (each row sums to 1).
        n_pixels: the image's pixel count, ``W * H``.
    """

    pixel: np.ndarray  # (m,) flat pixel index of each hit
    triangle: np.ndarray  # (m,) int64
    weights: np.ndarray  # (m, 3) float64
    n_pixels: int


def rasterize(vertices: np.ndarray, triangles: np.ndarray, cam: Camera, chunk: int = 2_000_000) -> Hits:
    """Pure-numpy z-buffer: the nearest triangle covering each pixel centre, and its weights there.

    Every (triangle, pixel-centre-in-its-bounding-box) pair is tested with edge functions, the
    nearest covering triangle wins each pixel (ties: lowest index). Edge-on triangles cover no
    pixel centre.

    With a perspective camera (``cam.perspective``) the screen-space weights are not those of
    the 3D point on the ray: 1/depth is affine in screen space, so the depth test compares
    interpolated 1/depth and the weights are corrected to ``w_i / z_i / sum_j w_j / z_j`` (the
    barycentric coordinates of the hit point, as Embree returns them). Triangles reaching
    behind the camera's near plane are not drawn (the framing never puts any there).

    Args:
        vertices: (n_v, 3) positions.
        triangles: (n_t, 3) vertex indices of the triangles.
        cam: the camera (:class:`~ggconv.render.camera.OrthographicCamera` or
            :class:`~ggconv.render.camera.PinholeCamera`).
        chunk: about how many (triangle, pixel) pairs are tested at once (default 2,000,000;
            bounds the memory, not the result).

    Returns:
        The :class:`Hits` of the view.
    """
    W, H = cam.width, cam.height
    perspective = bool(getattr(cam, "perspective", False))
    col, row, depth = cam.project(vertices)
    tc, tr, td = col[triangles], row[triangles], depth[triangles]  # (n_t, 3)
    if perspective:
        visible = (td > cam.near).all(axis=1)  # type: ignore[union-attr]  # a perspective camera
        tc, tr = np.where(visible[:, None], tc, -1.0), np.where(visible[:, None], tr, -1.0)
        inv_depth = 1.0 / np.where(visible[:, None], td, 1.0)
        td = -inv_depth  # affine in screen space; smaller is nearer, as for depth
    x0 = np.clip(np.ceil(tc.min(axis=1)), 0, W).astype(np.int64)
    x1 = np.clip(np.floor(tc.max(axis=1)), -1, W - 1).astype(np.int64)
    y0 = np.clip(np.ceil(tr.min(axis=1)), 0, H).astype(np.int64)
    y1 = np.clip(np.floor(tr.max(axis=1)), -1, H - 1).astype(np.int64)
    bw = np.maximum(x1 - x0 + 1, 0)
    bh = np.maximum(y1 - y0 + 1, 0)
    # Signed doubled area in pixel space; edge-on triangles (area 0) cover no pixel centre.
    ax, ay = tc[:, 0], tr[:, 0]
    e1x, e1y = tc[:, 1] - ax, tr[:, 1] - ay
    e2x, e2y = tc[:, 2] - ax, tr[:, 2] - ay
    area = e1x * e2y - e1y * e2x
    count = np.where(np.abs(area) > 1e-12, bw * bh, 0)
    best_depth = np.full(W * H, np.inf)
    best_tri = np.full(W * H, -1, np.int64)
    best_w = np.zeros((W * H, 2))
    candidates = np.flatnonzero(count)
    cum = np.cumsum(count[candidates])
    start = 0
    while start < candidates.size:
        base = cum[start - 1] if start else 0
        stop = int(np.searchsorted(cum, base + chunk, side="right"))
        stop = max(stop, start + 1)
        tris = candidates[start:stop]
        reps = count[tris]
        t = np.repeat(tris, reps)
        offsets = np.arange(t.size) - np.repeat(np.cumsum(reps) - reps, reps)
        px = x0[t] + offsets % bw[t]
        py = y0[t] + offsets // bw[t]
        dx, dy = px - ax[t], py - ay[t]
        inv = 1.0 / area[t]
        w1 = (dx * e2y[t] - dy * e2x[t]) * inv
        w2 = (e1x[t] * dy - e1y[t] * dx) * inv
        w0 = 1.0 - w1 - w2
        eps = -1e-9
        inside = (w0 >= eps) & (w1 >= eps) & (w2 >= eps)
        t, px, py, w0, w1, w2 = t[inside], px[inside], py[inside], w0[inside], w1[inside], w2[inside]
        z = w0 * td[t, 0] + w1 * td[t, 1] + w2 * td[t, 2]
        if perspective:
            a0, a1, a2 = w0 * inv_depth[t, 0], w1 * inv_depth[t, 1], w2 * inv_depth[t, 2]
            total = a0 + a1 + a2
            w1, w2 = a1 / total, a2 / total
        pix = py * W + px
        order = np.lexsort((t, z, pix))
        pix_sorted = pix[order]
        first = np.ones(order.size, bool)
        first[1:] = pix_sorted[1:] != pix_sorted[:-1]
        win = order[first]
        p = pix[win]
        better = z[win] < best_depth[p]
        win, p = win[better], p[better]
        best_depth[p] = z[win]
        best_tri[p] = t[win]
        best_w[p, 0] = w1[win]
        best_w[p, 1] = w2[win]
        start = stop
    pixel = np.flatnonzero(best_tri >= 0)
    w12 = best_w[pixel]
    weights = np.column_stack([1.0 - w12.sum(axis=1), w12])
    return Hits(pixel, best_tri[pixel], weights, W * H)

"""Shading: Lambert + ambient, two-sided, on interpolated vertex normals or face normals; and the
image of a view (shaded colours on the white background)."""

from __future__ import annotations

import numpy as np

from .camera import OrthographicCamera
from .raster import Hits

_BACKGROUND = np.array([255, 255, 255], np.uint8)
_AMBIENT = 0.3
_DIFFUSE = 0.7


def lambert_intensity(
    hits: Hits, cam: OrthographicCamera, face_n: np.ndarray, vert_n: np.ndarray | None, triangles: np.ndarray
) -> np.ndarray:
    """Light per hit pixel: Lambert + ambient, two-sided.

    ``face_n`` and ``vert_n`` are area-weighted, not unit, normals (:mod:`ggconv.mesh.geometry`
    with ``unit=False``): the vertex normals are interpolated with the hit's barycentric weights,
    then normalized (the face normal where they cancel); ``vert_n=None`` shades flat. A normal
    facing away from the viewer is flipped (two-sided lighting). The light comes from the viewer's
    side, a little above and to the left.

    Args:
        hits: the visible triangle and barycentric weights of each hit pixel.
        cam: the view's camera (its ``eye``, ``up`` and ``right`` place the light).
        face_n: (n_t, 3) area-weighted face normals.
        vert_n: (n_v, 3) area-weighted vertex normals for smooth shading, or None for flat.
        triangles: (n_t, 3) vertex indices of the triangles.

    Returns:
        The (m,) intensities, ``0.3 + 0.7 max(0, n . light)``, one per hit pixel.
    """
    if vert_n is not None:
        corners = triangles[hits.triangle]
        n = np.einsum("mk,mkd->md", hits.weights, vert_n[corners])
        flat = face_n[hits.triangle]
        # Where the vertex normals cancel (a fold, a degenerate vertex) use the face normal.
        bad = (n * n).sum(axis=1) < 1e-24
        n[bad] = flat[bad]
    else:
        n = face_n[hits.triangle].copy()
    norm = np.linalg.norm(n, axis=1, keepdims=True)
    n /= np.where(norm > 0, norm, 1.0)
    facing = n @ cam.eye
    n[facing < 0] *= -1.0  # two-sided lighting
    light = cam.eye + 0.45 * cam.up - 0.3 * cam.right
    light /= np.linalg.norm(light)
    return _AMBIENT + _DIFFUSE * np.clip(n @ light, 0.0, 1.0)


def compose_image(hits: Hits, cam: OrthographicCamera, rgb: np.ndarray, intensity: np.ndarray) -> np.ndarray:
    """The (H, W, 3) uint8 view: the hit pixels' colours times their light, white elsewhere.

    Args:
        hits: the hit pixels of the view.
        cam: the view's camera (its ``width`` and ``height``).
        rgb: (m, 3) colours in [0, 1], one per hit pixel.
        intensity: (m,) light per hit pixel (:func:`lambert_intensity`).

    Returns:
        The (H, W, 3) uint8 image (the shaded colours clipped to [0, 1] and rounded).
    """
    image = np.empty((cam.height * cam.width, 3), np.uint8)
    image[:] = _BACKGROUND
    shaded = np.clip(rgb * intensity[:, None], 0.0, 1.0)
    image[hits.pixel] = np.rint(shaded * 255.0).astype(np.uint8)
    return image.reshape(cam.height, cam.width, 3)

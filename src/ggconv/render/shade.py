"""Shading: Lambert + ambient, two-sided, on interpolated vertex normals or face normals; and the
image of a view (shaded colours on the white background)."""
from __future__ import annotations

import numpy as np

from .camera import OrthographicCamera
from .raster import Hits

_BACKGROUND = np.array([255, 255, 255], np.uint8)
_AMBIENT = 0.3
_DIFFUSE = 0.7


def face_normals(vertices: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    a, b, c = (vertices[triangles[:, i]] for i in range(3))
    n = np.cross(b - a, c - a)  # length = twice the area: area-weighted when summed
    return n


def vertex_normals(vertices: np.ndarray, triangles: np.ndarray, face_n: np.ndarray) -> np.ndarray:
    vn = np.zeros_like(vertices)
    for k in range(3):
        for axis in range(3):
            vn[:, axis] += np.bincount(triangles[:, k], weights=face_n[:, axis], minlength=vertices.shape[0])
    return vn


def lambert_intensity(hits: Hits, cam: OrthographicCamera, face_n: np.ndarray, vert_n: np.ndarray | None,
                      triangles: np.ndarray) -> np.ndarray:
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
    n[facing < 0] *= -1.0   # two-sided lighting
    light = cam.eye + 0.45 * cam.up - 0.3 * cam.right
    light /= np.linalg.norm(light)
    return _AMBIENT + _DIFFUSE * np.clip(n @ light, 0.0, 1.0)


def compose_image(hits: Hits, cam: OrthographicCamera, rgb: np.ndarray, intensity: np.ndarray) -> np.ndarray:
    image = np.empty((cam.height * cam.width, 3), np.uint8)
    image[:] = _BACKGROUND
    shaded = np.clip(rgb * intensity[:, None], 0.0, 1.0)
    image[hits.pixel] = np.rint(shaded * 255.0).astype(np.uint8)
    return image.reshape(cam.height, cam.width, 3)

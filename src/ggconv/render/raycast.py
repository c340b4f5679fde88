"""Visibility by Embree ray casting (``embreex``, the ray engine trimesh uses) when it imports,
else by the numpy rasterizer: :class:`Scene` prepares the geometry once for several cameras."""

from __future__ import annotations

from typing import Any

import numpy as np

from ..errors import GGConvError
from .camera import Camera
from .raster import Hits, rasterize

try:  # optional: installed on x86-64 only (pyproject.toml)
    from embreex import rtcore_scene
    from embreex.mesh_construction import TriangleMesh
except Exception:  # ImportError, or a broken binary: absent
    rtcore_scene = TriangleMesh = None


def embree_available() -> bool:
    """Whether Embree ray casting can be used: ``embreex`` imports (a broken binary counts as absent).

    Returns:
        True where ``embreex`` and its triangle mesh construction import.
    """
    return rtcore_scene is not None and TriangleMesh is not None


class Scene:
    """The geometry, prepared once for several cameras (an Embree scene when available).

    Embree works in float32, so its scene holds the vertices shifted to their bounding-box centre
    (the rays are shifted alike).

    Args:
        vertices: (n_v, 3) positions (stored as contiguous float64).
        triangles: (n_t, 3) vertex indices of the triangles (stored as contiguous int64).
        backend: ``"embree"``, ``"numpy"`` (the z-buffer of :func:`~ggconv.render.raster.rasterize`)
            or None: Embree where :func:`embree_available`, else numpy.

    Attributes:
        vertices: the positions, as given (float64).
        triangles: the triangles (int64).
        backend: the backend in use, ``"embree"`` or ``"numpy"``.

    Raises:
        GGConvError: an unknown backend, or ``"embree"`` without the ``embreex`` package.
    """

    def __init__(self, vertices: np.ndarray, triangles: np.ndarray, backend: str | None):
        self.vertices = np.ascontiguousarray(vertices, dtype=np.float64)
        self.triangles = np.ascontiguousarray(triangles, dtype=np.int64)
        if backend not in (None, "embree", "numpy"):
            raise GGConvError(f"unknown render backend {backend!r}; use 'embree' or 'numpy'")
        if backend is None:
            backend = "embree" if embree_available() else "numpy"
        elif backend == "embree" and not embree_available():
            raise GGConvError("the embree backend needs the embreex package")
        self.backend = backend
        self._embree: Any = None
        if backend == "embree":
            # Embree works in float32: shift to the bounding-box centre first.
            self._shift = (self.vertices.min(axis=0) + self.vertices.max(axis=0)) / 2.0
            self._embree = rtcore_scene.EmbreeScene()
            TriangleMesh(
                scene=self._embree,
                vertices=(self.vertices - self._shift).astype(np.float32),
                indices=self.triangles.astype(np.int32),
            )

    def cast(self, cam: Camera) -> Hits:
        """What each pixel of ``cam``'s image sees: one ray per pixel centre, or the z-buffer.

        Args:
            cam: the camera (orthographic or pinhole).

        Returns:
            The :class:`~ggconv.render.raster.Hits` of the view: the triangle and the barycentric
            weights of the 3D hit point at each hit pixel.
        """
        if self.backend == "embree":
            return self._cast_embree(cam)
        return rasterize(self.vertices, self.triangles, cam)

    def _cast_embree(self, cam: Camera) -> Hits:
        origins, directions = cam.rays()
        n = origins.shape[0]
        out = self._embree.run(
            (origins - self._shift).astype(np.float32),
            np.ascontiguousarray(directions, dtype=np.float32),
            output=1,
        )
        tri = out["primID"].astype(np.int64)
        pixel = np.flatnonzero(tri >= 0)
        u = out["u"][pixel].astype(np.float64)
        v = out["v"][pixel].astype(np.float64)
        weights = np.stack([1.0 - u - v, u, v], axis=1)
        return Hits(pixel, tri[pixel], weights, n)

"""Visibility by Embree ray casting (``embreex``, the ray engine trimesh uses) when it imports,
else by the numpy rasterizer: :class:`Scene` prepares the geometry once for several cameras."""

from __future__ import annotations

from typing import Any

import numpy as np

from ..errors import GGConvError
from .camera import Camera
from .raster import Hits, rasterize


def embree_available() -> bool:
    try:
        import embreex.rtcore_scene  # noqa: F401
        from embreex.mesh_construction import TriangleMesh  # noqa: F401
    except Exception:  # ImportError, or a broken binary
        return False
    return True


class Scene:
    """The geometry, prepared once for several cameras (an Embree scene when available)."""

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
            from embreex import rtcore_scene
            from embreex.mesh_construction import TriangleMesh

            # Embree works in float32: shift to the bounding-box centre first.
            self._shift = (self.vertices.min(axis=0) + self.vertices.max(axis=0)) / 2.0
            self._embree = rtcore_scene.EmbreeScene()
            TriangleMesh(
                scene=self._embree,
                vertices=(self.vertices - self._shift).astype(np.float32),
                indices=self.triangles.astype(np.int32),
            )

    def cast(self, cam: Camera) -> Hits:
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

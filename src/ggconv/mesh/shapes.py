"""Built-in shapes (generated in code: tests and demos need no download), ``builtin:NAME``."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..errors import MeshError
from .model import Mesh
from .weld import mesh_from_arrays


def _grid_quads(n_u: int, n_v: int, wrap_u: bool, wrap_v: bool) -> np.ndarray:
    """Quads (a, b, c, d) of an n_u x n_v vertex grid, vertex (i, j) = i * n_v + j."""
    iu = np.arange(n_u if wrap_u else n_u - 1)
    iv = np.arange(n_v if wrap_v else n_v - 1)
    i, j = np.meshgrid(iu, iv, indexing="ij")
    i, j = i.reshape(-1), j.reshape(-1)  # type: ignore[assignment]  # (n,) index arrays
    i1, j1 = (i + 1) % n_u, (j + 1) % n_v
    return np.stack([i * n_v + j, i1 * n_v + j, i1 * n_v + j1, i * n_v + j1], axis=1)


def _split_quads(quads: np.ndarray) -> np.ndarray:
    return np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]])


def _torus_vertices(n_major: int, n_minor: int, major: float = 1.0, minor: float = 0.4) -> np.ndarray:
    u = 2 * np.pi * np.arange(n_major) / n_major
    v = 2 * np.pi * np.arange(n_minor) / n_minor
    uu, vv = np.meshgrid(u, v, indexing="ij")
    r = major + minor * np.cos(vv)
    return np.stack([r * np.cos(uu), r * np.sin(uu), minor * np.sin(vv)], axis=-1).reshape(-1, 3)


def make_sphere(subdivisions: int = 3, *, normalize: bool = True) -> Mesh:
    """Icosphere (trimesh.creation): genus 0, no boundary; 642 vertices at 3 subdivisions.

    Args:
        subdivisions: subdivisions of the icosahedron (default 3).
        normalize: apply the normalization of docs/paper.md#frame (the default); ``False``
            keeps the generated coordinates.

    Returns:
        The mesh, named ``"sphere"``.
    """
    import trimesh  # lazy: a ~1 s import, for the icosphere only (not every command's start)

    ico = trimesh.creation.icosphere(subdivisions=subdivisions)
    return mesh_from_arrays(ico.vertices, ico.faces, name="sphere", normalize=normalize)


def make_torus(n_major: int = 32, n_minor: int = 16, *, normalize: bool = True) -> Mesh:
    """Triangulated torus (radii 1 and 0.4): genus 1, no boundary, n_major * n_minor vertices.

    Args:
        n_major: vertices around the central circle (default 32, at least 3).
        n_minor: vertices around the tube (default 16, at least 3).
        normalize: apply the normalization of docs/paper.md#frame (the default); ``False``
            keeps the generated coordinates.

    Returns:
        The mesh, named ``"torus"``: each quad of the grid split into two triangles.

    Raises:
        MeshError: ``n_major`` or ``n_minor`` is below 3.
    """
    if n_major < 3 or n_minor < 3:
        raise MeshError("a torus needs n_major, n_minor >= 3")
    quads = _grid_quads(n_major, n_minor, True, True)
    return mesh_from_arrays(
        _torus_vertices(n_major, n_minor), _split_quads(quads), name="torus", normalize=normalize
    )


def make_quad_torus(n_major: int = 24, n_minor: int = 12, *, normalize: bool = True) -> Mesh:
    """All-quad torus: genus 1; its polygon edges have no diagonals (docs/paper.md#computational-mesh).

    The same radii (1 and 0.4) as :func:`make_torus`, n_major * n_minor vertices.

    Args:
        n_major: vertices around the central circle (default 24, at least 3).
        n_minor: vertices around the tube (default 12, at least 3).
        normalize: apply the normalization of docs/paper.md#frame (the default); ``False``
            keeps the generated coordinates.

    Returns:
        The mesh, named ``"quad_torus"``, whose faces are quads.

    Raises:
        MeshError: ``n_major`` or ``n_minor`` is below 3.
    """
    if n_major < 3 or n_minor < 3:
        raise MeshError("a torus needs n_major, n_minor >= 3")
    return mesh_from_arrays(
        _torus_vertices(n_major, n_minor),
        _grid_quads(n_major, n_minor, True, True),
        name="quad_torus",
        normalize=normalize,
    )


def make_grid(n: int = 16, m: int = 16, *, normalize: bool = True) -> Mesh:
    """Flat triangulated unit square with ``n x m`` vertices: a disc (one boundary loop).

    Args:
        n: vertices along x (default 16, at least 2).
        m: vertices along y (default 16, at least 2).
        normalize: apply the normalization of docs/paper.md#frame (the default); ``False``
            keeps the generated coordinates.

    Returns:
        The mesh, named ``"grid"``, in the plane z = 0.

    Raises:
        MeshError: ``n`` or ``m`` is below 2.
    """
    if n < 2 or m < 2:
        raise MeshError("a grid needs n, m >= 2")
    x, y = np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, m), indexing="ij")
    vertices = np.stack([x.reshape(-1), y.reshape(-1), np.zeros(n * m)], axis=1)
    return mesh_from_arrays(
        vertices, _split_quads(_grid_quads(n, m, False, False)), name="grid", normalize=normalize
    )


def make_blob(subdivisions: int = 4, *, normalize: bool = True) -> Mesh:
    """The default demo shape (``builtin:blob``): a bumpy ellipsoid, 2,562 vertices.

    An icosphere has icosahedral symmetry and hence many repeated Laplacian eigenvalues, which
    makes eigenvector comparisons ill-posed; stretching it into an ellipsoid with unequal axes
    and adding a few smooth Gaussian bumps at asymmetric places gives a simple spectrum.

    Args:
        subdivisions: subdivisions of the icosphere it is made from (default 4: the 2,562
            vertices).
        normalize: apply the normalization of docs/paper.md#frame (the default); ``False``
            keeps the generated coordinates.

    Returns:
        The mesh, named ``"blob"``.
    """
    import trimesh  # lazy: a ~1 s import, for the icosphere only (not every command's start)

    ico = trimesh.creation.icosphere(subdivisions=subdivisions)
    p = np.asarray(ico.vertices, dtype=np.float64)
    bumps = np.array([[0.8, 0.3, 0.5], [-0.4, 0.9, -0.1], [0.1, -0.5, -0.85], [-0.7, -0.6, 0.4]])
    bumps /= np.linalg.norm(bumps, axis=1, keepdims=True)
    heights = np.array([0.35, 0.22, 0.28, 0.15])
    widths = np.array([0.35, 0.5, 0.3, 0.6])
    d2 = ((p[:, None, :] - bumps[None]) ** 2).sum(axis=-1)
    radius = 1.0 + (heights * np.exp(-d2 / widths**2)).sum(axis=1) + 0.05 * np.sin(3 * p[:, 0] + 2 * p[:, 1])
    vertices = p * radius[:, None] * np.array([1.0, 0.8, 0.65])
    return mesh_from_arrays(vertices, ico.faces, name="blob", normalize=normalize)


def make_box(subdivisions: int = 4, *, normalize: bool = True) -> Mesh:
    """A box of sides 1, 0.8 and 0.6, its 12 triangles subdivided: a piecewise-flat shape with sharp
    creases and corners (the denoisers' CAD stand-in); 1,538 vertices at 4 subdivisions.

    Args:
        subdivisions: midpoint subdivisions of the 12 triangles (default 4).
        normalize: apply the normalization of docs/paper.md#frame (the default); ``False``
            keeps the generated coordinates.

    Returns:
        The mesh, named ``"box"``.
    """
    import trimesh  # lazy: a ~1 s import

    box = trimesh.creation.box(extents=(1.0, 0.8, 0.6))
    for _ in range(subdivisions):
        box = box.subdivide()
    return mesh_from_arrays(box.vertices, box.faces, name="box", normalize=normalize)


BUILTIN_SHAPES: dict[str, Callable[..., Mesh]] = {
    "blob": make_blob,
    "box": make_box,
    "sphere": make_sphere,
    "torus": make_torus,
    "grid": make_grid,
    "quad_torus": make_quad_torus,
}
DEFAULT_BUILTIN = "builtin:blob"

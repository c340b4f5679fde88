"""Building the computational mesh from file arrays (docs/paper.md#computational-mesh): welding,
dropping degenerate and duplicate faces and unreferenced vertices, fan triangulation, and the
normalization of docs/paper.md#frame. Every reader ends in :func:`mesh_from_arrays`."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from ..errors import MeshError
from .geometry import face_areas
from .model import Mesh, normalization
from .polygons import (
    Polygons,
    fan_triangulate,
    polygon_edge_pairs,
    polygons_from_faces,
    select_faces,
    sorted_within_faces,
    unique_rows,
)

# Relative tolerance for "zero area": a triangle whose doubled area is below this times the
# squared longest bounding-box side is collinear up to round-off (the cross product of two
# edge vectors of length L carries an absolute error of about 1e-16 L^2).
_ZERO_AREA_RTOL = 1e-14


def _unit_box(positions: np.ndarray) -> np.ndarray:
    """``positions`` moved and scaled so that the longest side of their bounding box is 1."""
    lo = positions.min(axis=0)
    extent = float(np.max(positions.max(axis=0) - lo))
    return (positions - lo) / extent if extent > 0 else positions - lo


def counted(n: int, word: str, plural: str | None = None) -> str:
    """``"1 face"``, ``"1,024 faces"``: a count and its noun, for the notes of every reader.

    Args:
        n: the count.
        word: the noun in the singular.
        plural: the noun's plural; by default ``word + "s"``.

    Returns:
        The count with thousands separators, a space and the noun (singular for 1 only).
    """
    return f"{n:,} " + (word if n == 1 else (plural or word + "s"))


def mesh_from_arrays(
    vertices: np.ndarray,
    faces: Any = None,
    *,
    corner_uvs: np.ndarray | None = None,
    name: str = "mesh",
    normalize: bool = True,
    n_faces_input: int | None = None,
    warnings: Sequence[str] = (),
) -> Mesh:
    """Build the computational mesh (docs/paper.md#computational-mesh) from file vertices and polygon faces.

    Steps: weld vertices with exactly equal positions (UV-seam duplicates), drop degenerate
    faces (a repeated vertex after welding, fewer than 3 vertices, or zero area) and duplicate
    faces (same vertex set), drop vertices no face references, fan-triangulate
    (docs/paper.md#computational-mesh), normalize (docs/paper.md#frame). Each repair is recorded in
    ``mesh.warnings``. A zero-area fan triangle of a valid polygon (a vertex lying on a side) is
    left out of the triangulation while the polygon stays.

    Args:
        vertices: (n, 3) numeric array of the file vertices, in the file's frame.
        faces: polygon faces over the file vertices (0-based): an (m, k) int array, a list of
            index sequences or :class:`Polygons`. None (the default) or empty: a point cloud.
        corner_uvs: face-varying texture coordinates, one (u, v) per polygon corner: an (m, k, 2)
            array for (m, k) faces or an (n_corners, 2) array in corner order. None (the
            default): no UVs; UVs with NaN or inf are ignored with a warning.
        name: the mesh's name (default ``"mesh"``).
        normalize: apply docs/paper.md#frame (bounding-box centre to the origin, longest side 1);
            otherwise ``center = 0`` and ``scale = 1``.
        n_faces_input: for readers: the face count of the file (defaults to the number of faces
            given).
        warnings: for readers: notes to prepend to the repair warnings (default none).

    Returns:
        The computational :class:`Mesh`.

    Raises:
        MeshError: ``vertices`` is not an (n, 3) numeric array or has no rows, a coordinate is NaN
            or infinite, the bounding box overflows float64, a face index is not an integer or is
            out of range, the faces are malformed (see :func:`polygons_from_faces`), the corner UVs
            do not match the face corners in number, or every face is degenerate (zero total
            area).
    """
    notes = list(warnings)
    vertices = np.asarray(vertices)
    if vertices.dtype.kind not in "fiu" or vertices.ndim != 2 or vertices.shape[1] != 3:
        raise MeshError(f"vertices must be an (n, 3) numeric array, got shape {vertices.shape}")
    vertices = vertices.astype(np.float64) + 0.0  # "+ 0.0" turns -0.0 into 0.0 before welding
    n_input = vertices.shape[0]
    if n_input == 0:
        raise MeshError("the mesh has no vertices")
    bad = ~np.isfinite(vertices).all(axis=1)
    if bad.any():
        raise MeshError(
            f"{counted(int(bad.sum()), 'vertex', 'vertices')} with NaN or "
            f"infinite coordinates (first: vertex {int(np.argmax(bad))})"
        )
    with np.errstate(over="ignore"):
        span = np.ptp(vertices, axis=0)
    if not np.isfinite(span).all():
        raise MeshError(
            f"the coordinates are too large: the bounding box spans more than float64 holds "
            f"(largest |coordinate| {np.abs(vertices).max():.3g}); rescale the file"
        )
    polygons = polygons_from_faces(faces)
    n_faces_given = polygons.offsets.size - 1
    if n_faces_input is None:
        n_faces_input = n_faces_given
    if polygons.indices.size:
        lo, hi = int(polygons.indices.min()), int(polygons.indices.max())
        if lo < 0 or hi >= n_input:
            offender = lo if lo < 0 else hi
            raise MeshError(f"face index {offender} is out of range for {n_input:,} vertices")

    uv = None
    if corner_uvs is not None:
        uv = np.asarray(corner_uvs, dtype=np.float64).reshape(-1, 2)
        if uv.shape[0] != polygons.indices.size:
            raise MeshError(f"{uv.shape[0]} corner UVs for {polygons.indices.size} face corners")
        if not np.isfinite(uv).all():
            notes.append("texture coordinates contain NaN or inf: UVs ignored")
            uv = None

    # 1. Weld exactly equal positions, numbering welded vertices by first occurrence so the
    #    computational mesh keeps the file's vertex order.
    _, first_index, inverse, _ = unique_rows(vertices)
    rank = np.empty(first_index.size, np.int64)
    rank[np.argsort(first_index)] = np.arange(first_index.size)
    welded_of_input = rank[inverse]
    welded_positions = vertices[np.sort(first_index)]
    n_welded = n_input - first_index.size
    if n_welded:
        notes.append(
            f"welded {counted(n_welded, 'duplicate vertex', 'duplicate vertices')} "
            "with exactly equal positions (e.g. UV seams)"
        )
    polygons = Polygons(welded_of_input[polygons.indices], polygons.offsets)

    # 2. Degenerate faces: fewer than 3 corners or a repeated vertex.
    n_degenerate = 0
    n_duplicate = 0
    tri_area: np.ndarray | None = None
    if n_faces_given:
        sizes = np.diff(polygons.offsets)
        sorted_idx, face_id = sorted_within_faces(polygons)
        repeated = (sorted_idx[1:] == sorted_idx[:-1]) & (face_id[1:] == face_id[:-1])
        degenerate = sizes < 3
        degenerate[face_id[1:][repeated]] = True
        # Zero area: the fan triangles of the polygon add up to (numerically) nothing, measured
        # in the unit box (areas of coordinates near 1e308 overflow, near 1e-300 underflow).
        _, tri_face, tris = fan_triangulate(polygons)
        tri_area = face_areas(_unit_box(welded_positions), tris)
        face_area = np.bincount(tri_face, weights=tri_area, minlength=sizes.size)
        degenerate |= face_area <= 0.5 * _ZERO_AREA_RTOL
        n_degenerate = int(degenerate.sum())
        # 3. Duplicate faces (same vertex set, whatever the orientation): keep the first one.
        duplicate = np.zeros(sizes.size, bool)
        for k in np.unique(sizes[~degenerate]):
            faces_k = np.flatnonzero((sizes == k) & ~degenerate)
            starts = polygons.offsets[faces_k]
            keys = sorted_idx[starts[:, None] + np.arange(k)]
            _, first, _, _ = unique_rows(keys)
            is_dup = np.ones(faces_k.size, bool)
            is_dup[first] = False
            duplicate[faces_k[is_dup]] = True
        n_duplicate = int(duplicate.sum())
        if n_degenerate:
            notes.append(
                f"dropped {counted(n_degenerate, 'degenerate face')} "
                "(repeated vertex, fewer than 3 vertices or zero area)"
            )
        if n_duplicate:
            notes.append(
                f"dropped {counted(n_duplicate, 'duplicate face')} (same vertex set as an earlier face)"
            )
        polygons, uv = select_faces(polygons, ~degenerate & ~duplicate, uv)
        if polygons.offsets.size == 1:
            raise MeshError(
                f"the mesh has zero total area: all {counted(n_faces_given, 'face')} are degenerate"
            )

    # 4. Drop unreferenced vertices (a point cloud keeps them all: it has no faces to reference).
    n_welded_vertices = welded_positions.shape[0]
    if n_faces_given:
        referenced = np.zeros(n_welded_vertices, bool)
        referenced[polygons.indices] = True
    else:
        referenced = np.ones(n_welded_vertices, bool)
    new_index = np.full(n_welded_vertices, -1, np.int64)
    new_index[referenced] = np.arange(int(referenced.sum()))
    vertex_map = new_index[welded_of_input]
    computational = welded_positions[referenced]
    polygons = Polygons(new_index[polygons.indices], polygons.offsets)
    n_unreferenced = int((vertex_map < 0).sum())
    if n_unreferenced:
        notes.append(f"dropped {counted(n_unreferenced, 'unreferenced vertex', 'unreferenced vertices')}")

    # 5. Triangulate; a zero-area fan triangle inside a valid polygon (a vertex lying on a side)
    #    is left out of the triangulation (it would carry no cotangent weight) but the polygon stays.
    corners, _, triangles = fan_triangulate(polygons)
    tri_uv = None if uv is None else uv[corners]
    if triangles.shape[0]:
        if n_degenerate or n_duplicate or n_unreferenced:
            tri_area = face_areas(_unit_box(computational), triangles)
        # else nothing was dropped: the same fan triangles of the same positions as in step 2
        assert tri_area is not None
        flat = tri_area <= 0.5 * _ZERO_AREA_RTOL
        if flat.any():
            notes.append(
                f"left {counted(int(flat.sum()), 'zero-area triangle')} "
                "of polygon fans out of the triangulation"
            )
            triangles = triangles[~flat]
            tri_uv = None if tri_uv is None else tri_uv[~flat]
    edges = (
        unique_rows(polygon_edge_pairs(polygons))[0] if polygons.indices.size else np.zeros((0, 2), np.int64)
    )

    # 6. Normalize (docs/paper.md#frame): bounding-box centre to the origin, longest side 1.
    center, scale = normalization(computational) if normalize else (np.zeros(3), 1.0)
    return Mesh(
        vertices=(computational - center) / scale,
        triangles=triangles.reshape(-1, 3).astype(np.int64),
        polygon_indices=polygons.indices.astype(np.int64),
        polygon_offsets=polygons.offsets.astype(np.int64),
        edges=edges.reshape(-1, 2).astype(np.int64),
        vertex_map=vertex_map,
        center=np.asarray(center, dtype=np.float64),
        scale=float(scale),
        corner_uvs=tri_uv,
        name=name,
        n_faces_input=int(n_faces_input),
        warnings=notes,
        n_welded_vertices=int(n_welded),
        n_unreferenced_vertices_dropped=n_unreferenced,
        n_degenerate_faces_dropped=n_degenerate,
        n_duplicate_faces_dropped=n_duplicate,
    )

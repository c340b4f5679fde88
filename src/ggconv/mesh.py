"""Meshes: loading, welding into the computational mesh, normalization, writing.

Every reader (OBJ, OFF, PLY, STL, glTF, a ``trimesh.Trimesh``, the built-in shapes) produces
plain arrays and goes through :func:`mesh_from_arrays`, which builds the *computational mesh*
of docs/paper.md#computational-mesh (welded, unreferenced vertices and degenerate/duplicate faces dropped, the
map back to the file kept) in the normalized frame of docs/paper.md#frame. Quads and polygons are
kept as polygons (their edges form the graph) and fan-triangulated for the cotangent weights
(docs/paper.md#computational-mesh).

Anything a user can get wrong in a file raises :class:`~ggconv.errors.MeshError` with one
specific line; reader exceptions are wrapped, never shown as tracebacks.
"""
from __future__ import annotations

import contextlib
import io
import logging
import os
import re
import dataclasses
import struct
import sys
import warnings as _warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple, Sequence

import numpy as np
import scipy.sparse as sp
from scipy.sparse import csgraph

from ._files import atomic_write
from ._memory import load_estimate, require
from .errors import MeshError

__all__ = [
    "Mesh",
    "Polygons",
    "load_mesh",
    "mesh_from_arrays",
    "mesh_report",
    "make_sphere",
    "make_torus",
    "make_grid",
    "make_quad_torus",
    "make_blob",
    "BUILTIN_SHAPES",
    "DEFAULT_BUILTIN",
    "write_obj",
    "write_ply",
    "save_vertex_arrays",
    "SUPPORTED_EXTENSIONS",
]

SUPPORTED_EXTENSIONS = (".obj", ".off", ".ply", ".stl", ".glb", ".gltf")

# Relative tolerance for "zero area": a triangle whose doubled area is below this times the
# squared longest bounding-box side is collinear up to round-off (the cross product of two
# edge vectors of length L carries an absolute error of about 1e-16 L^2).
_ZERO_AREA_RTOL = 1e-14


class Polygons(NamedTuple):
    """Polygon faces in CSR form: face ``f`` is ``indices[offsets[f]:offsets[f + 1]]``."""

    indices: np.ndarray
    offsets: np.ndarray


@dataclass
class Mesh:
    """The computational mesh of docs/paper.md#computational-mesh, with the way back to the file.

    Attributes
    ----------
    vertices : (n_v, 3) float64
        Computational vertices (UV-seam duplicates welded by position, unreferenced vertices
        dropped), in the normalized frame of docs/paper.md#frame: ``(v - center) / scale``.
        They keep the file's order (first occurrence of each welded position).
    triangles : (n_t, 3) int64
        Triangulation of the polygon faces over the computational vertices (degenerate and
        duplicate faces dropped). Empty (0, 3) for a point cloud.
    polygon_indices, polygon_offsets : int64
        The polygon faces (kept as in the file: quads stay quads), CSR-like: face ``f`` is
        ``polygon_indices[polygon_offsets[f]:polygon_offsets[f + 1]]``.
    edges : (n_e, 2) int64
        Unique undirected edges of the polygon graph (``i < j``), sorted: quad diagonals are
        not edges.
    corner_uvs : (n_t, 3, 2) float64 or None
        Texture coordinates at each triangle corner (face-varying, so seams survive welding).
    vertex_map : (n_input,) int64
        File vertex -> computational vertex, -1 where the vertex was dropped.
    center, scale
        The normalization: ``vertices = (input_position - center) / scale``.
    warnings
        Human-readable notes on what was repaired (welded, dropped); stored, not emitted: the
        CLI prints them.
    """

    vertices: np.ndarray
    triangles: np.ndarray
    polygon_indices: np.ndarray
    polygon_offsets: np.ndarray
    edges: np.ndarray
    vertex_map: np.ndarray
    center: np.ndarray
    scale: float
    corner_uvs: np.ndarray | None = None
    name: str = "mesh"
    n_faces_input: int = 0
    warnings: list[str] = field(default_factory=list)
    n_welded_vertices: int = 0
    n_unreferenced_vertices_dropped: int = 0
    n_degenerate_faces_dropped: int = 0
    n_duplicate_faces_dropped: int = 0

    @property
    def n_vertices(self) -> int:
        return int(self.vertices.shape[0])

    @property
    def n_input_vertices(self) -> int:
        return int(self.vertex_map.shape[0])

    @property
    def n_faces(self) -> int:
        """Number of polygon faces after repair (a quad counts once)."""
        return int(self.polygon_offsets.shape[0] - 1)

    @property
    def n_triangles(self) -> int:
        return int(self.triangles.shape[0])

    @property
    def n_edges(self) -> int:
        return int(self.edges.shape[0])

    @property
    def is_point_cloud(self) -> bool:
        return self.triangles.shape[0] == 0

    @property
    def polygon_sizes(self) -> np.ndarray:
        return np.diff(self.polygon_offsets)

    @property
    def polygons(self) -> Polygons:
        return Polygons(self.polygon_indices, self.polygon_offsets)

    @property
    def is_all_triangles(self) -> bool:
        return bool(np.all(self.polygon_sizes == 3))

    def to_input_frame(self, positions: np.ndarray) -> np.ndarray:
        """Map positions from the normalized frame back to the file's frame."""
        return np.asarray(positions, dtype=np.float64) * self.scale + self.center

    def to_normalized_frame(self, positions: np.ndarray) -> np.ndarray:
        """Map positions from the file's frame into this mesh's normalized frame (docs/paper.md#frame)."""
        return (np.asarray(positions, dtype=np.float64) - self.center) / self.scale

    def vertices_input_frame(self) -> np.ndarray:
        return self.to_input_frame(self.vertices)

    def with_positions(self, positions: np.ndarray) -> "Mesh":
        """The same mesh (faces, vertex order, texture) at other vertex positions, given in the
        file's frame and normalized in their own frame — what :func:`load_mesh` returns for a file
        with these positions (a noisy copy, a deformed pose)."""
        positions = np.asarray(positions, dtype=np.float64)
        if positions.shape != self.vertices.shape:
            raise MeshError(f"expected {self.vertices.shape[0]} positions of 3 coordinates, got shape {positions.shape}")
        if not np.all(np.isfinite(positions)):
            raise MeshError("vertex positions must be finite")
        center, scale = normalization(positions)
        return dataclasses.replace(self, vertices=(positions - center) / scale, center=center, scale=scale,
                                   warnings=list(self.warnings))

    def triangle_areas(self) -> np.ndarray:
        return _triangle_areas(self.vertices, self.triangles)

    def to_trimesh(self, input_frame: bool = False):
        """A ``trimesh.Trimesh`` of the triangulation (``process=False``: nothing is merged).

        UVs are not carried over: trimesh stores them per vertex, ours are per corner.
        """
        import trimesh

        vertices = self.vertices_input_frame() if input_frame else self.vertices
        return trimesh.Trimesh(vertices=vertices.copy(), faces=self.triangles.copy(), process=False)

    def write(self, path: str | os.PathLike, fields: dict[str, np.ndarray] | None = None) -> Path:
        """Write the mesh in the file's frame: OBJ (polygons kept) or PLY (optionally with
        per-vertex scalar ``fields``), chosen by the extension of ``path``."""
        path = Path(path)
        ext = path.suffix.lower()
        vertices = self.vertices_input_frame()
        if ext == ".obj":
            if fields:
                raise MeshError(f"{path}: per-vertex fields need a .ply output, not .obj")
            write_obj(path, vertices, self.polygons)
        elif ext == ".ply":
            write_ply(path, vertices, self.polygons, fields)
        else:
            raise MeshError(f"{path}: cannot write {ext or 'files without extension'}; use .obj or .ply")
        return path


# --------------------------------------------------------------------------------------------
# Building the computational mesh (docs/paper.md#computational-mesh, docs/paper.md#frame)
# --------------------------------------------------------------------------------------------


def _polygons_from_faces(faces: Any) -> Polygons:
    """Faces as an (m, k) integer array, a list of index sequences or :class:`Polygons`."""
    if faces is None:
        return Polygons(np.zeros(0, np.int64), np.zeros(1, np.int64))
    if isinstance(faces, Polygons):
        indices = np.asarray(faces.indices).reshape(-1)
        offsets = np.asarray(faces.offsets, dtype=np.int64).reshape(-1)
        if offsets.size == 0 or offsets[0] != 0 or offsets[-1] != indices.size or np.any(np.diff(offsets) < 0):
            raise MeshError("polygon offsets do not describe the polygon indices")
        return Polygons(_as_index_array(indices), offsets)
    if isinstance(faces, np.ndarray) and faces.dtype != object:
        if faces.size == 0:
            return Polygons(np.zeros(0, np.int64), np.zeros(1, np.int64))
        if faces.ndim != 2:
            raise MeshError(f"faces must be an (m, k) array, got shape {faces.shape}")
        m, k = faces.shape
        return Polygons(_as_index_array(faces.reshape(-1)), np.arange(m + 1, dtype=np.int64) * k)
    faces = list(faces)
    if not faces:
        return Polygons(np.zeros(0, np.int64), np.zeros(1, np.int64))
    sizes = np.fromiter((len(f) for f in faces), dtype=np.int64, count=len(faces))
    offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
    flat = np.concatenate([np.asarray(f).reshape(-1) for f in faces]) if offsets[-1] else np.zeros(0)
    return Polygons(_as_index_array(flat), offsets)


def _as_index_array(values: np.ndarray) -> np.ndarray:
    values = np.asarray(values)
    if values.size == 0:
        return np.zeros(0, np.int64)
    if values.dtype.kind in "iu":
        return values.astype(np.int64, copy=False)
    if values.dtype.kind == "f" and np.all(np.isfinite(values)) and np.all(values == np.round(values)):
        return values.astype(np.int64)
    raise MeshError("face indices must be integers")


def _unique_rows(rows: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``np.unique(rows, axis=0, return_index, return_inverse, return_counts)``, via lexsort.

    Several times faster than ``np.unique(axis=0)`` (which sorts a structured view); the
    unique rows come out in lexicographic order and ``first`` is each one's first occurrence.
    """
    n = rows.shape[0]
    if n == 0:
        return rows[:0], np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0, np.int64)
    order = np.lexsort(rows.T[::-1])  # stable: equal rows stay in input order
    ordered = rows[order]
    new_group = np.ones(n, bool)
    new_group[1:] = np.any(ordered[1:] != ordered[:-1], axis=1)
    group = np.cumsum(new_group) - 1
    inverse = np.empty(n, np.int64)
    inverse[order] = group
    starts = np.flatnonzero(new_group)
    counts = np.diff(np.append(starts, n))
    return ordered[starts], order[starts], inverse, counts


def _triangle_areas(vertices: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    if triangles.shape[0] == 0:
        return np.zeros(0)
    a, b, c = (vertices[triangles[:, i]] for i in range(3))
    return 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)


def _unit_box(positions: np.ndarray) -> np.ndarray:
    """``positions`` moved and scaled so that the longest side of their bounding box is 1."""
    lo = positions.min(axis=0)
    extent = float(np.max(positions.max(axis=0) - lo))
    return (positions - lo) / extent if extent > 0 else positions - lo


def _fan_triangulate(polygons: Polygons) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Fan triangulation of each polygon from its first corner (docs/paper.md#computational-mesh).

    Returns ``(triangle_corners, triangle_face)``: the (n_t, 3) *corner positions* into
    ``polygons.indices`` (so face-varying data such as UVs can be gathered too) and the polygon
    each triangle came from, plus the triangles as vertex indices.
    """
    sizes = np.diff(polygons.offsets)
    n_tri_per_face = np.maximum(sizes - 2, 0)
    triangle_face = np.repeat(np.arange(sizes.size), n_tri_per_face)
    # Position of each triangle within its fan: 0 .. k-3.
    first_triangle = np.concatenate([[0], np.cumsum(n_tri_per_face)[:-1]]) if sizes.size else np.zeros(0, np.int64)
    local = np.arange(triangle_face.size) - np.repeat(first_triangle, n_tri_per_face)
    start = polygons.offsets[:-1][triangle_face]
    corners = np.stack([start, start + local + 1, start + local + 2], axis=1).astype(np.int64)
    return corners, triangle_face, polygons.indices[corners].reshape(-1, 3)


def _polygon_edge_pairs(polygons: Polygons) -> np.ndarray:
    """Every polygon side as a sorted (i, j) pair, one row per face corner (with repeats)."""
    idx = polygons.indices
    if idx.size == 0:
        return np.zeros((0, 2), np.int64)
    sizes = np.diff(polygons.offsets)
    nxt = np.arange(1, idx.size + 1)
    # The last corner of each polygon wraps around to its first corner.
    nxt[polygons.offsets[1:] - 1] = polygons.offsets[:-1]
    pairs = np.stack([idx, idx[nxt]], axis=1)
    pairs = pairs[np.repeat(sizes, sizes) >= 2]
    return np.sort(pairs, axis=1)


def _sorted_within_faces(polygons: Polygons) -> tuple[np.ndarray, np.ndarray]:
    """Each polygon's indices sorted (faces stay contiguous), and the face id of each entry."""
    sizes = np.diff(polygons.offsets)
    face_id = np.repeat(np.arange(sizes.size), sizes)
    if sizes.size and np.all(sizes == sizes[0]) and sizes[0] > 0:  # the common case, no lexsort
        return np.sort(polygons.indices.reshape(sizes.size, -1), axis=1).reshape(-1), face_id
    order = np.lexsort((polygons.indices, face_id))
    return polygons.indices[order], face_id


def _select_faces(polygons: Polygons, keep: np.ndarray, corner_data: np.ndarray | None):
    sizes = np.diff(polygons.offsets)
    keep_corner = np.repeat(keep, sizes)
    new_offsets = np.concatenate([[0], np.cumsum(sizes[keep])]).astype(np.int64)
    new = Polygons(polygons.indices[keep_corner], new_offsets)
    return new, (None if corner_data is None else corner_data[keep_corner])


def _plural(n: int, word: str, plural: str | None = None) -> str:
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

    Parameters
    ----------
    vertices : (n, 3) array
        File vertices, in the file's frame.
    faces : (m, k) int array, list of index sequences, :class:`Polygons` or None
        Polygon faces over the file vertices (0-based). None or empty: a point cloud.
    corner_uvs : optional
        Face-varying texture coordinates, one (u, v) per polygon corner: an (m, k, 2) array for
        (m, k) faces or an (n_corners, 2) array in corner order.
    normalize : bool
        Apply docs/paper.md#frame (bounding-box centre to the origin, longest side 1); otherwise
        ``center = 0`` and ``scale = 1``.
    n_faces_input, warnings
        For readers: the face count of the file (defaults to the number of faces given) and
        notes to prepend to the repair warnings.

    Steps: weld vertices with exactly equal positions (UV-seam duplicates), drop degenerate
    faces (a repeated vertex after welding, fewer than 3 vertices, or zero area) and duplicate
    faces (same vertex set), drop vertices no face references, fan-triangulate (docs/paper.md#computational-mesh),
    normalize (docs/paper.md#frame). Each repair is recorded in ``mesh.warnings``.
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
            f"{_plural(int(bad.sum()), 'vertex', 'vertices')} with NaN or "
            f"infinite coordinates (first: vertex {int(np.argmax(bad))})"
        )
    with np.errstate(over="ignore"):
        span = np.ptp(vertices, axis=0)
    if not np.isfinite(span).all():
        raise MeshError(f"the coordinates are too large: the bounding box spans more than float64 holds "
                        f"(largest |coordinate| {np.abs(vertices).max():.3g}); rescale the file")
    polygons = _polygons_from_faces(faces)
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
    _, first_index, inverse, _ = _unique_rows(vertices)
    rank = np.empty(first_index.size, np.int64)
    rank[np.argsort(first_index)] = np.arange(first_index.size)
    welded_of_input = rank[inverse]
    welded_positions = vertices[np.sort(first_index)]
    n_welded = n_input - first_index.size
    if n_welded:
        notes.append(f"welded {_plural(n_welded, 'duplicate vertex', 'duplicate vertices')} "
                     "with exactly equal positions (e.g. UV seams)")
    polygons = Polygons(welded_of_input[polygons.indices], polygons.offsets)

    # 2. Degenerate faces: fewer than 3 corners or a repeated vertex.
    n_degenerate = 0
    n_duplicate = 0
    if n_faces_given:
        sizes = np.diff(polygons.offsets)
        sorted_idx, face_id = _sorted_within_faces(polygons)
        repeated = (sorted_idx[1:] == sorted_idx[:-1]) & (face_id[1:] == face_id[:-1])
        degenerate = sizes < 3
        degenerate[face_id[1:][repeated]] = True
        # Zero area: the fan triangles of the polygon add up to (numerically) nothing, measured
        # in the unit box (areas of coordinates near 1e308 overflow, near 1e-300 underflow).
        _, tri_face, tris = _fan_triangulate(polygons)
        tri_area = _triangle_areas(_unit_box(welded_positions), tris)
        face_area = np.bincount(tri_face, weights=tri_area, minlength=sizes.size)
        degenerate |= face_area <= 0.5 * _ZERO_AREA_RTOL
        n_degenerate = int(degenerate.sum())
        # 3. Duplicate faces (same vertex set, whatever the orientation): keep the first one.
        duplicate = np.zeros(sizes.size, bool)
        for k in np.unique(sizes[~degenerate]):
            faces_k = np.flatnonzero((sizes == k) & ~degenerate)
            starts = polygons.offsets[faces_k]
            keys = sorted_idx[starts[:, None] + np.arange(k)]
            _, first, _, _ = _unique_rows(keys)
            is_dup = np.ones(faces_k.size, bool)
            is_dup[first] = False
            duplicate[faces_k[is_dup]] = True
        n_duplicate = int(duplicate.sum())
        if n_degenerate:
            notes.append(f"dropped {_plural(n_degenerate, 'degenerate face')} "
                         "(repeated vertex, fewer than 3 vertices or zero area)")
        if n_duplicate:
            notes.append(f"dropped {_plural(n_duplicate, 'duplicate face')} (same vertex set as an earlier face)")
        polygons, uv = _select_faces(polygons, ~degenerate & ~duplicate, uv)
        if polygons.offsets.size == 1:
            raise MeshError(
                f"the mesh has zero total area: all {_plural(n_faces_given, 'face')} are degenerate"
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
        notes.append(f"dropped {_plural(n_unreferenced, 'unreferenced vertex', 'unreferenced vertices')}")

    # 5. Triangulate; a zero-area fan triangle inside a valid polygon (a vertex lying on a side)
    #    is left out of the triangulation (it would carry no cotangent weight) but the polygon stays.
    corners, _, triangles = _fan_triangulate(polygons)
    tri_uv = None if uv is None else uv[corners]
    if triangles.shape[0]:
        flat = _triangle_areas(_unit_box(computational), triangles) <= 0.5 * _ZERO_AREA_RTOL
        if flat.any():
            notes.append(f"left {_plural(int(flat.sum()), 'zero-area triangle')} of polygon fans out of the triangulation")
            triangles = triangles[~flat]
            tri_uv = None if tri_uv is None else tri_uv[~flat]
    edges = _unique_rows(_polygon_edge_pairs(polygons))[0] if polygons.indices.size else np.zeros((0, 2), np.int64)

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


# --------------------------------------------------------------------------------------------
# Readers
# --------------------------------------------------------------------------------------------


def _parse_floats(text: str, what: str, path: Path) -> np.ndarray:
    try:
        return np.array(text.split(), dtype=np.float64)
    except ValueError:
        raise MeshError(f"{path}: could not parse the {what} lines as numbers") from None


def _parse_ints(text: str, what: str, path: Path) -> np.ndarray:
    try:
        return np.array(text.split(), dtype=np.int64)
    except (ValueError, OverflowError):
        raise MeshError(f"{path}: could not parse {what} as integers") from None


def _first_columns(bodies: list[str], ncols: int, minimum: int, what: str, path: Path) -> np.ndarray:
    """The first ``ncols`` numbers of each line (lines may carry extra values, e.g. colours)."""
    if not bodies:
        return np.zeros((0, ncols))
    values = _parse_floats(" ".join(bodies), what, path)
    n = len(bodies)
    for width in (ncols, ncols + 1, 2 * ncols):  # the common uniform layouts
        if values.size == width * n:
            return values.reshape(n, width)[:, :ncols]
    rows = [b.split() for b in bodies]
    short = [i for i, r in enumerate(rows) if len(r) < minimum]
    if short:
        raise MeshError(f"{path}: {what} line {short[0] + 1} has fewer than {minimum} numbers")
    padded = [(r + ["0"] * ncols)[:ncols] for r in rows]
    return _parse_floats(" ".join(" ".join(r) for r in padded), what, path).reshape(n, ncols)


def _read_text(path: Path, kind: str) -> str:
    data = path.read_bytes()
    if b"\x00" in data[:65536]:
        raise MeshError(f"{path}: binary data, not a text {kind} file")
    # latin-1 never fails; every number and keyword is ASCII anyway.
    return data.decode("latin-1")


def _read_obj(path: Path, normalize: bool, name: str) -> Mesh:
    """Our own OBJ reader: ``v``, ``vt`` and ``f`` lines, everything else ignored.

    Face tokens may be ``a``, ``a/b``, ``a/b/c`` or ``a//c``; negative indices count back
    from the last ``v`` (or ``vt``) line read so far; polygons of any size are kept. UVs are
    face-varying (per corner), as the file stores them, so UV seams survive welding.
    """
    text = _read_text(path, "OBJ")
    v_bodies: list[str] = []
    vt_bodies: list[str] = []
    f_bodies: list[str] = []
    f_v_seen: list[int] = []  # v lines before each f line, for relative (negative) indices
    f_vt_seen: list[int] = []
    for line in text.splitlines():
        head = line[:3]
        if head[:2] == "v ":
            v_bodies.append(line[2:])
        elif head[:2] == "f ":
            f_bodies.append(line[2:])
            f_v_seen.append(len(v_bodies))
            f_vt_seen.append(len(vt_bodies))
        elif head == "vt ":
            vt_bodies.append(line[3:])
        elif not head or head[0] == "#" or head == "vn ":
            continue
        else:  # leading whitespace, tabs or other keywords: the slow, general way
            parts = line.split(None, 1)
            if not parts:
                continue
            key, body = parts[0], (parts[1] if len(parts) > 1 else "")
            if key == "v":
                v_bodies.append(body)
            elif key == "vt":
                vt_bodies.append(body)
            elif key == "f":
                f_bodies.append(body)
                f_v_seen.append(len(v_bodies))
                f_vt_seen.append(len(vt_bodies))
    if not v_bodies:
        raise MeshError(f"{path}: no vertices ('v' lines) in this OBJ file")
    vertices = _first_columns(v_bodies, 3, 3, "vertex", path)
    n_v = vertices.shape[0]
    if not f_bodies:
        return mesh_from_arrays(vertices, None, name=name, normalize=normalize, n_faces_input=0)

    n_f = len(f_bodies)
    joined = " ".join(f_bodies)
    tokens = joined.split()
    # Per-line token counts without splitting every line: with single spaces as the only
    # separators a line holds (spaces + 1) tokens; every line has at least (tokens - 1) spaces,
    # so if the totals agree, every line does. Otherwise split line by line.
    sizes = np.fromiter(map(str.count, f_bodies, [" "] * n_f), dtype=np.int64, count=n_f) + 1
    if "\t" in joined or int(sizes.sum()) != len(tokens):
        sizes = np.fromiter((len(b.split()) for b in f_bodies), dtype=np.int64, count=n_f)
    n_tok = len(tokens)
    if "/" in joined:
        slashes = np.fromiter(map(str.count, tokens, ["/"] * n_tok), dtype=np.int64, count=n_tok)
    else:
        slashes = np.zeros(n_tok, np.int64)
    vt_idx = None
    if n_tok == 0:
        v_idx = np.zeros(0, np.int64)
    elif np.all(slashes == 0):
        v_idx = _parse_ints(joined, "face indices", path)
    elif np.all(slashes == 1):
        pairs = _parse_ints(joined.replace("/", " "), "face indices", path)
        if pairs.size != 2 * n_tok:
            raise MeshError(f"{path}: malformed face tokens (expected a/b)")
        v_idx, vt_idx = pairs[0::2], pairs[1::2]
    elif np.all(slashes == 2) and "//" not in joined:
        triples = _parse_ints(joined.replace("/", " "), "face indices", path)
        if triples.size != 3 * n_tok:
            raise MeshError(f"{path}: malformed face tokens (expected a/b/c)")
        v_idx, vt_idx = triples[0::3], triples[1::3]
    else:  # a//c or a mixture: per token
        if np.any(slashes > 2):
            raise MeshError(f"{path}: malformed face token {tokens[int(np.argmax(slashes > 2))]!r}")
        parts = [t.split("/") for t in tokens]
        v_idx = _parse_ints(" ".join(p[0] for p in parts), "face indices", path)
        vt_idx = _parse_ints(" ".join((p[1] if len(p) > 1 and p[1] else "0") for p in parts),
                             "texture indices", path)
        if v_idx.size != n_tok:
            raise MeshError(f"{path}: malformed face tokens")

    v_seen = np.repeat(np.asarray(f_v_seen, np.int64), sizes)
    if np.any(v_idx == 0):
        raise MeshError(f"{path}: face index 0 (OBJ indices start at 1; negative ones count back)")
    v_idx = np.where(v_idx < 0, v_seen + v_idx, v_idx - 1)
    if np.any(v_idx < 0):
        raise MeshError(f"{path}: a negative face index points before the first vertex")
    if np.any(v_idx >= n_v):
        raise MeshError(f"{path}: face index {int(v_idx.max()) + 1} is past the {n_v:,} vertices")

    corner_uvs = None
    notes: list[str] = []
    if vt_idx is not None and vt_bodies:
        uvs = _first_columns(vt_bodies, 2, 1, "texture coordinate", path)
        vt_seen = np.repeat(np.asarray(f_vt_seen, np.int64), sizes)
        vt_idx = np.where(vt_idx < 0, vt_seen + vt_idx, vt_idx - 1)  # missing (0) becomes -1
        missing = vt_idx == -1
        if np.any(vt_idx >= uvs.shape[0]) or np.any(vt_idx < -1):
            notes.append("texture indices out of range: UVs ignored")
        elif missing.all():
            pass
        elif missing.any():
            notes.append("only some face corners have texture coordinates: UVs ignored")
        else:
            corner_uvs = uvs[vt_idx]
    offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
    return mesh_from_arrays(vertices, Polygons(v_idx, offsets), corner_uvs=corner_uvs, name=name,
                            normalize=normalize, n_faces_input=n_f, warnings=notes)


def _parse_counted_rows(lines: list[str], path: Path, what: str) -> Polygons:
    """Rows ``k i_1 ... i_k [extra values]`` (OFF faces, ASCII PLY face lists) to polygons."""
    if not lines:
        return Polygons(np.zeros(0, np.int64), np.zeros(1, np.int64))
    n = len(lines)
    rows = [ln.split() for ln in lines]
    widths = np.fromiter(map(len, rows), dtype=np.int64, count=n)
    if np.all(widths == widths[0]) and widths[0] >= 1:
        values = _parse_ints(" ".join(" ".join(r) for r in rows), what, path).reshape(n, -1)
        k = values[:, 0]
        if np.all(k == k[0]) and 0 <= k[0] <= widths[0] - 1:
            k0 = int(k[0])
            return Polygons(values[:, 1:1 + k0].reshape(-1), np.arange(n + 1, dtype=np.int64) * k0)
    try:
        counts = np.array([r[0] for r in rows if r] if all(rows) else [], dtype=np.int64)
    except ValueError:
        raise MeshError(f"{path}: could not parse the vertex count of a {what[:-1]}") from None
    if counts.size != n:
        raise MeshError(f"{path}: empty {what[:-1]} line")
    if np.any(counts < 0) or np.any(counts > widths - 1):
        bad = int(np.argmax((counts < 0) | (counts > widths - 1)))
        raise MeshError(f"{path}: {what[:-1]} {bad + 1} lists fewer indices than its count {int(counts[bad])}")
    flat = _parse_ints(" ".join(" ".join(r[1:1 + c]) for r, c in zip(rows, counts.tolist())), what, path)
    return Polygons(flat, np.concatenate([[0], np.cumsum(counts)]).astype(np.int64))


def _read_off(path: Path, normalize: bool, name: str) -> Mesh:
    """Our own ASCII OFF reader (OFF, COFF, NOFF, CNOFF, STOFF headers; polygons of any size).

    The counts in the header are checked against the lines actually present before anything
    is allocated, so a header claiming 10^9 faces in a tiny file is an error, not a huge
    allocation.
    """
    text = _read_text(path, "OFF")
    # Comments run from '#' to the end of the line; blank lines carry nothing.
    lines = [ln for ln in (raw.split("#", 1)[0].strip() for raw in text.splitlines()) if ln]
    if not lines:
        raise MeshError(f"{path}: empty OFF file")
    header = lines[0].split()
    keyword = header[0]
    if not re.fullmatch(r"(ST)?C?N?4?n?OFF", keyword):
        raise MeshError(f"{path}: not an OFF file (first keyword {keyword[:20]!r})")
    if "BINARY" in (t.upper() for t in header[1:]):
        raise MeshError(f"{path}: binary OFF is not supported; convert it to ASCII OFF, OBJ or PLY")
    if keyword.startswith("4") or "4OFF" in keyword or "nOFF" in keyword:
        raise MeshError(f"{path}: {keyword} (non-3D vertices) is not supported")
    rest = header[1:]
    body_start = 1
    if len(rest) < 2:
        if len(lines) < 2:
            raise MeshError(f"{path}: OFF header has no vertex/face counts")
        rest = lines[1].split()
        body_start = 2
    try:
        n_v, n_f = int(rest[0]), int(rest[1])
    except (ValueError, IndexError):
        raise MeshError(f"{path}: could not read the vertex/face counts of the OFF header") from None
    if n_v < 0 or n_f < 0:
        raise MeshError(f"{path}: negative counts in the OFF header")
    available = len(lines) - body_start
    if n_v + n_f > available:
        raise MeshError(
            f"{path}: header claims {n_v:,} vertices and {n_f:,} faces but the file holds only "
            f"{available:,} data lines"
        )
    vertex_lines = lines[body_start:body_start + n_v]
    vertices = _first_columns(vertex_lines, 3, 3, "vertex", path)
    polygons = _parse_counted_rows(lines[body_start + n_v:body_start + n_v + n_f], path, "faces")
    if polygons.indices.size and (polygons.indices.min() < 0 or polygons.indices.max() >= n_v):
        bad = int(polygons.indices.max() if polygons.indices.max() >= n_v else polygons.indices.min())
        raise MeshError(f"{path}: face index {bad} is out of range for {n_v:,} vertices")
    extra = available - n_v - n_f
    notes = [f"{_plural(extra, 'data line')} after the {n_v:,} vertices and {n_f:,} faces the header "
             "declares; ignored"] if extra > 0 else []
    return mesh_from_arrays(vertices, polygons if n_f else None, name=name, normalize=normalize,
                            n_faces_input=n_f, warnings=notes)


_PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}


@dataclass
class _PlyElement:
    name: str
    count: int
    # (name, dtype) for scalars, (name, count dtype, item dtype) for lists
    properties: list[tuple]


def _parse_ply_header(path: Path, data: bytes) -> tuple[str, list[_PlyElement], int]:
    """Validate a PLY header; returns (format, elements, offset of the body).

    Checked before reading any body: for binary files the element counts times the minimum row
    size must fit in the bytes after the header; for ASCII the lines after the header must be
    at least as many as the rows claimed. A header claiming 10^9 vertices in a tiny file is
    therefore an error found without allocating anything.
    """
    if not data.startswith(b"ply"):
        raise MeshError(f"{path}: not a PLY file (missing 'ply' magic)")
    end = re.search(rb"end_header[ \t]*\r?\n", data[:1 << 20])
    if end is None:
        if data.rstrip().endswith(b"end_header"):
            end_offset = len(data)
        else:
            raise MeshError(f"{path}: PLY header has no end_header line")
    else:
        end_offset = end.end()
    header = data[:end_offset].decode("latin-1").splitlines()
    fmt = None
    elements: list[_PlyElement] = []
    for raw in header[1:]:
        words = raw.split()
        if not words or words[0] in ("comment", "obj_info", "end_header"):
            continue
        if words[0] == "format":
            if len(words) < 2 or words[1] not in ("ascii", "binary_little_endian", "binary_big_endian"):
                raise MeshError(f"{path}: unknown PLY format line {raw.strip()[:60]!r}")
            fmt = words[1]
        elif words[0] == "element":
            try:
                count = int(words[2])
            except (IndexError, ValueError):
                raise MeshError(f"{path}: bad PLY element line {raw.strip()[:60]!r}") from None
            if count < 0:
                raise MeshError(f"{path}: negative element count in {raw.strip()[:60]!r}")
            elements.append(_PlyElement(words[1], count, []))
        elif words[0] == "property":
            if not elements:
                raise MeshError(f"{path}: PLY property before any element")
            try:
                if words[1] == "list":
                    prop = (words[4], np.dtype(_PLY_TYPES[words[2]]), np.dtype(_PLY_TYPES[words[3]]))
                else:
                    prop = (words[2], np.dtype(_PLY_TYPES[words[1]]))
            except (IndexError, KeyError):
                raise MeshError(f"{path}: bad PLY property line {raw.strip()[:60]!r}") from None
            elements[-1].properties.append(prop)
        else:
            raise MeshError(f"{path}: unexpected PLY header line {raw.strip()[:60]!r}")
    if fmt is None:
        raise MeshError(f"{path}: PLY header has no format line")
    if fmt == "ascii":
        remaining = data[end_offset:]
        n_lines = remaining.count(b"\n") + (0 if remaining.endswith(b"\n") or not remaining else 1)
        claimed = sum(e.count for e in elements)
        if claimed > n_lines:
            raise MeshError(f"{path}: header claims {claimed:,} rows but the file holds only {n_lines:,} lines")
    else:
        available = len(data) - end_offset
        needed = 0
        for e in elements:
            row = sum(p[1].itemsize for p in e.properties)  # a list costs at least its count
            needed += e.count * row
        if needed > available:
            counts = ", ".join(f"element {e.name} {e.count:,}" for e in elements)
            raise MeshError(f"{path}: header claims {counts} (at least {needed:,} bytes) but only "
                            f"{available:,} bytes follow the header")
    return fmt, elements, end_offset


def _read_ply_binary_element(data: bytes, pos: int, e: _PlyElement, endian: str, path: Path):
    """One binary element: a structured array for scalars, and the list columns as Polygons."""
    props = [(p[0], p[1].newbyteorder(endian)) if len(p) == 2 else (p[0], p[1].newbyteorder(endian),
             p[2].newbyteorder(endian)) for p in e.properties]
    if all(len(p) == 2 for p in props):
        dtype = np.dtype([(p[0], p[1]) for p in props])
        table = np.frombuffer(data, dtype=dtype, count=e.count, offset=pos)
        return table, {}, pos + e.count * dtype.itemsize
    if e.count == 0:
        empty = Polygons(np.zeros(0, np.int64), np.zeros(1, np.int64))
        return {}, {p[0]: empty for p in props if len(p) == 3}, pos
    # With list properties, try the usual case first: every row has the same list lengths
    # (all triangles, all quads), so the element is a fixed-size record.
    fields, cursor = [], pos
    for p in props:
        if len(p) == 2:
            fields.append((p[0], p[1]))
            cursor += p[1].itemsize
        else:
            if cursor + p[1].itemsize > len(data):
                raise MeshError(f"{path}: PLY file truncated in element {e.name!r}")
            k = int(np.frombuffer(data, dtype=p[1], count=1, offset=cursor)[0])
            fields.append((p[0] + "__count", p[1]))
            fields.append((p[0], p[2], (k,)))
            cursor += p[1].itemsize + k * p[2].itemsize
    dtype = np.dtype(fields)
    if e.count == 0 or pos + e.count * dtype.itemsize <= len(data):
        table = np.frombuffer(data, dtype=dtype, count=e.count, offset=pos)
        uniform = all(np.all(table[p[0] + "__count"] == table[p[0]].shape[1]) for p in props if len(p) == 3)
        if uniform:
            lists = {p[0]: Polygons(table[p[0]].reshape(-1).astype(np.int64),
                                    np.arange(e.count + 1, dtype=np.int64) * (table[p[0]].shape[1] if e.count else 0))
                     for p in props if len(p) == 3}
            return table, lists, pos + e.count * dtype.itemsize
    # Mixed list lengths: row by row (slow, but only for mixed polygon files).
    scalars = {p[0]: [] for p in props if len(p) == 2}
    list_values = {p[0]: ([], [0]) for p in props if len(p) == 3}
    for _ in range(e.count):
        for p in props:
            size = p[1].itemsize
            if pos + size > len(data):
                raise MeshError(f"{path}: PLY file truncated in element {e.name!r}")
            value = np.frombuffer(data, dtype=p[1], count=1, offset=pos)[0]
            pos += size
            if len(p) == 2:
                scalars[p[0]].append(value)
            else:
                k = int(value)
                if k < 0 or pos + k * p[2].itemsize > len(data):
                    raise MeshError(f"{path}: PLY file truncated in element {e.name!r}")
                items, offs = list_values[p[0]]
                items.append(np.frombuffer(data, dtype=p[2], count=k, offset=pos))
                offs.append(offs[-1] + k)
                pos += k * p[2].itemsize
    table = {name: np.asarray(vals) for name, vals in scalars.items()}
    lists = {name: Polygons(np.concatenate(items).astype(np.int64) if items else np.zeros(0, np.int64),
                            np.asarray(offs, np.int64)) for name, (items, offs) in list_values.items()}
    return table, lists, pos


def _read_ply(path: Path, normalize: bool, name: str) -> Mesh:
    """PLY (ASCII, binary little/big endian) with our own reader after header validation.

    Vertex ``x, y, z`` are required; ``s, t`` / ``u, v`` / ``texture_u, texture_v`` are
    taken as per-vertex UVs (spread to the face corners); the face list is
    ``vertex_indices`` (or ``vertex_index``); other elements and properties are skipped.
    A PLY with vertices only is a point cloud.
    """
    data = path.read_bytes()
    fmt, elements, pos = _parse_ply_header(path, data)
    tables: dict[str, Any] = {}
    lists: dict[str, dict[str, Polygons]] = {}
    if fmt == "ascii":
        body = data[pos:].decode("latin-1").splitlines()
        row = 0
        for e in elements:
            rows = body[row:row + e.count]
            row += e.count
            if all(len(p) == 2 for p in e.properties):
                n_p = len(e.properties)
                values = _parse_floats(" ".join(rows), f"{e.name} values", path)
                if values.size != n_p * e.count:
                    raise MeshError(f"{path}: {e.name} rows do not have {n_p} values each")
                values = values.reshape(e.count, n_p)
                tables[e.name] = {p[0]: values[:, i] for i, p in enumerate(e.properties)}
                lists[e.name] = {}
            elif len(e.properties) == 1 or (len(e.properties[0]) == 3):
                # The usual face element: the list comes first (extra scalars after it are ignored).
                tables[e.name] = {}
                lists[e.name] = {e.properties[0][0]: _parse_counted_rows(rows, path, f"{e.name}s")}
            else:
                tables[e.name], lists[e.name] = {}, {}
        extra = sum(1 for line in body[row:] if line.strip())
        unread = f"{_plural(extra, 'data line')}" if extra else ""
    else:
        endian = "<" if fmt == "binary_little_endian" else ">"
        for e in elements:
            table, lst, pos = _read_ply_binary_element(data, pos, e, endian, path)
            tables[e.name] = table
            lists[e.name] = lst
        unread = f"{_plural(len(data) - pos, 'byte')}" if len(data) > pos else ""
    counts = ", ".join(f"{e.count:,} {e.name}" for e in elements)
    notes = [f"{unread} after the elements the header declares ({counts}); ignored"] if unread else []
    if "vertex" not in tables:
        raise MeshError(f"{path}: PLY file has no vertex element")
    vt = tables["vertex"]
    names = vt.dtype.names if isinstance(vt, np.ndarray) else tuple(vt.keys())
    if not all(c in names for c in "xyz"):
        raise MeshError(f"{path}: PLY vertex element lacks x, y, z properties")
    vertices = np.stack([np.asarray(vt[c], dtype=np.float64) for c in "xyz"], axis=1)
    if vertices.shape[0] == 0:
        raise MeshError(f"{path}: the mesh has no vertices")
    face_lists = lists.get("face", {})
    polygons = face_lists.get("vertex_indices", face_lists.get("vertex_index"))
    n_f = next((e.count for e in elements if e.name == "face"), 0)
    corner_uvs = None
    for u_name, v_name in (("s", "t"), ("u", "v"), ("texture_u", "texture_v")):
        if polygons is not None and u_name in names and v_name in names:
            per_vertex = np.stack([np.asarray(vt[u_name], np.float64), np.asarray(vt[v_name], np.float64)], axis=1)
            if polygons.indices.size and 0 <= polygons.indices.min() and polygons.indices.max() < len(per_vertex):
                corner_uvs = per_vertex[polygons.indices]
            break
    return mesh_from_arrays(vertices, polygons if n_f else None, corner_uvs=corner_uvs, name=name,
                            normalize=normalize, n_faces_input=n_f, warnings=notes)


@contextlib.contextmanager
def _quiet_readers():
    """Third-party readers warn through ``warnings``, logging or straight to stderr; the CLI
    promises one ``error:`` line, so silence them while they run."""
    logger = logging.getLogger("trimesh")
    level = logger.level
    logger.setLevel(logging.CRITICAL + 1)
    try:
        with _warnings.catch_warnings(), contextlib.redirect_stderr(io.StringIO()):
            _warnings.simplefilter("ignore")
            yield
    finally:
        logger.setLevel(level)


def _uvs_of_trimesh(tm) -> np.ndarray | None:
    uv = getattr(getattr(tm, "visual", None), "uv", None)
    if uv is None:
        return None
    uv = np.asarray(uv, dtype=np.float64)
    if uv.ndim != 2 or uv.shape[0] != len(tm.vertices) or uv.shape[1] < 2 or len(tm.faces) == 0:
        return None
    return uv[:, :2][np.asarray(tm.faces)]  # per vertex -> per corner


def _mesh_from_trimesh(tm, normalize: bool, name: str, where: str = "trimesh object") -> Mesh:
    vertices = np.asarray(tm.vertices, dtype=np.float64).reshape(-1, 3)
    faces = np.asarray(tm.faces, dtype=np.int64).reshape(-1, 3)
    if vertices.shape[0] == 0:
        raise MeshError(f"{where}: the mesh has no vertices")
    return mesh_from_arrays(vertices, faces if faces.size else None, corner_uvs=_uvs_of_trimesh(tm),
                            name=name, normalize=normalize)


def _read_stl(path: Path, normalize: bool, name: str) -> Mesh:
    """STL through trimesh (``process=False``), after checking a binary STL's size.

    A binary STL is 84 + 50 n bytes for the n triangles its header claims; a header claiming
    more than the file holds is an error found before anything is allocated.
    """
    size = path.stat().st_size
    with path.open("rb") as fh:
        head = fh.read(84)
    if size == 0:
        raise MeshError(f"{path}: empty file")
    is_binary = False
    if size >= 84:
        (n_tri,) = struct.unpack("<I", head[80:84])
        is_binary = 84 + 50 * n_tri == size
        if not is_binary and not head.lstrip().lower().startswith(b"solid"):
            raise MeshError(f"{path}: binary STL header claims {n_tri:,} triangles "
                            f"({84 + 50 * n_tri:,} bytes) but the file has {size:,} bytes")
    elif not head.lstrip().lower().startswith(b"solid"):
        raise MeshError(f"{path}: too short for a binary STL and not an ASCII STL")
    if not is_binary:
        text = path.read_bytes()
        if b"\x00" in text[:65536] or b"facet" not in text:
            raise MeshError(f"{path}: not a valid ASCII STL file (no facets)")
    tm = _trimesh_load(path, file_type="stl")
    mesh = _mesh_from_trimesh(tm, normalize, name, where=str(path))
    # STL has no shared vertices: every triangle lists its own three corners
    mesh.warnings = [note.replace("(e.g. UV seams)", "(STL stores each triangle's corners apart)")
                     for note in mesh.warnings]
    return mesh


def _trimesh_load(path: Path, **kwargs):
    import trimesh

    try:
        with _quiet_readers():
            tm = trimesh.load(str(path), force="mesh", process=False, **kwargs)
    except MeshError:
        raise
    except Exception as exc:  # reader internals vary; the user needs one line
        detail = str(exc).splitlines()[0][:120] if str(exc) else type(exc).__name__
        raise MeshError(f"{path}: could not read the file ({detail})") from None
    if not isinstance(tm, trimesh.Trimesh):
        raise MeshError(f"{path}: the file holds no triangle mesh")
    return tm


def _read_gltf(path: Path, normalize: bool, name: str) -> Mesh:
    """glTF / GLB through trimesh (``force='mesh'``, ``process=False``), UVs from ``visual.uv``."""
    tm = _trimesh_load(path)
    return _mesh_from_trimesh(tm, normalize, name, where=str(path))


_READERS = {".obj": _read_obj, ".off": _read_off, ".ply": _read_ply, ".stl": _read_stl,
            ".glb": _read_gltf, ".gltf": _read_gltf}


def normalization(positions: np.ndarray) -> tuple[np.ndarray, float]:
    """docs/paper.md#frame: the bounding-box centre and the longest side (1 for a single point)."""
    lo, hi = positions.min(axis=0), positions.max(axis=0)
    longest = float(np.max(hi - lo))
    return 0.5 * (lo + hi), (longest if longest > 0 else 1.0)


def load_mesh(source: Any, *, normalize: bool = True, name: str | None = None) -> Mesh:
    """Load a mesh as the computational mesh of docs/paper.md#computational-mesh.

    ``source`` is a path (``.obj``, ``.off``, ``.ply``, ``.stl``, ``.glb``, ``.gltf``), a
    ``trimesh.Trimesh``, or ``"builtin:NAME"`` for a shape generated in code (see
    :data:`BUILTIN_SHAPES`; ``builtin:blob`` is the default demo shape).

    Every problem the user can cause (missing file, a folder, unsupported extension, corrupt
    or truncated data, no vertices, NaN/inf coordinates, face indices out of range, zero total
    area) raises :class:`MeshError` with one line naming the file and the problem.
    """
    trimesh = sys.modules.get("trimesh")  # a Trimesh object means trimesh is imported (a 1-3 s import)
    if trimesh is not None and isinstance(source, trimesh.Trimesh):
        return _mesh_from_trimesh(source, normalize, name or "trimesh")
    if isinstance(source, Mesh):
        raise MeshError("load_mesh got a Mesh already; pass the file path or use it directly")
    if isinstance(source, str) and source.startswith("builtin:"):
        shape = source[len("builtin:"):]
        if shape not in BUILTIN_SHAPES:
            raise MeshError(f"unknown built-in shape {shape!r}; choose one of: "
                            + ", ".join(f"builtin:{k}" for k in BUILTIN_SHAPES))
        mesh = BUILTIN_SHAPES[shape](normalize=normalize)
        mesh.name = name or shape
        return mesh
    if not isinstance(source, (str, os.PathLike)):
        raise MeshError(f"cannot load a mesh from a {type(source).__name__}; give a file path, "
                        "a trimesh.Trimesh or 'builtin:NAME'")
    path = Path(source)
    if not path.exists():
        raise MeshError(f"{path}: no such file")
    if path.is_dir():
        raise MeshError(f"{path}: is a directory, not a mesh file")
    ext = path.suffix.lower()
    if ext not in _READERS:
        raise MeshError(f"{path}: unsupported file type {ext or '(no extension)'!r}; "
                        f"supported: {', '.join(SUPPORTED_EXTENSIONS)}")
    try:
        size = path.stat().st_size
    except OSError as exc:
        raise MeshError(f"{path}: could not read the file ({type(exc).__name__}: {exc})") from None
    if size == 0:
        raise MeshError(f"{path}: empty file")
    require(load_estimate(ext, size), f"loading {path} ({size / 2**20:,.0f} MiB)")
    try:
        return _READERS[ext](path, normalize, name or path.stem)
    except MeshError as exc:
        message = str(exc)
        if not message.startswith(str(path)):
            message = f"{path}: {message}"
        raise MeshError(message) from None
    except (OSError, MemoryError) as exc:
        raise MeshError(f"{path}: could not read the file ({type(exc).__name__}: {exc})") from None
    except Exception as exc:  # a reader bug must still reach the user as one line
        raise MeshError(f"{path}: could not read the file ({type(exc).__name__}: "
                        f"{str(exc).splitlines()[0][:120] if str(exc) else ''})") from None


# --------------------------------------------------------------------------------------------
# Report
# --------------------------------------------------------------------------------------------


def mesh_report(mesh: Mesh) -> dict:
    """Counts and topology of the computational mesh, as plain JSON-serializable values.

    ``genus`` comes from the Euler characteristic summed over the components,
    ``V - E + F = 2C - 2g - B`` (F counts polygons, E polygon edges, B boundary loops); it is
    None for point clouds or when that formula gives no non-negative integer (non-manifold
    meshes).
    """
    n_v = mesh.n_vertices
    n_e = mesh.n_edges
    n_f = mesh.n_faces
    if mesh.is_point_cloud or n_e == 0:
        n_components, n_loops, n_nonmanifold, genus = n_v, 0, 0, None
    else:
        i, j = mesh.edges[:, 0], mesh.edges[:, 1]
        graph = sp.coo_matrix((np.ones(n_e), (i, j)), shape=(n_v, n_v)).tocsr()
        n_components = int(csgraph.connected_components(graph, directed=False)[0])
        pairs = _polygon_edge_pairs(mesh.polygons)
        uses = _unique_rows(pairs)[3]  # same (lexicographic) order as mesh.edges
        boundary = mesh.edges[uses == 1]
        n_nonmanifold = int((uses > 2).sum())
        if boundary.shape[0]:
            bgraph = sp.coo_matrix((np.ones(boundary.shape[0]), (boundary[:, 0], boundary[:, 1])),
                                   shape=(n_v, n_v)).tocsr()
            n_bcomp = csgraph.connected_components(bgraph, directed=False)[0]
            on_boundary = np.zeros(n_v, bool)
            on_boundary[boundary.reshape(-1)] = True
            # Vertices off the boundary are singleton components of that graph: not loops.
            n_loops = int(n_bcomp - (n_v - on_boundary.sum()))
        else:
            n_loops = 0
        chi = n_v - n_e + n_f
        twice_genus = 2 * n_components - n_loops - chi
        genus = twice_genus // 2 if twice_genus >= 0 and twice_genus % 2 == 0 else None
    vin = mesh.vertices_input_frame()
    return {
        "name": mesh.name,
        "n_vertices": int(n_v),
        "n_vertices_input": int(mesh.n_input_vertices),
        "n_faces": int(n_f),
        "n_faces_input": int(mesh.n_faces_input),
        "n_triangles": int(mesh.n_triangles),
        "n_edges": int(n_e),
        "n_components": int(n_components),
        "n_boundary_loops": int(n_loops),
        "n_nonmanifold_edges": int(n_nonmanifold),
        "genus": None if genus is None else int(genus),
        "n_unreferenced_vertices_dropped": int(mesh.n_unreferenced_vertices_dropped),
        "n_welded_vertices": int(mesh.n_welded_vertices),
        "n_degenerate_faces_dropped": int(mesh.n_degenerate_faces_dropped),
        "n_duplicate_faces_dropped": int(mesh.n_duplicate_faces_dropped),
        "is_point_cloud": bool(mesh.is_point_cloud),
        "all_triangles": bool(mesh.is_all_triangles) if n_f else None,
        "has_uvs": mesh.corner_uvs is not None,
        "surface_area": float(mesh.triangle_areas().sum()),
        "bbox_input": {"min": [float(x) for x in vin.min(axis=0)], "max": [float(x) for x in vin.max(axis=0)]},
        "center": [float(x) for x in mesh.center],
        "scale": float(mesh.scale),
    }


# --------------------------------------------------------------------------------------------
# Built-in shapes (generated in code: tests and demos need no download)
# --------------------------------------------------------------------------------------------


def _grid_quads(n_u: int, n_v: int, wrap_u: bool, wrap_v: bool) -> np.ndarray:
    """Quads (a, b, c, d) of an n_u x n_v vertex grid, vertex (i, j) = i * n_v + j."""
    iu = np.arange(n_u if wrap_u else n_u - 1)
    iv = np.arange(n_v if wrap_v else n_v - 1)
    i, j = np.meshgrid(iu, iv, indexing="ij")
    i, j = i.reshape(-1), j.reshape(-1)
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
    """Icosphere (trimesh.creation): genus 0, no boundary; 642 vertices at 3 subdivisions."""
    import trimesh

    ico = trimesh.creation.icosphere(subdivisions=subdivisions)
    return mesh_from_arrays(ico.vertices, ico.faces, name="sphere", normalize=normalize)


def make_torus(n_major: int = 32, n_minor: int = 16, *, normalize: bool = True) -> Mesh:
    """Triangulated torus (radii 1 and 0.4): genus 1, no boundary, n_major * n_minor vertices."""
    if n_major < 3 or n_minor < 3:
        raise MeshError("a torus needs n_major, n_minor >= 3")
    quads = _grid_quads(n_major, n_minor, True, True)
    return mesh_from_arrays(_torus_vertices(n_major, n_minor), _split_quads(quads), name="torus",
                            normalize=normalize)


def make_quad_torus(n_major: int = 24, n_minor: int = 12, *, normalize: bool = True) -> Mesh:
    """All-quad torus: genus 1; its polygon edges have no diagonals (docs/paper.md#computational-mesh)."""
    if n_major < 3 or n_minor < 3:
        raise MeshError("a torus needs n_major, n_minor >= 3")
    return mesh_from_arrays(_torus_vertices(n_major, n_minor), _grid_quads(n_major, n_minor, True, True),
                            name="quad_torus", normalize=normalize)


def make_grid(n: int = 16, m: int = 16, *, normalize: bool = True) -> Mesh:
    """Flat triangulated unit square with ``n x m`` vertices: a disc (one boundary loop)."""
    if n < 2 or m < 2:
        raise MeshError("a grid needs n, m >= 2")
    x, y = np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, m), indexing="ij")
    vertices = np.stack([x.reshape(-1), y.reshape(-1), np.zeros(n * m)], axis=1)
    return mesh_from_arrays(vertices, _split_quads(_grid_quads(n, m, False, False)), name="grid",
                            normalize=normalize)


def make_blob(subdivisions: int = 4, *, normalize: bool = True) -> Mesh:
    """The default demo shape (``builtin:blob``): a bumpy ellipsoid, 2,562 vertices.

    An icosphere has icosahedral symmetry and hence many repeated Laplacian eigenvalues, which
    makes eigenvector comparisons ill-posed; stretching it into an ellipsoid with unequal axes
    and adding a few smooth Gaussian bumps at asymmetric places gives a simple spectrum.
    """
    import trimesh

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


BUILTIN_SHAPES = {
    "blob": make_blob,
    "sphere": make_sphere,
    "torus": make_torus,
    "grid": make_grid,
    "quad_torus": make_quad_torus,
}
DEFAULT_BUILTIN = "builtin:blob"


# --------------------------------------------------------------------------------------------
# Writers (atomic: a failure never leaves a partial file)
# --------------------------------------------------------------------------------------------


def write_obj(path: str | os.PathLike, vertices: np.ndarray, faces: Any) -> Path:
    """Write an OBJ with ``v`` and ``f`` lines (1-based); faces as an (m, k) array, a list of
    index sequences or the mesh's :class:`Polygons` (quads stay quads). Vertices as given."""
    path = Path(path)
    vertices = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    polygons = _polygons_from_faces(faces)
    sizes = np.diff(polygons.offsets)
    with atomic_write(path, "w") as fh:
        fh.write(f"# written by ggconv: {vertices.shape[0]} vertices, {sizes.size} faces\n")
        np.savetxt(fh, vertices, fmt="v %.17g %.17g %.17g")
        for k in np.unique(sizes):
            # Faces of one size go out together; the order changes only for mixed-size meshes.
            rows = np.flatnonzero(sizes == k)
            block = polygons.indices[polygons.offsets[rows][:, None] + np.arange(k)] + 1
            np.savetxt(fh, block, fmt="f" + " %d" * int(k))
    return path


def _sanitize_field_names(names: list[str]) -> list[str]:
    out: list[str] = []
    taken = {"x", "y", "z"}
    for raw in names:
        base = re.sub(r"[^A-Za-z0-9_]", "_", str(raw)) or "field"
        if base[0].isdigit():
            base = "f_" + base
        candidate, k = base, 2
        while candidate in taken:
            candidate, k = f"{base}_{k}", k + 1
        taken.add(candidate)
        out.append(candidate)
    return out


def write_ply(path: str | os.PathLike, vertices: np.ndarray, faces: Any = None,
              fields: dict[str, np.ndarray] | None = None) -> Path:
    """Binary little-endian PLY: ``double x, y, z``, one ``float NAME`` per scalar field
    (names sanitized to ``[A-Za-z0-9_]``; an (n_v, k) field becomes NAME_0 .. NAME_k-1), and a
    ``list uchar int vertex_indices`` face element (polygons kept). Opens in trimesh, meshio,
    MeshLab."""
    path = Path(path)
    vertices = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    n_v = vertices.shape[0]
    columns: list[tuple[str, np.ndarray]] = []
    for key, values in (fields or {}).items():
        values = np.asarray(values, dtype=np.float64)
        if values.shape[0] != n_v or values.ndim > 2:
            raise ValueError(f"field {key!r} has shape {values.shape}, expected ({n_v},) or ({n_v}, k)")
        if values.ndim == 1:
            columns.append((key, values))
        else:
            columns.extend((f"{key}_{c}", values[:, c]) for c in range(values.shape[1]))
    names = _sanitize_field_names([c[0] for c in columns])
    vertex_dtype = np.dtype([("x", "<f8"), ("y", "<f8"), ("z", "<f8")] + [(nm, "<f4") for nm in names])
    table = np.empty(n_v, dtype=vertex_dtype)
    table["x"], table["y"], table["z"] = vertices.T
    for nm, (_, values) in zip(names, columns):
        table[nm] = values
    polygons = _polygons_from_faces(faces)
    sizes = np.diff(polygons.offsets)
    if np.any(sizes > 255):
        raise ValueError("PLY faces are written with a uchar vertex count: at most 255 corners")
    # Face rows are a uchar count then int32 indices: the count of face f sits at byte
    # 4 * offsets[f] + f and the bytes of corner c at 4 * c + face(c) + 1 (vectorized packing).
    n_f, n_c = sizes.size, polygons.indices.size
    face_bytes = np.empty(n_f + 4 * n_c, dtype=np.uint8)
    face_bytes[4 * polygons.offsets[:-1] + np.arange(n_f)] = sizes.astype(np.uint8)
    corner_face = np.repeat(np.arange(n_f), sizes)
    starts = 4 * np.arange(n_c) + corner_face + 1
    face_bytes[(starts[:, None] + np.arange(4)).reshape(-1)] = polygons.indices.astype("<i4").view(np.uint8)
    header = ["ply", "format binary_little_endian 1.0", "comment written by ggconv",
              f"element vertex {n_v}", "property double x", "property double y", "property double z"]
    header += [f"property float {nm}" for nm in names]
    header += [f"element face {n_f}", "property list uchar int vertex_indices", "end_header"]
    with atomic_write(path, "wb") as fh:
        fh.write(("\n".join(header) + "\n").encode("ascii"))
        fh.write(table.tobytes())
        fh.write(face_bytes.tobytes())
    return path


def save_vertex_arrays(directory: str | os.PathLike, stem: str, array: np.ndarray, mesh: Mesh) -> tuple[Path, Path]:
    """Write ``stem.npy`` (an array over the computational vertices) and ``vertex_map.npy``
    beside it (docs/paper.md#computational-mesh: the way back to the file's vertex order; -1 = dropped).

    ``array[mesh.vertex_map[i]]`` is the value of file vertex ``i`` where the map is >= 0.
    """
    directory = Path(directory)
    array = np.asarray(array)
    if array.ndim == 0 or array.shape[0] != mesh.n_vertices:
        raise ValueError(f"array has {array.shape[0] if array.ndim else 0} rows, the mesh {mesh.n_vertices} vertices")
    out = directory / f"{stem}.npy"
    map_path = directory / "vertex_map.npy"
    with atomic_write(out, "wb") as fh:
        np.save(fh, array)
    with atomic_write(map_path, "wb") as fh:
        np.save(fh, mesh.vertex_map)
    return out, map_path

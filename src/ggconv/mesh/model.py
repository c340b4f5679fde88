"""The computational mesh (docs/paper.md#computational-mesh) as a dataclass, the normalization of
docs/paper.md#frame, and ``.npy`` arrays over its vertices written with the map back to the file."""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .._files import atomic_write
from ..errors import MeshError
from .geometry import face_areas
from .polygons import Polygons
from .write import write_obj, write_ply


@dataclass
class Mesh:
    """The computational mesh of docs/paper.md#computational-mesh, with the way back to the file.

    Built by :func:`~ggconv.mesh.mesh_from_arrays` (every reader and :func:`~ggconv.mesh.load_mesh`
    end there); the fields below are its constructor's arguments, in this order.

    Attributes:
        vertices: (n_v, 3) float64 computational vertices (UV-seam duplicates welded by position,
            unreferenced vertices dropped), in the normalized frame of docs/paper.md#frame:
            ``(v - center) / scale``. They keep the file's order (first occurrence of each welded
            position).
        triangles: (n_t, 3) int64 triangulation of the polygon faces over the computational
            vertices (degenerate and duplicate faces dropped). Empty (0, 3) for a point cloud.
        polygon_indices: int64 corner indices of the polygon faces (kept as in the file: quads
            stay quads), CSR-like: face ``f`` is
            ``polygon_indices[polygon_offsets[f]:polygon_offsets[f + 1]]``.
        polygon_offsets: (n_faces + 1,) int64 offsets of the faces into ``polygon_indices``.
        edges: (n_e, 2) int64 unique undirected edges of the polygon graph (``i < j``), sorted:
            quad diagonals are not edges.
        vertex_map: (n_input,) int64 map file vertex -> computational vertex, -1 where the vertex
            was dropped.
        center: (3,) the normalization's centre: ``vertices = (input_position - center) / scale``.
        scale: the normalization's scale (the bounding box's longest side; 1 without
            normalization).
        corner_uvs: (n_t, 3, 2) float64 texture coordinates at each triangle corner (face-varying,
            so seams survive welding), or None (the default) when the file has none.
        name: the mesh's name (the file's stem, the built-in shape's name; default ``"mesh"``).
        n_faces_input: the face count of the file, before repair (default 0).
        warnings: human-readable notes on what was repaired (welded, dropped); stored, not
            emitted: the CLI prints them. Empty by default.
        n_welded_vertices: how many file vertices were welded into an earlier one (default 0).
        n_unreferenced_vertices_dropped: how many vertices no face references were dropped
            (default 0).
        n_degenerate_faces_dropped: how many degenerate faces were dropped (default 0).
        n_duplicate_faces_dropped: how many duplicate faces were dropped (default 0).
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
        """Number of computational vertices, n_v (the rows of ``vertices``)."""
        return int(self.vertices.shape[0])

    @property
    def n_input_vertices(self) -> int:
        """Number of vertices in the file (the length of ``vertex_map``)."""
        return int(self.vertex_map.shape[0])

    @property
    def n_faces(self) -> int:
        """Number of polygon faces after repair (a quad counts once)."""
        return int(self.polygon_offsets.shape[0] - 1)

    @property
    def n_triangles(self) -> int:
        """Number of triangles of the triangulation (0 for a point cloud)."""
        return int(self.triangles.shape[0])

    @property
    def n_edges(self) -> int:
        """Number of unique undirected edges of the polygon graph."""
        return int(self.edges.shape[0])

    @property
    def is_point_cloud(self) -> bool:
        """Whether the mesh has no triangles (vertices only)."""
        return self.triangles.shape[0] == 0

    @property
    def polygon_sizes(self) -> np.ndarray:
        """The corner count of each polygon face, (n_faces,) int64."""
        return np.diff(self.polygon_offsets)

    @property
    def polygons(self) -> Polygons:
        """The polygon faces as :class:`~ggconv.mesh.Polygons` (``polygon_indices``, ``polygon_offsets``)."""
        return Polygons(self.polygon_indices, self.polygon_offsets)

    @property
    def is_all_triangles(self) -> bool:
        """Whether every polygon face is a triangle (also True for a mesh without faces)."""
        return bool(np.all(self.polygon_sizes == 3))

    def to_input_frame(self, positions: np.ndarray) -> np.ndarray:
        """Map positions from the normalized frame back to the file's frame.

        Args:
            positions: (..., 3) positions in this mesh's normalized frame (docs/paper.md#frame).

        Returns:
            The float64 positions ``positions * scale + center``.
        """
        return np.asarray(positions, dtype=np.float64) * self.scale + self.center

    def to_normalized_frame(self, positions: np.ndarray) -> np.ndarray:
        """Map positions from the file's frame into this mesh's normalized frame (docs/paper.md#frame).

        Args:
            positions: (..., 3) positions in the file's frame.

        Returns:
            The float64 positions ``(positions - center) / scale``.
        """
        return (np.asarray(positions, dtype=np.float64) - self.center) / self.scale

    def vertices_input_frame(self) -> np.ndarray:
        """The computational vertices in the file's frame.

        Returns:
            The (n_v, 3) float64 positions :meth:`to_input_frame` gives for ``vertices``.
        """
        return self.to_input_frame(self.vertices)

    def with_positions(self, positions: np.ndarray) -> Mesh:
        """The same mesh (faces, vertex order, texture) at other vertex positions.

        The positions are given in the file's frame and normalized in their own frame — what
        :func:`load_mesh` returns for a file with these positions (a noisy copy, a deformed pose).

        Args:
            positions: (n_v, 3) positions of the computational vertices, in the file's frame.

        Returns:
            A new :class:`Mesh` with these vertices, its own ``center`` and ``scale``, and a copy of
            the warnings; every other field is shared with this mesh.

        Raises:
            MeshError: ``positions`` is not of the shape of ``vertices``, or not finite.
        """
        positions = np.asarray(positions, dtype=np.float64)
        if positions.shape != self.vertices.shape:
            raise MeshError(
                f"expected {self.vertices.shape[0]} positions of 3 coordinates, got shape {positions.shape}"
            )
        if not np.all(np.isfinite(positions)):
            raise MeshError("vertex positions must be finite")
        center, scale = normalization(positions)
        return dataclasses.replace(
            self,
            vertices=(positions - center) / scale,
            center=center,
            scale=scale,
            warnings=list(self.warnings),
        )

    def triangle_areas(self) -> np.ndarray:
        """The areas of the triangles, in the normalized frame.

        Returns:
            The (n_t,) float64 areas (:func:`~ggconv.mesh.geometry.face_areas`).
        """
        return face_areas(self.vertices, self.triangles)

    def to_trimesh(self, input_frame: bool = False):
        """A ``trimesh.Trimesh`` of the triangulation (``process=False``: nothing is merged).

        UVs are not carried over: trimesh stores them per vertex, ours are per corner.

        Args:
            input_frame: give the vertices in the file's frame; by default (``False``) in the
                normalized frame.

        Returns:
            (trimesh.Trimesh): A new mesh on copies of the vertices and triangles.
        """
        import trimesh  # lazy: a ~1 s import that only this conversion needs, not every command's start

        vertices = self.vertices_input_frame() if input_frame else self.vertices
        return trimesh.Trimesh(vertices=vertices.copy(), faces=self.triangles.copy(), process=False)

    def write(self, path: str | os.PathLike, fields: dict[str, np.ndarray] | None = None) -> Path:
        """Write the mesh in the file's frame: OBJ or PLY, chosen by the extension of ``path``.

        OBJ keeps the polygons (:func:`~ggconv.mesh.write_obj`); PLY keeps them too and can carry
        per-vertex scalar fields (:func:`~ggconv.mesh.write_ply`). The file is written atomically.

        Args:
            path: the file to write, ending in ``.obj`` or ``.ply`` (any case).
            fields: per-vertex values by name for a PLY file, each (n_v,) or (n_v, k) over the
                computational vertices; None (the default) or empty writes the geometry alone.

        Returns:
            ``path`` as a :class:`~pathlib.Path`.

        Raises:
            MeshError: ``fields`` are given for an ``.obj`` file, or the extension is neither
                ``.obj`` nor ``.ply``.
            ValueError: from :func:`~ggconv.mesh.write_ply`: a field is not (n_v,) or (n_v, k),
                or a face has more than 255 corners.
        """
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


def normalization(positions: np.ndarray) -> tuple[np.ndarray, float]:
    """The normalization of docs/paper.md#frame: the bounding-box centre and the longest side.

    Args:
        positions: (n, 3) positions, at least one row.

    Returns:
        The centre (3,) of the bounding box, and its longest side as a float (1 where the box
        has no extent, e.g. a single point).
    """
    lo, hi = positions.min(axis=0), positions.max(axis=0)
    longest = float(np.max(hi - lo))
    return 0.5 * (lo + hi), (longest if longest > 0 else 1.0)


def save_vertex_arrays(
    directory: str | os.PathLike, stem: str, array: np.ndarray, mesh: Mesh
) -> tuple[Path, Path]:
    """Write ``stem.npy`` (an array over the computational vertices) and ``vertex_map.npy`` beside it.

    ``vertex_map.npy`` is docs/paper.md#computational-mesh's way back to the file's vertex order
    (-1 = dropped): ``array[mesh.vertex_map[i]]`` is the value of file vertex ``i`` where the map is
    >= 0. Both files are written atomically.

    Args:
        directory: the folder to write into.
        stem: the name of the array's file, without ``.npy``.
        array: the values, one row per computational vertex (shape (n_v, ...)).
        mesh: the mesh the rows belong to; its ``vertex_map`` is written.

    Returns:
        The paths of ``stem.npy`` and of ``vertex_map.npy``.

    Raises:
        ValueError: ``array`` is a scalar or its row count is not the mesh's vertex count.
    """
    directory = Path(directory)
    array = np.asarray(array)
    if array.ndim == 0 or array.shape[0] != mesh.n_vertices:
        raise ValueError(
            f"array has {array.shape[0] if array.ndim else 0} rows, the mesh {mesh.n_vertices} vertices"
        )
    out = directory / f"{stem}.npy"
    map_path = directory / "vertex_map.npy"
    with atomic_write(out, "wb") as fh:
        np.save(fh, array)
    with atomic_write(map_path, "wb") as fh:
        np.save(fh, mesh.vertex_map)
    return out, map_path

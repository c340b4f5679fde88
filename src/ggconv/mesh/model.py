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

    def with_positions(self, positions: np.ndarray) -> Mesh:
        """The same mesh (faces, vertex order, texture) at other vertex positions, given in the
        file's frame and normalized in their own frame — what :func:`load_mesh` returns for a file
        with these positions (a noisy copy, a deformed pose)."""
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
        return face_areas(self.vertices, self.triangles)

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


def normalization(positions: np.ndarray) -> tuple[np.ndarray, float]:
    """docs/paper.md#frame: the bounding-box centre and the longest side (1 for a single point)."""
    lo, hi = positions.min(axis=0), positions.max(axis=0)
    longest = float(np.max(hi - lo))
    return 0.5 * (lo + hi), (longest if longest > 0 else 1.0)


def save_vertex_arrays(
    directory: str | os.PathLike, stem: str, array: np.ndarray, mesh: Mesh
) -> tuple[Path, Path]:
    """Write ``stem.npy`` (an array over the computational vertices) and ``vertex_map.npy``
    beside it (docs/paper.md#computational-mesh: the way back to the file's vertex order; -1 = dropped).

    ``array[mesh.vertex_map[i]]`` is the value of file vertex ``i`` where the map is >= 0.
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

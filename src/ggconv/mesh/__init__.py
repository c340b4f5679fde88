"""Meshes: loading, welding into the computational mesh, normalization, writing.

Every reader (OBJ, OFF, PLY, STL, glTF, a ``trimesh.Trimesh``, the built-in shapes) produces
plain arrays and goes through :func:`mesh_from_arrays`, which builds the *computational mesh*
of docs/paper.md#computational-mesh (welded, unreferenced vertices and degenerate/duplicate faces dropped, the
map back to the file kept) in the normalized frame of docs/paper.md#frame. Quads and polygons are
kept as polygons (their edges form the graph) and fan-triangulated for the cotangent weights
(docs/paper.md#computational-mesh).

Anything a user can get wrong in a file raises :class:`~ggconv.errors.MeshError` with one
specific line; reader exceptions are wrapped, never shown as tracebacks.

Modules: ``model`` (:class:`Mesh`, the normalization), ``polygons`` (polygon faces in CSR form),
``weld`` (:func:`mesh_from_arrays`), ``geometry`` (triangle areas, face and vertex normals),
``load`` (:func:`load_mesh`), one reader per format (``obj``, ``off``, ``ply``; ``trimesh_io`` for
STL, glTF and ``trimesh.Trimesh`` objects) with ``text_parsing`` shared by the text formats,
``shapes`` (the built-ins), ``report`` (:func:`mesh_report`) and ``write`` (the writers).
"""

from .load import SUPPORTED_EXTENSIONS, load_mesh
from .model import Mesh, save_vertex_arrays
from .polygons import Polygons
from .report import mesh_report
from .shapes import (
    BUILTIN_SHAPES,
    DEFAULT_BUILTIN,
    make_blob,
    make_grid,
    make_quad_torus,
    make_sphere,
    make_torus,
)
from .weld import mesh_from_arrays
from .write import write_obj, write_ply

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

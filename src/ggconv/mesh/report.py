"""The topology report of ``ggconv info``: counts, components, boundary loops, genus."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse import csgraph

from .model import Mesh
from .polygons import polygon_edge_pairs, unique_rows


def mesh_report(mesh: Mesh) -> dict:
    """Counts and topology of the computational mesh, as plain JSON-serializable values.

    ``genus`` comes from the Euler characteristic summed over the components,
    ``V - E + F = 2C - 2g - B`` (F counts polygons, E polygon edges, B boundary loops); it is
    None for point clouds or when that formula gives no non-negative integer (non-manifold
    meshes).

    Args:
        mesh: the mesh to describe.

    Returns:
        The report of ``ggconv info``: the name; the vertex, face, triangle and edge counts (and
        the file's); ``n_components``, ``n_boundary_loops``, ``n_nonmanifold_edges`` (used by more
        than two faces) and ``genus``; the repair counts; ``is_point_cloud``, ``all_triangles``
        (None without faces), ``has_uvs``; ``surface_area`` (normalized frame); ``bbox_input``
        (the file frame's ``min`` and ``max``), ``center`` and ``scale``. A point cloud (or a
        mesh without edges) counts each vertex as a component.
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
        pairs = polygon_edge_pairs(mesh.polygons)
        uses = unique_rows(pairs)[3]  # same (lexicographic) order as mesh.edges
        boundary = mesh.edges[uses == 1]
        n_nonmanifold = int((uses > 2).sum())
        if boundary.shape[0]:
            bgraph = sp.coo_matrix(
                (np.ones(boundary.shape[0]), (boundary[:, 0], boundary[:, 1])), shape=(n_v, n_v)
            ).tocsr()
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
        "bbox_input": {
            "min": [float(x) for x in vin.min(axis=0)],
            "max": [float(x) for x in vin.max(axis=0)],
        },
        "center": [float(x) for x in mesh.center],
        "scale": float(mesh.scale),
    }

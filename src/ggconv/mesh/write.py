"""Writers (atomic: a failure never leaves a partial file): OBJ, and binary PLY with per-vertex fields."""

from __future__ import annotations

import os
import re
from pathlib import Path
from typing import Any

import numpy as np

from .._files import atomic_write
from .polygons import polygons_from_faces


def write_obj(path: str | os.PathLike, vertices: np.ndarray, faces: Any) -> Path:
    """Write an OBJ with ``v`` and ``f`` lines (1-based), atomically.

    Faces of one size go out together, so the face order changes only for mixed-size meshes.

    Args:
        path: the file to write.
        vertices: (n_v, 3) positions, written as given (17 significant digits).
        faces: an (m, k) array, a list of index sequences or the mesh's :class:`Polygons` (quads
            stay quads); None writes the vertices alone.

    Returns:
        ``path`` as a :class:`~pathlib.Path`.

    Raises:
        MeshError: ``faces`` cannot be read as polygons (:func:`polygons_from_faces`).
    """
    path = Path(path)
    vertices = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    polygons = polygons_from_faces(faces)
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


def write_ply(
    path: str | os.PathLike,
    vertices: np.ndarray,
    faces: Any = None,
    fields: dict[str, np.ndarray] | None = None,
) -> Path:
    """Binary little-endian PLY with per-vertex scalar fields, written atomically.

    The vertex element holds ``double x, y, z`` and one ``float NAME`` per scalar field (names
    sanitized to ``[A-Za-z0-9_]``, made unique, prefixed ``f_`` where they start with a digit; an
    (n_v, k) field becomes NAME_0 .. NAME_k-1); the face element is a ``list uchar int
    vertex_indices`` (polygons kept). Opens in trimesh, meshio, MeshLab.

    Args:
        path: the file to write.
        vertices: (n_v, 3) positions, written as given.
        faces: an (m, k) array, a list of index sequences or :class:`Polygons`; None (the
            default) writes an empty face element.
        fields: per-vertex values by name, each (n_v,) or (n_v, k); None (the default): none.

    Returns:
        ``path`` as a :class:`~pathlib.Path`.

    Raises:
        ValueError: a field is not (n_v,) or (n_v, k), or a face has more than 255 corners.
        MeshError: ``faces`` cannot be read as polygons (:func:`polygons_from_faces`).
    """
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
    polygons = polygons_from_faces(faces)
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
    header = [
        "ply",
        "format binary_little_endian 1.0",
        "comment written by ggconv",
        f"element vertex {n_v}",
        "property double x",
        "property double y",
        "property double z",
    ]
    header += [f"property float {nm}" for nm in names]
    header += [f"element face {n_f}", "property list uchar int vertex_indices", "end_header"]
    with atomic_write(path, "wb") as fh:
        fh.write(("\n".join(header) + "\n").encode("ascii"))
        fh.write(table.tobytes())
        fh.write(face_bytes.tobytes())
    return path

"""Per-vertex fields: field files (``.npy``, the vertex properties of a ``.ply``) and their columns
over the computational vertices."""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import GGConvError
from ..mesh.ply import read_ply_fields


def to_computational(mesh, values: np.ndarray, what: str = "field") -> np.ndarray:
    """Rows over computational vertices; rows over file vertices are mapped with vertex_map.

    A computational vertex takes the row of the first file vertex mapped to it; a computational
    vertex no file vertex maps to would stay NaN.

    Args:
        mesh (ggconv.mesh.Mesh): the mesh the values belong to.
        values: the values, one row per computational vertex (returned as they are) or per file
            vertex (``mesh.n_input_vertices`` rows).
        what: how the error message names the values (default ``"field"``).

    Returns:
        The values with one row per computational vertex.

    Raises:
        GGConvError: the row count is neither the computational nor the file's vertex count.
    """
    n_v, n_in = mesh.n_vertices, mesh.n_input_vertices
    if values.shape[0] == n_v:
        return values
    if values.shape[0] == n_in:
        vmap = np.asarray(mesh.vertex_map)
        kept = np.flatnonzero(vmap >= 0)
        targets, first = np.unique(vmap[kept], return_index=True)
        out = np.full((n_v,) + values.shape[1:], np.nan)
        out[targets] = values[kept[first]]
        return out
    expected = f"{n_v}" if n_v == n_in else f"{n_v} (computational) or {n_in} (file)"
    raise GGConvError(
        f"the {what} has {values.shape[0]} values per column but the mesh has {expected} vertices"
    )


def as_field_matrix(mesh, fields: Any, columns: Sequence[int] | None) -> tuple[np.ndarray, list[int]]:
    """The selected columns of a field, as float64 rows over the computational vertices.

    Args:
        mesh (ggconv.mesh.Mesh): the mesh the field belongs to.
        fields: (n,) or (n, k) numeric values over the computational or the file's vertices
            (:func:`to_computational`).
        columns: the columns to keep (negative ones count from the end); None keeps them all.

    Returns:
        The (n_v, len(columns)) values and the selected column numbers (non-negative).

    Raises:
        GGConvError: the field is not numeric, not (n,) or (n, k) with k >= 1, its row count does
            not fit the mesh, a column is out of range, or ``columns`` is empty.
    """
    try:
        values = np.asarray(fields, dtype=np.float64)
    except (TypeError, ValueError):
        raise GGConvError("a field must be a numeric array with one row per vertex") from None
    if values.ndim == 1:
        values = values[:, None]
    if values.ndim != 2 or values.shape[1] == 0:
        raise GGConvError(f"a field must be (n_v,) or (n_v, k), got shape {values.shape}")
    values = to_computational(mesh, values)
    k = values.shape[1]
    if columns is None:
        cols = list(range(k))
    else:
        cols = []
        for c in columns:
            c = int(c)
            if not -k <= c < k:
                raise GGConvError(f"column {c} out of range: the field has {k} column{'s' if k != 1 else ''}")
            cols.append(c % k)
        if not cols:
            raise GGConvError("no columns selected")
    return values[:, cols], cols


def load_field(path: str | os.PathLike) -> tuple[np.ndarray, list[str] | None]:
    """A field file: ``.npy`` ((n,) or (n, k)) or ``.ply`` (its vertex scalar properties).

    Args:
        path: the file, ``.npy`` (read without pickles) or ``.ply`` (see :func:`read_ply_fields`).

    Returns:
        The (n, k) float64 values, and the column names (PLY) or None (``.npy``).

    Raises:
        GGConvError: the file is missing, not a readable ``.npy`` array, not numeric, not (n,) or
            (n, k), a PLY without per-vertex scalar fields besides x, y, z, or of another
            extension.
        MeshError: the PLY file is invalid (:func:`read_ply_fields`).
    """
    path = Path(path)
    if not path.is_file():
        raise GGConvError(f"{path}: no such field file")
    ext = path.suffix.lower()
    if ext == ".npy":
        try:
            values = np.load(path, allow_pickle=False)
        except (ValueError, OSError) as exc:
            raise GGConvError(
                f"{path}: not a readable .npy array ({str(exc).splitlines()[0][:100]})"
            ) from None
        if values.dtype.kind not in "fiub":
            raise GGConvError(f"{path}: the array is not numeric ({values.dtype})")
        if values.ndim == 1:
            values = values[:, None]
        if values.ndim != 2:
            raise GGConvError(f"{path}: a field must be (n,) or (n, k), got shape {values.shape}")
        return values.astype(np.float64), None
    if ext == ".ply":
        _, fields = read_ply_fields(path)
        if not fields:
            raise GGConvError(f"{path}: the PLY file has no per-vertex scalar fields besides x, y, z")
        return np.column_stack(list(fields.values())), list(fields.keys())
    raise GGConvError(f"{path}: a field file must be .npy or .ply, not {ext or 'without extension'}")

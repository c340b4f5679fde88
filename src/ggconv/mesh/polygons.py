"""Polygon faces in CSR form and the array operations on them that welding, the report and the
writers share (docs/paper.md#computational-mesh): parsing faces given in any form, fan
triangulation, polygon sides, per-face sorting and selection, and a fast ``unique`` of rows."""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from ..errors import MeshError


class Polygons(NamedTuple):
    """Polygon faces in CSR form: face ``f`` is ``indices[offsets[f]:offsets[f + 1]]``.

    Attributes:
        indices: the faces' vertex indices, face after face (int64 where ggconv builds it).
        offsets: (n_faces + 1,) int64 start of each face in ``indices``, from 0 to
            ``indices.size``.
    """

    indices: np.ndarray
    offsets: np.ndarray


def polygons_from_faces(faces: Any) -> Polygons:
    """Polygons from faces given as an (m, k) integer array, a list of index sequences or :class:`Polygons`.

    Args:
        faces: an (m, k) integer array (or float array of integral values), a sequence of index
            sequences (polygons of any size), :class:`Polygons` (checked), or None (no faces).

    Returns:
        The faces as :class:`Polygons` with int64 indices and offsets; None or empty input gives
        no faces.

    Raises:
        MeshError: the offsets of :class:`Polygons` do not describe its indices, an array is not
            two-dimensional, or an index is not an integer.
    """
    if faces is None:
        return Polygons(np.zeros(0, np.int64), np.zeros(1, np.int64))
    if isinstance(faces, Polygons):
        indices = np.asarray(faces.indices).reshape(-1)
        offsets = np.asarray(faces.offsets, dtype=np.int64).reshape(-1)
        if (
            offsets.size == 0
            or offsets[0] != 0
            or offsets[-1] != indices.size
            or np.any(np.diff(offsets) < 0)
        ):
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


def unique_rows(rows: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``np.unique(rows, axis=0, return_index, return_inverse, return_counts)``, via one sort.

    Several times faster than ``np.unique(axis=0)`` (which sorts a structured view); the
    unique rows come out in lexicographic order and ``first`` is each one's first occurrence.
    Rows of non-negative integers (indices) whose mixed-radix key fits in int64 are sorted by that
    key (one 1-D sort: 0.16 s for the 3.3 million face sides of a 1.1-million-triangle mesh, where
    the lexsort took 0.31 s and its row comparisons as long again); others by lexsort.

    Args:
        rows: an (n, k) array.

    Returns:
        The unique rows (lexicographic order), ``first`` (the index of each one's first
        occurrence in ``rows``), ``inverse`` (the unique row of each row: ``unique[inverse]`` is
        ``rows``) and ``counts`` (how often each occurs).
    """
    n = rows.shape[0]
    if n == 0:
        return rows[:0], np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0, np.int64)
    key = _lexicographic_key(rows)
    new_group = np.ones(n, bool)
    if key is not None:
        order = np.argsort(key)  # not stable (a SIMD sort, 3x faster): the first occurrence is the minimum
        ordered_key = key[order]
        np.not_equal(ordered_key[1:], ordered_key[:-1], out=new_group[1:])
    else:
        order = np.lexsort(rows.T[::-1])  # stable: the first of equal rows is the first occurrence
        ordered = rows[order]
        new_group[1:] = np.any(ordered[1:] != ordered[:-1], axis=1)
    inverse = np.empty(n, np.int64)
    inverse[order] = np.cumsum(new_group) - 1
    starts = np.flatnonzero(new_group)
    counts = np.diff(np.append(starts, n))
    first = np.minimum.reduceat(order, starts) if key is not None else order[starts]
    return rows[first], first, inverse, counts


def _lexicographic_key(rows: np.ndarray) -> np.ndarray | None:
    """One int64 per row ordered as the rows are lexicographically (the digits of base max + 1),
    or None when the rows are not non-negative integers or the key would overflow."""
    if rows.dtype.kind not in "iu" or rows.ndim != 2 or rows.shape[1] == 0:
        return None
    if rows.min() < 0:
        return None
    base = int(rows.max()) + 1
    if base ** rows.shape[1] >= 2**63:
        return None
    key = rows[:, 0].astype(np.int64)
    for column in range(1, rows.shape[1]):
        key *= base
        key += rows[:, column].astype(np.int64, copy=False)  # unsigned rows too (their values < base)
    return key


def fan_triangulate(polygons: Polygons) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Fan triangulation of each polygon from its first corner (docs/paper.md#computational-mesh).

    A polygon of k corners gives k - 2 triangles (none for fewer than 3 corners).

    Args:
        polygons: the faces.

    Returns:
        ``triangle_corners``, the (n_t, 3) *corner positions* into ``polygons.indices`` (so
        face-varying data such as UVs can be gathered too); ``triangle_face``, the polygon each
        triangle came from; and the (n_t, 3) triangles as vertex indices.
    """
    sizes = np.diff(polygons.offsets)
    if sizes.size and (sizes == 3).all():  # a triangle mesh: each face is its own fan
        corners = np.arange(polygons.indices.size, dtype=np.int64).reshape(-1, 3)
        return corners, np.arange(sizes.size), polygons.indices.reshape(-1, 3)
    n_tri_per_face = np.maximum(sizes - 2, 0)
    triangle_face = np.repeat(np.arange(sizes.size), n_tri_per_face)
    # Position of each triangle within its fan: 0 .. k-3.
    first_triangle = (
        np.concatenate([[0], np.cumsum(n_tri_per_face)[:-1]]) if sizes.size else np.zeros(0, np.int64)
    )
    local = np.arange(triangle_face.size) - np.repeat(first_triangle, n_tri_per_face)
    start = polygons.offsets[:-1][triangle_face]
    corners = np.stack([start, start + local + 1, start + local + 2], axis=1).astype(np.int64)
    return corners, triangle_face, polygons.indices[corners].reshape(-1, 3)


def polygon_edge_pairs(polygons: Polygons) -> np.ndarray:
    """Every polygon side as a sorted (i, j) pair, one row per face corner (with repeats).

    The last corner of each polygon pairs with its first; polygons of fewer than 2 corners have
    no sides.

    Args:
        polygons: the faces.

    Returns:
        An (n_sides, 2) array with ``i <= j`` in each row, in corner order.
    """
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


def sorted_within_faces(polygons: Polygons) -> tuple[np.ndarray, np.ndarray]:
    """Each polygon's indices sorted (faces stay contiguous), and the face id of each entry.

    Args:
        polygons: the faces.

    Returns:
        The indices with each face's entries sorted (laid out as ``polygons.indices``), and the
        face id of each entry.
    """
    sizes = np.diff(polygons.offsets)
    face_id = np.repeat(np.arange(sizes.size), sizes)
    if sizes.size and np.all(sizes == sizes[0]) and sizes[0] > 0:  # the common case, no lexsort
        return np.sort(polygons.indices.reshape(sizes.size, -1), axis=1).reshape(-1), face_id
    order = np.lexsort((polygons.indices, face_id))
    return polygons.indices[order], face_id


def select_faces(polygons: Polygons, keep: np.ndarray, corner_data: np.ndarray | None):
    """The faces where ``keep`` is True, with their per-corner data.

    Args:
        polygons: the faces.
        keep: (n_faces,) bool, which faces to keep.
        corner_data: per-corner rows (one per entry of ``polygons.indices``, e.g. UVs), or None.

    Returns:
        (tuple[Polygons, np.ndarray | None]): The kept faces (in their order), and the rows of
            ``corner_data`` of their corners (None where ``corner_data`` is None).
    """
    sizes = np.diff(polygons.offsets)
    keep_corner = np.repeat(keep, sizes)
    new_offsets = np.concatenate([[0], np.cumsum(sizes[keep])]).astype(np.int64)
    new = Polygons(polygons.indices[keep_corner], new_offsets)
    return new, (None if corner_data is None else corner_data[keep_corner])

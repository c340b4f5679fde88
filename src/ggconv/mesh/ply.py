"""PLY (ASCII, binary little/big endian): the one PLY reader, for meshes (:func:`read_ply`) and for
the per-vertex fields of a PLY file (:func:`read_ply_fields`)."""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from ..errors import GGConvError, MeshError
from .model import Mesh
from .polygons import Polygons
from .text_parsing import parse_counted_rows, parse_floats
from .weld import counted, mesh_from_arrays

_PLY_TYPES = {
    "char": "i1",
    "int8": "i1",
    "uchar": "u1",
    "uint8": "u1",
    "short": "i2",
    "int16": "i2",
    "ushort": "u2",
    "uint16": "u2",
    "int": "i4",
    "int32": "i4",
    "uint": "u4",
    "uint32": "u4",
    "float": "f4",
    "float32": "f4",
    "double": "f8",
    "float64": "f8",
}


@dataclass
class PlyElement:
    """One element declared in a PLY header (``element NAME COUNT`` and its property lines).

    Attributes:
        name: the element's name (``vertex``, ``face``, ...).
        count: its number of rows.
        properties: its properties in file order: ``(name, dtype)`` for scalars,
            ``(name, count dtype, item dtype)`` for lists.
    """

    name: str
    count: int
    # (name, dtype) for scalars, (name, count dtype, item dtype) for lists
    properties: list[tuple]


class PlyHeader(NamedTuple):
    """A validated PLY header (:func:`parse_ply_header`).

    Attributes:
        format: ``"ascii"``, ``"binary_little_endian"`` or ``"binary_big_endian"``.
        elements: the declared elements, in file order.
        body_offset: the byte offset where the data after ``end_header`` begins.
    """

    format: str  # "ascii", "binary_little_endian" or "binary_big_endian"
    elements: list[PlyElement]
    body_offset: int  # where the data after ``end_header`` begins


@dataclass
class PlyBody:
    """The elements read, by name: each one's scalar and list properties (:func:`read_ply_body`).

    Attributes:
        scalars: per element name, its scalar properties: a structured array (binary with only
            scalars), or a dict of columns by property name (ASCII, or binary with lists).
        lists: per element name, its list properties by property name, as :class:`Polygons`.
        trailing: what follows the declared elements (``"12 data lines"``, ``"3 bytes"``, or ``""``
            for nothing); None when the reading stopped at an earlier element.
    """

    scalars: dict[str, Any]
    lists: dict[str, dict[str, Polygons]]
    #: what follows the declared elements ("12 data lines", "3 bytes", or "" for nothing); None
    #: when the reading stopped at an earlier element
    trailing: str | None


def parse_ply_header(path: Path, data: bytes) -> PlyHeader:
    """Validate a PLY header; returns the format, the elements and the offset of the body.

    Checked before reading any body: for binary files the element counts times the minimum row
    size must fit in the bytes after the header; for ASCII the lines after the header must be
    at least as many as the rows claimed. A header claiming 10^9 vertices in a tiny file is
    therefore an error found without allocating anything.

    Args:
        path: the file's path, for the error messages.
        data: the file's bytes (the ``end_header`` line is looked for in the first MiB).

    Returns:
        The :class:`PlyHeader`: the format, the elements with their properties, and where the body
        begins.

    Raises:
        MeshError: the ``ply`` magic, the ``end_header`` line or the format line is missing, a
            format, element or property line is malformed (or an unknown property type), a
            property comes before any element, a line is of an unknown kind, an element count is
            negative, or the counts claim more rows than the body can hold.
    """
    if not data.startswith(b"ply"):
        raise MeshError(f"{path}: not a PLY file (missing 'ply' magic)")
    end = re.search(rb"end_header[ \t]*\r?\n", data[: 1 << 20])
    if end is None:
        if data.rstrip().endswith(b"end_header"):
            end_offset = len(data)
        else:
            raise MeshError(f"{path}: PLY header has no end_header line")
    else:
        end_offset = end.end()
    header = data[:end_offset].decode("latin-1").splitlines()
    fmt = None
    elements: list[PlyElement] = []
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
            elements.append(PlyElement(words[1], count, []))
        elif words[0] == "property":
            if not elements:
                raise MeshError(f"{path}: PLY property before any element")
            try:
                prop: tuple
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
            raise MeshError(
                f"{path}: header claims {claimed:,} rows but the file holds only {n_lines:,} lines"
            )
    else:
        available = len(data) - end_offset
        needed = 0
        for e in elements:
            row = sum(p[1].itemsize for p in e.properties)  # a list costs at least its count
            needed += e.count * row
        if needed > available:
            counts = ", ".join(f"element {e.name} {e.count:,}" for e in elements)
            raise MeshError(
                f"{path}: header claims {counts} (at least {needed:,} bytes) but only "
                f"{available:,} bytes follow the header"
            )
    return PlyHeader(fmt, elements, end_offset)


def _read_ply_binary_element(data: bytes, pos: int, e: PlyElement, endian: str, path: Path):
    """One binary element: a structured array for scalars, and the list columns as Polygons."""
    props = [
        (p[0], p[1].newbyteorder(endian))
        if len(p) == 2
        else (p[0], p[1].newbyteorder(endian), p[2].newbyteorder(endian))
        for p in e.properties
    ]
    if all(len(p) == 2 for p in props):
        dtype = np.dtype([(p[0], p[1]) for p in props])
        table = np.frombuffer(data, dtype=dtype, count=e.count, offset=pos)
        return table, {}, pos + e.count * dtype.itemsize
    if e.count == 0:
        empty = Polygons(np.zeros(0, np.int64), np.zeros(1, np.int64))
        return {}, {p[0]: empty for p in props if len(p) == 3}, pos
    # With list properties, try the usual case first: every row has the same list lengths
    # (all triangles, all quads), so the element is a fixed-size record.
    fields: list[tuple] = []
    cursor = pos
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
            lists = {
                p[0]: Polygons(
                    table[p[0]].reshape(-1).astype(np.int64),
                    np.arange(e.count + 1, dtype=np.int64) * (table[p[0]].shape[1] if e.count else 0),
                )
                for p in props
                if len(p) == 3
            }
            return table, lists, pos + e.count * dtype.itemsize
    # Mixed list lengths: row by row (slow, but only for mixed polygon files).
    scalars: dict[str, list] = {p[0]: [] for p in props if len(p) == 2}
    list_values: dict[str, tuple[list, list[int]]] = {p[0]: ([], [0]) for p in props if len(p) == 3}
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
    columns = {name: np.asarray(vals) for name, vals in scalars.items()}
    lists = {
        name: Polygons(
            np.concatenate(items).astype(np.int64) if items else np.zeros(0, np.int64),
            np.asarray(offs, np.int64),
        )
        for name, (items, offs) in list_values.items()
    }
    return columns, lists, pos


def _read_ply_ascii_element(rows: list[str], e: PlyElement, path: Path) -> tuple[dict, dict]:
    """One ASCII element from its rows: its scalar columns, or the list of an element whose first
    property is a list (the usual face element; extra scalars after it are ignored). Any other
    mixture is skipped."""
    if all(len(p) == 2 for p in e.properties):
        n_p = len(e.properties)
        values = parse_floats(" ".join(rows), f"{e.name} values", path)
        if values.size != n_p * e.count:
            raise MeshError(f"{path}: {e.name} rows do not have {n_p} values each")
        values = values.reshape(e.count, n_p)
        return {p[0]: values[:, i] for i, p in enumerate(e.properties)}, {}
    if len(e.properties[0]) == 3:
        return {}, {e.properties[0][0]: parse_counted_rows(rows, path, f"{e.name}s")}
    return {}, {}


def read_ply_body(path: Path, data: bytes, header: PlyHeader, last: str | None = None) -> PlyBody:
    """The elements of a PLY file in file order, up to and including the one named ``last``.

    In an ASCII file an element whose first property is a list keeps that list only (the usual
    face element; scalars after it are ignored), and an element that mixes scalars and lists
    otherwise is skipped.

    Args:
        path: the file's path, for the error messages.
        data: the file's bytes.
        header: its header, from :func:`parse_ply_header`.
        last: the name of the last element to read; None (the default) reads them all: only then
            is :attr:`PlyBody.trailing` known.

    Returns:
        The :class:`PlyBody` of the elements read.

    Raises:
        MeshError: a binary element is truncated, or ASCII rows do not parse or do not hold the
            element's values.
    """
    scalars: dict[str, Any] = {}
    lists: dict[str, dict[str, Polygons]] = {}
    if header.format == "ascii":
        body = data[header.body_offset :].decode("latin-1").splitlines()
        row = 0
        for e in header.elements:
            scalars[e.name], lists[e.name] = _read_ply_ascii_element(body[row : row + e.count], e, path)
            row += e.count
            if e.name == last:
                return PlyBody(scalars, lists, None)
        extra = sum(1 for line in body[row:] if line.strip())
        return PlyBody(scalars, lists, counted(extra, "data line") if extra else "")
    endian = "<" if header.format == "binary_little_endian" else ">"
    pos = header.body_offset
    for e in header.elements:
        scalars[e.name], lists[e.name], pos = _read_ply_binary_element(data, pos, e, endian, path)
        if e.name == last:
            return PlyBody(scalars, lists, None)
    return PlyBody(scalars, lists, counted(len(data) - pos, "byte") if len(data) > pos else "")


def read_ply(path: Path, normalize: bool, name: str) -> Mesh:
    """PLY (ASCII, binary little/big endian) with our own reader after header validation.

    Vertex ``x, y, z`` are required; ``s, t`` / ``u, v`` / ``texture_u, texture_v`` are
    taken as per-vertex UVs (spread to the face corners); the face list is
    ``vertex_indices`` (or ``vertex_index``); other elements and properties are skipped.
    A PLY with vertices only is a point cloud.

    Args:
        path: the file to read.
        normalize: apply the normalization of docs/paper.md#frame (as :func:`~ggconv.mesh.load_mesh`
            passes it); ``False`` keeps the file's coordinates.
        name: the name the mesh gets.

    Returns:
        The computational mesh (:func:`~ggconv.mesh.mesh_from_arrays`), with a note on data after
        the declared elements prepended to its warnings.

    Raises:
        MeshError: the header or the body is invalid (:func:`parse_ply_header`,
            :func:`read_ply_body`), there is no vertex element or it lacks ``x, y, z``, or it has
            no rows.
    """
    data = path.read_bytes()
    header = parse_ply_header(path, data)
    elements = header.elements
    body = read_ply_body(path, data, header)
    counts = ", ".join(f"{e.count:,} {e.name}" for e in elements)
    notes = (
        [f"{body.trailing} after the elements the header declares ({counts}); ignored"]
        if body.trailing
        else []
    )
    if "vertex" not in body.scalars:
        raise MeshError(f"{path}: PLY file has no vertex element")
    vt = body.scalars["vertex"]
    names = vt.dtype.names if isinstance(vt, np.ndarray) else tuple(vt.keys())
    if not all(c in names for c in "xyz"):
        raise MeshError(f"{path}: PLY vertex element lacks x, y, z properties")
    vertices = np.stack([np.asarray(vt[c], dtype=np.float64) for c in "xyz"], axis=1)
    if vertices.shape[0] == 0:
        raise MeshError(f"{path}: the mesh has no vertices")
    face_lists = body.lists.get("face", {})
    polygons = face_lists.get("vertex_indices", face_lists.get("vertex_index"))
    n_f = next((e.count for e in elements if e.name == "face"), 0)
    corner_uvs = None
    for u_name, v_name in (("s", "t"), ("u", "v"), ("texture_u", "texture_v")):
        if polygons is not None and u_name in names and v_name in names:
            per_vertex = np.stack(
                [np.asarray(vt[u_name], np.float64), np.asarray(vt[v_name], np.float64)], axis=1
            )
            if (
                polygons.indices.size
                and 0 <= polygons.indices.min()
                and polygons.indices.max() < len(per_vertex)
            ):
                corner_uvs = per_vertex[polygons.indices]
            break
    return mesh_from_arrays(
        vertices,
        polygons if n_f else None,
        corner_uvs=corner_uvs,
        name=name,
        normalize=normalize,
        n_faces_input=n_f,
        warnings=notes,
    )


# Vertex properties that are geometry or appearance, not fields.
_NON_FIELD_PROPERTIES = {
    "x",
    "y",
    "z",
    "nx",
    "ny",
    "nz",
    "red",
    "green",
    "blue",
    "alpha",
    "s",
    "t",
    "u",
    "v",
    "texture_u",
    "texture_v",
}


def read_ply_fields(path: str | os.PathLike) -> tuple[int, dict[str, np.ndarray]]:
    """The vertex count of a PLY file and its per-vertex scalar fields.

    The fields are the vertex element's scalar properties other than position, normal, colour and
    UV (in file order), e.g. those written by :meth:`Mesh.write`. The elements after the vertex
    element are not read.

    Args:
        path: the PLY file.

    Returns:
        The number of rows of the vertex element, and the fields by property name, each a
        float64 array with one value per file vertex.

    Raises:
        GGConvError: ``path`` is not a file.
        MeshError: the header or the body is invalid, there is no vertex element, or the vertex
            element of an ASCII file has list properties.
    """
    path = Path(path)
    if not path.is_file():
        raise GGConvError(f"{path}: no such file")
    data = path.read_bytes()
    header = parse_ply_header(path, data)
    vertex = next((e for e in header.elements if e.name == "vertex"), None)
    if vertex is None:
        raise MeshError(f"{path}: PLY file has no vertex element")
    if header.format == "ascii" and any(len(p) == 3 for p in vertex.properties):
        # the ASCII reader skips an element that mixes scalars and lists
        raise MeshError(f"{path}: list properties in the vertex element are not supported")
    names = [p[0] for p in vertex.properties if len(p) == 2 and p[0].lower() not in _NON_FIELD_PROPERTIES]
    table = read_ply_body(path, data, header, last="vertex").scalars["vertex"]
    return vertex.count, {n: np.asarray(table[n], dtype=np.float64) for n in names}

"""OFF: our own reader of ASCII OFF and its variants (COFF, NOFF, CNOFF, STOFF)."""

from __future__ import annotations

import re
from pathlib import Path

from ..errors import MeshError
from .model import Mesh
from .text_parsing import first_columns, parse_counted_rows, read_text
from .weld import counted, mesh_from_arrays


def read_off(path: Path, normalize: bool, name: str) -> Mesh:
    """Our own ASCII OFF reader (OFF, COFF, NOFF, CNOFF, STOFF headers; polygons of any size).

    The counts in the header are checked against the lines actually present before anything
    is allocated, so a header claiming 10^9 faces in a tiny file is an error, not a huge
    allocation. Comments (``#`` to the end of the line) and blank lines are skipped; data lines
    after the declared vertices and faces are ignored with a warning; no faces: a point cloud.

    Args:
        path: the file to read.
        normalize: apply the normalization of docs/paper.md#frame (as :func:`~ggconv.mesh.load_mesh`
            passes it); ``False`` keeps the file's coordinates.
        name: the name the mesh gets.

    Returns:
        The computational mesh (:func:`~ggconv.mesh.mesh_from_arrays`), with notes on what the
        reader skipped or ignored prepended to its warnings.

    Raises:
        MeshError: the file is empty, binary, not OFF, binary OFF, of non-3D vertices (``4OFF``,
            ``nOFF``), its counts are missing, negative or more than the lines present, a line does
            not parse, or a face index is out of range.
    """
    text = read_text(path, "OFF")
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
    vertex_lines = lines[body_start : body_start + n_v]
    vertices = first_columns(vertex_lines, 3, 3, "vertex", path)
    polygons = parse_counted_rows(lines[body_start + n_v : body_start + n_v + n_f], path, "faces")
    if polygons.indices.size and (polygons.indices.min() < 0 or polygons.indices.max() >= n_v):
        bad = int(polygons.indices.max() if polygons.indices.max() >= n_v else polygons.indices.min())
        raise MeshError(f"{path}: face index {bad} is out of range for {n_v:,} vertices")
    extra = available - n_v - n_f
    notes = (
        [
            f"{counted(extra, 'data line')} after the {n_v:,} vertices and {n_f:,} faces the header "
            "declares; ignored"
        ]
        if extra > 0
        else []
    )
    return mesh_from_arrays(
        vertices, polygons if n_f else None, name=name, normalize=normalize, n_faces_input=n_f, warnings=notes
    )

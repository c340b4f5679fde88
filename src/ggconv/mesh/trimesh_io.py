"""Everything read through trimesh: STL (after our own size check), glTF / GLB, and
``trimesh.Trimesh`` objects. trimesh is imported only when one of these is read (a 1-3 s import)."""

from __future__ import annotations

import contextlib
import io
import logging
import struct
import warnings as _warnings
from pathlib import Path

import numpy as np

from ..errors import MeshError
from .model import Mesh
from .weld import mesh_from_arrays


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


def mesh_from_trimesh(tm, normalize: bool, name: str, where: str = "trimesh object") -> Mesh:
    """The computational mesh of a ``trimesh.Trimesh``: its vertices, faces and per-vertex UVs.

    The UVs (``tm.visual.uv``, where it has one per vertex) are spread to the face corners.

    Args:
        tm (trimesh.Trimesh): the mesh object (read, not changed).
        normalize: apply the normalization of docs/paper.md#frame; ``False`` keeps its coordinates.
        name: the name the mesh gets.
        where: how error messages name the source (default ``"trimesh object"``; the readers pass
            the file's path).

    Returns:
        The computational mesh (:func:`~ggconv.mesh.mesh_from_arrays`); no faces: a point cloud.

    Raises:
        MeshError: the object has no vertices, or :func:`~ggconv.mesh.mesh_from_arrays` refuses
            its arrays.
    """
    vertices = np.asarray(tm.vertices, dtype=np.float64).reshape(-1, 3)
    faces = np.asarray(tm.faces, dtype=np.int64).reshape(-1, 3)
    if vertices.shape[0] == 0:
        raise MeshError(f"{where}: the mesh has no vertices")
    return mesh_from_arrays(
        vertices,
        faces if faces.size else None,
        corner_uvs=_uvs_of_trimesh(tm),
        name=name,
        normalize=normalize,
    )


def read_stl(path: Path, normalize: bool, name: str) -> Mesh:
    """STL through trimesh (``process=False``), after checking a binary STL's size.

    A binary STL is 84 + 50 n bytes for the n triangles its header claims; a header claiming
    more than the file holds is an error found before anything is allocated. STL stores each
    triangle's corners apart, so the welding warning says so.

    Args:
        path: the file to read.
        normalize: apply the normalization of docs/paper.md#frame (as :func:`~ggconv.mesh.load_mesh`
            passes it); ``False`` keeps the file's coordinates.
        name: the name the mesh gets.

    Returns:
        The computational mesh (:func:`~ggconv.mesh.mesh_from_arrays`), its repairs in its warnings.

    Raises:
        MeshError: the file is empty, its size does not match a binary STL's header and it does not
            start as an ASCII STL (``solid``), it is not a valid ASCII STL (no facets), trimesh
            cannot read it or finds no triangle mesh in it, or it has no vertices.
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
            raise MeshError(
                f"{path}: binary STL header claims {n_tri:,} triangles "
                f"({84 + 50 * n_tri:,} bytes) but the file has {size:,} bytes"
            )
    elif not head.lstrip().lower().startswith(b"solid"):
        raise MeshError(f"{path}: too short for a binary STL and not an ASCII STL")
    if not is_binary:
        text = path.read_bytes()
        if b"\x00" in text[:65536] or b"facet" not in text:
            raise MeshError(f"{path}: not a valid ASCII STL file (no facets)")
    tm = _trimesh_load(path, file_type="stl")
    mesh = mesh_from_trimesh(tm, normalize, name, where=str(path))
    # STL has no shared vertices: every triangle lists its own three corners
    mesh.warnings = [
        note.replace("(e.g. UV seams)", "(STL stores each triangle's corners apart)")
        for note in mesh.warnings
    ]
    return mesh


def _trimesh_load(path: Path, **kwargs):
    import trimesh  # lazy: a 1-3 s import, for these formats only (module docstring)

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


def read_gltf(path: Path, normalize: bool, name: str) -> Mesh:
    """glTF / GLB through trimesh (``force='mesh'``, ``process=False``), UVs from ``visual.uv``.

    Args:
        path: the file to read.
        normalize: apply the normalization of docs/paper.md#frame (as :func:`~ggconv.mesh.load_mesh`
            passes it); ``False`` keeps the file's coordinates.
        name: the name the mesh gets.

    Returns:
        The computational mesh (:func:`~ggconv.mesh.mesh_from_arrays`), its repairs in its warnings.

    Raises:
        MeshError: trimesh cannot read the file or finds no triangle mesh in it, or the mesh has no
            vertices.
    """
    tm = _trimesh_load(path)
    return mesh_from_trimesh(tm, normalize, name, where=str(path))

"""``load_mesh``: one entry point for files, ``trimesh.Trimesh`` objects and built-in shapes."""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Any

from .._memory import load_estimate, require
from ..errors import MeshError
from .model import Mesh
from .obj import read_obj
from .off import read_off
from .ply import read_ply
from .shapes import BUILTIN_SHAPES
from .trimesh_io import mesh_from_trimesh, read_gltf, read_stl

SUPPORTED_EXTENSIONS = (".obj", ".off", ".ply", ".stl", ".glb", ".gltf")

_READERS = {
    ".obj": read_obj,
    ".off": read_off,
    ".ply": read_ply,
    ".stl": read_stl,
    ".glb": read_gltf,
    ".gltf": read_gltf,
}


def load_mesh(source: Any, *, normalize: bool = True, name: str | None = None) -> Mesh:
    """Load a mesh as the computational mesh of docs/paper.md#computational-mesh.

    Every problem the user can cause (missing file, a folder, unsupported extension, corrupt
    or truncated data, no vertices, NaN/inf coordinates, face indices out of range, zero total
    area) raises :class:`MeshError` with one line naming the file and the problem.

    Args:
        source: a path (``.obj``, ``.off``, ``.ply``, ``.stl``, ``.glb``, ``.gltf``; the extension in
            any case), a ``trimesh.Trimesh``, or ``"builtin:NAME"`` for a shape generated in code
            (see :data:`BUILTIN_SHAPES`; ``builtin:blob`` is the default demo shape).
        normalize: move and scale the mesh into the normalized frame of docs/paper.md#frame (the
            default); ``False`` keeps the file's coordinates (``center = 0``, ``scale = 1``).
        name: the mesh's name; by default the file's stem, the built-in shape's name, or
            ``"trimesh"`` for a ``trimesh.Trimesh``.

    Returns:
        The computational :class:`Mesh`, its repairs noted in ``mesh.warnings``.

    Raises:
        MeshError: any problem with the source (the list above; also an unknown built-in shape, a
            :class:`Mesh` or an object of another type passed as ``source``, an empty file, and any
            failure of a reader, reported in one line).
        GGConvError: the estimated memory for parsing the file exceeds what is available
            (:mod:`ggconv._memory`).
    """
    trimesh = sys.modules.get("trimesh")  # a Trimesh object means trimesh is imported (a 1-3 s import)
    if trimesh is not None and isinstance(source, trimesh.Trimesh):
        return mesh_from_trimesh(source, normalize, name or "trimesh")
    if isinstance(source, Mesh):
        raise MeshError("load_mesh got a Mesh already; pass the file path or use it directly")
    if isinstance(source, str) and source.startswith("builtin:"):
        shape = source[len("builtin:") :]
        if shape not in BUILTIN_SHAPES:
            raise MeshError(
                f"unknown built-in shape {shape!r}; choose one of: "
                + ", ".join(f"builtin:{k}" for k in BUILTIN_SHAPES)
            )
        mesh = BUILTIN_SHAPES[shape](normalize=normalize)
        mesh.name = name or shape
        return mesh
    if not isinstance(source, (str, os.PathLike)):
        raise MeshError(
            f"cannot load a mesh from a {type(source).__name__}; give a file path, "
            "a trimesh.Trimesh or 'builtin:NAME'"
        )
    path = Path(source)
    if not path.exists():
        raise MeshError(f"{path}: no such file")
    if path.is_dir():
        raise MeshError(f"{path}: is a directory, not a mesh file")
    ext = path.suffix.lower()
    if ext not in _READERS:
        raise MeshError(
            f"{path}: unsupported file type {ext or '(no extension)'!r}; "
            f"supported: {', '.join(SUPPORTED_EXTENSIONS)}"
        )
    try:
        size = path.stat().st_size
    except OSError as exc:
        raise MeshError(f"{path}: could not read the file ({type(exc).__name__}: {exc})") from None
    if size == 0:
        raise MeshError(f"{path}: empty file")
    require(load_estimate(ext, size), f"loading {path} ({size / 2**20:,.0f} MiB)")
    try:
        return _READERS[ext](path, normalize, name or path.stem)
    except MeshError as exc:
        message = str(exc)
        if not message.startswith(str(path)):
            message = f"{path}: {message}"
        raise MeshError(message) from None
    except (OSError, MemoryError) as exc:
        raise MeshError(f"{path}: could not read the file ({type(exc).__name__}: {exc})") from None
    except Exception as exc:  # a reader bug must still reach the user as one line
        raise MeshError(
            f"{path}: could not read the file ({type(exc).__name__}: "
            f"{str(exc).splitlines()[0][:120] if str(exc) else ''})"
        ) from None

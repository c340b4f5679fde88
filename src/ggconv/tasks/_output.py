"""Output folders and result files shared by the task commands (atomic writes, JSON)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np

from .._files import atomic_write, ensure_writable_dir, hold_folder
from ..errors import GGConvError
from ..mesh import SUPPORTED_EXTENSIONS

#: files that mark a folder as holding a run's outputs (an earlier version's checkpoint among them)
RUN_MARKERS = ("metrics.json", "checkpoint.safetensors", "field-checkpoint.safetensors", "checkpoint.pt")


def output_dir(
    out: str | Path | None, command: str, mesh_name: str, *, resume: bool = False, overwrite: bool = False
) -> Path:
    """``out`` or ``ggconv-out/<command>-<mesh name>/``, created, and checked to be writable.

    A folder that holds an earlier run's outputs (:data:`RUN_MARKERS`) is refused unless the run
    resumes it or ``overwrite`` is given; overwriting drops the earlier run's checkpoint, so that
    a later ``--resume`` cannot continue a run whose outputs are gone. The folder is locked for the
    run (:func:`ggconv._files.hold_folder`): a second run into it is refused while the first goes on.

    Args:
        out: the folder to use; None: ``ggconv-out/<command>-<mesh name>/`` (characters other than
            letters, digits, ``_``, ``.`` and ``-`` in the name replaced by ``_``).
        command: the command's name, for the default folder.
        mesh_name: the mesh's name, for the default folder.
        resume: the run continues an earlier one in this folder (its outputs are then expected,
            not refused).
        overwrite: replace an earlier run's outputs (its checkpoint is deleted).

    Returns:
        The folder, created and locked for this run.

    Raises:
        GGConvError: the folder holds an earlier run, is in use by another run, or is not writable.
    """
    if out is None:
        safe = re.sub(r"[^A-Za-z0-9_.-]+", "_", mesh_name).strip("_") or "mesh"
        out = Path("ggconv-out") / f"{command}-{safe}"
    folder = Path(out)
    earlier = not resume and any((folder / name).is_file() for name in RUN_MARKERS)
    if earlier and not overwrite:
        raise GGConvError(
            f"{folder} holds the outputs of an earlier run: pass --overwrite to replace them, "
            f"--resume {folder} to continue it, or choose another --out"
        )
    ensure_writable_dir(folder)
    hold_folder(folder)
    if earlier:
        for name in RUN_MARKERS[1:]:
            (folder / name).unlink(missing_ok=True)
    return folder


def _plain(value):
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return _plain(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, float) and not np.isfinite(value):
        return None  # JSON has no NaN/inf
    return value


def write_json(path: str | Path, data: dict) -> Path:
    """Write ``data`` as indented JSON, atomically (numpy values converted, NaN -> null).

    numpy arrays and scalars become lists and numbers, paths strings, tuples lists, keys strings,
    and non-finite floats ``null`` (JSON has no NaN or inf).

    Args:
        path: the file to write.
        data: the values to write.

    Returns:
        ``path`` as a :class:`~pathlib.Path`.
    """
    path = Path(path)
    with atomic_write(path, "w") as fh:
        json.dump(_plain(data), fh, indent=2)
        fh.write("\n")
    return path


def save_array(path: str | Path, array: np.ndarray) -> Path:
    """Write ``array`` as a ``.npy`` file, atomically.

    Args:
        path: the file to write.
        array: the array (anything ``np.asarray`` takes).

    Returns:
        ``path`` as a :class:`~pathlib.Path`.
    """
    path = Path(path)
    with atomic_write(path, "wb") as fh:
        np.save(fh, np.asarray(array))
    return path


def check_model_path(model_path) -> Path:
    """MODEL as a path, checked to end in ``.safetensors``.

    Args:
        model_path (str | os.PathLike): the file to write.

    Returns:
        The path.

    Raises:
        GGConvError: it does not end in ``.safetensors``.
    """
    model_path = Path(model_path)
    if model_path.suffix != ".safetensors":
        raise GGConvError(
            f"--model must end in .safetensors (a model file holds data only, not a pickle), got {model_path}"
        )
    return model_path


def clean_sources(sources) -> list[Path | str]:
    """The mesh files of ``sources``: files as given, folders expanded to their mesh files.

    Files (and ``builtin:NAME``) are kept as given; a folder is expanded to the mesh files directly
    inside it (sorted), and to ``*/clean.obj`` for a folder of noisy/clean pairs.

    Args:
        sources (str | pathlib.Path | Sequence[str | pathlib.Path]): one source or several.

    Returns:
        The mesh files, in the order of ``sources``.

    Raises:
        GGConvError: a folder holds no mesh files (and no ``*/clean.obj``).
    """
    files: list[Path | str] = []
    for source in [sources] if isinstance(sources, (str, Path)) else sources:
        if str(source).startswith("builtin:"):
            files.append(str(source))  # a shape generated in code, as load_mesh takes it
            continue
        source = Path(source)
        if source.is_dir():
            found = sorted(
                p for p in source.iterdir() if p.is_file() and p.suffix.lower() in SUPPORTED_EXTENSIONS
            )
            found = found or sorted(source.glob("*/clean.obj"))
            if not found:
                raise GGConvError(f"{source}: no mesh files in this folder")
            files.extend(found)
        else:
            files.append(source)
    return files

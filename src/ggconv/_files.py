"""Small file helpers: atomic replacement of output files, fingerprints of the data a file is keyed by."""
from __future__ import annotations

import contextlib
import hashlib
import os
import tempfile
from pathlib import Path
from typing import IO, Iterator

# mkstemp creates files readable by the owner only; outputs should get the usual permissions.
# Reading the umask means setting it, so do it once, at import time.
_UMASK = os.umask(0o022)
os.umask(_UMASK)


def _unwritable(folder: Path, create: bool) -> str | None:
    """Why no file can be made in ``folder``, or None. ``create``: make the folder (with its
    parents) and a probe file in it; otherwise look only, changing nothing — the nearest existing
    ancestor must be a folder this process may write to."""
    if not create:
        ancestor = folder
        while not ancestor.exists() and ancestor.parent != ancestor:
            ancestor = ancestor.parent
        if not ancestor.is_dir():
            return f"{ancestor} is a file, not a folder"
        if not os.access(ancestor, os.W_OK | os.X_OK):
            return f"{ancestor} is not writable"
        return None
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".ggconv-probe.", dir=folder)
        os.close(fd)
        os.unlink(probe)
    except FileExistsError:
        return f"{folder} is a file, not a folder"
    except OSError as exc:
        return exc.strerror or str(exc)
    return None


def ensure_writable_dir(path: str | os.PathLike, create: bool = True) -> Path:
    """Create the folder ``path`` (with its parents) and check that a file can be made in it, so a
    command that cannot write its results says so before its work rather than after it.
    ``create=False`` checks without creating anything (for a command not yet sure to run)."""
    from .errors import GGConvError

    folder = Path(path)
    reason = _unwritable(folder, create)
    if reason is not None:
        raise GGConvError(f"cannot write to {folder}: {reason}")
    return folder


def ensure_writable_file(path: str | os.PathLike) -> Path:
    """Check, changing nothing, that the file ``path`` can be written: see :func:`ensure_writable_dir`."""
    from .errors import GGConvError

    target = Path(path)
    reason = "it is a folder (a file name is needed)" if target.is_dir() else _unwritable(target.parent, False)
    if reason is not None:
        raise GGConvError(f"cannot write to {target}: {reason}")
    return target


def array_fingerprint(salt: str, *arrays) -> str:
    """32 hex digits of SHA-256 over ``salt`` and each array's dtype, shape and bytes: the key of a
    cache file, and what a checkpoint records of the mesh it was trained on."""
    import numpy as np

    h = hashlib.sha256(salt.encode())
    for arr in arrays:
        a = np.ascontiguousarray(arr)
        h.update(str((a.dtype.str, a.shape)).encode())
        h.update(a.tobytes())
    return h.hexdigest()[:32]


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike, mode: str = "wb") -> Iterator[IO]:
    """Open a temporary file beside ``path`` and rename it onto ``path`` on success.

    A crash or an exception in the ``with`` body never leaves a half-written output behind (a
    later run, or a user, would otherwise mistake it for a result): the temporary file is
    removed and the exception propagates. The temporary lives in the same folder so that the
    final ``os.replace`` is a rename on one file system, which is atomic. Missing parent
    folders are created.

    ``mode`` is ``"wb"`` (binary) or ``"w"`` (text, UTF-8, ``\\n`` line endings).
    """
    if mode not in ("wb", "w"):
        raise ValueError(f"atomic_write mode must be 'wb' or 'w', got {mode!r}")
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    try:
        os.chmod(tmp_name, 0o666 & ~_UMASK)
        if mode == "wb":
            handle = os.fdopen(fd, "wb")
        else:
            handle = os.fdopen(fd, "w", encoding="utf-8", newline="\n")
    except BaseException:
        os.close(fd)
        os.unlink(tmp_name)
        raise
    try:
        with handle:
            yield handle
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp_name, target)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp_name)
        raise

"""Small file helpers: atomic replacement of output files, fingerprints of the data a file is keyed by."""

from __future__ import annotations

import contextlib
import contextvars
import errno
import hashlib
import os
import socket
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import IO

import numpy as np

from .errors import GGConvError

try:  # not on Windows: no folder locks there (FolderLock)
    import fcntl
except ImportError:
    fcntl = None  # type: ignore[assignment]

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
    folder = Path(path)
    reason = _unwritable(folder, create)
    if reason is not None:
        raise GGConvError(f"cannot write to {folder}: {reason}")
    return folder


def ensure_writable_file(path: str | os.PathLike) -> Path:
    """Check, changing nothing, that the file ``path`` can be written: see :func:`ensure_writable_dir`."""
    target = Path(path)
    reason = (
        "it is a folder (a file name is needed)" if target.is_dir() else _unwritable(target.parent, False)
    )
    if reason is not None:
        raise GGConvError(f"cannot write to {target}: {reason}")
    return target


def array_fingerprint(salt: str, *arrays) -> str:
    """32 hex digits of SHA-256 over ``salt`` and each array's dtype, shape and bytes: the key of a
    cache file, and what a checkpoint records of the mesh it was trained on."""
    h = hashlib.sha256(salt.encode())
    for arr in arrays:
        a = np.ascontiguousarray(arr)
        h.update(str((a.dtype.str, a.shape)).encode())
        h.update(a.tobytes())
    return h.hexdigest()[:32]


#: write errors that mean the disk (or the process's share of it) is full
_EDQUOT = getattr(errno, "EDQUOT", errno.ENOSPC)
NO_SPACE = {errno.ENOSPC, _EDQUOT, errno.EFBIG}


def write_failure(path: str | os.PathLike, exc: OSError) -> str:
    """The words for ``exc``, raised while writing ``path``: ``cannot write PATH: no space left on
    the device``, or the system's reason."""
    reasons = {
        errno.ENOSPC: "no space left on the device",
        _EDQUOT: "no space left (disk quota exceeded)",
        errno.EFBIG: "no space for it (larger than the file-size limit)",
    }
    return f"cannot write {path}: {reasons.get(exc.errno) or exc.strerror or exc}"


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike, mode: str = "wb") -> Iterator[IO]:
    """Open a temporary file beside ``path`` and rename it onto ``path`` on success.

    A crash or an exception in the ``with`` body never leaves a half-written output behind (a
    later run, or a user, would otherwise mistake it for a result): the temporary file is
    removed and the exception propagates. The temporary lives in the same folder so that the
    final ``os.replace`` is a rename on one file system, which is atomic. Missing parent
    folders are created. A temporary left by a process killed mid-write (``.NAME.*.tmp``) is
    removed by the next run that locks the folder (:class:`FolderLock`).

    ``mode`` is ``"wb"`` (binary) or ``"w"`` (text, UTF-8, ``\\n`` line endings).

    Raises:
        GGConvError: the file could not be written (a full disk among the reasons), naming it;
            whatever was at ``path`` before is left as it was.
    """
    if mode not in ("wb", "w"):
        raise ValueError(f"atomic_write mode must be 'wb' or 'w', got {mode!r}")
    target = Path(path)
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp_name = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    except OSError as exc:
        raise GGConvError(write_failure(target, exc)) from None
    try:
        os.chmod(tmp_name, 0o666 & ~_UMASK)
        handle: IO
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
    except BaseException as exc:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp_name)
        if isinstance(exc, OSError):
            raise GGConvError(write_failure(target, exc)) from None
        raise


LOCK_NAME = ".ggconv.lock"
_held: contextvars.ContextVar[list | None] = contextvars.ContextVar("ggconv_held_locks", default=None)


class FolderLock:
    """An exclusive lock on an output folder, so that two runs never write one folder at once.

    It is ``fcntl.flock`` on ``FOLDER/.ggconv.lock``, which the kernel releases when the process
    ends, however it ends: the lock of a process that crashed or was killed never blocks a later
    run (the file it leaves, holding the dead process's id, is taken over). Taking the lock also
    removes the temporaries a killed writer left (``.NAME.*.tmp``, :func:`atomic_write`) where
    ``tidy``. Where ``fcntl`` is missing (Windows) there is no lock.

    Args:
        folder: the folder (created if missing).
        tidy: remove stale temporaries under it once the lock is held.

    Raises:
        GGConvError: another process holds the folder (its pid and start in the message).
    """

    def __init__(self, folder: str | os.PathLike, tidy: bool = True):
        self.folder, self.tidy = Path(folder), tidy
        self._fd: int | None = None

    def acquire(self) -> FolderLock:
        self.folder.mkdir(parents=True, exist_ok=True)
        if fcntl is None:
            return self
        path = self.folder / LOCK_NAME
        while True:
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as exc:
                if exc.errno not in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                    os.close(fd)
                    raise
                owner = os.pread(fd, 200, 0).decode(errors="replace").strip() or "another process"
                os.close(fd)
                raise GGConvError(
                    f"{self.folder} is in use by another ggconv run ({owner}): wait for it to "
                    "end, or choose another --out"
                ) from None
            try:  # the last holder may have removed the file between our open and our lock
                same = os.stat(path).st_ino == os.fstat(fd).st_ino
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(fd)
        os.ftruncate(fd, 0)
        os.pwrite(
            fd,
            f"pid {os.getpid()} on {socket.gethostname()}, "
            f"since {time.strftime('%Y-%m-%d %H:%M:%S')}\n".encode(),
            0,
        )
        self._fd = fd
        if self.tidy:
            for stale in self.folder.rglob(".*.tmp"):
                with contextlib.suppress(OSError):
                    stale.unlink()
        return self

    def release(self) -> None:
        if self._fd is None:
            return
        with contextlib.suppress(OSError):
            os.unlink(self.folder / LOCK_NAME)
        os.close(self._fd)
        self._fd = None

    def __enter__(self) -> FolderLock:
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()


@contextlib.contextmanager
def lock_scope() -> Iterator[None]:
    """The folders :func:`hold_folder` locks inside this block stay locked until it ends (a
    command's run: ``ggconv``'s main and each mesh of a batch open one)."""
    token = _held.set([])
    try:
        yield
    finally:
        for lock in reversed(_held.get() or []):
            lock.release()
        _held.reset(token)


def hold_folder(folder: str | os.PathLike) -> None:
    """Lock the output folder ``folder`` until the enclosing :func:`lock_scope` ends; outside one
    (a library call), only check that no other process holds it.

    Raises:
        GGConvError: another process holds it.
    """
    held = _held.get()
    if held is not None and any(lock.folder.resolve() == Path(folder).resolve() for lock in held):
        return  # already this run's
    lock = FolderLock(folder).acquire()
    if held is None:
        lock.release()
    else:
        held.append(lock)

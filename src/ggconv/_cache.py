"""The on-disk cache of derived arrays (the operators, the field embeddings): files only their
user can read, each signed with a key only that user can read, so that a damaged file — or one
planted with the right structure but wrong values — is rebuilt, never used.

The folder is ``$GGCONV_CACHE_DIR`` or ``~/.cache/ggconv`` (created user-only, 0700). Its ``key``
file (32 random bytes, 0600, made on first use) keys an HMAC-SHA256 of each entry's name and
arrays, stored in the entry (an ``.npz`` of plain arrays, 0600). A plain checksum beside the data
would not do: whoever plants a file can compute it. A key file that is not a regular file of this
user's, readable by no one else, is not trusted: the cache is then neither read nor written.
"""

from __future__ import annotations

import contextlib
import hashlib
import hmac
import os
import secrets
import stat as st
import tempfile
from pathlib import Path

import numpy as np

KEY_NAME = "key"
_KEY_BYTES = 32
_MAC = "ggconv_mac"


def cache_dir(folder=None) -> Path:
    """``folder``, else ``$GGCONV_CACHE_DIR``, else ``~/.cache/ggconv``."""
    if folder is not None:
        return Path(folder)
    env = os.environ.get("GGCONV_CACHE_DIR")
    return Path(env) if env else Path.home() / ".cache" / "ggconv"


def _owned_privately(stat) -> bool:
    mine = not hasattr(os, "getuid") or stat.st_uid == os.getuid()
    return st.S_ISREG(stat.st_mode) and mine and not stat.st_mode & 0o077


def _key(folder: Path, create: bool) -> bytes | None:
    """The folder's signing key (made where ``create`` and missing), or None where there is none
    or it cannot be trusted."""
    path = folder / KEY_NAME
    flags = os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0)
    try:
        fd = os.open(path, flags)
    except FileNotFoundError:
        if not create:
            return None
        try:
            folder.mkdir(mode=0o700, parents=True, exist_ok=True)
            fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0), 0o600)
            with os.fdopen(fd, "wb") as fh:
                fh.write(secrets.token_bytes(_KEY_BYTES))
        except FileExistsError:  # another process made it first
            pass
        except OSError:
            return None
        return _key(folder, create=False)
    except OSError:
        return None
    with os.fdopen(fd, "rb") as fh:
        if not _owned_privately(os.fstat(fh.fileno())):
            return None
        key = fh.read(_KEY_BYTES + 1)
    return key if len(key) == _KEY_BYTES else None


def _mac(key: bytes, name: str, arrays: dict[str, np.ndarray]) -> str:
    h = hmac.new(key, name.encode(), hashlib.sha256)
    for field in sorted(arrays):
        a = np.ascontiguousarray(arrays[field])
        h.update(f"\0{field}:{a.dtype.str}:{a.shape}\0".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def load(name: str, folder=None) -> dict[str, np.ndarray] | None:
    """The arrays of the cache entry ``name`` (a file name), or None where there is none or it
    is damaged, foreign or unsigned (it is then rebuilt and saved again).

    Args:
        name: the entry's file name, which should hash everything its arrays depend on.
        folder: the cache folder (:func:`cache_dir`).

    Returns:
        The arrays by field name, or None.
    """
    folder = cache_dir(folder)
    path = folder / name
    if not path.is_file():
        return None
    key = _key(folder, create=False)
    if key is None:
        return None
    try:
        if not _owned_privately(path.stat()):
            return None
        with np.load(path, allow_pickle=False) as z:
            arrays = {field: z[field] for field in z.files}
        mac = str(arrays.pop(_MAC))
    except Exception:  # noqa: BLE001 - anything unreadable is a miss
        return None
    return arrays if hmac.compare_digest(mac, _mac(key, name, arrays)) else None


def save(name: str, arrays: dict, folder=None) -> Path | None:
    """Store ``arrays`` as the cache entry ``name`` (atomically, user-only, signed); None where the
    cache cannot be written (that only costs a rebuild next time).

    Args:
        name: the entry's file name.
        arrays: plain numeric arrays (or values numpy turns into them).
        folder: the cache folder (:func:`cache_dir`).

    Returns:
        The entry's path, or None.
    """
    folder = cache_dir(folder)
    key = _key(folder, create=True)
    if key is None:
        return None
    arrays = {field: np.asarray(value) for field, value in arrays.items()}
    tmp = None
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{name}.", suffix=".tmp", dir=folder)  # 0600
        with os.fdopen(fd, "wb") as fh:
            np.savez(fh, **arrays, **{_MAC: np.array(_mac(key, name, arrays))})  # type: ignore[arg-type]  # the stub reads ** as its own flags
        os.replace(tmp, folder / name)
    except OSError:
        if tmp is not None:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
        return None
    return folder / name

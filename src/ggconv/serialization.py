"""Model and checkpoint files that hold data only: tensors in safetensors, everything else as JSON.

A ``torch.save`` file is a pickle, and loading a pickle runs whatever code it names: a model file
someone hands you could do anything with your rights. ggconv's files are instead one
`safetensors <https://huggingface.co/docs/safetensors>`_ file each — a JSON header and raw tensor
bytes, a format that cannot carry code — with the rest of the state (configuration, epoch,
history, the optimizer's scalars) as JSON in the header's metadata. :func:`save_state` writes a
nested structure of dicts, lists, tuples, numbers, strings, tensors and numpy arrays;
:func:`load_state` gives it back, equal value for value (floats round-trip exactly), after checking:

* the file's size against the memory guard (:func:`ggconv._memory.require`) before reading it;
* that it is a safetensors file of the expected kind (a pickle — an earlier ggconv's ``.pt`` file
  — is recognized by its first bytes and refused in words, never unpickled);
* a SHA-256 digest of the kind, the JSON and every tensor's dtype, shape and bytes, stored in the
  header, so that a truncated or bit-flipped file is reported as damaged rather than loaded with
  wrong values.
"""

from __future__ import annotations

import hashlib
import io
import json
import struct
import zipfile
from pathlib import Path

import numpy as np
import safetensors.torch
import torch

from ._files import atomic_write
from ._memory import BASE_BYTES, require
from .errors import GGConvError

#: the one key of the safetensors header's metadata (one, since the library writes several keys
#: in no fixed order): a JSON object of the file's kind, the state's JSON and the digest
METADATA_KEY = "ggconv"
#: the safetensors library's own limit on the header (where the JSON of the state lives)
MAX_HEADER_BYTES = 100_000_000
#: peak bytes per byte of the file while loading it (the file's bytes, then the tensors made from them)
LOAD_BYTES_PER_FILE_BYTE = 3
_SPECIAL = ("$tensor", "$array", "$tuple", "$items")


class StateFileError(GGConvError):
    """A model or checkpoint file that is missing, foreign, of another kind, or damaged.

    Raised by :func:`load_state`; a :class:`~ggconv.errors.GGConvError`, so the command line reports
    it in one line.
    """


def save_state(path: str | Path, state, kind: str) -> Path:
    """Write ``state`` to ``path`` (atomically) as a safetensors file of ``kind``.

    The tensors and arrays go into the file's tensors, everything else into the JSON of its header,
    with the SHA-256 digest that :func:`load_state` checks (module docstring).

    Args:
        path: the file to write (any name; ggconv's own end in ``.safetensors``).
        state (object): dicts (any keys of the types below), lists, tuples, ``str``, ``int``,
            ``float``, ``bool``, ``None``, torch tensors (dense, any device: stored from the CPU) and
            numpy arrays of numeric dtypes.
        kind: what the file is (``"checkpoint"``, ``"denoise-model"``, ...); :func:`load_state`
            refuses a file of another kind.

    Returns:
        ``path``.

    Raises:
        TypeError: ``state`` holds a value of another type (it would not come back as it was): a
            numpy array of a non-numeric dtype, a sparse tensor, or an object of another class.
    """
    tensors: dict = {}
    tree = json.dumps(_encode(state, tensors, set()), separators=(",", ":"))
    header = {"kind": kind, "state": tree, "sha256": _digest(kind, tree, tensors)}
    data = safetensors.torch.save(tensors, metadata={METADATA_KEY: json.dumps(header, sort_keys=True)})
    path = Path(path)
    with atomic_write(path, "wb") as fh:
        fh.write(data)
    return path


def load_state(path: str | Path, kind: str, *, what: str, remedy: str):
    """Read a file written by :func:`save_state` with the same ``kind``.

    Args:
        path: the file.
        kind: the kind it must be.
        what: the file in words, for the errors ("a model written by 'ggconv denoise-train'").
        remedy: what the user can do about a file that cannot be used ("re-train it with ...").

    Returns:
        (object): The state as it was saved (numpy arrays as numpy arrays, tensors on the CPU).

    Raises:
        StateFileError: the file is missing or cannot be read, is a pickle, is not a safetensors file,
            is of another kind, or is damaged (its digest does not match).
        GGConvError: it is larger than the memory available to load it.
    """
    path = Path(path)
    if not path.is_file():
        raise StateFileError(f"{path}: no such file" + (" (it is a folder)" if path.is_dir() else ""))
    size = path.stat().st_size
    require(BASE_BYTES + LOAD_BYTES_PER_FILE_BYTE * size, f"reading {path} ({size:,} bytes)")
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise StateFileError(f"{path}: cannot be read ({exc.strerror or exc})") from None
    pickled = _pickle_kind(data)
    if pickled:
        raise StateFileError(
            f"{path}: {pickled}, which ggconv does not load, since loading a pickle can "
            f"run any code it holds (files of ggconv before 0.2 were pickles); {remedy}"
        )
    header = _header(data)
    if header is None:
        raise StateFileError(f"{path}: not {what} (not a safetensors file of ggconv); {remedy}")
    found = header.get("kind")
    if found != kind:
        raise StateFileError(
            f"{path}: not {what}"
            + (
                f" (it is a ggconv {found} file)"
                if isinstance(found, str)
                else " (a safetensors file, but not one of ggconv)"
            )
        )
    damaged = f"{path}: damaged (truncated or altered: it does not match its checksum); {remedy}"
    try:
        tensors = safetensors.torch.load(data)
    except Exception:  # noqa: BLE001 - the library's own error for an inconsistent file
        raise StateFileError(damaged) from None
    del data
    tree = header.get("state")
    if not isinstance(tree, str) or header.get("sha256") != _digest(kind, tree, tensors):
        raise StateFileError(damaged)
    try:
        return _decode(json.loads(tree), tensors)
    except (ValueError, KeyError, TypeError, AttributeError, RecursionError):
        raise StateFileError(damaged) from None


def _pickle_kind(data: bytes) -> str | None:
    """What a pickle-based file is, from its bytes, or None: ``torch.save``'s zip archive (with a
    ``data.pkl`` member; the archive's table of contents is read, nothing in it), or a raw pickle."""
    if data[:4] == b"PK\x03\x04":
        try:
            names = zipfile.ZipFile(io.BytesIO(data)).namelist()
        except (zipfile.BadZipFile, ValueError, OSError):
            return "a zip archive"
        return (
            "a PyTorch pickle (torch.save)" if any(n.endswith("data.pkl") for n in names) else "a zip archive"
        )
    if data[:1] == b"\x80" and data[1:2] in (b"\x02", b"\x03", b"\x04", b"\x05"):
        return "a Python pickle"
    return None


def _header(data: bytes) -> dict | None:
    """ggconv's header in the metadata of a safetensors file (``{}`` for another program's
    safetensors file), or None where ``data`` is not a safetensors file."""
    if len(data) < 8:
        return None
    (length,) = struct.unpack("<Q", data[:8])
    if length > min(len(data) - 8, MAX_HEADER_BYTES):
        return None
    try:
        header = json.loads(data[8 : 8 + length])
        ours = json.loads(header.get("__metadata__", {}).get(METADATA_KEY, "{}"))
    except (ValueError, RecursionError, AttributeError, TypeError):
        return None
    return ours if isinstance(ours, dict) else {}


def _digest(kind: str, tree: str, tensors: dict) -> str:
    """SHA-256 of the kind, the JSON tree and each tensor's name, dtype, shape and bytes."""
    h = hashlib.sha256()
    for part in (kind, tree):
        h.update(part.encode())
        h.update(b"\0")
    for name in sorted(tensors):
        t = tensors[name]
        h.update(f"{name}:{t.dtype}:{tuple(t.shape)}".encode())
        h.update(t.reshape(-1).view(torch.uint8).numpy().data if t.numel() else b"")
    return h.hexdigest()


def _encode(value, tensors: dict, storages: set):
    if value is None or isinstance(value, (str, bool, int, float)):
        return value
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, (torch.Tensor, np.ndarray)):
        is_array = isinstance(value, np.ndarray)
        if isinstance(value, np.ndarray):
            if value.dtype.kind not in "biuf":
                raise TypeError(f"cannot store a numpy array of dtype {value.dtype} in a state file")
            value = torch.from_numpy(np.ascontiguousarray(value))
        if value.layout != torch.strided:
            raise TypeError(f"cannot store a {value.layout} tensor in a state file")
        tensor = value.detach().cpu().contiguous()
        pointer = tensor.untyped_storage().data_ptr()
        if pointer in storages or tensor.untyped_storage().nbytes() != tensor.nbytes:
            tensor = tensor.clone()  # safetensors refuses tensors that share memory
        storages.add(tensor.untyped_storage().data_ptr())
        name = str(len(tensors))
        tensors[name] = tensor
        return {"$array" if is_array else "$tensor": name}
    if isinstance(value, tuple):
        return {"$tuple": [_encode(v, tensors, storages) for v in value]}
    if isinstance(value, list):
        return [_encode(v, tensors, storages) for v in value]
    if isinstance(value, dict):
        if all(isinstance(k, str) and not k.startswith("$") for k in value):
            return {k: _encode(v, tensors, storages) for k, v in value.items()}
        return {
            "$items": [
                [_encode(k, tensors, storages), _encode(v, tensors, storages)] for k, v in value.items()
            ]
        }
    raise TypeError(f"cannot store a {type(value).__name__} in a state file")


def _decode(node, tensors: dict):
    if isinstance(node, list):
        return [_decode(v, tensors) for v in node]
    if not isinstance(node, dict):
        return node
    if len(node) == 1 and next(iter(node)) in _SPECIAL:
        ((tag, body),) = node.items()
        if tag == "$tensor":
            return tensors[body]
        if tag == "$array":
            return tensors[body].numpy()
        if tag == "$tuple":
            return tuple(_decode(v, tensors) for v in body)
        return {_decode(k, tensors): _decode(v, tensors) for k, v in body}
    return {k: _decode(v, tensors) for k, v in node.items()}

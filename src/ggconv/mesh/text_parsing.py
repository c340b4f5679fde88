"""Number parsing shared by the text readers (OBJ, OFF, ASCII PLY): whole blocks of lines at once,
with one-line errors naming the file."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import MeshError
from .polygons import Polygons


def parse_floats(text: str, what: str, path: Path) -> np.ndarray:
    """The whitespace-separated numbers of ``text`` as float64, in one call.

    Args:
        text: the numbers, separated by any whitespace.
        what: what the values are, for the error message.
        path: the file, for the error message.

    Returns:
        A flat float64 array of the numbers.

    Raises:
        MeshError: a token is not a number.
    """
    try:
        return np.array(text.split(), dtype=np.float64)
    except ValueError:
        raise MeshError(f"{path}: could not parse the {what} lines as numbers") from None


def parse_ints(text: str, what: str, path: Path) -> np.ndarray:
    """The whitespace-separated integers of ``text`` as int64, in one call.

    Args:
        text: the integers, separated by any whitespace.
        what: what the values are, for the error message.
        path: the file, for the error message.

    Returns:
        A flat int64 array of the integers.

    Raises:
        MeshError: a token is not an integer, or does not fit in int64.
    """
    try:
        return np.array(text.split(), dtype=np.int64)
    except (ValueError, OverflowError):
        raise MeshError(f"{path}: could not parse {what} as integers") from None


def first_columns(bodies: list[str], ncols: int, minimum: int, what: str, path: Path) -> np.ndarray:
    """The first ``ncols`` numbers of each line (lines may carry extra values, e.g. colours).

    Lines with fewer than ``ncols`` (but at least ``minimum``) numbers are padded with zeros.

    Args:
        bodies: the lines, without their keyword.
        ncols: how many numbers to keep per line.
        minimum: the fewest numbers a line may hold.
        what: what the values are, for the error message.
        path: the file, for the error message.

    Returns:
        A (len(bodies), ncols) float64 array; (0, ncols) for no lines.

    Raises:
        MeshError: a number does not parse, or a line holds fewer than ``minimum`` numbers.
    """
    if not bodies:
        return np.zeros((0, ncols))
    values = parse_floats(" ".join(bodies), what, path)
    n = len(bodies)
    for width in (ncols, ncols + 1, 2 * ncols):  # the common uniform layouts
        if values.size == width * n:
            return values.reshape(n, width)[:, :ncols]
    rows = [b.split() for b in bodies]
    short = [i for i, r in enumerate(rows) if len(r) < minimum]
    if short:
        raise MeshError(f"{path}: {what} line {short[0] + 1} has fewer than {minimum} numbers")
    padded = [(r + ["0"] * ncols)[:ncols] for r in rows]
    return parse_floats(" ".join(" ".join(r) for r in padded), what, path).reshape(n, ncols)


def read_text(path: Path, kind: str) -> str:
    """The text of a text mesh file, decoded as latin-1 (which never fails).

    Args:
        path: the file.
        kind: the format's name, for the error message (``"OBJ"``, ``"OFF"``).

    Returns:
        The whole file as a string.

    Raises:
        MeshError: the first 64 KiB hold a NUL byte (binary data, not a text file).
    """
    data = path.read_bytes()
    if b"\x00" in data[:65536]:
        raise MeshError(f"{path}: binary data, not a text {kind} file")
    # latin-1 never fails; every number and keyword is ASCII anyway.
    return data.decode("latin-1")


def parse_counted_rows(lines: list[str], path: Path, what: str) -> Polygons:
    """Rows ``k i_1 ... i_k [extra values]`` (OFF faces, ASCII PLY face lists) to polygons.

    Args:
        lines: the rows, one polygon each.
        path: the file, for the error messages.
        what: the plural of what a row is, for the error messages (``"faces"``).

    Returns:
        The polygons, one per row (no faces for no rows).

    Raises:
        MeshError: a row is empty, its count or an index does not parse, or a row lists fewer
            indices than its count (or a negative count).
    """
    if not lines:
        return Polygons(np.zeros(0, np.int64), np.zeros(1, np.int64))
    n = len(lines)
    rows = [ln.split() for ln in lines]
    widths = np.fromiter(map(len, rows), dtype=np.int64, count=n)
    if np.all(widths == widths[0]) and widths[0] >= 1:
        values = parse_ints(" ".join(" ".join(r) for r in rows), what, path).reshape(n, -1)
        k = values[:, 0]
        if np.all(k == k[0]) and 0 <= k[0] <= widths[0] - 1:
            k0 = int(k[0])
            return Polygons(values[:, 1 : 1 + k0].reshape(-1), np.arange(n + 1, dtype=np.int64) * k0)
    try:
        counts = np.array([r[0] for r in rows if r] if all(rows) else [], dtype=np.int64)
    except ValueError:
        raise MeshError(f"{path}: could not parse the vertex count of a {what[:-1]}") from None
    if counts.size != n:
        raise MeshError(f"{path}: empty {what[:-1]} line")
    if np.any(counts < 0) or np.any(counts > widths - 1):
        bad = int(np.argmax((counts < 0) | (counts > widths - 1)))
        raise MeshError(
            f"{path}: {what[:-1]} {bad + 1} lists fewer indices than its count {int(counts[bad])}"
        )
    flat = parse_ints(" ".join(" ".join(r[1 : 1 + c]) for r, c in zip(rows, counts.tolist())), what, path)
    return Polygons(flat, np.concatenate([[0], np.cumsum(counts)]).astype(np.int64))

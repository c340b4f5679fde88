"""OBJ: our own reader (``v``, ``vt`` and ``f`` lines; polygons and face-varying UVs kept)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import MeshError
from .model import Mesh
from .polygons import Polygons
from .text_parsing import first_columns, parse_ints, read_text
from .weld import mesh_from_arrays


def read_obj(path: Path, normalize: bool, name: str) -> Mesh:
    """Our own OBJ reader: ``v``, ``vt`` and ``f`` lines, everything else ignored.

    Face tokens may be ``a``, ``a/b``, ``a/b/c`` or ``a//c``; negative indices count back
    from the last ``v`` (or ``vt``) line read so far; polygons of any size are kept. UVs are
    face-varying (per corner), as the file stores them, so UV seams survive welding. A file
    without ``f`` lines is a point cloud. Texture indices out of range, or given for only some
    corners, leave the mesh without UVs (with a warning).

    Args:
        path: the file to read.
        normalize: apply the normalization of docs/paper.md#frame (as :func:`~ggconv.mesh.load_mesh`
            passes it); ``False`` keeps the file's coordinates.
        name: the name the mesh gets.

    Returns:
        The computational mesh (:func:`~ggconv.mesh.mesh_from_arrays`), with notes on what the
        reader skipped or ignored prepended to its warnings.

    Raises:
        MeshError: the file holds binary data, has no ``v`` lines, a ``v`` line with fewer than 3
            numbers, numbers or face tokens that do not parse, a face index 0, a negative index
            pointing before the first vertex, or a face index past the last vertex.
    """
    text = read_text(path, "OBJ")
    v_bodies: list[str] = []
    vt_bodies: list[str] = []
    f_bodies: list[str] = []
    f_v_seen: list[int] = []  # v lines before each f line, for relative (negative) indices
    f_vt_seen: list[int] = []
    for line in text.splitlines():
        head = line[:3]
        if head[:2] == "v ":
            v_bodies.append(line[2:])
        elif head[:2] == "f ":
            f_bodies.append(line[2:])
            f_v_seen.append(len(v_bodies))
            f_vt_seen.append(len(vt_bodies))
        elif head == "vt ":
            vt_bodies.append(line[3:])
        elif not head or head[0] == "#" or head == "vn ":
            continue
        else:  # leading whitespace, tabs or other keywords: the slow, general way
            parts = line.split(None, 1)
            if not parts:
                continue
            key, body = parts[0], (parts[1] if len(parts) > 1 else "")
            if key == "v":
                v_bodies.append(body)
            elif key == "vt":
                vt_bodies.append(body)
            elif key == "f":
                f_bodies.append(body)
                f_v_seen.append(len(v_bodies))
                f_vt_seen.append(len(vt_bodies))
    if not v_bodies:
        raise MeshError(f"{path}: no vertices ('v' lines) in this OBJ file")
    vertices = first_columns(v_bodies, 3, 3, "vertex", path)
    n_v = vertices.shape[0]
    if not f_bodies:
        return mesh_from_arrays(vertices, None, name=name, normalize=normalize, n_faces_input=0)

    n_f = len(f_bodies)
    joined = " ".join(f_bodies)
    tokens = joined.split()
    # Per-line token counts without splitting every line: with single spaces as the only
    # separators a line holds (spaces + 1) tokens; every line has at least (tokens - 1) spaces,
    # so if the totals agree, every line does. Otherwise split line by line.
    sizes = np.fromiter(map(str.count, f_bodies, [" "] * n_f), dtype=np.int64, count=n_f) + 1
    if "\t" in joined or int(sizes.sum()) != len(tokens):
        sizes = np.fromiter((len(b.split()) for b in f_bodies), dtype=np.int64, count=n_f)
    n_tok = len(tokens)
    if "/" in joined:
        slashes = np.fromiter(map(str.count, tokens, ["/"] * n_tok), dtype=np.int64, count=n_tok)
    else:
        slashes = np.zeros(n_tok, np.int64)
    vt_idx = None
    if n_tok == 0:
        v_idx = np.zeros(0, np.int64)
    elif np.all(slashes == 0):
        v_idx = parse_ints(joined, "face indices", path)
    elif np.all(slashes == 1):
        pairs = parse_ints(joined.replace("/", " "), "face indices", path)
        if pairs.size != 2 * n_tok:
            raise MeshError(f"{path}: malformed face tokens (expected a/b)")
        v_idx, vt_idx = pairs[0::2], pairs[1::2]
    elif np.all(slashes == 2) and "//" not in joined:
        triples = parse_ints(joined.replace("/", " "), "face indices", path)
        if triples.size != 3 * n_tok:
            raise MeshError(f"{path}: malformed face tokens (expected a/b/c)")
        v_idx, vt_idx = triples[0::3], triples[1::3]
    else:  # a//c or a mixture: per token
        if np.any(slashes > 2):
            raise MeshError(f"{path}: malformed face token {tokens[int(np.argmax(slashes > 2))]!r}")
        token_parts = [t.split("/") for t in tokens]
        v_idx = parse_ints(" ".join(p[0] for p in token_parts), "face indices", path)
        vt_idx = parse_ints(
            " ".join((p[1] if len(p) > 1 and p[1] else "0") for p in token_parts), "texture indices", path
        )
        if v_idx.size != n_tok:
            raise MeshError(f"{path}: malformed face tokens")

    v_seen = np.repeat(np.asarray(f_v_seen, np.int64), sizes)
    if np.any(v_idx == 0):
        raise MeshError(f"{path}: face index 0 (OBJ indices start at 1; negative ones count back)")
    v_idx = np.where(v_idx < 0, v_seen + v_idx, v_idx - 1)
    if np.any(v_idx < 0):
        raise MeshError(f"{path}: a negative face index points before the first vertex")
    if np.any(v_idx >= n_v):
        raise MeshError(f"{path}: face index {int(v_idx.max()) + 1} is past the {n_v:,} vertices")

    corner_uvs = None
    notes: list[str] = []
    if vt_idx is not None and vt_bodies:
        uvs = first_columns(vt_bodies, 2, 1, "texture coordinate", path)
        vt_seen = np.repeat(np.asarray(f_vt_seen, np.int64), sizes)
        vt_idx = np.where(vt_idx < 0, vt_seen + vt_idx, vt_idx - 1)  # missing (0) becomes -1
        missing = vt_idx == -1
        if np.any(vt_idx >= uvs.shape[0]) or np.any(vt_idx < -1):
            notes.append("texture indices out of range: UVs ignored")
        elif missing.all():
            pass
        elif missing.any():
            notes.append("only some face corners have texture coordinates: UVs ignored")
        else:
            corner_uvs = uvs[vt_idx]
    offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
    return mesh_from_arrays(
        vertices,
        Polygons(v_idx, offsets),
        corner_uvs=corner_uvs,
        name=name,
        normalize=normalize,
        n_faces_input=n_f,
        warnings=notes,
    )

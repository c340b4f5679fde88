"""Rendered training data for intrinsic neural fields (``ggconv field-data``, issue 7, Task D).

Koestler et al., *Intrinsic Neural Fields* (ECCV 2022), learn a texture as a field on the
surface from posed images. This module makes such data from a textured mesh, so that every
pixel's surface point is known exactly:

* **Cameras.** ``N = train + val + test`` pinhole cameras (:class:`ggconv.render.camera.PinholeCamera`,
  OpenCV conventions: camera x right, y down, z forward, pixel centres at integer coordinates)
  with their eyes on a Fibonacci sphere around the bounding-sphere centre (bounding-box centre,
  radius the farthest vertex), all looking at that centre, at the distance where the bounding
  sphere fills 95% of the narrower field of view. The sphere is turned by a random rotation
  drawn from ``seed``, so a seed gives other viewpoints and the same seed the same ones. The
  world ``+y`` is drawn upwards (``+z`` for a view along ``y``).
* **Splits, interleaved.** The Fibonacci sequence runs from one pole to the other, each point
  a golden angle further round. Test views take evenly spaced places in that sequence, val
  views evenly spaced places among the rest, train views all the others: every val/test view
  has train views on both sides, so the held-out views are novel viewpoints *between* the
  training views, not a region the training never saw.
* **Pixels.** One ray per pixel centre (Embree, or the numpy rasterizer, perspective-correct),
  no anti-aliasing. An object pixel's colour is the unlit texture colour, looked up bilinearly
  (wrapping) at the UV interpolated with the hit's barycentric weights, rounded to 8 bits;
  the background is white. Per view we store the image, the object mask and, for every mask
  pixel (row-major, as ``np.flatnonzero(mask)``), the hit triangle and its barycentric weights
  (float32). The colours are computed *from the stored float32 weights*, so
  :func:`texture_colors` on the stored data gives the stored image exactly.
* **Mesh.** The welded computational mesh of :func:`ggconv.load_mesh` (UV-seam duplicates are
  one vertex: the field lives on the surface, not on the texture chart) in ggconv's normalized
  frame; the face-varying ``corner_uvs`` are used for the texture lookup only.

On disk (the folder ``DATA``), built in a temporary sibling folder and renamed into place, so
an interrupted run never leaves a half-written ``DATA``::

    field_data.json     format, version, mesh source, texture, size, split counts, seed, fov,
                        n_vertices, n_triangles, views [{file, image, split, index, view}]
    mesh.npz            vertices, triangles, corner_uvs (+ center, scale of the normalization)
    texture.png         the texture as sampled (8-bit RGB)
    views/NNN.npz       image, mask, face, bary, eye, target, up, fov_degrees, intrinsics,
                        world_to_camera, width, height   (NNN: the view's number in the sequence)
    images/<split>_NNN.png   the images, to look at (NNN: the index within the split)
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import shutil
import sys
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image
from tqdm.auto import tqdm

from .._files import _UMASK
from ..errors import GGConvError
from ..mesh import Mesh, load_mesh
from ..render.camera import PinholeCamera
from ..render.layout import parse_size
from ..render.raster import Hits
from ..render.raycast import Scene
from ..render.texture import load_texture
from ..render.texture import texture_colors as hit_texture_colors  # this module's texture_colors wraps it

__all__ = [
    "FieldView",
    "FieldData",
    "make_field_data",
    "load_field_data",
    "parse_split",
    "texture_colors",
    "fibonacci_directions",
    "interleaved_splits",
    "FORMAT",
    "VERSION",
]

FORMAT = "ggconv-field-data"
VERSION = 1
SPLITS = ("train", "val", "test")
_FILL = 0.95  # the bounding sphere covers this share of the narrower field of view
_MAX_VIEWS = 10_000
_CAMERA_KEYS = ("eye", "target", "up", "fov_degrees", "intrinsics", "world_to_camera", "width", "height")
_VIEW_KEYS = ("image", "mask", "face", "bary") + _CAMERA_KEYS


@dataclass
class FieldView:
    """One rendered view: the picture, which pixels show the object, and where they hit it.

    Attributes:
        split: ``"train"``, ``"val"`` or ``"test"``.
        image: (H, W, 3) uint8, white background.
        mask: (H, W) bool, the object pixels.
        face: (m,) int64: the hit triangle of each mask pixel (row-major order).
        bary: (m, 3) float32: the barycentric weights of its 3 corners (sum 1).
        camera: eye, target, up, fov_degrees, intrinsics, world_to_camera, width, height.
    """

    split: str  # "train" | "val" | "test"
    image: np.ndarray  # (H, W, 3) uint8, white background
    mask: np.ndarray  # (H, W) bool, object pixels
    face: np.ndarray  # (m,) int64: hit triangle of each mask pixel (row-major order)
    bary: np.ndarray  # (m, 3) float32: barycentric weights of its 3 corners (sum 1)
    camera: dict  # eye, target, up, fov_degrees, intrinsics, world_to_camera, width, height

    @property
    def colors(self) -> np.ndarray:
        """(m, 3) float32 in [0, 1]: the colours of the mask pixels, in the order of ``face``."""
        return self.image[self.mask].astype(np.float32) / 255.0

    @property
    def pixels(self) -> np.ndarray:
        """(m,) int64 flat pixel index (``row * W + col``) of each mask pixel."""
        return np.flatnonzero(self.mask)


@dataclass
class FieldData:
    """A ``field-data`` folder, loaded: the mesh the field lives on and the rendered views.

    Attributes:
        path: the folder.
        vertices: (n_v, 3) float64, the welded computational mesh, normalized frame.
        triangles: (n_t, 3) int64.
        corner_uvs: (n_t, 3, 2) float64.
        size: (width, height) of every view.
        views: the views, in sequence order.
        meta: the contents of field_data.json.
    """

    path: Path
    vertices: np.ndarray  # (n_v, 3) float64, welded computational mesh, normalized frame
    triangles: np.ndarray  # (n_t, 3) int64
    corner_uvs: np.ndarray  # (n_t, 3, 2) float64
    size: tuple[int, int]  # (width, height)
    views: list[FieldView]
    meta: dict  # the contents of field_data.json

    def split(self, name: str) -> list[FieldView]:
        """The views of one split, in sequence order.

        Args:
            name: ``"train"``, ``"val"`` or ``"test"``.

        Returns:
            The split's views.

        Raises:
            GGConvError: ``name`` is not a split.
        """
        if name not in SPLITS:
            raise GGConvError(f"unknown split {name!r}; use one of: {', '.join(SPLITS)}")
        return [v for v in self.views if v.split == name]

    @property
    def texture_path(self) -> Path:
        """The texture as sampled, copied into the folder (8-bit RGB PNG)."""
        return self.path / self.meta.get("texture_file", "texture.png")


# --------------------------------------------------------------------------------------------
# Options
# --------------------------------------------------------------------------------------------


def parse_split(split: Any) -> tuple[int, int, int]:
    """``"40:5:20"`` or ``(40, 5, 20)`` -> validated (train, val, test) view counts, each >= 1.

    Args:
        split: a string ``"TRAIN:VAL:TEST"`` or a sequence of three counts.

    Returns:
        The three counts.

    Raises:
        GGConvError: the split does not parse, does not have three counts, a count is below 1, or
            the views would be more than 10,000.
    """
    if isinstance(split, str):
        parts = split.split(":")
        try:
            counts = tuple(int(p) for p in parts)
        except ValueError:
            raise GGConvError(f"bad split {split!r}; write it as TRAIN:VAL:TEST, e.g. 40:5:20") from None
    else:
        try:
            counts = tuple(int(c) for c in split)
        except (TypeError, ValueError):
            raise GGConvError(f"bad split {split!r}; give three view counts (train, val, test)") from None
    if len(counts) != 3:
        raise GGConvError(f"bad split {split!r}; give three view counts TRAIN:VAL:TEST, e.g. 40:5:20")
    if min(counts) < 1:
        raise GGConvError(f"split counts must be positive, got {':'.join(map(str, counts))}")
    if sum(counts) > _MAX_VIEWS:
        raise GGConvError(f"{sum(counts)} views is too many (at most {_MAX_VIEWS})")
    return counts  # type: ignore[return-value]


def _check_fov(fov_degrees: Any) -> float:
    try:
        fov = float(fov_degrees)
    except (TypeError, ValueError):
        raise GGConvError(f"bad field of view {fov_degrees!r}; give degrees") from None
    if not 1.0 <= fov <= 150.0:
        raise GGConvError(f"the field of view must be between 1 and 150 degrees, got {fov:g}")
    return fov


# --------------------------------------------------------------------------------------------
# Cameras and splits
# --------------------------------------------------------------------------------------------


def _random_rotation(seed: int) -> np.ndarray:
    """A rotation matrix drawn uniformly (QR of a Gaussian matrix with the sign fix) from seed."""
    rng = np.random.default_rng(seed)
    q, r = np.linalg.qr(rng.standard_normal((3, 3)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return q


def fibonacci_directions(n: int, seed: int = 0) -> np.ndarray:
    """(n, 3) unit vectors on a Fibonacci sphere, in sequence order, turned by a rotation from seed.

    Point ``i`` has height ``1 - (2i + 1) / n`` and azimuth ``i`` golden angles: the points
    cover the sphere evenly, and consecutive points are near in height, far round.

    Args:
        n: the number of points.
        seed: draws the rotation (uniform; the same seed gives the same directions; default 0).

    Returns:
        The (n, 3) unit vectors.
    """
    i = np.arange(n, dtype=np.float64)
    z = 1.0 - (2.0 * i + 1.0) / n
    rho = np.sqrt(np.maximum(1.0 - z * z, 0.0))
    phi = i * math.pi * (3.0 - math.sqrt(5.0))
    points = np.column_stack([rho * np.cos(phi), z, rho * np.sin(phi)])  # poles along y
    return points @ _random_rotation(seed).T


def _evenly_spaced(n: int, k: int) -> np.ndarray:
    """k of the positions 0..n-1, evenly spread, none at the ends unless k is large."""
    return np.floor((np.arange(k) + 0.5) * n / k).astype(np.int64)


def interleaved_splits(counts: tuple[int, int, int]) -> list[str]:
    """The split of each view of the sequence, interleaved (see the module docstring).

    Test views are evenly spaced through the sequence, val views evenly spaced among the rest,
    train views everywhere else.

    Args:
        counts: the (train, val, test) view counts.

    Returns:
        ``"train"``, ``"val"`` or ``"test"`` for each of the ``sum(counts)`` views, in sequence
        order.
    """
    n_train, n_val, n_test = counts
    n = n_train + n_val + n_test
    labels = np.array(["train"] * n, dtype=object)
    test = _evenly_spaced(n, n_test)
    labels[test] = "test"
    rest = np.flatnonzero(labels == "train")
    labels[rest[_evenly_spaced(rest.size, n_val)]] = "val"
    return [str(s) for s in labels]


def _cameras(vertices: np.ndarray, n: int, size: tuple[int, int], fov: float, seed: int):
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    center = (lo + hi) / 2.0
    radius = float(np.sqrt(((vertices - center) ** 2).sum(axis=1).max()))
    if not radius > 0:
        raise GGConvError("the mesh has no extent to look at")
    w, h = size
    half_v = math.radians(fov) / 2.0
    half_min = min(half_v, math.atan(math.tan(half_v) * w / h))
    # The sphere of radius r seen from distance d spans the half-angle asin(r / d).
    distance = radius / math.sin(math.atan(_FILL * math.tan(half_min)))
    directions = fibonacci_directions(n, seed)
    world_up = np.array([0.0, 1.0, 0.0])
    cams = []
    for d in directions:
        up = world_up if abs(d @ world_up) < 0.999 else np.array([0.0, 0.0, 1.0])
        cams.append(PinholeCamera(center + distance * d, center, up, w, h, fov))
    return cams


def _camera_record(cam) -> dict:
    return {
        "eye": cam.eye.copy(),
        "target": cam.target.copy(),
        "up": np.asarray(cam.up, np.float64),
        "fov_degrees": float(cam.fov_degrees),
        "intrinsics": cam.intrinsics,
        "world_to_camera": cam.world_to_camera,
        "width": int(cam.width),
        "height": int(cam.height),
    }


# --------------------------------------------------------------------------------------------
# Colours
# --------------------------------------------------------------------------------------------


def texture_colors(texture: Any, corner_uvs: np.ndarray, face: np.ndarray, bary: np.ndarray) -> np.ndarray:
    """(m, 3) float64 in [0, 1]: the texture sampled bilinearly (wrapping) at the UVs that the
    barycentric weights ``bary`` (m, 3) interpolate in the triangles ``face`` (m,).

    This is the lookup that made the images: ``np.rint(texture_colors(...) * 255)`` on a view's
    stored ``face`` and ``bary`` is its stored image on the mask.

    Args:
        texture: an image path or an (H, W, 3) array (uint8, or floats in [0, 1]).
        corner_uvs: (n_t, 3, 2) texture coordinates at each triangle corner.
        face: (m,) the hit triangles.
        bary: (m, 3) the barycentric weights (used at float32 precision, as stored).

    Returns:
        The (m, 3) float64 colours, clipped to [0, 1].

    Raises:
        GGConvError: the texture cannot be read or is not an image
            (:func:`~ggconv.render.texture.load_texture`).
    """
    return _sample(load_texture(texture), np.asarray(corner_uvs, dtype=np.float64), face, bary)


def _sample(tex: np.ndarray, corner_uvs: np.ndarray, face: np.ndarray, bary: np.ndarray) -> np.ndarray:
    """:func:`texture_colors` on a texture already loaded as floats (no per-view reload)."""
    face = np.asarray(face, dtype=np.int64)
    weights = np.asarray(bary, dtype=np.float32).astype(np.float64)  # the stored precision
    hits = Hits(np.arange(face.size), face, weights, face.size)
    return np.clip(hit_texture_colors(hits, corner_uvs, tex), 0.0, 1.0)


def _to_uint8(colors: np.ndarray) -> np.ndarray:
    return np.rint(colors * 255.0).astype(np.uint8)


# --------------------------------------------------------------------------------------------
# The folder
# --------------------------------------------------------------------------------------------


def _check_out(out: Path) -> None:
    if out.exists() and not out.is_dir():
        raise GGConvError(f"{out}: exists and is not a folder")
    if out.is_dir() and any(out.iterdir()) and not (out / "field_data.json").is_file():
        raise GGConvError(f"{out}: exists and is not a field-data folder; remove it or choose another --out")


@contextlib.contextmanager
def _atomic_folder(out: Path):
    """Yield a temporary sibling folder; on success it replaces ``out``, on failure it goes."""
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent))
    try:
        os.chmod(tmp, 0o777 & ~_UMASK)
        yield tmp
        old = None
        if out.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".old", dir=out.parent))
            os.rmdir(old)
            os.rename(out, old)
        os.rename(tmp, out)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _savez(path: Path, **arrays) -> None:
    with open(path, "wb") as fh:
        np.savez_compressed(fh, **arrays)


def _save_png(path: Path, image: np.ndarray) -> None:
    Image.fromarray(image).save(path, format="PNG")


def make_field_data(
    mesh,
    texture,
    out,
    *,
    split=(40, 5, 20),
    size=(256, 256),
    seed: int = 0,
    fov_degrees: float = 40.0,
    progress: bool = True,
    backend: str | None = None,
) -> FieldData:
    """Render the textured mesh from ``sum(split)`` cameras and write the folder ``out``.

    Every check (split, size, fov, output path, texture, mesh and its UVs) runs before anything
    is written; bad input raises :class:`~ggconv.errors.GGConvError`. The folder is built in a
    temporary sibling and renamed into place (the module docstring lists its files).

    Args:
        mesh (str | os.PathLike | ggconv.mesh.Mesh): a path, ``"builtin:NAME"`` or :class:`ggconv.Mesh`; must
            have texture coordinates.
        texture (str | os.PathLike | np.ndarray): an image path or (H, W, 3) array; it is sampled
            as 8-bit RGB (what ``texture.png`` holds).
        out (str | os.PathLike): the folder to write (replaced if it is a field-data folder
            already).
        split (tuple[int, int, int] | str): (train, val, test) counts or ``"TRAIN:VAL:TEST"``;
            each at least 1 (default 40:5:20).
        size (tuple[int, int] | str | int): (width, height) or ``"WxH"`` of every view (default
            256 x 256).
        seed: turns the Fibonacci sphere of cameras (same seed, same views); an integer >= 0
            (default 0).
        fov_degrees: vertical field of view of the pinhole cameras, 1 to 150 degrees (default 40).
        progress: a progress bar on stderr (default True).
        backend: None (Embree when importable, the default), ``"embree"`` or ``"numpy"``.

    Returns:
        The :class:`FieldData` written: the mesh, the views and the metadata.

    Raises:
        GGConvError: a bad split, size, field of view or seed, an output path that is a file or a
            non-empty folder other than a field-data folder, a texture that cannot be read, a mesh
            without UVs or faces, or an unknown backend.
        MeshError: the mesh cannot be loaded.
    """
    counts = parse_split(split)
    size = parse_size(size)
    fov = _check_fov(fov_degrees)
    try:
        seed = int(seed)
    except (TypeError, ValueError):
        raise GGConvError(f"the seed must be an integer, got {seed!r}") from None
    if seed < 0:
        raise GGConvError(f"the seed must be >= 0, got {seed}")
    out = Path(out)
    _check_out(out)
    source = mesh.name if isinstance(mesh, Mesh) else str(mesh)
    if not isinstance(mesh, Mesh):
        mesh = load_mesh(mesh)
    if mesh.corner_uvs is None:
        raise GGConvError(f"{source}: the mesh has no texture coordinates (UVs) to sample the texture with")
    if mesh.triangles.shape[0] == 0:
        raise GGConvError(f"{source}: nothing to render: the mesh has no faces")
    tex = load_texture(texture)
    tex_u8 = _to_uint8(tex)
    tex = tex_u8.astype(np.float64) / 255.0  # exactly what texture.png holds
    texture_source = str(texture) if isinstance(texture, (str, os.PathLike)) else None

    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    triangles = np.asarray(mesh.triangles, dtype=np.int64)
    corner_uvs = np.asarray(mesh.corner_uvs, dtype=np.float64)
    scene = Scene(vertices, triangles, backend)
    n = sum(counts)
    labels = interleaved_splits(counts)
    cams = _cameras(vertices, n, size, fov, seed)
    width = max(3, len(str(n - 1)))
    w, h = size

    views: list[FieldView] = []
    records = []
    seen = {s: 0 for s in SPLITS}
    with _atomic_folder(out) as tmp:
        (tmp / "views").mkdir()
        (tmp / "images").mkdir()
        for i, (cam, label) in enumerate(
            tqdm(
                list(zip(cams, labels)),
                desc="field-data",
                unit="view",
                disable=not progress,
                file=sys.stderr,
                dynamic_ncols=True,
                mininterval=0.5,
                leave=False,
            )
        ):
            hits = scene.cast(cam)
            face = hits.triangle.astype(np.int64)
            bary = hits.weights.astype(np.float32)
            image = np.full((h * w, 3), 255, np.uint8)
            image[hits.pixel] = _to_uint8(_sample(tex, corner_uvs, face, bary))
            image = image.reshape(h, w, 3)
            mask = np.zeros(h * w, bool)
            mask[hits.pixel] = True
            mask = mask.reshape(h, w)
            camera = _camera_record(cam)
            index = seen[label]
            seen[label] += 1
            view_file = f"views/{i:0{width}d}.npz"
            image_file = f"images/{label}_{index:0{width}d}.png"
            _savez(tmp / view_file, image=image, mask=mask, face=face, bary=bary, **camera)
            _save_png(tmp / image_file, image)
            views.append(FieldView(label, image, mask, face, bary, camera))
            records.append(
                {"file": view_file, "image": image_file, "split": label, "index": index, "view": i}
            )
        _savez(
            tmp / "mesh.npz",
            vertices=vertices,
            triangles=triangles,
            corner_uvs=corner_uvs,
            center=np.asarray(mesh.center, dtype=np.float64),
            scale=np.float64(mesh.scale),
        )
        _save_png(tmp / "texture.png", tex_u8)
        meta = {
            "format": FORMAT,
            "version": VERSION,
            "mesh": source,
            "mesh_name": mesh.name,
            "texture": texture_source,
            "texture_file": "texture.png",
            "size": [w, h],
            "split": dict(zip(SPLITS, counts)),
            "seed": seed,
            "fov_degrees": fov,
            "camera_convention": "OpenCV: camera x right, y down, z forward; pixel centres at integer "
            "coordinates; world_to_camera maps the mesh's normalized frame",
            "backend": scene.backend,
            "n_vertices": int(vertices.shape[0]),
            "n_triangles": int(triangles.shape[0]),
            "warnings": list(mesh.warnings),
            "views": records,
        }
        with open(tmp / "field_data.json", "w", encoding="utf-8", newline="\n") as fh:
            json.dump(meta, fh, indent=2)
            fh.write("\n")
    return FieldData(out, vertices, triangles, corner_uvs, (w, h), views, meta)


# --------------------------------------------------------------------------------------------
# Loading
# --------------------------------------------------------------------------------------------


def _load_npz(path: Path, keys: tuple[str, ...]) -> dict[str, np.ndarray]:
    if not path.is_file():
        raise GGConvError(f"{path}: missing (not a complete field-data folder)")
    try:
        with np.load(path, allow_pickle=False) as z:
            missing = [k for k in keys if k not in z.files]
            if missing:
                raise GGConvError(f"{path}: corrupt field-data file (no {', '.join(missing)})")
            return {k: z[k] for k in keys}
    except GGConvError:
        raise
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, KeyError) as exc:
        raise GGConvError(
            f"{path}: corrupt field-data file ({type(exc).__name__}: "
            f"{str(exc).splitlines()[0][:100] if str(exc) else ''})"
        ) from None


def load_field_data(path) -> FieldData:
    """Read a folder written by :func:`make_field_data`.

    Args:
        path (str | os.PathLike): the folder.

    Returns:
        The :class:`FieldData`: the mesh, the views (bary as float32) and the metadata.

    Raises:
        GGConvError: a missing or corrupt folder, with one line naming the problem (no folder, no
            or an unreadable field_data.json, another format or version, a missing or corrupt
            ``.npz`` file, shapes or indices that do not fit, a view entry outside the folder).
    """
    path = Path(path)
    if not path.is_dir():
        raise GGConvError(f"{path}: no such field-data folder")
    meta_path = path / "field_data.json"
    if not meta_path.is_file():
        raise GGConvError(f"{path}: not a field-data folder (no field_data.json)")
    try:
        meta = json.loads(meta_path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise GGConvError(f"{meta_path}: unreadable ({type(exc).__name__})") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise GGConvError(f"{meta_path}: not a {FORMAT} file")
    if meta.get("version") != VERSION:
        raise GGConvError(f"{meta_path}: format version {meta.get('version')!r}, this ggconv reads {VERSION}")
    try:
        w, h = (int(s) for s in meta["size"])
        records = [(str(r["file"]), str(r["split"])) for r in meta["views"]]
    except (KeyError, TypeError, ValueError):
        raise GGConvError(f"{meta_path}: corrupt (size or views)") from None

    m = _load_npz(path / "mesh.npz", ("vertices", "triangles", "corner_uvs"))
    vertices = m["vertices"].astype(np.float64)
    triangles = m["triangles"].astype(np.int64)
    corner_uvs = m["corner_uvs"].astype(np.float64)
    n_t = triangles.shape[0] if triangles.ndim == 2 else -1
    if (
        vertices.ndim != 2
        or vertices.shape[1] != 3
        or triangles.ndim != 2
        or triangles.shape[1] != 3
        or corner_uvs.shape != (n_t, 3, 2)
        or (triangles.size and (triangles.min() < 0 or triangles.max() >= vertices.shape[0]))
    ):
        raise GGConvError(f"{path / 'mesh.npz'}: corrupt (inconsistent shapes or indices)")

    views = []
    for file, split in records:
        if split not in SPLITS or Path(file).is_absolute() or ".." in Path(file).parts:
            raise GGConvError(f"{meta_path}: corrupt view entry {file!r} ({split!r})")
        z = _load_npz(path / file, _VIEW_KEYS)
        image, mask, face, bary = z["image"], z["mask"], z["face"].astype(np.int64), z["bary"]
        if (
            image.shape != (h, w, 3)
            or image.dtype != np.uint8
            or mask.shape != (h, w)
            or mask.dtype != bool
            or face.shape != (int(mask.sum()),)
            or bary.shape != (face.size, 3)
            or (face.size and (face.min() < 0 or face.max() >= n_t))
        ):
            raise GGConvError(f"{path / file}: corrupt (shapes do not match the folder's {w}x{h} views)")
        camera: dict[str, Any] = {k: z[k] for k in _CAMERA_KEYS}
        camera["fov_degrees"] = float(camera["fov_degrees"])
        camera["width"], camera["height"] = int(camera["width"]), int(camera["height"])
        views.append(FieldView(split, image, mask, face, bary.astype(np.float32), camera))
    return FieldData(path, vertices, triangles, corner_uvs, (w, h), views, meta)

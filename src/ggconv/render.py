"""Headless pictures of meshes and per-vertex fields (the paper's figure conventions).

Everything runs on the CPU, with no display and no network:

* **Camera.** Orthographic, framed automatically so that the whole shape fits every view: the
  smallest cylinder about the up axis through the bounding-box centre (the views turn about that
  axis), or the bounding sphere when the camera is lifted (``elevation``). The default
  looks along ``-z`` with ``+y`` up (the OBJ / glTF convention); ``up="z"`` looks along ``+y``
  with ``+z`` up. ``views=N`` turns the camera around the up axis in N equal steps.
  (``_PinholeCamera`` is the perspective camera of ``ggconv field-data``; both ray casters take
  either, and both give the barycentric weights of the 3D hit point.)
* **Visibility.** One ray per pixel centre, cast with Embree (``embreex``, the ray engine trimesh
  uses) when it imports, else a vectorized numpy z-buffer rasterizer (same pixel centres, same
  barycentric weights; slower, equally correct). ``backend="numpy"`` forces the fallback.
* **Shading.** Lambert + ambient, two-sided (a back face seen through a hole is lit like a front
  face), on vertex normals interpolated with the barycentric weights of the hit
  (``shading="smooth"``) or on face normals (``"flat"``). White background.
* **Colours** (per pixel, from the vertex values interpolated with the barycentric weights):

  ``diverging``
      signed fields, Fig. 3: blue negative, white zero, red positive (matplotlib's ``bwr``),
      symmetric range ``[-m, m]`` with ``m = max |column|``, each column scaled on its own.
  ``thresholded``
      as ``diverging``, but where ``|value| < threshold`` the surface is gray (Table 5's
      compressed modes: their support stands out). ``threshold`` is absolute; by default it is
      ``1e-3 * max |column|`` for each column. The test is made at the vertices and the mask is
      interpolated (gray where more than half of it), so a sign change between two large values
      is not drawn as a gray line.
  ``sequential``
      viridis over ``[min, max]`` of each column.

  NaN values are drawn dark gray. A texture (``texture=``, an image path or array) is sampled
  bilinearly (wrapping) at the UVs interpolated from ``mesh.corner_uvs``.
* **Layout.** ``k`` field columns give a grid (up to 5 panels per row), each panel ``size`` pixels
  (``views`` panels wide), each with its caption below (PIL's built-in font, nothing downloaded)
  and, with ``colorbar=True``, a colour bar with its range.

Deterministic: the same call gives the same pixels.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar, Sequence

import numpy as np

from ._files import atomic_write
from .errors import GGConvError
from .mesh.ply import read_ply_fields

__all__ = ["render_fields", "render_meshes", "save_png", "load_field", "read_ply_fields", "COLORMAPS",
           "parse_size", "embree_available"]

COLORMAPS = ("diverging", "thresholded", "sequential")

_BACKGROUND = np.array([255, 255, 255], np.uint8)
_BASE_GRAY = np.array([0.80, 0.80, 0.82])   # plain mesh
_ZERO_GRAY = np.array([0.55, 0.55, 0.55])   # thresholded: |value| < threshold
_NAN_GRAY = np.array([0.25, 0.25, 0.25])
_AMBIENT = 0.3
_DIFFUSE = 0.7
_FILL = 0.95          # the framed extent covers this share of the image
_MAX_PIXELS = 40_000_000
_MAX_PANELS_PER_ROW = 5
_RELATIVE_THRESHOLD = 1e-3


# --------------------------------------------------------------------------------------------
# Camera and visibility
# --------------------------------------------------------------------------------------------

_AXES = {"x": np.array([1.0, 0, 0]), "y": np.array([0, 1.0, 0]), "z": np.array([0, 0, 1.0])}
# For each up axis: the direction from the object towards the eye in the default (front) view.
_FRONT = {"x": np.array([0, 0, 1.0]), "y": np.array([0, 0, 1.0]), "z": np.array([0, -1.0, 0])}


@dataclass
class _Camera:
    center: np.ndarray
    radius: float
    eye: np.ndarray    # unit vector from the centre towards the viewer
    up: np.ndarray
    right: np.ndarray
    width: int
    height: int
    half_width: float    # half the extent to fit, across and along the up axis
    half_height: float

    @property
    def pixels_per_unit(self) -> float:
        return _FILL * min(self.width / (2.0 * self.half_width), self.height / (2.0 * self.half_height))

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Pixel coordinates (column, row; pixel centres at integers) and depth along the ray."""
        d = points - self.center
        s = self.pixels_per_unit
        col = d @ self.right * s + self.width / 2.0 - 0.5
        row = self.height / 2.0 - d @ self.up * s - 0.5
        depth = 3.0 * self.radius - d @ self.eye
        return col, row, depth

    def rays(self) -> tuple[np.ndarray, np.ndarray]:
        s = self.pixels_per_unit
        x = (np.arange(self.width) + 0.5 - self.width / 2.0) / s
        y = (self.height / 2.0 - (np.arange(self.height) + 0.5)) / s
        origins = (self.center + 3.0 * self.radius * self.eye)[None, None, :] \
            + x[None, :, None] * self.right + y[:, None, None] * self.up
        directions = np.broadcast_to(-self.eye, origins.shape)
        return origins.reshape(-1, 3), directions.reshape(-1, 3)


@dataclass
class _PinholeCamera:
    """A perspective (pinhole) camera at ``eye`` looking at ``target``, in OpenCV conventions.

    Camera axes: x right, y down, z forward (``world_to_camera`` maps world points to them).
    Pixel ``(col, row)`` centres lie at integer image coordinates, so the principal point of
    this centred camera is ``((W - 1) / 2, (H - 1) / 2)``; pixels are square and
    ``fov_degrees`` is the vertical field of view. ``up`` is the world direction drawn
    upwards; it is orthogonalized against the viewing direction (``self.up`` is then the
    camera's true up, a unit vector). ``rays`` (Embree) and ``project`` (the numpy rasterizer,
    which then interpolates perspective-correctly, see :func:`_rasterize`) agree on pixels.
    """

    eye: np.ndarray
    target: np.ndarray
    up: np.ndarray
    width: int
    height: int
    fov_degrees: float
    perspective: ClassVar[bool] = True
    rotation: np.ndarray = field(init=False, repr=False)   # rows: camera x, y, z in world
    near: float = field(init=False, repr=False)            # nearest drawable depth

    def __post_init__(self) -> None:
        self.eye = np.asarray(self.eye, dtype=np.float64)
        self.target = np.asarray(self.target, dtype=np.float64)
        forward = self.target - self.eye
        dist = float(np.linalg.norm(forward))
        if not dist > 0:
            raise GGConvError("a camera's eye and target must differ")
        forward /= dist
        right = np.cross(forward, np.asarray(self.up, dtype=np.float64))
        if not np.linalg.norm(right) > 1e-9:
            raise GGConvError("a camera's up direction must not be parallel to its viewing direction")
        right /= np.linalg.norm(right)
        down = np.cross(forward, right)
        self.up = -down
        self.rotation = np.stack([right, down, forward])
        self.near = 1e-6 * dist

    @property
    def focal(self) -> float:
        """Focal length in pixels."""
        return 0.5 * self.height / math.tan(math.radians(self.fov_degrees) / 2.0)

    @property
    def intrinsics(self) -> np.ndarray:
        f = self.focal
        return np.array([[f, 0.0, (self.width - 1) / 2.0], [0.0, f, (self.height - 1) / 2.0], [0.0, 0.0, 1.0]])

    @property
    def world_to_camera(self) -> np.ndarray:
        m = np.eye(4)
        m[:3, :3] = self.rotation
        m[:3, 3] = -self.rotation @ self.eye
        return m

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Pixel coordinates (column, row; pixel centres at integers) and depth (camera z)."""
        c = (np.asarray(points, dtype=np.float64) - self.eye) @ self.rotation.T
        z = c[:, 2]
        safe = np.where(z > self.near, z, np.inf)    # behind the camera: the rasterizer drops it
        f = self.focal
        return f * c[:, 0] / safe + (self.width - 1) / 2.0, f * c[:, 1] / safe + (self.height - 1) / 2.0, z

    def rays(self) -> tuple[np.ndarray, np.ndarray]:
        """One ray per pixel centre (row-major): origins at the eye, unit directions."""
        f = self.focal
        x = (np.arange(self.width) - (self.width - 1) / 2.0) / f
        y = (np.arange(self.height) - (self.height - 1) / 2.0) / f
        cam = np.stack(np.broadcast_arrays(x[None, :], y[:, None], np.ones((1, 1))), axis=-1).reshape(-1, 3)
        directions = cam @ self.rotation
        directions /= np.linalg.norm(directions, axis=1, keepdims=True)
        origins = np.broadcast_to(self.eye, directions.shape)
        return origins, directions


def _parse_up(up: str) -> tuple[np.ndarray, np.ndarray]:
    key = str(up).lower().lstrip("+")
    sign = -1.0 if key.startswith("-") else 1.0
    key = key.lstrip("-")
    if key not in _AXES:
        raise GGConvError(f"unknown up axis {up!r}; use x, y or z (optionally with a sign)")
    return sign * _AXES[key], _FRONT[key]


def _cameras(points: np.ndarray, size: tuple[int, int], views: int, up: str, azimuth: float,
             elevation: float) -> list[_Camera]:
    lo, hi = points.min(axis=0), points.max(axis=0)
    center = (lo + hi) / 2.0
    radius = float(np.sqrt(((points - center) ** 2).sum(axis=1).max()))
    if not np.isfinite(radius) or radius <= 0:
        radius = 1.0
    up_vec, front = _parse_up(up)
    # Views turned around the up axis all fit the same cylinder about it (tighter than the
    # sphere for long or flat shapes); a lifted camera fits the bounding sphere.
    d = points - center
    along = d @ up_vec
    if abs(elevation) < 1e-9:
        half_w = float(np.sqrt(np.maximum((d * d).sum(axis=1) - along**2, 0.0).max()))
        half_h = float(np.abs(along).max())
        half_w = half_w if half_w > 0 else radius
        half_h = half_h if half_h > 0 else radius
    else:
        half_w = half_h = radius
    cams = []
    for i in range(views):
        a = math.radians(azimuth) + 2.0 * math.pi * i / views
        e = math.radians(elevation)
        side = np.cross(up_vec, front)
        horizontal = math.cos(a) * front + math.sin(a) * side
        eye = math.cos(e) * horizontal + math.sin(e) * up_vec
        eye /= np.linalg.norm(eye)
        right = np.cross(up_vec, eye)
        right /= np.linalg.norm(right)
        cam_up = np.cross(eye, right)
        cams.append(_Camera(center, radius, eye, cam_up, right, int(size[0]), int(size[1]), half_w, half_h))
    return cams


def embree_available() -> bool:
    try:
        import embreex.rtcore_scene  # noqa: F401
        from embreex.mesh_construction import TriangleMesh  # noqa: F401
    except Exception:  # ImportError, or a broken binary
        return False
    return True


@dataclass
class _Hits:
    """Per-pixel visibility: the triangle seen (-1 = background) and the barycentric weights of
    the hit point with respect to the triangle's three corners (rows of hit pixels only)."""

    pixel: np.ndarray      # (m,) flat pixel index of each hit
    triangle: np.ndarray   # (m,) int64
    weights: np.ndarray    # (m, 3) float64
    n_pixels: int


class _Scene:
    """The geometry, prepared once for several cameras (an Embree scene when available)."""

    def __init__(self, vertices: np.ndarray, triangles: np.ndarray, backend: str | None):
        self.vertices = np.ascontiguousarray(vertices, dtype=np.float64)
        self.triangles = np.ascontiguousarray(triangles, dtype=np.int64)
        if backend not in (None, "embree", "numpy"):
            raise GGConvError(f"unknown render backend {backend!r}; use 'embree' or 'numpy'")
        if backend is None:
            backend = "embree" if embree_available() else "numpy"
        elif backend == "embree" and not embree_available():
            raise GGConvError("the embree backend needs the embreex package")
        self.backend = backend
        self._embree = None
        if backend == "embree":
            from embreex import rtcore_scene
            from embreex.mesh_construction import TriangleMesh

            # Embree works in float32: shift to the bounding-box centre first.
            self._shift = (self.vertices.min(axis=0) + self.vertices.max(axis=0)) / 2.0
            self._embree = rtcore_scene.EmbreeScene()
            TriangleMesh(scene=self._embree, vertices=(self.vertices - self._shift).astype(np.float32),
                         indices=self.triangles.astype(np.int32))

    def cast(self, cam: _Camera) -> _Hits:
        if self.backend == "embree":
            return self._cast_embree(cam)
        return _rasterize(self.vertices, self.triangles, cam)

    def _cast_embree(self, cam: _Camera) -> _Hits:
        origins, directions = cam.rays()
        n = origins.shape[0]
        out = self._embree.run((origins - self._shift).astype(np.float32),
                               np.ascontiguousarray(directions, dtype=np.float32), output=1)
        tri = out["primID"].astype(np.int64)
        pixel = np.flatnonzero(tri >= 0)
        u = out["u"][pixel].astype(np.float64)
        v = out["v"][pixel].astype(np.float64)
        weights = np.stack([1.0 - u - v, u, v], axis=1)
        return _Hits(pixel, tri[pixel], weights, n)


def _rasterize(vertices: np.ndarray, triangles: np.ndarray, cam: _Camera,
               chunk: int = 2_000_000) -> _Hits:
    """Pure-numpy z-buffer: every (triangle, pixel-centre-in-its-bounding-box) pair is tested
    with edge functions, the nearest covering triangle wins each pixel (ties: lowest index).

    With a perspective camera (``cam.perspective``) the screen-space weights are not those of
    the 3D point on the ray: 1/depth is affine in screen space, so the depth test compares
    interpolated 1/depth and the weights are corrected to ``w_i / z_i / sum_j w_j / z_j`` (the
    barycentric coordinates of the hit point, as Embree returns them). Triangles reaching
    behind the camera's near plane are not drawn (the framing never puts any there)."""
    W, H = cam.width, cam.height
    perspective = bool(getattr(cam, "perspective", False))
    col, row, depth = cam.project(vertices)
    tc, tr, td = col[triangles], row[triangles], depth[triangles]        # (n_t, 3)
    if perspective:
        visible = (td > cam.near).all(axis=1)
        tc, tr = np.where(visible[:, None], tc, -1.0), np.where(visible[:, None], tr, -1.0)
        inv_depth = 1.0 / np.where(visible[:, None], td, 1.0)
        td = -inv_depth          # affine in screen space; smaller is nearer, as for depth
    x0 = np.clip(np.ceil(tc.min(axis=1)), 0, W).astype(np.int64)
    x1 = np.clip(np.floor(tc.max(axis=1)), -1, W - 1).astype(np.int64)
    y0 = np.clip(np.ceil(tr.min(axis=1)), 0, H).astype(np.int64)
    y1 = np.clip(np.floor(tr.max(axis=1)), -1, H - 1).astype(np.int64)
    bw = np.maximum(x1 - x0 + 1, 0)
    bh = np.maximum(y1 - y0 + 1, 0)
    # Signed doubled area in pixel space; edge-on triangles (area 0) cover no pixel centre.
    ax, ay = tc[:, 0], tr[:, 0]
    e1x, e1y = tc[:, 1] - ax, tr[:, 1] - ay
    e2x, e2y = tc[:, 2] - ax, tr[:, 2] - ay
    area = e1x * e2y - e1y * e2x
    count = np.where(np.abs(area) > 1e-12, bw * bh, 0)
    best_depth = np.full(W * H, np.inf)
    best_tri = np.full(W * H, -1, np.int64)
    best_w = np.zeros((W * H, 2))
    candidates = np.flatnonzero(count)
    cum = np.cumsum(count[candidates])
    start = 0
    while start < candidates.size:
        base = cum[start - 1] if start else 0
        stop = int(np.searchsorted(cum, base + chunk, side="right"))
        stop = max(stop, start + 1)
        tris = candidates[start:stop]
        reps = count[tris]
        t = np.repeat(tris, reps)
        offsets = np.arange(t.size) - np.repeat(np.cumsum(reps) - reps, reps)
        px = x0[t] + offsets % bw[t]
        py = y0[t] + offsets // bw[t]
        dx, dy = px - ax[t], py - ay[t]
        inv = 1.0 / area[t]
        w1 = (dx * e2y[t] - dy * e2x[t]) * inv
        w2 = (e1x[t] * dy - e1y[t] * dx) * inv
        w0 = 1.0 - w1 - w2
        eps = -1e-9
        inside = (w0 >= eps) & (w1 >= eps) & (w2 >= eps)
        t, px, py, w0, w1, w2 = t[inside], px[inside], py[inside], w0[inside], w1[inside], w2[inside]
        z = w0 * td[t, 0] + w1 * td[t, 1] + w2 * td[t, 2]
        if perspective:
            a0, a1, a2 = w0 * inv_depth[t, 0], w1 * inv_depth[t, 1], w2 * inv_depth[t, 2]
            total = a0 + a1 + a2
            w1, w2 = a1 / total, a2 / total
        pix = py * W + px
        order = np.lexsort((t, z, pix))
        pix_sorted = pix[order]
        first = np.ones(order.size, bool)
        first[1:] = pix_sorted[1:] != pix_sorted[:-1]
        win = order[first]
        p = pix[win]
        better = z[win] < best_depth[p]
        win, p = win[better], p[better]
        best_depth[p] = z[win]
        best_tri[p] = t[win]
        best_w[p, 0] = w1[win]
        best_w[p, 1] = w2[win]
        start = stop
    pixel = np.flatnonzero(best_tri >= 0)
    w12 = best_w[pixel]
    weights = np.column_stack([1.0 - w12.sum(axis=1), w12])
    return _Hits(pixel, best_tri[pixel], weights, W * H)


# --------------------------------------------------------------------------------------------
# Shading and colours
# --------------------------------------------------------------------------------------------


def _face_normals(vertices: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    a, b, c = (vertices[triangles[:, i]] for i in range(3))
    n = np.cross(b - a, c - a)  # length = twice the area: area-weighted when summed
    return n


def _vertex_normals(vertices: np.ndarray, triangles: np.ndarray, face_n: np.ndarray) -> np.ndarray:
    vn = np.zeros_like(vertices)
    for k in range(3):
        for axis in range(3):
            vn[:, axis] += np.bincount(triangles[:, k], weights=face_n[:, axis], minlength=vertices.shape[0])
    return vn


def _intensity(hits: _Hits, cam: _Camera, face_n: np.ndarray, vert_n: np.ndarray | None,
               triangles: np.ndarray) -> np.ndarray:
    if vert_n is not None:
        corners = triangles[hits.triangle]
        n = np.einsum("mk,mkd->md", hits.weights, vert_n[corners])
        flat = face_n[hits.triangle]
        # Where the vertex normals cancel (a fold, a degenerate vertex) use the face normal.
        bad = (n * n).sum(axis=1) < 1e-24
        n[bad] = flat[bad]
    else:
        n = face_n[hits.triangle].copy()
    norm = np.linalg.norm(n, axis=1, keepdims=True)
    n /= np.where(norm > 0, norm, 1.0)
    facing = n @ cam.eye
    n[facing < 0] *= -1.0   # two-sided lighting
    light = cam.eye + 0.45 * cam.up - 0.3 * cam.right
    light /= np.linalg.norm(light)
    return _AMBIENT + _DIFFUSE * np.clip(n @ light, 0.0, 1.0)


_LUTS: dict[str, np.ndarray] = {}


def _lut(name: str) -> np.ndarray:
    """A 256-entry RGB table of a matplotlib colormap (colormaps only: no figure, no backend)."""
    if name not in _LUTS:
        from matplotlib import colormaps

        _LUTS[name] = np.asarray(colormaps[name](np.linspace(0.0, 1.0, 256)))[:, :3]
    return _LUTS[name]


def _apply_lut(lut: np.ndarray, t: np.ndarray) -> np.ndarray:
    idx = np.clip(np.rint(np.nan_to_num(t, nan=0.0) * 255.0), 0, 255).astype(np.int64)
    return lut[idx]


@dataclass
class _ColumnStyle:
    lo: float
    hi: float
    threshold: float | None


def _column_style(values: np.ndarray, colormap: str, threshold: float | None) -> _ColumnStyle:
    finite = values[np.isfinite(values)]
    if colormap == "sequential":
        lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
        if hi <= lo:
            lo, hi = lo - 0.5, lo + 0.5
        return _ColumnStyle(lo, hi, None)
    m = float(np.abs(finite).max()) if finite.size else 0.0
    thr = None
    if colormap == "thresholded":
        thr = float(threshold) if threshold is not None else _RELATIVE_THRESHOLD * m
    if m <= 0:
        m = 1.0
    return _ColumnStyle(-m, m, thr)


def _field_colors(hits: _Hits, triangles: np.ndarray, values: np.ndarray, colormap: str,
                  style: _ColumnStyle) -> np.ndarray:
    corners = triangles[hits.triangle]
    vals = np.einsum("mk,mk->m", hits.weights, values[corners])
    if colormap == "sequential":
        rgb = _apply_lut(_lut("viridis"), (vals - style.lo) / (style.hi - style.lo))
    else:
        rgb = _apply_lut(_lut("bwr"), 0.5 + 0.5 * vals / style.hi)
    if style.threshold is not None:
        near_zero = (np.abs(values) < style.threshold).astype(np.float64)
        mask = np.einsum("mk,mk->m", hits.weights, near_zero[corners]) > 0.5
        rgb[mask] = _ZERO_GRAY
    rgb[~np.isfinite(vals)] = _NAN_GRAY
    return rgb


def _load_texture(texture: Any) -> np.ndarray:
    if isinstance(texture, (str, os.PathLike)):
        path = Path(texture)
        if not path.is_file():
            raise GGConvError(f"{path}: no such texture file")
        from PIL import Image, UnidentifiedImageError

        try:
            with Image.open(path) as img:
                arr = np.asarray(img.convert("RGB"))
        except (UnidentifiedImageError, OSError) as exc:
            raise GGConvError(f"{path}: cannot read the texture image ({exc})") from None
    else:
        arr = np.asarray(texture)
    if arr.ndim == 2:
        arr = np.repeat(arr[:, :, None], 3, axis=2)
    if arr.ndim != 3 or arr.shape[2] not in (3, 4) or arr.shape[0] == 0 or arr.shape[1] == 0:
        raise GGConvError(f"a texture must be an (H, W, 3) image, got shape {arr.shape}")
    arr = arr[:, :, :3]
    if arr.dtype.kind in "ui":
        return arr.astype(np.float64) / 255.0
    return np.clip(arr.astype(np.float64), 0.0, 1.0)


def _texture_colors(hits: _Hits, corner_uvs: np.ndarray, tex: np.ndarray) -> np.ndarray:
    uv = np.einsum("mk,mkd->md", hits.weights, corner_uvs[hits.triangle])
    th, tw = tex.shape[:2]
    x = np.mod(uv[:, 0], 1.0) * tw - 0.5
    y = (1.0 - np.mod(uv[:, 1], 1.0)) * th - 0.5
    x0, y0 = np.floor(x), np.floor(y)
    fx, fy = (x - x0)[:, None], (y - y0)[:, None]
    x0 = x0.astype(np.int64) % tw
    y0 = y0.astype(np.int64) % th
    x1, y1 = (x0 + 1) % tw, (y0 + 1) % th
    return ((tex[y0, x0] * (1 - fx) + tex[y0, x1] * fx) * (1 - fy)
            + (tex[y1, x0] * (1 - fx) + tex[y1, x1] * fx) * fy)


def _compose(hits: _Hits, cam: _Camera, rgb: np.ndarray, intensity: np.ndarray) -> np.ndarray:
    image = np.empty((cam.height * cam.width, 3), np.uint8)
    image[:] = _BACKGROUND
    shaded = np.clip(rgb * intensity[:, None], 0.0, 1.0)
    image[hits.pixel] = np.rint(shaded * 255.0).astype(np.uint8)
    return image.reshape(cam.height, cam.width, 3)


# --------------------------------------------------------------------------------------------
# Captions and layout
# --------------------------------------------------------------------------------------------


def _font(size: int):
    from PIL import ImageFont

    try:
        return ImageFont.load_default(size=size)   # Pillow >= 10.1 with FreeType: scalable
    except (TypeError, OSError, ImportError):
        return ImageFont.load_default()


def _caption_height(size: tuple[int, int]) -> int:
    return int(max(14, round(min(size) * 0.06))) + 6


def _draw_text_centered(image: np.ndarray, text: str, top: int, height: int) -> np.ndarray:
    from PIL import Image, ImageDraw

    img = Image.fromarray(image)
    draw = ImageDraw.Draw(img)
    font = _font(max(10, height - 6))
    box = draw.textbbox((0, 0), text, font=font)
    w, h = box[2] - box[0], box[3] - box[1]
    x = max(0, (image.shape[1] - w) // 2) - box[0]
    y = top + max(0, (height - h) // 2) - box[1]
    draw.text((x, y), text, fill=(0, 0, 0), font=font)
    return np.asarray(img)


def _format_value(x: float) -> str:
    return f"{x:.3g}"


def _colorbar_strip(width: int, height: int, colormap: str, style: _ColumnStyle) -> np.ndarray:
    """A horizontal colour bar (60% of the width) with its end values written beside it."""
    from PIL import Image, ImageDraw

    strip = np.full((height, width, 3), 255, np.uint8)
    bar_w = max(8, int(width * 0.5))
    x0 = (width - bar_w) // 2
    t = np.linspace(0.0, 1.0, bar_w)
    lut = _lut("viridis" if colormap == "sequential" else "bwr")
    colors = np.rint(_apply_lut(lut, t) * 255).astype(np.uint8)
    bar_h = max(4, height // 2)
    y0 = (height - bar_h) // 2
    strip[y0:y0 + bar_h, x0:x0 + bar_w] = colors[None]
    img = Image.fromarray(strip)
    draw = ImageDraw.Draw(img)
    font = _font(max(9, height - 8))
    for text, anchor_x, align in ((_format_value(style.lo), x0 - 4, "right"),
                                  (_format_value(style.hi), x0 + bar_w + 4, "left")):
        box = draw.textbbox((0, 0), text, font=font)
        w, h = box[2] - box[0], box[3] - box[1]
        x = anchor_x - w if align == "right" else anchor_x
        draw.text((x - box[0], (height - h) // 2 - box[1]), text, fill=(0, 0, 0), font=font)
    return np.asarray(img)


def _grid(panels: list[np.ndarray], ncols: int) -> np.ndarray:
    ph, pw = panels[0].shape[:2]
    nrows = math.ceil(len(panels) / ncols)
    out = np.full((nrows * ph, ncols * pw, 3), 255, np.uint8)
    for i, p in enumerate(panels):
        r, c = divmod(i, ncols)
        out[r * ph:(r + 1) * ph, c * pw:(c + 1) * pw] = p
    return out


def _grid_columns(k: int) -> int:
    if k <= _MAX_PANELS_PER_ROW:
        return k
    rows = math.ceil(k / _MAX_PANELS_PER_ROW)
    return math.ceil(k / rows)


def _panel(views: list[np.ndarray], caption: str | None, size: tuple[int, int],
           colorbar: np.ndarray | None = None) -> np.ndarray:
    body = np.concatenate(views, axis=1)
    parts = [body]
    if caption is not None:
        h = _caption_height(size)
        strip = np.full((h, body.shape[1], 3), 255, np.uint8)
        parts.append(_draw_text_centered(strip, str(caption), 0, h))
    if colorbar is not None:
        parts.append(colorbar)
    return np.concatenate(parts, axis=0)


# --------------------------------------------------------------------------------------------
# Public API
# --------------------------------------------------------------------------------------------


def parse_size(size: Any) -> tuple[int, int]:
    """``(W, H)``, ``"WxH"`` or a single int (square) -> validated ``(W, H)``."""
    if isinstance(size, str):
        parts = size.lower().replace("*", "x").split("x")
        try:
            size = tuple(int(p) for p in parts)
        except ValueError:
            raise GGConvError(f"bad size {size!r}; write it as WxH, e.g. 800x600") from None
        if len(size) == 1:
            size = (size[0], size[0])
    elif isinstance(size, (int, np.integer)):
        size = (int(size), int(size))
    try:
        w, h = (int(s) for s in size)
    except (TypeError, ValueError):
        raise GGConvError(f"bad size {size!r}; give (width, height)") from None
    if w < 8 or h < 8 or w * h > _MAX_PIXELS:
        raise GGConvError(f"image size {w}x{h} out of range (each side at least 8, at most "
                          f"{_MAX_PIXELS:,} pixels)")
    return w, h


def _check_mesh_geometry(vertices: np.ndarray, triangles: np.ndarray) -> None:
    if triangles.shape[0] == 0:
        raise GGConvError("nothing to render: the mesh has no faces (a point cloud)")
    if not np.all(np.isfinite(vertices)):
        raise GGConvError("cannot render vertices with NaN or infinite coordinates")


def _to_computational(mesh, values: np.ndarray, what: str = "field") -> np.ndarray:
    """Rows over computational vertices; rows over file vertices are mapped with vertex_map."""
    n_v, n_in = mesh.n_vertices, mesh.n_input_vertices
    if values.shape[0] == n_v:
        return values
    if values.shape[0] == n_in:
        vmap = np.asarray(mesh.vertex_map)
        kept = np.flatnonzero(vmap >= 0)
        targets, first = np.unique(vmap[kept], return_index=True)
        out = np.full((n_v,) + values.shape[1:], np.nan)
        out[targets] = values[kept[first]]
        return out
    expected = f"{n_v}" if n_v == n_in else f"{n_v} (computational) or {n_in} (file)"
    raise GGConvError(f"the {what} has {values.shape[0]} values per column but the mesh has "
                      f"{expected} vertices")


def _as_field_matrix(mesh, fields: Any, columns: Sequence[int] | None) -> tuple[np.ndarray, list[int]]:
    try:
        values = np.asarray(fields, dtype=np.float64)
    except (TypeError, ValueError):
        raise GGConvError("a field must be a numeric array with one row per vertex") from None
    if values.ndim == 1:
        values = values[:, None]
    if values.ndim != 2 or values.shape[1] == 0:
        raise GGConvError(f"a field must be (n_v,) or (n_v, k), got shape {values.shape}")
    values = _to_computational(mesh, values)
    k = values.shape[1]
    if columns is None:
        cols = list(range(k))
    else:
        cols = []
        for c in columns:
            c = int(c)
            if not -k <= c < k:
                raise GGConvError(f"column {c} out of range: the field has {k} column{'s' if k != 1 else ''}")
            cols.append(c % k)
        if not cols:
            raise GGConvError("no columns selected")
    return values[:, cols], cols


def render_fields(mesh, fields=None, *, captions=None, colormap: str = "diverging",
                  size=(400, 400), views: int = 1, texture=None, threshold: float | None = None,
                  columns: Sequence[int] | None = None, up: str = "y", azimuth: float = 0.0,
                  elevation: float = 0.0, shading: str = "smooth", colorbar: bool = False,
                  backend: str | None = None) -> np.ndarray:
    """Render a mesh, coloured by per-vertex field columns or a texture; returns (H, W, 3) uint8.

    Parameters
    ----------
    mesh : ggconv.Mesh
    fields : (n_v,) or (n_v, k) array, optional
        Values over the computational vertices, or over the file's vertices (length
        ``mesh.n_input_vertices``, mapped with ``mesh.vertex_map``). Each (selected) column is
        one panel of a grid (at most 5 per row); None and no texture: a light-gray mesh.
    captions : sequence of str, optional
        One per selected column (default: the column numbers when there are several, none for
        one column).
    colormap : "diverging", "thresholded" or "sequential"
        See the module docstring. ``threshold`` (absolute) applies to ``thresholded``; default
        ``1e-3 * max |column|`` per column.
    size : (W, H) or "WxH"
        Pixels of one view. ``views`` > 1 puts that many views (turned around the up axis in
        equal steps) side by side in each panel.
    texture : path or (H, W, 3) image, optional
        Sampled with ``mesh.corner_uvs`` (bilinear, wrapping); only without ``fields``.
    columns : sequence of int, optional
        Which columns of ``fields`` to show.
    up, azimuth, elevation
        Camera: the up axis ("x", "y", "z", "-y", ...), and the first view's turn around it and
        lift above the horizontal plane, in degrees.
    shading : "smooth" (interpolated vertex normals) or "flat" (face normals)
    colorbar : bool
        Add a colour bar with its range under each field panel.
    backend : None (Embree if importable), "embree" or "numpy"
    """
    if colormap not in COLORMAPS:
        raise GGConvError(f"unknown colormap {colormap!r}; choose one of: {', '.join(COLORMAPS)}")
    if shading not in ("smooth", "flat"):
        raise GGConvError(f"unknown shading {shading!r}; use 'smooth' or 'flat'")
    size = parse_size(size)
    views = int(views)
    if not 1 <= views <= 36:
        raise GGConvError(f"views must be between 1 and 36, got {views}")
    if threshold is not None and not (np.isfinite(threshold) and threshold >= 0):
        raise GGConvError(f"threshold must be a non-negative number, got {threshold}")
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    triangles = np.asarray(mesh.triangles, dtype=np.int64)
    _check_mesh_geometry(vertices, triangles)

    tex = None
    if texture is not None:
        if fields is not None:
            raise GGConvError("give either a field or a texture, not both")
        if mesh.corner_uvs is None:
            raise GGConvError(f"{getattr(mesh, 'name', 'the mesh')} has no texture coordinates (UVs)")
        tex = _load_texture(texture)

    values = None
    if fields is not None:
        values, cols = _as_field_matrix(mesh, fields, columns)
        k = values.shape[1]
        if captions is None:
            captions = [str(c) for c in cols] if k > 1 else [None]
        else:
            captions = [None if c is None else str(c) for c in captions]
            if len(captions) != k:
                raise GGConvError(f"{len(captions)} captions for {k} field column{'s' if k != 1 else ''}")
    else:
        k = 1
        if captions is None:
            captions = [None]
        elif isinstance(captions, str):
            captions = [captions]
        else:
            captions = list(captions)[:1] or [None]

    scene = _Scene(vertices, triangles, backend)
    face_n = _face_normals(vertices, triangles)
    vert_n = _vertex_normals(vertices, triangles, face_n) if shading == "smooth" else None
    cams = _cameras(vertices, size, views, up, azimuth, elevation)
    cast = []
    for cam in cams:
        hits = scene.cast(cam)
        cast.append((cam, hits, _intensity(hits, cam, face_n, vert_n, triangles)))

    panels = []
    for j in range(k):
        images = []
        style = None
        if values is not None:
            style = _column_style(values[:, j], colormap, threshold)
        for cam, hits, shade in cast:
            if values is not None:
                rgb = _field_colors(hits, triangles, values[:, j], colormap, style)
            elif tex is not None:
                rgb = _texture_colors(hits, np.asarray(mesh.corner_uvs, np.float64), tex)
            else:
                rgb = np.broadcast_to(_BASE_GRAY, (hits.pixel.size, 3))
            images.append(_compose(hits, cam, rgb, shade))
        bar = None
        if colorbar and style is not None:
            bar = _colorbar_strip(size[0] * views, _caption_height(size), colormap, style)
        panels.append(_panel(images, captions[j], size, bar))
    return _grid(panels, _grid_columns(len(panels)))


def _mesh_color(color: Any, n_v: int, n_hit: int, hits: _Hits, triangles: np.ndarray) -> np.ndarray:
    if color is None:
        return np.broadcast_to(_BASE_GRAY, (n_hit, 3))
    c = np.asarray(color, dtype=np.float64)
    if c.dtype.kind in "ui" or (c.size and c.max() > 1.0):
        c = c / 255.0
    if c.shape == (3,):
        return np.broadcast_to(np.clip(c, 0, 1), (n_hit, 3))
    if c.shape == (n_v, 3):
        return np.clip(np.einsum("mk,mkd->md", hits.weights, c[triangles[hits.triangle]]), 0, 1)
    raise GGConvError(f"a mesh colour must be an RGB triple or ({n_v}, 3) per-vertex colours, got shape {c.shape}")


def render_meshes(vertex_sets, triangles, *, captions=None, size=(400, 400), colors=None,
                  up: str = "y", azimuth: float = 0.0, elevation: float = 0.0, shading: str = "flat",
                  backend: str | None = None) -> np.ndarray:
    """Several meshes with the same connectivity side by side, one camera for all of them.

    ``vertex_sets``: a sequence of (n_v, 3) arrays (e.g. noisy, denoised, clean, in one frame);
    ``triangles``: (n_t, 3); ``captions``: one per mesh; ``colors``: None (light gray), or per
    mesh an RGB triple or (n_v, 3) per-vertex colours (0..1 floats or 0..255 integers).
    ``shading`` defaults to ``"flat"`` so that noise and sharp features show. Returns
    (H, W, 3) uint8.
    """
    size = parse_size(size)
    sets = [np.asarray(v, dtype=np.float64) for v in vertex_sets]
    if not sets:
        raise GGConvError("no meshes to render")
    triangles = np.asarray(triangles, dtype=np.int64)
    n_v = sets[0].shape[0]
    for v in sets:
        if v.ndim != 2 or v.shape != (n_v, 3):
            raise GGConvError(f"all vertex sets must be ({n_v}, 3) arrays, got {v.shape}")
    if triangles.ndim != 2 or triangles.shape[1] != 3 or (triangles.size and (triangles.min() < 0 or triangles.max() >= n_v)):
        raise GGConvError("triangles must be an (n_t, 3) array of indices into the vertices")
    for v in sets:
        _check_mesh_geometry(v, triangles)
    if captions is not None and len(captions) != len(sets):
        raise GGConvError(f"{len(captions)} captions for {len(sets)} meshes")
    if colors is not None and (isinstance(colors, np.ndarray) and colors.shape in ((3,), (n_v, 3))):
        colors = [colors] * len(sets)
    if colors is not None and len(colors) != len(sets):
        raise GGConvError(f"{len(colors)} colours for {len(sets)} meshes")
    if shading not in ("smooth", "flat"):
        raise GGConvError(f"unknown shading {shading!r}; use 'smooth' or 'flat'")
    cam = _cameras(np.concatenate(sets, axis=0), size, 1, up, azimuth, elevation)[0]
    panels = []
    for i, v in enumerate(sets):
        scene = _Scene(v, triangles, backend)
        hits = scene.cast(cam)
        face_n = _face_normals(v, triangles)
        vert_n = _vertex_normals(v, triangles, face_n) if shading == "smooth" else None
        shade = _intensity(hits, cam, face_n, vert_n, triangles)
        rgb = _mesh_color(None if colors is None else colors[i], n_v, hits.pixel.size, hits, triangles)
        panels.append(_panel([_compose(hits, cam, rgb, shade)], None if captions is None else captions[i], size))
    return np.concatenate(panels, axis=1)


def save_png(path: str | os.PathLike, image: np.ndarray) -> Path:
    """Write an (H, W, 3) uint8 image as PNG, atomically (never a half-written file)."""
    from PIL import Image

    path = Path(path)
    image = np.asarray(image)
    if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] not in (3, 4):
        raise GGConvError(f"save_png needs an (H, W, 3) uint8 image, got {image.dtype} {image.shape}")
    with atomic_write(path, "wb") as fh:
        Image.fromarray(image).save(fh, format="PNG")
    return path


# --------------------------------------------------------------------------------------------
# Field files
# --------------------------------------------------------------------------------------------


def load_field(path: str | os.PathLike) -> tuple[np.ndarray, list[str] | None]:
    """A field file: ``.npy`` ((n,) or (n, k)) or ``.ply`` (its vertex scalar properties, see
    :func:`~ggconv.mesh.ply.read_ply_fields`). Returns the (n, k) values and the column names (PLY) or None."""
    path = Path(path)
    if not path.is_file():
        raise GGConvError(f"{path}: no such field file")
    ext = path.suffix.lower()
    if ext == ".npy":
        try:
            values = np.load(path, allow_pickle=False)
        except (ValueError, OSError) as exc:
            raise GGConvError(f"{path}: not a readable .npy array ({str(exc).splitlines()[0][:100]})") from None
        if values.dtype.kind not in "fiub":
            raise GGConvError(f"{path}: the array is not numeric ({values.dtype})")
        if values.ndim == 1:
            values = values[:, None]
        if values.ndim != 2:
            raise GGConvError(f"{path}: a field must be (n,) or (n, k), got shape {values.shape}")
        return values.astype(np.float64), None
    if ext == ".ply":
        _, fields = read_ply_fields(path)
        if not fields:
            raise GGConvError(f"{path}: the PLY file has no per-vertex scalar fields besides x, y, z")
        return np.column_stack(list(fields.values())), list(fields.keys())
    raise GGConvError(f"{path}: a field file must be .npy or .ply, not {ext or 'without extension'}")


def render_to_file(mesh_source, out, *, field=None, columns=None, colormap: str = "diverging",
                   texture=None, views: int = 1, size="800x800", threshold=None, up: str = "y",
                   shading: str = "smooth", colorbar: bool = False) -> tuple[Path, Any]:
    """``ggconv render``: load ``mesh_source``, an optional field file, render, save a PNG.

    Returns ``(path written, mesh)``. Every check (colormap, size, texture file, field length)
    runs before the picture is made; bad input raises :class:`~ggconv.errors.GGConvError`.
    """
    from .mesh import load_mesh

    if colormap not in COLORMAPS:
        raise GGConvError(f"unknown colormap {colormap!r}; choose one of: {', '.join(COLORMAPS)}")
    size = parse_size(size)
    out = Path(out)
    if out.suffix.lower() != ".png":
        raise GGConvError(f"{out}: the output image must be a .png file")
    if texture is not None and not Path(texture).is_file():
        raise GGConvError(f"{texture}: no such texture file")
    mesh = load_mesh(mesh_source)
    values, captions = None, None
    if field is not None:
        values, names = load_field(field)
        if names is not None:
            captions = names
        if columns is not None and captions is not None:
            k = len(captions)
            bad = [c for c in columns if not -k <= int(c) < k]
            if bad:
                raise GGConvError(f"column {bad[0]} out of range: the field has {k} columns")
            captions = [captions[int(c)] for c in columns]
    image = render_fields(mesh, values, captions=captions, colormap=colormap, size=size, views=views,
                          texture=texture, threshold=threshold, columns=columns, up=up, shading=shading,
                          colorbar=colorbar)
    return save_png(out, image), mesh

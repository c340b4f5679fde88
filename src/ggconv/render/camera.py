"""Cameras: the orthographic views of the pictures, framed to fit the shape and turned around the
up axis, and the pinhole camera of ``ggconv field-data``. Both give one ray per pixel centre
(``rays``, for Embree) and the projection of points to pixel coordinates (``project``, for the
numpy rasterizer)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from ..errors import GGConvError

_FILL = 0.95  # the framed extent covers this share of the image

_AXES = {"x": np.array([1.0, 0, 0]), "y": np.array([0, 1.0, 0]), "z": np.array([0, 0, 1.0])}
# For each up axis: the direction from the object towards the eye in the default (front) view.
_FRONT = {"x": np.array([0, 0, 1.0]), "y": np.array([0, 0, 1.0]), "z": np.array([0, -1.0, 0])}


@dataclass
class OrthographicCamera:
    """An orthographic view of the pictures: parallel rays along ``-eye``.

    The extent ``2 half_width x 2 half_height`` about ``center`` fills ``_FILL`` (95%) of the
    image. :func:`orbit_cameras` builds them.

    Attributes:
        center: (3,) the point the view is centred on (the bounding-box centre).
        radius: the bounding radius about ``center``; the ray origins lie ``3 radius`` towards
            the viewer.
        eye: (3,) unit vector from the centre towards the viewer.
        up: (3,) unit vector drawn upwards in the image.
        right: (3,) unit vector drawn rightwards in the image.
        width: image width in pixels.
        height: image height in pixels.
        half_width: half the extent to fit, across the up axis.
        half_height: half the extent to fit, along the up axis.
    """

    center: np.ndarray
    radius: float
    eye: np.ndarray  # unit vector from the centre towards the viewer
    up: np.ndarray
    right: np.ndarray
    width: int
    height: int
    half_width: float  # half the extent to fit, across and along the up axis
    half_height: float

    @property
    def pixels_per_unit(self) -> float:
        """The scale of the image: pixels per unit length, the same across and along the up axis."""
        return _FILL * min(self.width / (2.0 * self.half_width), self.height / (2.0 * self.half_height))

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Pixel coordinates (column, row; pixel centres at integers) and depth along the ray.

        Args:
            points: (n, 3) positions.

        Returns:
            The columns, the rows and the depths (distance along the ray from its origin), each
            (n,).
        """
        d = points - self.center
        s = self.pixels_per_unit
        col = d @ self.right * s + self.width / 2.0 - 0.5
        row = self.height / 2.0 - d @ self.up * s - 0.5
        depth = 3.0 * self.radius - d @ self.eye
        return col, row, depth

    def rays(self) -> tuple[np.ndarray, np.ndarray]:
        """One ray per pixel centre (row-major): parallel, along ``-eye``.

        Returns:
            The (H W, 3) origins, on the plane ``3 radius`` from the centre towards the viewer,
            and the (H W, 3) unit directions ``-eye``.
        """
        s = self.pixels_per_unit
        x = (np.arange(self.width) + 0.5 - self.width / 2.0) / s
        y = (self.height / 2.0 - (np.arange(self.height) + 0.5)) / s
        origins = (
            (self.center + 3.0 * self.radius * self.eye)[None, None, :]
            + x[None, :, None] * self.right
            + y[:, None, None] * self.up
        )
        directions = np.broadcast_to(-self.eye, origins.shape)
        return origins.reshape(-1, 3), directions.reshape(-1, 3)


@dataclass
class PinholeCamera:
    """A perspective (pinhole) camera at ``eye`` looking at ``target``, in OpenCV conventions.

    Camera axes: x right, y down, z forward (``world_to_camera`` maps world points to them).
    Pixel ``(col, row)`` centres lie at integer image coordinates, so the principal point of
    this centred camera is ``((W - 1) / 2, (H - 1) / 2)``; pixels are square and
    ``fov_degrees`` is the vertical field of view. ``up`` is the world direction drawn
    upwards; it is orthogonalized against the viewing direction (``self.up`` is then the
    camera's true up, a unit vector). ``rays`` (Embree) and ``project`` (the numpy rasterizer,
    which then interpolates perspective-correctly, see :func:`rasterize`) agree on pixels.

    Attributes:
        eye: (3,) the camera's position (stored as float64).
        target: (3,) the point it looks at (stored as float64).
        up: (3,) the world direction drawn upwards; after construction the camera's true up.
        width: image width in pixels.
        height: image height in pixels.
        fov_degrees: the vertical field of view, in degrees.
        perspective: True (a class constant): the rasterizer interpolates perspective-correctly.
        rotation: (3, 3) rows: the camera's x, y, z axes in world coordinates (set on
            construction).
        near: the nearest drawable depth, 1e-6 of the eye-target distance (set on construction).

    Raises:
        GGConvError: ``eye`` and ``target`` coincide, or ``up`` is parallel to the viewing
            direction.
    """

    eye: np.ndarray
    target: np.ndarray
    up: np.ndarray
    width: int
    height: int
    fov_degrees: float
    perspective: ClassVar[bool] = True
    rotation: np.ndarray = field(init=False, repr=False)  # rows: camera x, y, z in world
    near: float = field(init=False, repr=False)  # nearest drawable depth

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
        """Focal length in pixels: ``(H / 2) / tan(fov / 2)``."""
        return 0.5 * self.height / math.tan(math.radians(self.fov_degrees) / 2.0)

    @property
    def intrinsics(self) -> np.ndarray:
        """The 3 x 3 intrinsic matrix ``[[f, 0, (W - 1) / 2], [0, f, (H - 1) / 2], [0, 0, 1]]``."""
        f = self.focal
        return np.array(
            [[f, 0.0, (self.width - 1) / 2.0], [0.0, f, (self.height - 1) / 2.0], [0.0, 0.0, 1.0]]
        )

    @property
    def world_to_camera(self) -> np.ndarray:
        """The 4 x 4 rigid transform from world to camera coordinates (x right, y down, z forward)."""
        m = np.eye(4)
        m[:3, :3] = self.rotation
        m[:3, 3] = -self.rotation @ self.eye
        return m

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Pixel coordinates (column, row; pixel centres at integers) and depth (camera z).

        Points not beyond the near plane are not divided by their depth (they land on the
        principal point); the rasterizer drops the triangles that reach them, by their depth.

        Args:
            points: (n, 3) world positions.

        Returns:
            The columns, the rows and the depths (camera z), each (n,).
        """
        c = (np.asarray(points, dtype=np.float64) - self.eye) @ self.rotation.T
        z = c[:, 2]
        safe = np.where(z > self.near, z, np.inf)  # behind the camera: the rasterizer drops it
        f = self.focal
        return f * c[:, 0] / safe + (self.width - 1) / 2.0, f * c[:, 1] / safe + (self.height - 1) / 2.0, z

    def rays(self) -> tuple[np.ndarray, np.ndarray]:
        """One ray per pixel centre (row-major): origins at the eye, unit directions.

        Returns:
            The (H W, 3) origins (all the eye) and the (H W, 3) unit directions through the pixel
            centres.
        """
        f = self.focal
        x = (np.arange(self.width) - (self.width - 1) / 2.0) / f
        y = (np.arange(self.height) - (self.height - 1) / 2.0) / f
        cam = np.stack(np.broadcast_arrays(x[None, :], y[:, None], np.ones((1, 1))), axis=-1).reshape(-1, 3)
        directions = cam @ self.rotation
        directions /= np.linalg.norm(directions, axis=1, keepdims=True)
        origins = np.broadcast_to(self.eye, directions.shape)
        return origins, directions


#: either camera: both ray casters take it
Camera = OrthographicCamera | PinholeCamera


def _parse_up(up: str) -> tuple[np.ndarray, np.ndarray]:
    key = str(up).lower().lstrip("+")
    sign = -1.0 if key.startswith("-") else 1.0
    key = key.lstrip("-")
    if key not in _AXES:
        raise GGConvError(f"unknown up axis {up!r}; use x, y or z (optionally with a sign)")
    return sign * _AXES[key], _FRONT[key]


def orbit_cameras(
    points: np.ndarray, size: tuple[int, int], views: int, up: str, azimuth: float, elevation: float
) -> list[OrthographicCamera]:
    """The orthographic views of the pictures, framed to fit ``points`` and turned around the up axis.

    Views turned around the up axis all fit the same cylinder about it through the bounding-box
    centre (tighter than the sphere for long or flat shapes); a lifted camera (``elevation`` not
    0) fits the bounding sphere. The default front view looks along ``-z`` for ``up="y"`` (and
    ``"x"``) and along ``+y`` for ``up="z"``.

    Args:
        points: (n, 3) positions to frame (all the meshes shown with these cameras).
        size: ``(width, height)`` of each view in pixels.
        views: the number of views, turned around the up axis in equal steps.
        up: the up axis, ``"x"``, ``"y"`` or ``"z"``, optionally signed (``"-y"``, ``"+z"``).
        azimuth: the first view's turn around the up axis, in degrees.
        elevation: the lift of the camera above the horizontal plane, in degrees.

    Returns:
        ``views`` cameras, one per view.

    Raises:
        GGConvError: ``up`` is not an axis.
    """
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
        cams.append(
            OrthographicCamera(center, radius, eye, cam_up, right, int(size[0]), int(size[1]), half_w, half_h)
        )
    return cams

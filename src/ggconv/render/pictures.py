"""The pictures: :func:`render_fields` (fields or a texture on one mesh), :func:`render_meshes`
(several meshes side by side), :func:`save_png` and ``ggconv render`` (:func:`render_to_file`)."""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image

from .._files import atomic_write
from ..errors import GGConvError
from ..mesh import load_mesh
from ..mesh.geometry import face_normals, vertex_normals
from .camera import orbit_cameras
from .colormap import COLORMAPS, column_style, field_colors
from .fields import as_field_matrix, load_field
from .layout import caption_height, colorbar_strip, grid, grid_columns, panel, parse_size
from .raster import Hits
from .raycast import Scene
from .shade import compose_image, lambert_intensity
from .texture import load_texture, texture_colors

_BASE_GRAY = np.array([0.80, 0.80, 0.82])  # plain mesh


def _check_mesh_geometry(vertices: np.ndarray, triangles: np.ndarray) -> None:
    if triangles.shape[0] == 0:
        raise GGConvError("nothing to render: the mesh has no faces (a point cloud)")
    if not np.all(np.isfinite(vertices)):
        raise GGConvError("cannot render vertices with NaN or infinite coordinates")


def render_fields(
    mesh,
    fields=None,
    *,
    captions=None,
    colormap: str = "diverging",
    size=(400, 400),
    views: int = 1,
    texture=None,
    threshold: float | None = None,
    columns: Sequence[int] | None = None,
    up: str = "y",
    azimuth: float = 0.0,
    elevation: float = 0.0,
    shading: str = "smooth",
    colorbar: bool = False,
    backend: str | None = None,
) -> np.ndarray:
    """Render a mesh, coloured by per-vertex field columns or a texture; returns (H, W, 3) uint8.

    Args:
        mesh (ggconv.mesh.Mesh): the mesh (its computational vertices and triangles are drawn).
        fields (np.ndarray | None): (n_v,) or (n_v, k) values over the computational vertices, or
            over the file's vertices (length ``mesh.n_input_vertices``, mapped with
            ``mesh.vertex_map``). Each (selected) column is one panel of a grid (at most 5 per
            row); None (the default) and no texture: a light-gray mesh.
        captions (Sequence[str | None] | None): one per selected column (default: the column
            numbers when there are several, none for one column); without ``fields``, the first
            caption (or a single string) captions the one panel.
        colormap: ``"diverging"`` (the default), ``"thresholded"`` or ``"sequential"``; see the
            module docstring.
        size (tuple[int, int] | str | int): pixels of one view, ``(W, H)`` or ``"WxH"``
            (:func:`parse_size`); default 400 x 400.
        views: the number of views (1 to 36, default 1); ``views`` > 1 puts that many views
            (turned around the up axis in equal steps) side by side in each panel.
        texture (str | os.PathLike | np.ndarray | None): an image path or (H, W, 3) image, sampled
            with ``mesh.corner_uvs`` (bilinear, wrapping); only without ``fields``. None (the
            default): no texture.
        threshold: the absolute threshold of ``thresholded`` (non-negative); None (the default):
            ``1e-3 * max |column|`` per column.
        columns: which columns of ``fields`` to show (negative ones count from the end); None
            (the default): all.
        up: the camera's up axis (``"x"``, ``"y"``, ``"z"``, ``"-y"``, ...; default ``"y"``).
        azimuth: the first view's turn around the up axis, in degrees (default 0).
        elevation: the camera's lift above the horizontal plane, in degrees (default 0).
        shading: ``"smooth"`` (interpolated vertex normals, the default) or ``"flat"`` (face
            normals).
        colorbar: add a colour bar with its range under each field panel (default False).
        backend: None (Embree if importable, the default), ``"embree"`` or ``"numpy"``.

    Returns:
        The (H, W, 3) uint8 picture: the grid of panels, each with its views, caption and colour
        bar, on a white background.

    Raises:
        GGConvError: an unknown colormap, shading or backend, a bad size, ``views`` outside 1..36,
            a negative or non-finite threshold, a mesh without faces or with non-finite vertices,
            both a field and a texture, a texture on a mesh without UVs or that cannot be read, a
            field that does not fit the mesh, a column out of range, or captions that do not
            match the columns in number.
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
        tex = load_texture(texture)

    values = None
    if fields is not None:
        values, cols = as_field_matrix(mesh, fields, columns)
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

    scene = Scene(vertices, triangles, backend)
    face_n = face_normals(vertices, triangles, unit=False)
    vert_n = vertex_normals(vertices, triangles, unit=False) if shading == "smooth" else None
    cams = orbit_cameras(vertices, size, views, up, azimuth, elevation)
    cast = []
    for cam in cams:
        hits = scene.cast(cam)
        cast.append((cam, hits, lambert_intensity(hits, cam, face_n, vert_n, triangles)))

    panels = []
    for j in range(k):
        images = []
        style = None
        if values is not None:
            style = column_style(values[:, j], colormap, threshold)
        for cam, hits, shade in cast:
            if values is not None and style is not None:
                rgb = field_colors(hits, triangles, values[:, j], colormap, style)
            elif tex is not None:
                rgb = texture_colors(hits, np.asarray(mesh.corner_uvs, np.float64), tex)
            else:
                rgb = np.broadcast_to(_BASE_GRAY, (hits.pixel.size, 3))
            images.append(compose_image(hits, cam, rgb, shade))
        bar = None
        if colorbar and style is not None:
            bar = colorbar_strip(size[0] * views, caption_height(size), colormap, style)
        panels.append(panel(images, captions[j], size, bar))
    return grid(panels, grid_columns(len(panels)))


def _mesh_color(color: Any, n_v: int, n_hit: int, hits: Hits, triangles: np.ndarray) -> np.ndarray:
    if color is None:
        return np.broadcast_to(_BASE_GRAY, (n_hit, 3))
    c = np.asarray(color, dtype=np.float64)
    if c.dtype.kind in "ui" or (c.size and c.max() > 1.0):
        c = c / 255.0
    if c.shape == (3,):
        return np.broadcast_to(np.clip(c, 0, 1), (n_hit, 3))
    if c.shape == (n_v, 3):
        return np.clip(np.einsum("mk,mkd->md", hits.weights, c[triangles[hits.triangle]]), 0, 1)
    raise GGConvError(
        f"a mesh colour must be an RGB triple or ({n_v}, 3) per-vertex colours, got shape {c.shape}"
    )


def render_meshes(
    vertex_sets,
    triangles,
    *,
    captions=None,
    size=(400, 400),
    colors=None,
    up: str = "y",
    azimuth: float = 0.0,
    elevation: float = 0.0,
    shading: str = "flat",
    backend: str | None = None,
) -> np.ndarray:
    """Several meshes with the same connectivity side by side, one camera for all of them.

    The camera is framed to fit all the meshes together, so they are drawn at one scale.

    Args:
        vertex_sets (Sequence[np.ndarray]): a sequence of (n_v, 3) arrays (e.g. noisy, denoised,
            clean, in one frame).
        triangles (np.ndarray): (n_t, 3) vertex indices, shared by all the meshes.
        captions (Sequence[str] | None): one per mesh; None (the default): no captions.
        size (tuple[int, int] | str | int): pixels of each mesh's view, ``(W, H)`` or ``"WxH"``
            (default 400 x 400).
        colors (Sequence[np.ndarray] | np.ndarray | None): None (light gray, the default), or per
            mesh an RGB triple or (n_v, 3) per-vertex colours (0..1 floats or 0..255 integers); a
            single such array colours every mesh.
        up: the camera's up axis (default ``"y"``).
        azimuth: the view's turn around the up axis, in degrees (default 0).
        elevation: the camera's lift above the horizontal plane, in degrees (default 0).
        shading: defaults to ``"flat"`` so that noise and sharp features show; ``"smooth"``
            interpolates vertex normals.
        backend: None (Embree if importable, the default), ``"embree"`` or ``"numpy"``.

    Returns:
        The (H, W, 3) uint8 picture, one panel per mesh from left to right.

    Raises:
        GGConvError: no meshes, vertex sets of other shapes than the first's (n_v, 3), triangles
            that are not (n_t, 3) indices into the vertices, a mesh without faces or with
            non-finite vertices, captions or colours that do not match the meshes in number, a
            colour of another shape, an unknown shading, up axis or backend, or a bad size.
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
    if (
        triangles.ndim != 2
        or triangles.shape[1] != 3
        or (triangles.size and (triangles.min() < 0 or triangles.max() >= n_v))
    ):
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
    cam = orbit_cameras(np.concatenate(sets, axis=0), size, 1, up, azimuth, elevation)[0]
    panels = []
    for i, v in enumerate(sets):
        scene = Scene(v, triangles, backend)
        hits = scene.cast(cam)
        face_n = face_normals(v, triangles, unit=False)
        vert_n = vertex_normals(v, triangles, unit=False) if shading == "smooth" else None
        shade = lambert_intensity(hits, cam, face_n, vert_n, triangles)
        rgb = _mesh_color(None if colors is None else colors[i], n_v, hits.pixel.size, hits, triangles)
        panels.append(
            panel([compose_image(hits, cam, rgb, shade)], None if captions is None else captions[i], size)
        )
    return np.concatenate(panels, axis=1)


def save_png(path: str | os.PathLike, image: np.ndarray) -> Path:
    """Write an (H, W, 3) uint8 image as PNG, atomically (never a half-written file).

    Args:
        path: the file to write.
        image: the (H, W, 3) (or (H, W, 4), RGBA) uint8 image.

    Returns:
        ``path`` as a :class:`~pathlib.Path`.

    Raises:
        GGConvError: the image is not a three-dimensional uint8 array with 3 or 4 channels.
    """
    path = Path(path)
    image = np.asarray(image)
    if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] not in (3, 4):
        raise GGConvError(f"save_png needs an (H, W, 3) uint8 image, got {image.dtype} {image.shape}")
    with atomic_write(path, "wb") as fh:
        Image.fromarray(image).save(fh, format="PNG")
    return path


def render_to_file(
    mesh_source,
    out,
    *,
    field=None,
    columns=None,
    colormap: str = "diverging",
    texture=None,
    views: int = 1,
    size="800x800",
    threshold=None,
    up: str = "y",
    shading: str = "smooth",
    colorbar: bool = False,
) -> tuple[Path, Any]:
    """``ggconv render``: load ``mesh_source``, an optional field file, render, save a PNG.

    Every check (colormap, size, texture file, field length) runs before the picture is made;
    bad input raises :class:`~ggconv.errors.GGConvError`. A PLY field file's property names
    caption its columns.

    Args:
        mesh_source (Any): what :func:`~ggconv.mesh.load_mesh` takes (a path, ``"builtin:NAME"``).
        out (str | os.PathLike): the ``.png`` file to write.
        field (str | os.PathLike | None): a field file, ``.npy`` or ``.ply``
            (:func:`load_field`); None (the default): the plain mesh, or its texture.
        columns (Sequence[int] | None): which columns of the field to show; None (the default):
            all.
        colormap: ``"diverging"`` (the default), ``"thresholded"`` or ``"sequential"``.
        texture (str | os.PathLike | None): an image file sampled with the mesh's UVs; None (the
            default): none.
        views: views per panel, turned around the up axis (default 1).
        size (tuple[int, int] | str | int): pixels of one view (default ``"800x800"``).
        threshold (float | None): the absolute threshold of ``thresholded``; None (the default):
            ``1e-3 * max |column|``.
        up: the camera's up axis (default ``"y"``).
        shading: ``"smooth"`` (the default) or ``"flat"``.
        colorbar: add a colour bar under each field panel (default False).

    Returns:
        The path written and the loaded mesh.

    Raises:
        GGConvError: an unknown colormap, a bad size, an output that is not ``.png``, a missing
            texture file, a bad field file or column, or any check of :func:`render_fields`.
        MeshError: the mesh cannot be loaded (:func:`~ggconv.mesh.load_mesh`).
    """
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
    image = render_fields(
        mesh,
        values,
        captions=captions,
        colormap=colormap,
        size=size,
        views=views,
        texture=texture,
        threshold=threshold,
        columns=columns,
        up=up,
        shading=shading,
        colorbar=colorbar,
    )
    return save_png(out, image), mesh

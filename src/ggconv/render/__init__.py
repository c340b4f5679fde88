"""Headless pictures of meshes and per-vertex fields (the paper's figure conventions).

Everything runs on the CPU, with no display and no network:

* **Camera.** Orthographic, framed automatically so that the whole shape fits every view: the
  smallest cylinder about the up axis through the bounding-box centre (the views turn about that
  axis), or the bounding sphere when the camera is lifted (``elevation``). The default
  looks along ``-z`` with ``+y`` up (the OBJ / glTF convention); ``up="z"`` looks along ``+y``
  with ``+z`` up. ``views=N`` turns the camera around the up axis in N equal steps.
  (:class:`~ggconv.render.camera.PinholeCamera` is the perspective camera of ``ggconv field-data``;
  both ray casters take either, and both give the barycentric weights of the 3D hit point.)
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

Modules: ``camera``, ``raycast`` (Embree, and the :class:`~ggconv.render.raycast.Scene` that picks
the backend), ``raster`` (the numpy z-buffer), ``shade``, ``colormap``, ``texture``, ``layout``
(sizes, captions, colour bars, grids), ``fields`` (field files and columns) and ``pictures`` (the
entry points below). PLY field files are read by :func:`ggconv.mesh.ply.read_ply_fields`, the
reader of PLY meshes.
"""

from ..mesh.ply import read_ply_fields
from .colormap import COLORMAPS
from .fields import load_field
from .layout import parse_size
from .pictures import render_fields, render_meshes, render_to_file, save_png
from .raycast import embree_available

__all__ = [
    "render_fields",
    "render_meshes",
    "save_png",
    "load_field",
    "read_ply_fields",
    "COLORMAPS",
    "parse_size",
    "embree_available",
    "render_to_file",
]

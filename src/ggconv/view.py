"""Interactive HTML viewer: one self-contained page (plotly.js inlined, no network needed) in
which the mesh can be rotated and zoomed and each stored per-vertex field chosen from a list,
with a colour bar.

The page holds one plotly ``Mesh3d`` trace per geometry; the drop-down menu restyles the
visible trace (``intensity``, range and colour scale), so k fields over one mesh store the mesh
once. Colours follow :mod:`ggconv.render`: signed fields in blue-white-red on a symmetric range,
non-negative fields in viridis.
"""

from __future__ import annotations

import html
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import plotly.graph_objects as go

from ._files import atomic_write
from .errors import GGConvError
from .mesh import load_mesh
from .mesh.ply import read_ply_fields
from .render.colormap import colormap_lut
from .render.fields import to_computational

__all__ = ["write_view_html", "write_view", "view_entries_from_dir"]

_MESH_EXTENSIONS = (".ply", ".obj", ".off", ".stl", ".glb", ".gltf")
_MAX_FIELDS = 200
_PLAIN_COLOR = "rgb(205,205,210)"


@dataclass
class _Geometry:
    name: str
    vertices: np.ndarray
    triangles: np.ndarray
    fields: list[tuple[str, np.ndarray]] = field(default_factory=list)


def _colorscale(name: str, n: int = 11) -> list:
    lut = colormap_lut(name)
    idx = np.rint(np.linspace(0, 255, n)).astype(int)
    return [
        [float(i / (n - 1)), "rgb({},{},{})".format(*(int(round(c * 255)) for c in lut[j]))]
        for i, j in enumerate(idx)
    ]


def _compact(values: np.ndarray) -> list:
    """Numbers for the page's JSON, 6 significant digits (NaN -> null)."""
    values = np.asarray(values, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        scale = 10.0 ** (5 - np.floor(np.log10(np.abs(values))))
        rounded = np.where(np.isfinite(scale), np.round(values * scale) / scale, values)
    if np.all(np.isfinite(rounded)):
        return rounded.tolist()
    out = rounded.astype(object)
    out[~np.isfinite(rounded)] = None
    return out.tolist()


def _style(values: np.ndarray) -> dict:
    finite = values[np.isfinite(values)]
    if finite.size == 0:
        return {"cmin": -1.0, "cmax": 1.0, "colorscale": _colorscale("bwr")}
    lo, hi = float(finite.min()), float(finite.max())
    if lo < 0:
        m = max(abs(lo), abs(hi)) or 1.0
        return {"cmin": -m, "cmax": m, "colorscale": _colorscale("bwr")}
    if hi <= lo:
        hi = lo + 1.0
    return {"cmin": lo, "cmax": hi, "colorscale": _colorscale("viridis")}


def _expand_fields(mesh, fields: dict | None) -> list[tuple[str, np.ndarray]]:
    out = []
    for name, values in (fields or {}).items():
        try:
            values = np.asarray(values, dtype=np.float64)
        except (TypeError, ValueError):
            raise GGConvError(f"field {name!r} is not numeric") from None
        if values.ndim not in (1, 2) or values.shape[0] == 0:
            raise GGConvError(f"field {name!r} must be (n_v,) or (n_v, k), got shape {values.shape}")
        values = to_computational(mesh, values, what=f"field {name!r}")
        if values.ndim == 1:
            out.append((str(name), values))
        else:
            out.extend((f"{name}[{c}]", values[:, c]) for c in range(values.shape[1]))
    return out


def _figure(geometries: list[_Geometry], title: str):
    n_entries = sum(max(1, len(g.fields)) for g in geometries)
    if n_entries > _MAX_FIELDS:
        raise GGConvError(f"{n_entries} fields: the viewer shows at most {_MAX_FIELDS}")
    fig = go.Figure()
    entries: list[tuple[str, int, np.ndarray | None]] = []  # (label, trace index, values or None)
    for t, g in enumerate(geometries):
        first = g.fields[0][1] if g.fields else None
        trace = dict(
            x=g.vertices[:, 0],
            y=g.vertices[:, 1],
            z=g.vertices[:, 2],
            i=g.triangles[:, 0].astype(np.int32),
            j=g.triangles[:, 1].astype(np.int32),
            k=g.triangles[:, 2].astype(np.int32),
            name=g.name,
            visible=(t == 0),
            color=_PLAIN_COLOR,
            flatshading=False,
            hoverinfo="skip",
            lighting=dict(ambient=0.45, diffuse=0.6, specular=0.05, roughness=0.9),
            lightposition=dict(x=1000, y=2000, z=3000),
        )
        if first is not None:
            trace.update(intensity=_compact(first), showscale=(t == 0), **_style(first))
        fig.add_trace(go.Mesh3d(**trace))
        if g.fields:
            prefix = f"{g.name}: " if len(geometries) > 1 else ""
            entries.extend((prefix + label, t, values) for label, values in g.fields)
        else:
            entries.append((g.name, t, None))
    n = len(geometries)
    buttons = []
    for label, t, values in entries:
        update: dict[str, Any] = {
            "visible": [i == t for i in range(n)],
            "showscale": [i == t and values is not None for i in range(n)],
        }
        if values is not None:
            style = _style(values)
            update["intensity"] = [_compact(values) if i == t else None for i in range(n)]
            update["cmin"] = [style["cmin"]] * n
            update["cmax"] = [style["cmax"]] * n
            update["colorscale"] = [style["colorscale"]] * n
        else:
            update["intensity"] = [None] * n
        buttons.append(dict(label=label, method="restyle", args=[update]))
    axis = dict(visible=False, showbackground=False)
    fig.update_layout(
        title=dict(text=html.escape(title), x=0.5),
        template="none",
        paper_bgcolor="white",
        margin=dict(l=0, r=0, t=40, b=0),
        scene=dict(
            xaxis=axis,
            yaxis=axis,
            zaxis=axis,
            aspectmode="data",
            camera=dict(up=dict(x=0, y=1, z=0), eye=dict(x=0, y=0, z=1.8)),
        ),
        updatemenus=[
            dict(
                buttons=buttons,
                direction="down",
                x=0.01,
                y=0.99,
                xanchor="left",
                yanchor="top",
                showactive=True,
            )
        ]
        if len(buttons) > 1
        else [],
    )
    return fig


def _write_figure(path: Path, fig, title: str) -> Path:
    page = fig.to_html(
        include_plotlyjs=True,
        full_html=True,
        config={"displaylogo": False, "responsive": True},
        default_width="100%",
        default_height="100vh",
    )
    page = page.replace("<head>", f"<head><title>{html.escape(title)}</title>", 1)
    with atomic_write(path, "w") as fh:
        fh.write(page)
    return path


def write_view_html(
    path: str | os.PathLike, mesh, fields: dict[str, np.ndarray] | None = None, *, title: str | None = None
) -> Path:
    """Write the viewer page for ``mesh`` with each of ``fields`` in the drop-down list.

    The page is one self-contained HTML file (plotly.js inlined), written atomically. Signed
    fields are drawn blue-white-red on a symmetric range, non-negative ones in viridis.

    Args:
        path: the ``.html`` file to write.
        mesh (ggconv.mesh.Mesh): the mesh (its computational vertices and triangles are shown).
        fields: maps a name to (n_v,) or (n_v, k) values over the computational vertices or
            over the file's vertices (mapped with ``mesh.vertex_map``); an (n_v, k) array gives the
            entries ``name[0]`` .. ``name[k-1]``. No fields (None, the default): the mesh alone,
            in gray.
        title: the page's title; by default the mesh's name.

    Returns:
        ``path`` as a :class:`~pathlib.Path`.

    Raises:
        GGConvError: the mesh is a point cloud, a field is not numeric, not (n_v,) or (n_v, k),
            or does not fit the mesh, or there are more than 200 entries.
    """
    if mesh.is_point_cloud:
        raise GGConvError("the viewer shows meshes with faces, not point clouds")
    geometry = _Geometry(
        getattr(mesh, "name", "mesh"),
        np.asarray(mesh.vertices, np.float64),
        np.asarray(mesh.triangles, np.int64),
        _expand_fields(mesh, fields),
    )
    title = title or geometry.name
    return _write_figure(Path(path), _figure([geometry], title), title)


def view_entries_from_dir(directory: str | os.PathLike) -> list[_Geometry]:
    """The meshes of an output folder: each PLY with its fields, and each other mesh file (shown plain).

    A PLY's vertex scalar properties are its fields (e.g. ``eigenfunctions.ply``, ``modes.ply``).
    Hidden files and point clouds are skipped; the meshes with fields come first (the page
    opens on the first field), each group in file-name order.

    Args:
        directory: the folder (its files directly inside, not its subfolders).

    Returns:
        One geometry per mesh file: its file name, its computational vertices and triangles, and
        its fields.

    Raises:
        GGConvError: the folder holds no mesh file with faces, or a field does not fit its mesh.
        MeshError: a mesh file cannot be loaded.
    """
    directory = Path(directory)
    files = sorted(
        p
        for p in directory.iterdir()
        if p.is_file() and p.suffix.lower() in _MESH_EXTENSIONS and not p.name.startswith(".")
    )
    geometries = []
    for path in files:
        mesh = load_mesh(path)
        if mesh.is_point_cloud:
            continue
        fields: dict[str, np.ndarray] = {}
        if path.suffix.lower() == ".ply":
            _, fields = read_ply_fields(path)
        geometries.append(_Geometry(path.name, mesh.vertices, mesh.triangles, _expand_fields(mesh, fields)))
    # Folders with fields first: the page opens on the first field.
    geometries.sort(key=lambda g: 0 if g.fields else 1)
    if not geometries:
        raise GGConvError(f"{directory}: no mesh files (.ply, .obj, ...) with faces in this folder")
    return geometries


def write_view(source: str | os.PathLike, out: str | os.PathLike | None = None) -> Path:
    """``ggconv view``: a page for an output folder (all its meshes and fields) or a mesh file.

    A mesh file is shown with its x, y, z coordinates (normalized frame) as fields, after a PLY's
    own vertex fields.

    Args:
        source: an output folder, a mesh file or ``"builtin:NAME"``.
        out: the ``.html`` (or ``.htm``) page to write; by default ``view.html`` inside the folder,
            or ``<name>-view.html`` in the current folder for a mesh (``name``: the file's stem or
            the built-in shape's name).

    Returns:
        The path written.

    Raises:
        GGConvError: ``out`` is not an ``.html`` file, the mesh is a point cloud, the folder holds
            no mesh with faces, or there are more than 200 entries.
        MeshError: a mesh cannot be loaded.
    """
    src = Path(source)
    if out is not None and Path(out).suffix.lower() not in (".html", ".htm"):
        raise GGConvError(f"{out}: the page must be an .html file")
    if src.is_dir():
        geometries = view_entries_from_dir(src)
        title = src.resolve().name
        path = Path(out) if out is not None else src / "view.html"
        return _write_figure(path, _figure(geometries, title), title)
    mesh = load_mesh(source)
    if mesh.is_point_cloud:
        raise GGConvError(f"{source}: a point cloud; the viewer shows meshes with faces")
    v = mesh.vertices
    name = mesh.name if str(source).startswith("builtin:") else Path(str(source)).stem
    path = Path(out) if out is not None else Path(f"{name}-view.html")
    fields = {"x": v[:, 0], "y": v[:, 1], "z": v[:, 2]}
    if str(source).lower().endswith(".ply"):
        fields = {**read_ply_fields(source)[1], **fields}  # a PLY's own fields first
    return write_view_html(path, mesh, fields, title=name)

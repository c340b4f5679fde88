"""Headless rendering (ggconv.render and ``ggconv render``): colours, layout, determinism, errors."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from ggconv.cli import main
from ggconv.errors import GGConvError
from ggconv.mesh import make_sphere, mesh_from_arrays
from ggconv.render import embree_available, load_field, render_fields, render_meshes, save_png

BACKENDS = ["numpy"] + (["embree"] if embree_available() else [])
SIZE = (96, 96)


@pytest.fixture(scope="module")
def sphere():
    return make_sphere(3)


def _is_red(p):
    r, g, b = (int(c) for c in p)
    return r > 150 and r > g + 60 and r > b + 60


def _is_blue(p):
    r, g, b = (int(c) for c in p)
    return b > 90 and b > r + 60 and b > g + 60


@pytest.mark.parametrize("backend", BACKENDS)
def test_sphere_coloured_by_z(sphere, backend):
    z = sphere.vertices[:, 2]
    img = render_fields(sphere, z, up="z", size=SIZE, backend=backend)
    assert img.shape == (SIZE[1], SIZE[0], 3) and img.dtype == np.uint8
    h, w = img.shape[:2]
    assert _is_red(img[int(h * 0.15), w // 2]), img[int(h * 0.15), w // 2]  # top
    assert _is_blue(img[int(h * 0.85), w // 2]), img[int(h * 0.85), w // 2]  # bottom
    for corner in (img[0, 0], img[0, -1], img[-1, 0], img[-1, -1]):
        assert tuple(corner) == (255, 255, 255)  # white background
    # The equator (z = 0) is white, shaded: gray levels, no hue.
    mid = img[h // 2, w // 2].astype(int)
    assert mid.max() - mid.min() < 12 and mid.min() > 150
    again = render_fields(sphere, z, up="z", size=SIZE, backend=backend)
    assert np.array_equal(img, again)  # deterministic


def test_default_camera_is_y_up(sphere):
    img = render_fields(sphere, sphere.vertices[:, 1], size=SIZE)
    h, w = img.shape[:2]
    assert _is_red(img[int(h * 0.15), w // 2]) and _is_blue(img[int(h * 0.85), w // 2])


@pytest.mark.skipif(
    not embree_available(), reason="embreex is not installed: nothing to compare the fallback with"
)
def test_numpy_fallback_matches_embree(sphere):
    f = sphere.vertices @ np.array([0.3, -0.5, 0.8])
    a = render_fields(sphere, f, size=(120, 90), backend="embree").astype(int)
    b = render_fields(sphere, f, size=(120, 90), backend="numpy").astype(int)
    differs = np.abs(a - b).max(axis=2) > 8
    assert differs.mean() < 0.005  # at most a few silhouette pixels


def test_thresholded_shows_gray_near_zero(sphere):
    z = sphere.vertices[:, 2]
    field = np.where(np.abs(z) > 0.25, z, 0.0)  # a "compressed mode": zero around the equator
    thr = render_fields(sphere, field, colormap="thresholded", up="z", size=SIZE)
    div = render_fields(sphere, field, colormap="diverging", up="z", size=SIZE)
    h, w = thr.shape[:2]
    p_thr, p_div = thr[h // 2, w // 2].astype(int), div[h // 2, w // 2].astype(int)
    assert p_thr.max() - p_thr.min() < 8  # gray: no hue
    assert p_thr.max() < p_div.min() - 40  # darker than the white of zero in `diverging`
    assert _is_red(thr[int(h * 0.12), w // 2]) and _is_blue(thr[int(h * 0.88), w // 2])
    # An explicit threshold above every value turns the whole surface gray.
    all_gray = render_fields(sphere, field, colormap="thresholded", threshold=10.0, up="z", size=SIZE)
    hit = (all_gray != 255).any(axis=2)
    spread = all_gray.astype(int).max(axis=2) - all_gray.astype(int).min(axis=2)
    assert hit.sum() > 1000 and spread[hit].max() < 8


def test_sequential_and_plain(sphere):
    seq = render_fields(sphere, sphere.vertices[:, 2] ** 2, colormap="sequential", size=SIZE)
    h, w = seq.shape[:2]
    r, g, b = seq[h // 2, w // 2].astype(int)
    assert g > b + 60 and r > b + 60  # the view's centre has z^2 = 1, viridis's yellow end
    plain = render_fields(sphere, None, size=SIZE)
    centre = plain[h // 2, w // 2].astype(int)
    assert centre.max() - centre.min() < 12 and 120 < centre.min() < 255


def test_grid_of_columns_with_captions_and_views(sphere):
    v = sphere.vertices
    grid = render_fields(sphere, v, captions=["x", "y", "z"], size=SIZE)
    assert grid.shape[1] == 3 * SIZE[0] and grid.shape[0] > SIZE[1]
    strip = grid[SIZE[1] :, : SIZE[0]]
    assert (strip < 128).any()  # caption text drawn under the first panel
    fifteen = render_fields(sphere, np.repeat(v, 5, axis=1), size=SIZE)  # Fig. 3's 15 panels
    assert fifteen.shape[1] == 5 * SIZE[0] and fifteen.shape[0] == 3 * grid.shape[0]
    two = render_fields(sphere, v[:, 0], views=2, size=SIZE)
    assert two.shape == (SIZE[1], 2 * SIZE[0], 3)
    # Turned by 180 degrees, x changes sign: red on the right of the first view, left of the second.
    y = SIZE[1] // 2
    assert _is_red(two[y, int(SIZE[0] * 0.8)]) and _is_red(two[y, SIZE[0] + int(SIZE[0] * 0.2)])
    cols = render_fields(sphere, v, columns=[2], size=SIZE, colorbar=True)
    assert cols.shape[1] == SIZE[0] and cols.shape[0] > SIZE[1]


def _seamed_square():
    """Two triangles with the shared edge's vertices duplicated in the file (a UV seam)."""
    vertices = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 0, 0], [1, 1, 0], [0, 1, 0]], float)
    faces = np.array([[0, 1, 2], [3, 4, 5]])
    uvs = np.array([[[0, 0], [1, 0], [1, 1]], [[0, 0], [1, 1], [0, 1]]], float)
    return mesh_from_arrays(vertices, faces, corner_uvs=uvs)


def test_field_over_file_vertices_is_mapped():
    mesh = _seamed_square()
    assert mesh.n_vertices == 4 and mesh.n_input_vertices == 6
    comp = mesh.vertices[:, 0]
    file_values = mesh.vertices[mesh.vertex_map, 0]
    a = render_fields(mesh, comp, size=SIZE)
    b = render_fields(mesh, file_values, size=SIZE)
    assert np.array_equal(a, b)
    with pytest.raises(GGConvError, match="5 values"):
        render_fields(mesh, np.zeros(5), size=SIZE)


def test_texture_is_sampled_with_uvs():
    mesh = _seamed_square()
    tex = np.zeros((8, 8, 3), np.uint8)
    tex[:, :4] = (255, 0, 0)  # u < 0.5 red
    tex[:, 4:] = (0, 0, 255)  # u > 0.5 blue
    img = render_fields(mesh, texture=tex, size=SIZE)
    y = SIZE[1] // 2
    assert _is_red(img[y, int(SIZE[0] * 0.2)]) and _is_blue(img[y, int(SIZE[0] * 0.8)])
    with pytest.raises(GGConvError, match="texture"):
        render_fields(mesh, texture="/nonexistent/tex.png", size=SIZE)
    with pytest.raises(GGConvError, match="UV"):
        render_fields(make_sphere(1), texture=tex, size=SIZE)


def test_render_meshes_side_by_side(sphere):
    v = sphere.vertices
    img = render_meshes(
        [v, v + [0.5, 0, 0]], sphere.triangles, captions=["a", "b"], size=SIZE, colors=[(1.0, 0.0, 0.0), None]
    )
    assert img.shape[1] == 2 * SIZE[0] and img.shape[0] > SIZE[1]
    first, second = img[: SIZE[1], : SIZE[0]], img[: SIZE[1], SIZE[0] :]
    cols_first = np.flatnonzero((first != 255).any(axis=2).any(axis=0))
    cols_second = np.flatnonzero((second != 255).any(axis=2).any(axis=0))
    assert cols_second.mean() > cols_first.mean() + 5  # one camera: the shifted copy sits right
    assert _is_red(first[SIZE[1] // 2, int(cols_first.mean())])
    with pytest.raises(GGConvError):
        render_meshes([v, v[:10]], sphere.triangles)


def test_errors_in_the_library(sphere):
    with pytest.raises(GGConvError, match="colormap"):
        render_fields(sphere, sphere.vertices[:, 0], colormap="rainbow")
    with pytest.raises(GGConvError, match="column"):
        render_fields(sphere, sphere.vertices, columns=[3])
    with pytest.raises(GGConvError, match="size"):
        render_fields(sphere, size="0x10")


def test_save_png_roundtrip(tmp_path, sphere):
    img = render_fields(sphere, sphere.vertices[:, 0], size=SIZE)
    path = save_png(tmp_path / "sub" / "a.png", img)
    assert np.array_equal(np.asarray(Image.open(path).convert("RGB")), img)
    assert not [p for p in path.parent.iterdir() if p.name.endswith(".tmp")]


# ---------------------------------------------------------------- command line


def _cli(argv, capsys):
    code = main(argv)
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def test_cli_render_npy_and_ply_fields(tmp_path, capsys, sphere):
    np.save(tmp_path / "z.npy", np.column_stack([sphere.vertices[:, 2], sphere.vertices[:, 0]]))
    out = tmp_path / "z.png"
    code, stdout, err = _cli(
        [
            "render",
            "builtin:sphere",
            "--field",
            str(tmp_path / "z.npy"),
            "--columns",
            "0",
            "--up",
            "z",
            "--size",
            "64x48",
            "--out",
            str(out),
        ],
        capsys,
    )
    assert code == 0, err
    img = np.asarray(Image.open(out).convert("RGB"))
    assert img.shape == (48, 64, 3) and _is_red(img[8, 32])
    # A PLY with per-vertex fields (what the task commands write): names become captions.
    ply = tmp_path / "fields.ply"
    sphere.write(ply, {"height": sphere.vertices[:, 2], "width": sphere.vertices[:, 0]})
    values, names = load_field(ply)
    assert names == ["height", "width"] and values.shape == (sphere.n_vertices, 2)
    code, _, err = _cli(
        [
            "render",
            str(ply),
            "--field",
            str(ply),
            "--size",
            "64x64",
            "--views",
            "2",
            "--out",
            str(tmp_path / "p.png"),
        ],
        capsys,
    )
    assert code == 0, err
    assert np.asarray(Image.open(tmp_path / "p.png")).shape[1] == 2 * 2 * 64


def test_ascii_and_binary_ply_fields_read_alike_by_the_mesh_reader(tmp_path, sphere):
    """Field files go through the PLY reader of load_mesh (ggconv.mesh.ply): ASCII or binary, a
    face element before the vertex element, normals and colours left out of the fields."""
    fields = {"height": sphere.vertices[:, 2], "width": sphere.vertices[:, 0]}
    binary = sphere.write(tmp_path / "binary.ply", fields)
    n_v = sphere.n_vertices
    rows = "\n".join(f"3 {a} {b} {c}" for a, b, c in sphere.triangles)
    table = np.column_stack(
        [sphere.vertices, np.tile([0.0, 0.0, 1.0], (n_v, 1)), fields["height"], fields["width"]]
    )
    vertex_rows = "\n".join(" ".join(f"{value:.17g}" for value in row) for row in table)
    ascii_ply = tmp_path / "ascii.ply"
    ascii_ply.write_text(
        f"ply\nformat ascii 1.0\nelement face {sphere.n_triangles}\n"
        "property list uchar int vertex_indices\n"
        f"element vertex {n_v}\nproperty double x\nproperty double y\nproperty double z\n"
        "property float nx\nproperty float ny\nproperty float nz\n"
        f"property double height\nproperty double width\nend_header\n{rows}\n{vertex_rows}\n"
    )
    values, names = load_field(ascii_ply)
    binary_values, binary_names = load_field(binary)
    assert names == binary_names == ["height", "width"]
    np.testing.assert_allclose(values, binary_values, rtol=1e-6)  # the binary file stores float32
    np.testing.assert_array_equal(values, np.column_stack(list(fields.values())))


def test_cli_render_plain_and_texture(tmp_path, capsys):
    mesh = _seamed_square()
    obj = tmp_path / "sq.obj"
    # An OBJ with vt lines so the UVs survive the file.
    obj.write_text(
        "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nf 1/1 2/2 3/3\nf 1/1 3/3 4/4\n"
    )
    tex = np.zeros((4, 4, 3), np.uint8)
    tex[:, 2:] = (0, 0, 255)
    Image.fromarray(tex).save(tmp_path / "t.png")
    code, _, err = _cli(
        [
            "render",
            str(obj),
            "--texture",
            str(tmp_path / "t.png"),
            "--size",
            "40x40",
            "--out",
            str(tmp_path / "t_out.png"),
        ],
        capsys,
    )
    assert code == 0, err
    img = np.asarray(Image.open(tmp_path / "t_out.png").convert("RGB"))
    assert _is_blue(img[20, 32])
    assert mesh.corner_uvs is not None


@pytest.mark.parametrize("case", ["length", "texture", "colormap", "size", "field_file", "extension"])
def test_cli_render_errors(tmp_path, capsys, case):
    np.save(tmp_path / "bad.npy", np.zeros(7))
    args = {
        "length": ["--field", str(tmp_path / "bad.npy")],
        "texture": ["--texture", str(tmp_path / "missing.png")],
        "colormap": ["--colormap", "rainbow"],
        "size": ["--size", "big"],
        "field_file": ["--field", str(tmp_path / "missing.npy")],
        "extension": [],
    }[case]
    out = str(tmp_path / ("x.jpg" if case == "extension" else "x.png"))
    code, stdout, err = _cli(["render", "builtin:sphere", *args, "--out", out], capsys)
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and lines[0].startswith("error:"), err
    assert "Traceback" not in err
    assert not (tmp_path / "x.png").exists()

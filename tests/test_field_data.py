"""``ggconv field-data`` (issue 7, Task D, the data): rendered views whose stored faces and
barycentrics reproduce the images exactly, cameras, splits, the folder format and bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest
from helpers import checker_texture, textured_sphere
from PIL import Image

from ggconv.cli import main
from ggconv.errors import GGConvError
from ggconv.mesh import load_mesh
from ggconv.render import embree_available
from ggconv.tasks import field_data as fd
from ggconv.tasks.field_data import load_field_data, make_field_data, texture_colors

BACKENDS = ["numpy"] + (["embree"] if embree_available() else [])
SIZE = (48, 40)


# --------------------------------------------------------------------------------------------
# Independent re-implementations of what the views must satisfy
# --------------------------------------------------------------------------------------------


def _bilinear(tex_u8: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Bilinear, wrapping lookup: u to the right, v up, texel centres at half-integers."""
    tex = tex_u8.astype(np.float64) / 255.0
    th, tw = tex.shape[:2]
    x = np.mod(uv[:, 0], 1.0) * tw - 0.5
    y = (1.0 - np.mod(uv[:, 1], 1.0)) * th - 0.5
    x0, y0 = np.floor(x), np.floor(y)
    fx, fy = (x - x0)[:, None], (y - y0)[:, None]
    x0, y0 = x0.astype(np.int64) % tw, y0.astype(np.int64) % th
    x1, y1 = (x0 + 1) % tw, (y0 + 1) % th
    return (tex[y0, x0] * (1 - fx) + tex[y0, x1] * fx) * (1 - fy) + (
        tex[y1, x0] * (1 - fx) + tex[y1, x1] * fx
    ) * fy


def _reconstruct(view, corner_uvs, tex_u8) -> np.ndarray:
    """The view's image rebuilt from its stored faces and barycentrics alone."""
    w = view.bary.astype(np.float64)
    uv = np.einsum("mk,mkd->md", w, corner_uvs[view.face])
    image = np.full(view.image.shape, 255, np.uint8)
    image[view.mask] = np.rint(np.clip(_bilinear(tex_u8, uv), 0, 1) * 255.0).astype(np.uint8)
    return image


def _project(view, points):
    """Pixel (col, row) of world points through the stored intrinsics and world_to_camera."""
    cam = view.camera
    c = points @ cam["world_to_camera"][:3, :3].T + cam["world_to_camera"][:3, 3]
    p = c @ cam["intrinsics"].T
    return p[:, 0] / p[:, 2], p[:, 1] / p[:, 2], c[:, 2]


def _check_exact(data, tex_u8):
    for view in data.views:
        assert view.image.dtype == np.uint8 and view.image.shape == (SIZE[1], SIZE[0], 3)
        assert view.mask.any(), "the object must be in every view"
        assert np.all(view.image[~view.mask] == 255), "background must be white"
        assert np.array_equal(_reconstruct(view, data.corner_uvs, tex_u8), view.image)
        # The module's own lookup on the stored data gives the same pixels.
        again = np.rint(texture_colors(tex_u8, data.corner_uvs, view.face, view.bary) * 255).astype(np.uint8)
        assert np.array_equal(again, view.image[view.mask])
        assert np.allclose(view.colors, view.image[view.mask] / 255.0)


def _check_hits_on_rays(data, tol=1e-3):
    """Perspective-correct barycentrics: the 3D hit point projects onto its pixel's centre."""
    for view in data.views:
        assert view.bary.dtype == np.float32 and np.allclose(view.bary.sum(axis=1), 1.0, atol=1e-5)
        assert view.bary.min() > -1e-5
        points = np.einsum(
            "mk,mkd->md", view.bary.astype(np.float64), data.vertices[data.triangles[view.face]]
        )
        col, row, z = _project(view, points)
        rows, cols = np.nonzero(view.mask)  # row-major, as np.flatnonzero(mask)
        assert np.all(z > 0)
        assert np.abs(col - cols).max() < tol and np.abs(row - rows).max() < tol


# --------------------------------------------------------------------------------------------
# Spot, the real data
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def spot(shared_meshes, tmp_path_factory):
    obj = shared_meshes / "spot" / "spot_triangulated.obj"
    tex = shared_meshes / "spot" / "spot_texture.png"
    out = tmp_path_factory.mktemp("spot") / "DATA"
    data = make_field_data(obj, tex, out, split=(5, 2, 3), size=SIZE, seed=0, progress=False)
    return data, np.asarray(Image.open(tex).convert("RGB")), obj, tex


def test_spot_barycentrics_reproduce_the_images_exactly(spot):
    data, tex_u8, obj, _ = spot
    mesh = load_mesh(obj)
    assert np.array_equal(data.vertices, mesh.vertices) and np.array_equal(data.triangles, mesh.triangles)
    _check_exact(data, tex_u8)
    _check_hits_on_rays(data)
    # Stored images and the PNGs for people agree; the copied texture is the one sampled.
    for view, rec in zip(data.views, data.meta["views"]):
        assert np.array_equal(np.asarray(Image.open(data.path / rec["image"])), view.image)
    assert np.array_equal(np.asarray(Image.open(data.texture_path)), tex_u8)


def test_spot_cameras_on_a_sphere_looking_at_the_centre(spot):
    data = spot[0]
    v = data.vertices
    center = (v.min(axis=0) + v.max(axis=0)) / 2
    radius = np.sqrt(((v - center) ** 2).sum(axis=1)).max()
    eyes = np.array([view.camera["eye"] for view in data.views])
    dist = np.linalg.norm(eyes - center, axis=1)
    assert np.allclose(dist, dist[0]) and dist[0] > radius
    for view in data.views:
        cam = view.camera
        assert np.allclose(cam["target"], center)
        assert (cam["width"], cam["height"]) == SIZE and cam["fov_degrees"] == 40.0
        # The centre projects to the principal point; the eye is the camera's origin.
        col, row, z = _project(view, center[None])
        assert np.allclose([col[0], row[0]], [(SIZE[0] - 1) / 2, (SIZE[1] - 1) / 2]) and z[0] > 0
        assert np.allclose(cam["world_to_camera"][:3, :3] @ cam["eye"] + cam["world_to_camera"][:3, 3], 0)
        R = cam["world_to_camera"][:3, :3]
        assert np.allclose(R @ R.T, np.eye(3)) and np.isclose(np.linalg.det(R), 1.0)
        assert np.allclose(R[1], -cam["up"])  # image rows run down
        f = cam["intrinsics"][1, 1]
        assert np.isclose(2 * np.degrees(np.arctan(SIZE[1] / 2 / f)), 40.0)
        # The whole bounding sphere fits in the picture: nothing touches the border.
        assert not (
            view.mask[0].any() or view.mask[-1].any() or view.mask[:, 0].any() or view.mask[:, -1].any()
        )


def test_spot_splits_interleaved(spot):
    data = spot[0]
    labels = [view.split for view in data.views]
    assert [len(data.split(s)) for s in ("train", "val", "test")] == [5, 2, 3]
    assert data.meta["split"] == {"train": 5, "val": 2, "test": 3}
    # Every held-out view has train views before and after it in the Fibonacci sequence.
    train = [i for i, s in enumerate(labels) if s == "train"]
    for i, s in enumerate(labels):
        if s != "train":
            assert train[0] < i < train[-1], labels
    assert [r["index"] for r in data.meta["views"] if r["split"] == "test"] == [0, 1, 2]


def test_load_round_trip(spot):
    data = spot[0]
    back = load_field_data(data.path)
    assert back.size == data.size and back.meta == data.meta
    for name in ("vertices", "triangles", "corner_uvs"):
        a, b = getattr(data, name), getattr(back, name)
        assert a.dtype == b.dtype and np.array_equal(a, b)
    assert len(back.views) == len(data.views)
    for a, b in zip(data.views, back.views):
        assert a.split == b.split
        for name in ("image", "mask", "face", "bary"):
            x, y = getattr(a, name), getattr(b, name)
            assert x.dtype == y.dtype and np.array_equal(x, y)
        assert set(b.camera) == set(a.camera)
        for k in a.camera:
            assert np.array_equal(np.asarray(a.camera[k]), np.asarray(b.camera[k])), k
    meta = json.loads((data.path / "field_data.json").read_text())
    assert meta["format"] == "ggconv-field-data" and meta["version"] == 1
    assert meta["n_vertices"] == data.vertices.shape[0] and meta["n_triangles"] == data.triangles.shape[0]
    assert meta["texture"].endswith("spot_texture.png") and meta["seed"] == 0


# --------------------------------------------------------------------------------------------
# A small textured sphere: both ray casters, determinism, the folder's atomicity
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def sphere():
    return textured_sphere(2)


@pytest.mark.parametrize("backend", BACKENDS)
def test_sphere_both_backends_exact_and_perspective_correct(sphere, tmp_path, backend):
    tex = checker_texture(64)
    data = make_field_data(
        sphere, tex, tmp_path / "d", split=(3, 1, 2), size=SIZE, progress=False, backend=backend
    )
    assert data.meta["backend"] == backend and data.meta["texture"] is None
    assert data.vertices.shape[0] == sphere.n_vertices  # the welded mesh, not the soup
    _check_exact(data, tex)
    _check_hits_on_rays(data)


@pytest.mark.skipif(
    not embree_available(), reason="embreex is not installed: nothing to compare the fallback with"
)
def test_numpy_rasterizer_matches_embree(sphere, tmp_path):
    tex = checker_texture(64)
    a = make_field_data(
        sphere, tex, tmp_path / "a", split=(2, 1, 1), size=SIZE, progress=False, backend="embree"
    )
    b = make_field_data(
        sphere, tex, tmp_path / "b", split=(2, 1, 1), size=SIZE, progress=False, backend="numpy"
    )
    for va, vb in zip(a.views, b.views):
        assert (va.mask != vb.mask).mean() < 0.01
        both = va.mask & vb.mask
        same = va.face[both[va.mask]] == vb.face[both[vb.mask]]
        assert same.mean() > 0.97
        assert np.abs(va.bary[both[va.mask]][same] - vb.bary[both[vb.mask]][same]).max() < 1e-3


def test_seed_turns_the_cameras_deterministically(sphere, tmp_path):
    tex = checker_texture(32)
    kwargs = dict(split=(2, 1, 1), size=(16, 16), progress=False)
    a = make_field_data(sphere, tex, tmp_path / "a", seed=3, **kwargs)
    b = make_field_data(sphere, tex, tmp_path / "b", seed=3, **kwargs)
    c = make_field_data(sphere, tex, tmp_path / "c", seed=4, **kwargs)
    for va, vb in zip(a.views, b.views):
        assert np.array_equal(va.camera["eye"], vb.camera["eye"]) and np.array_equal(va.image, vb.image)
    assert not np.allclose(a.views[0].camera["eye"], c.views[0].camera["eye"])
    d = fd.fibonacci_directions(200, seed=1)
    assert np.allclose(np.linalg.norm(d, axis=1), 1.0) and np.linalg.norm(d.mean(axis=0)) < 0.02


def test_interleaved_splits_default_counts():
    labels = fd.interleaved_splits((40, 5, 20))
    assert len(labels) == 65 and [labels.count(s) for s in ("train", "val", "test")] == [40, 5, 20]
    held_out = [i for i, s in enumerate(labels) if s != "train"]
    train = [i for i, s in enumerate(labels) if s == "train"]
    assert train[0] < min(held_out) and max(held_out) < train[-1]
    assert all(labels[i] == "train" or labels[i + 1] == "train" for i in range(64)), (
        "no two held-out views in a row"
    )


def test_folder_is_written_atomically(sphere, tmp_path, monkeypatch):
    tex = checker_texture(32)
    out = tmp_path / "DATA"
    kwargs = dict(split=(2, 1, 1), size=(16, 16), progress=False)
    first = make_field_data(sphere, tex, out, seed=0, **kwargs)
    calls = {"n": 0}
    real = fd._save_png

    def failing(path, image):
        calls["n"] += 1
        if calls["n"] == 3:
            raise RuntimeError("disk full")
        real(path, image)

    monkeypatch.setattr(fd, "_save_png", failing)
    with pytest.raises(RuntimeError):
        make_field_data(sphere, tex, out, seed=1, **kwargs)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["DATA"]  # no temporary left over
    kept = load_field_data(out)  # the old folder, intact
    assert np.array_equal(kept.views[0].camera["eye"], first.views[0].camera["eye"])
    monkeypatch.setattr(fd, "_save_png", real)
    second = make_field_data(sphere, tex, out, seed=1, **kwargs)  # replaces a field-data folder
    assert sorted(p.name for p in tmp_path.iterdir()) == ["DATA"]
    assert np.array_equal(load_field_data(out).views[0].camera["eye"], second.views[0].camera["eye"])


def test_load_refuses_missing_or_corrupt_folders(sphere, tmp_path):
    with pytest.raises(GGConvError, match="no such field-data folder"):
        load_field_data(tmp_path / "nothing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(GGConvError, match="no field_data.json"):
        load_field_data(tmp_path / "empty")
    out = tmp_path / "d"
    make_field_data(sphere, checker_texture(16), out, split=(1, 1, 1), size=(16, 16), progress=False)
    (out / "views" / "001.npz").write_bytes(b"not a zip")
    with pytest.raises(GGConvError, match="corrupt"):
        load_field_data(out)
    (out / "views" / "001.npz").unlink()
    with pytest.raises(GGConvError, match="missing"):
        load_field_data(out)
    (out / "field_data.json").write_text("{")
    with pytest.raises(GGConvError, match="unreadable"):
        load_field_data(out)


# --------------------------------------------------------------------------------------------
# Command line: bad input is one error line, exit status 2, nothing written
# --------------------------------------------------------------------------------------------


@pytest.fixture
def texture_png(tmp_path):
    path = tmp_path / "tex.png"
    Image.fromarray(checker_texture(16)).save(path)
    return path


def _run_error(capsys, argv):
    code = main(argv)
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2, err
    assert len(err) == 1 and err[0].startswith("error: "), err
    return err[0]


def test_cli_writes_a_folder(tmp_path, texture_png, capsys):
    obj = tmp_path / "sphere.obj"
    m = textured_sphere(1, soup=False)
    uv = m.corner_uvs.reshape(-1, 2)
    lines = [f"v {x} {y} {z}" for x, y, z in m.vertices] + [f"vt {u} {v}" for u, v in uv]
    lines += [
        f"f {a + 1}/{3 * i + 1} {b + 1}/{3 * i + 2} {c + 1}/{3 * i + 3}"
        for i, (a, b, c) in enumerate(m.triangles)
    ]
    obj.write_text("\n".join(lines) + "\n")
    out = tmp_path / "DATA"
    assert (
        main(
            [
                "field-data",
                str(obj),
                "--texture",
                str(texture_png),
                "--split",
                "2:1:1",
                "--size",
                "16x12",
                "--seed",
                "2",
                "--quiet",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    assert f"wrote {out}/" in capsys.readouterr().out
    data = load_field_data(out)
    assert data.size == (16, 12) and len(data.views) == 4 and data.meta["seed"] == 2
    assert [v.image.shape for v in data.views] == [(12, 16, 3)] * 4
    assert data.meta["mesh"] == str(obj) and data.meta["texture"] == str(texture_png)


@pytest.mark.parametrize(
    "case",
    [
        "no_uvs",
        "unreadable_texture",
        "missing_texture",
        "bad_split",
        "two_counts",
        "zero_count",
        "bad_size",
        "out_is_file",
        "out_not_ours",
    ],
)
def test_cli_errors(case, tmp_path, texture_png, capsys):
    out = tmp_path / "DATA"
    mesh, texture, split, size = "builtin:sphere", str(texture_png), "2:1:1", "16x16"
    if case != "no_uvs":
        obj = tmp_path / "tri.obj"
        obj.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 0 1\nf 1/1 2/2 3/3\n")
        mesh = str(obj)
    if case == "unreadable_texture":
        texture = str(tmp_path / "text.png")
        (tmp_path / "text.png").write_text("this is not an image\n")
    elif case == "missing_texture":
        texture = str(tmp_path / "absent.png")
    elif case == "bad_split":
        split = "a:b:c"
    elif case == "two_counts":
        split = "40:5"
    elif case == "zero_count":
        split = "4:0:2"
    elif case == "bad_size":
        size = "big"
    elif case == "out_is_file":
        out.write_text("x")
    elif case == "out_not_ours":
        out.mkdir()
        (out / "precious.txt").write_text("keep me")
    before = sorted(p.name for p in tmp_path.iterdir())
    line = _run_error(
        capsys,
        [
            "field-data",
            mesh,
            "--texture",
            texture,
            "--split",
            split,
            "--size",
            size,
            "--quiet",
            "--out",
            str(out),
        ],
    )
    if case == "no_uvs":
        assert "UVs" in line
    assert sorted(p.name for p in tmp_path.iterdir()) == before, "nothing may be left behind"
    if case == "out_not_ours":
        assert (out / "precious.txt").read_text() == "keep me"

"""Loading, the computational mesh (docs/paper.md#computational-mesh, docs/paper.md#frame), reports,
built-ins, writers."""

from __future__ import annotations

import json
import os
import struct

import meshio
import numpy as np
import pytest
import trimesh

from ggconv import _files
from ggconv.errors import GGConvError, MeshError
from ggconv.mesh import (
    BUILTIN_SHAPES,
    load_mesh,
    make_grid,
    make_quad_torus,
    make_sphere,
    make_torus,
    mesh_from_arrays,
    mesh_report,
    save_vertex_arrays,
    write_obj,
    write_ply,
)

# ---------------------------------------------- public meshes (docs/paper.md#computational-mesh)


def test_spot_welds_to_computational_mesh_with_uvs(shared_meshes):
    mesh = load_mesh(shared_meshes / "spot" / "spot_triangulated.obj")
    assert mesh.n_vertices == 2930
    assert mesh.n_triangles == 5856
    assert mesh.corner_uvs is not None and mesh.corner_uvs.shape == (5856, 3, 2)
    # Face-varying UVs: some computational vertex carries different UVs in different corners.
    flat_v = mesh.triangles.reshape(-1)
    flat_uv = mesh.corner_uvs.reshape(-1, 2)
    distinct = np.unique(np.column_stack([flat_v, flat_uv]), axis=0)
    assert distinct.shape[0] == 3225  # the 3,225 'vt' lines: seams survive welding
    assert mesh_report(mesh)["genus"] == 0


def test_stanford_bunny_vertex_map(shared_meshes):
    mesh = load_mesh(shared_meshes / "common" / "stanford-bunny.obj")
    assert mesh.n_vertices == 34834
    assert mesh.n_triangles == 69451
    assert mesh.vertex_map.shape == (35947,)
    assert int((mesh.vertex_map == -1).sum()) == 1113
    kept = mesh.vertex_map[mesh.vertex_map >= 0]
    assert np.array_equal(np.sort(kept), np.arange(34834))  # a bijection onto the kept vertices
    report = mesh_report(mesh)
    assert report["n_unreferenced_vertices_dropped"] == 1113
    assert report["n_boundary_loops"] >= 1  # holes at the base
    assert any("unreferenced" in w for w in mesh.warnings)


def test_horse_quad_keeps_quads_and_their_edges(shared_meshes):
    mesh = load_mesh(shared_meshes / "common" / "horse_quad.obj")
    report = mesh_report(mesh)
    assert (report["n_vertices"], report["n_faces"], report["n_triangles"], report["n_edges"]) == (
        2400,
        2398,
        4796,
        4796,
    )
    assert np.all(mesh.polygon_sizes == 4)
    assert report["n_vertices"] - report["n_edges"] + report["n_faces"] == 2
    # Every polygon side is an edge; no triangle diagonal is.
    quads = mesh.polygon_indices.reshape(-1, 4)
    diagonals = np.sort(quads[:, [0, 2]], axis=1)
    edge_keys = set(map(tuple, mesh.edges.tolist()))
    assert not any(tuple(d) in edge_keys for d in diagonals.tolist())
    assert np.all(mesh.edges[:, 0] < mesh.edges[:, 1])
    assert np.array_equal(mesh.edges, np.unique(mesh.edges, axis=0))


def test_obj_reader_is_fast(shared_meshes):
    import time

    load_mesh(shared_meshes / "common" / "horse_quad.obj")  # warm imports
    start = time.perf_counter()
    load_mesh(shared_meshes / "common" / "stanford-bunny.obj")
    assert time.perf_counter() - start < 1.5  # ~0.3 s here; generous for slow CI machines


# ------------------------------------------------------------------------- normalization (14)


def test_normalization_and_round_trip():
    rng = np.random.default_rng(1)
    vertices = rng.normal(size=(50, 3)) * [3.0, 1.0, 0.5] + [10.0, -4.0, 2.0]
    faces = np.array([[i, i + 1, i + 2] for i in range(48)])
    mesh = mesh_from_arrays(vertices, faces)
    lo, hi = mesh.vertices.min(axis=0), mesh.vertices.max(axis=0)
    assert np.allclose((lo + hi) / 2, 0)
    assert np.isclose(np.max(hi - lo), 1.0)
    assert np.allclose(
        mesh.to_input_frame(mesh.vertices),
        vertices[mesh.vertex_map >= 0][np.argsort(mesh.vertex_map[mesh.vertex_map >= 0])],
    )
    assert np.allclose(mesh.to_normalized_frame(mesh.to_input_frame(mesh.vertices)), mesh.vertices)
    raw = mesh_from_arrays(vertices, faces, normalize=False)
    assert raw.scale == 1.0 and np.all(raw.center == 0)
    assert np.allclose(raw.vertices, vertices)


# ------------------------------------------------------------------------------ repairs (4)


def test_trimesh_with_seam_duplicates_is_welded():
    sphere = trimesh.creation.icosphere(subdivisions=1)
    v, f = sphere.vertices, sphere.faces.copy()
    # Duplicate the vertices of the first 10 faces, as a UV seam would.
    dup_of = np.unique(f[:10])
    new_ids = np.arange(len(v), len(v) + len(dup_of))
    remap = dict(zip(dup_of.tolist(), new_ids.tolist()))
    f[:10] = np.vectorize(remap.get)(f[:10])
    split = trimesh.Trimesh(np.vstack([v, v[dup_of]]), f, process=False)
    uv = np.random.default_rng(0).random((len(split.vertices), 2))
    split.visual = trimesh.visual.TextureVisuals(uv=uv)
    mesh = load_mesh(split)
    assert mesh.n_vertices == len(v)
    assert mesh.n_input_vertices == len(v) + len(dup_of)
    assert mesh_report(mesh)["n_welded_vertices"] == len(dup_of)
    assert np.array_equal(mesh.vertex_map[new_ids], dup_of)  # file order kept
    assert mesh.corner_uvs is not None and np.allclose(mesh.corner_uvs, uv[f])
    assert mesh_report(mesh)["genus"] == 0 and mesh_report(mesh)["n_boundary_loops"] == 0


def test_degenerate_and_duplicate_faces_are_dropped_with_warnings():
    vertices = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0], [2, 0, 0], [5, 5, 5]], float)
    faces = [[0, 1, 2], [2, 1, 3], [0, 0, 1], [0, 1, 4], [2, 1, 0], [1, 2]]
    mesh = mesh_from_arrays(vertices, faces)
    report = mesh_report(mesh)
    # [0,0,1] repeats a vertex, [0,1,4] is collinear, [1,2] has two corners; [2,1,0] repeats [0,1,2].
    assert report["n_degenerate_faces_dropped"] == 3
    assert report["n_duplicate_faces_dropped"] == 1
    assert report["n_faces"] == 2 and report["n_faces_input"] == 6
    assert report["n_unreferenced_vertices_dropped"] == 2  # vertices 4 and 5
    assert mesh.vertex_map.tolist() == [0, 1, 2, 3, -1, -1]
    text = " ".join(mesh.warnings)
    assert "degenerate" in text and "duplicate" in text and "unreferenced" in text


def test_polygons_point_clouds_and_odd_input():
    # A quad and a pentagon sharing an edge, plus a second component (a triangle).
    vertices = np.array(
        [
            [0, 0, 0],
            [1, 0, 0],
            [1, 1, 0],
            [0, 1, 0],
            [2, 0, 0],
            [2, 1, 0],
            [1.5, 1.5, 0],
            [5, 5, 5],
            [6, 5, 5],
            [5, 6, 5],
        ],
        float,
    )
    faces = [[0, 1, 2, 3], [1, 4, 5, 6, 2], [7, 8, 9]]
    mesh = mesh_from_arrays(vertices, faces)
    report = mesh_report(mesh)
    assert report["n_faces"] == 3 and report["n_triangles"] == 2 + 3 + 1
    assert report["n_edges"] == 4 + 4 + 3
    assert report["n_components"] == 2 and report["n_boundary_loops"] == 2 and report["genus"] == 0
    cloud = mesh_from_arrays(vertices, None)
    assert cloud.is_point_cloud and cloud.triangles.shape == (0, 3) and cloud.edges.shape == (0, 2)
    assert cloud.n_vertices == len(vertices)
    rep = mesh_report(cloud)
    assert rep["n_components"] == len(vertices) and rep["genus"] is None
    # Non-manifold: three triangles on one edge.
    nm = mesh_from_arrays(
        np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1]], float),
        [[0, 1, 2], [0, 1, 3], [0, 1, 4]],
    )
    assert mesh_report(nm)["n_nonmanifold_edges"] == 1


def test_obj_token_forms_negative_indices_and_point_cloud(tmp_path):
    path = tmp_path / "forms.obj"
    path.write_text(
        "# comment\nmtllib x.mtl\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\n"
        "vn 0 0 1\ns off\nf 1/1/1 2/2/1 3/3/1\nf -4//1 -2//1 -1//1\nl 1 2\n"
    )
    mesh = load_mesh(path)
    assert mesh.n_faces == 2 and mesh.n_vertices == 4
    assert mesh.corner_uvs is None  # only some corners have UVs
    quad = tmp_path / "quad.obj"
    quad.write_text("v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nf 1/1 2/2 3/3 4/4\n")
    q = load_mesh(quad)
    assert q.n_faces == 1 and q.n_triangles == 2 and q.n_edges == 4
    assert np.allclose(q.corner_uvs, [[[0, 0], [1, 0], [1, 1]], [[0, 0], [1, 1], [0, 1]]])
    cloud = tmp_path / "cloud.obj"
    cloud.write_text("v 0 0 0\nv 1 0 0\nv 1 0 0\n\tv 0 2 0\n")
    c = load_mesh(cloud)
    assert c.is_point_cloud and c.n_vertices == 3 and c.vertex_map.tolist() == [0, 1, 1, 2]


def test_other_formats_load(tmp_path):
    torus = make_torus(12, 8, normalize=False)
    tm = torus.to_trimesh()
    for ext in ("stl", "glb", "ply"):
        path = tmp_path / f"torus.{ext}"
        tm.export(path)
        mesh = load_mesh(path)
        assert mesh.n_vertices == torus.n_vertices, ext  # STL's per-triangle vertices weld back
        assert mesh_report(mesh)["genus"] == 1, ext
    ascii_stl = tmp_path / "ascii.stl"
    ascii_stl.write_bytes(trimesh.exchange.stl.export_stl_ascii(tm).encode())
    assert load_mesh(ascii_stl).n_vertices == torus.n_vertices
    off = tmp_path / "poly.off"
    off.write_text(
        "COFF\n# a comment\n5 2 0\n0 0 0 1 1 1\n1 0 0 1 1 1\n1 1 0 1 1 1\n0 1 0 1 1 1\n2 0.5 0 1 1 1\n"
        "4 0 1 2 3\n3 1 4 2 255 0 0\n"
    )
    poly = load_mesh(off)
    assert poly.n_faces == 2 and poly.n_triangles == 3 and poly.n_edges == 6
    ply = tmp_path / "ascii.ply"
    ply.write_text(
        "ply\nformat ascii 1.0\ncomment hi\nelement vertex 4\nproperty float x\nproperty float y\n"
        "property float z\nelement face 2\nproperty list uchar int vertex_indices\nend_header\n"
        "0 0 0\n1 0 0\n1 1 0\n0 1 0\n4 0 1 2 3\n3 0 2 3\n"
    )
    # The triangle [0, 2, 3] repeats vertices of the quad but is a different vertex set.
    assert load_mesh(ply).n_faces == 2
    cloud_ply = tmp_path / "cloud.ply"
    write_ply(cloud_ply, np.eye(3), None)
    assert load_mesh(cloud_ply).is_point_cloud


# --------------------------------------------------------------------------------- built-ins


def test_builtins_have_expected_topology():
    sphere = mesh_report(make_sphere())
    assert sphere["genus"] == 0 and sphere["n_boundary_loops"] == 0 and sphere["n_vertices"] == 642
    torus = mesh_report(make_torus())
    assert torus["genus"] == 1 and torus["n_boundary_loops"] == 0 and torus["n_vertices"] == 32 * 16
    grid = mesh_report(make_grid())
    assert grid["n_boundary_loops"] == 1 and grid["genus"] == 0 and grid["n_components"] == 1
    quad_torus = make_quad_torus()
    assert np.all(quad_torus.polygon_sizes == 4)
    qt = mesh_report(quad_torus)
    assert qt["genus"] == 1 and qt["n_edges"] == 2 * qt["n_faces"]
    blob = load_mesh("builtin:blob")
    assert 1000 <= blob.n_vertices <= 2600 and mesh_report(blob)["genus"] == 0
    assert not np.allclose(
        np.linalg.norm(blob.vertices, axis=1), np.linalg.norm(blob.vertices, axis=1).mean()
    )
    for name in BUILTIN_SHAPES:
        assert load_mesh(f"builtin:{name}").n_vertices > 0
    with pytest.raises(MeshError, match="builtin:blob"):
        load_mesh("builtin:nope")


def test_report_keys_and_json():
    report = mesh_report(make_grid(4, 3))
    for key in (
        "n_vertices",
        "n_vertices_input",
        "n_faces",
        "n_faces_input",
        "n_triangles",
        "n_edges",
        "n_components",
        "n_boundary_loops",
        "n_nonmanifold_edges",
        "genus",
        "n_unreferenced_vertices_dropped",
        "n_welded_vertices",
        "n_degenerate_faces_dropped",
        "n_duplicate_faces_dropped",
        "surface_area",
        "bbox_input",
        "scale",
    ):
        assert key in report
    json.dumps(report)
    assert report["n_vertices"] == 12 and report["n_triangles"] == 12
    assert np.isclose(report["surface_area"], 1.0)  # the unit square, already of longest side 1
    assert report["bbox_input"] == {"min": [0.0, 0.0, 0.0], "max": [1.0, 1.0, 0.0]}


# ---------------------------------------------------------------------------------- writers


def test_write_ply_round_trips_with_fields(tmp_path):
    mesh = make_quad_torus(8, 5)
    rng = np.random.default_rng(2)
    fields = {"eig 0": rng.normal(size=mesh.n_vertices), "curv": rng.normal(size=(mesh.n_vertices, 2))}
    path = write_ply(tmp_path / "out.ply", mesh.vertices, mesh.polygons, fields)
    read = meshio.read(path)
    assert np.allclose(read.points, mesh.vertices)
    assert np.allclose(read.point_data["eig_0"], fields["eig 0"], atol=1e-6)
    assert np.allclose(read.point_data["curv_1"], fields["curv"][:, 1], atol=1e-6)
    assert np.array_equal(read.cells_dict["quad"], mesh.polygon_indices.reshape(-1, 4))
    tm = trimesh.load(path, process=False)
    assert len(tm.vertices) == mesh.n_vertices
    again = load_mesh(path, normalize=False)
    assert np.allclose(again.vertices, mesh.vertices) and np.array_equal(
        again.polygon_indices, mesh.polygon_indices
    )
    # Mixed polygon sizes exercise the row-by-row binary path.
    mixed = tmp_path / "mixed.ply"
    verts = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [2, 0, 0]], float)
    write_ply(mixed, verts, [[0, 1, 2, 3], [1, 4, 2]])
    m = load_mesh(mixed)
    assert m.n_faces == 2 and m.n_triangles == 3


def test_write_obj_and_mesh_write_round_trip(tmp_path):
    mesh = load_mesh("builtin:quad_torus")
    path = mesh.write(tmp_path / "qt.obj")
    again = load_mesh(path)
    assert np.allclose(again.vertices, mesh.vertices)
    assert np.array_equal(again.polygon_indices, mesh.polygon_indices)
    assert np.allclose(again.center, mesh.center) and np.isclose(again.scale, mesh.scale)
    tri = tmp_path / "tri.obj"
    write_obj(tri, mesh.vertices, mesh.triangles)
    assert load_mesh(tri).n_triangles == mesh.n_triangles
    ply = mesh.write(tmp_path / "qt.ply", fields={"z": mesh.vertices[:, 2]})
    assert "z_2" in meshio.read(ply).point_data  # 'z' is taken by the coordinate
    with pytest.raises(GGConvError):
        mesh.write(tmp_path / "qt.vtk")


def test_save_vertex_arrays(tmp_path, shared_meshes):
    mesh = load_mesh(shared_meshes / "common" / "stanford-bunny.obj")
    values = np.arange(mesh.n_vertices, dtype=float)
    out, map_path = save_vertex_arrays(tmp_path / "run", "values", values, mesh)
    assert np.array_equal(np.load(out), values)
    assert np.array_equal(np.load(map_path), mesh.vertex_map)
    with pytest.raises(ValueError):
        save_vertex_arrays(tmp_path, "bad", values[:-1], mesh)


def test_atomic_write_leaves_nothing_on_failure(tmp_path):
    target = tmp_path / "out.bin"
    with pytest.raises(RuntimeError):
        with _files.atomic_write(target) as fh:
            fh.write(b"partial")
            raise RuntimeError("boom")
    assert list(tmp_path.iterdir()) == []
    with _files.atomic_write(target, "w") as fh:
        fh.write("done")
    assert target.read_text() == "done" and list(tmp_path.iterdir()) == [target]
    target.write_text("old")
    with pytest.raises(RuntimeError):
        with _files.atomic_write(target, "w") as fh:
            fh.write("new")
            raise RuntimeError("boom")
    assert target.read_text() == "old"  # the previous result survives a failed rewrite


def test_atomic_write_names_the_file_when_the_disk_is_full(tmp_path, monkeypatch):
    import errno

    target = tmp_path / "out.bin"
    target.write_bytes(b"old")

    def full(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(_files.os, "fsync", full)
    with pytest.raises(GGConvError) as info:
        with _files.atomic_write(target) as fh:
            fh.write(b"new")
    assert str(info.value) == f"cannot write {target}: no space left on the device"
    assert target.read_bytes() == b"old" and sorted(tmp_path.iterdir()) == [target]


def test_a_folder_lock_refuses_a_second_holder_and_dies_with_its_process(tmp_path):
    import subprocess
    import sys

    folder = tmp_path / "run"
    (folder / "sub").mkdir(parents=True)
    stale = [folder / ".result.npy.x1.tmp", folder / "sub" / ".checkpoint.safetensors.x2.tmp"]
    for path in stale:
        path.write_bytes(b"half")
    (folder / "kept.tmp").write_bytes(b"not ours")
    with _files.FolderLock(folder):
        assert (
            not any(p.exists() for p in stale) and (folder / "kept.tmp").exists()
        )  # a killed writer's litter
        assert f"pid {os.getpid()} " in (folder / _files.LOCK_NAME).read_text()
        with pytest.raises(GGConvError, match=r"in use by another ggconv run \(pid \d+"):
            _files.FolderLock(folder).acquire()  # another holder, even in this process
        with _files.lock_scope():
            with pytest.raises(GGConvError, match="in use"):
                _files.hold_folder(folder)
    assert not (folder / _files.LOCK_NAME).exists()
    with _files.lock_scope():
        _files.hold_folder(folder)
        _files.hold_folder(folder)  # the run's own folder again: fine
        assert (folder / _files.LOCK_NAME).exists()
    assert not (folder / _files.LOCK_NAME).exists()
    # a process that dies holding the lock (no release, no clean-up) leaves its file, not its lock
    code = (
        "import os, sys; from ggconv import _files; _files.FolderLock(sys.argv[1]).acquire(); "
        "os.kill(os.getpid(), 9)"
    )
    subprocess.run([sys.executable, "-c", code, str(folder)])
    assert (folder / _files.LOCK_NAME).exists()
    with _files.FolderLock(folder):
        pass


# ----------------------------------------------------------------------------- bad input


def test_bad_inputs_raise_one_line_mesh_error(bad_mesh_files):
    for name, path in bad_mesh_files.items():
        with pytest.raises(MeshError) as info:
            load_mesh(path)
        message = str(info.value)
        assert message and "\n" not in message, name
        assert isinstance(info.value, ValueError)


def test_bad_array_inputs():
    tri = np.array([[0, 1, 2]])
    with pytest.raises(MeshError, match="no vertices"):
        mesh_from_arrays(np.zeros((0, 3)), None)
    with pytest.raises(MeshError, match="NaN"):
        mesh_from_arrays(np.array([[0, 0, 0], [1, 0, 0], [np.nan, 1, 0]]), tri)
    with pytest.raises(MeshError, match="out of range"):
        mesh_from_arrays(np.eye(3), np.array([[0, 1, 3]]))
    with pytest.raises(MeshError, match="out of range"):
        mesh_from_arrays(np.eye(3), np.array([[0, 1, -1]]))
    with pytest.raises(MeshError, match="zero total area"):
        mesh_from_arrays(np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0]], float), tri)
    with pytest.raises(MeshError):
        load_mesh(12)
    with pytest.raises(MeshError):
        load_mesh(trimesh.Trimesh())


@pytest.mark.parametrize("scale", [1e300, 1e-300])
def test_huge_and_tiny_coordinates_load_without_overflow_in_the_area_test(scale):
    tetra = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0]]) * scale
    mesh = mesh_from_arrays(tetra, [[0, 1, 2], [0, 3, 1], [0, 2, 3], [1, 3, 2]])
    assert mesh.n_faces == 4 and mesh.n_degenerate_faces_dropped == 0
    assert np.isfinite(mesh.vertices).all() and np.ptp(mesh.vertices, axis=0).max() == pytest.approx(1.0)


def test_a_bounding_box_beyond_float64_is_named_as_such():
    with pytest.raises(MeshError, match="coordinates are too large"):
        mesh_from_arrays(np.array([[-1e308, 0, 0], [1e308, 0, 0], [0, 1, 0.0]]), [[0, 1, 2]])


def test_data_past_the_header_counts_is_reported_not_silently_dropped(tmp_path):
    off = tmp_path / "extra.off"
    off.write_text("OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n3 0 2 1\n")
    header = (
        b"ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
        b"property float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n"
    )
    ply = tmp_path / "extra.ply"
    ply.write_bytes(header + np.eye(3, dtype="<f4").tobytes() + struct.pack("<B3i", 3, 0, 1, 2) + b"junk")
    for path, what in (
        (off, "1 data line after the 3 vertices and 1 faces"),
        (ply, "4 bytes after the elements"),
    ):
        mesh = load_mesh(path)
        assert mesh.n_faces == 1 and any(what in note for note in mesh.warnings), mesh.warnings


def test_an_stl_welds_its_repeated_corners_and_says_why(tmp_path):
    path = tmp_path / "box.stl"
    trimesh.creation.box().export(path)
    mesh = load_mesh(path)
    assert mesh.n_vertices == 8
    assert any("STL stores each triangle's corners apart" in note for note in mesh.warnings)


def test_an_ascii_stl_with_a_latin1_solid_name_loads(tmp_path):
    path = tmp_path / "latin1.stl"
    path.write_bytes(
        b"solid caf\xe9\n facet normal 0 0 1\n  outer loop\n   vertex 0 0 0\n   vertex 1 0 0\n"
        b"   vertex 0 1 0\n  endloop\n endfacet\nendsolid\n"
    )
    assert load_mesh(path).n_faces == 1


def test_cross3_is_numpys_cross_bit_for_bit():
    from ggconv.mesh.geometry import cross3

    rng = np.random.default_rng(0)
    a, b = (
        rng.standard_normal((1000, 3)) * 10.0 ** rng.integers(-200, 200, (1000, 1)),
        rng.standard_normal((1000, 3)),
    )
    np.testing.assert_array_equal(cross3(a, b), np.cross(a, b))
    np.testing.assert_array_equal(
        cross3(np.eye(3), np.roll(np.eye(3), -1, axis=0)), np.roll(np.eye(3), -2, axis=0)
    )

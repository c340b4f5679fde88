"""Task E: noise model (58), MAD / SR / Chamfer / Hausdorff, the three denoisers, the commands.

E-GGC descent of the ε-smoothed energy (51) for p in {1.1, 1.5, 1.8} and the no-NaN guard for
coincident neighbours are tested in tests/test_layers.py
(``test_eggc_descends_the_smoothed_energy_and_reaches_its_minimizer``,
``test_eggc_has_no_nan_when_neighbours_coincide``); the fast path's backward in
tests/test_gradcheck.py.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh
from helpers import run_cli

from ggconv import denoise as dn
from ggconv import metrics
from ggconv.baselines.denoise import bilateral, taubin
from ggconv.cli import main
from ggconv.mesh import load_mesh, mesh_from_arrays, write_obj
from ggconv.mesh.geometry import vertex_normals
from ggconv.tasks import denoise as tasks_denoise


def _sphere(subdivisions=3):
    s = trimesh.creation.icosphere(subdivisions)
    return mesh_from_arrays(np.array(s.vertices), np.array(s.faces), name="sphere")


@pytest.fixture(scope="module")
def sphere_files(tmp_path_factory):
    folder = tmp_path_factory.mktemp("denoise")
    mesh = _sphere(3)
    clean = folder / "clean.obj"
    write_obj(clean, mesh.vertices_input_frame(), mesh.polygons)
    noisy = folder / "noisy.obj"
    write_obj(noisy, mesh.to_input_frame(dn.noise_mesh(mesh, 0.4, seed=1)), mesh.polygons)
    return folder, clean, noisy


# ----------------------------------------------------------------------------- noise (58)
def test_noise_has_the_requested_deviation_along_the_normals():
    mesh = _sphere(4)
    level = 0.3
    noisy = dn.noise_mesh(mesh, level, seed=3)
    displacement = noisy - mesh.vertices
    normals = vertex_normals(mesh.vertices, mesh.triangles)
    along = np.einsum("ij,ij->i", displacement, normals)
    # along the normals: no tangential part
    np.testing.assert_allclose(displacement, along[:, None] * normals, atol=1e-12)
    sigma = level * dn.mean_edge_length(mesh.vertices, mesh.edges)
    assert abs(along.std() / sigma - 1) < 0.05  # 2562 draws: ~1.4% standard error
    assert abs(along.mean()) < 0.1 * sigma
    # the same seed gives the same copy, another seed another
    np.testing.assert_array_equal(noisy, dn.noise_mesh(mesh, level, seed=3))
    assert not np.allclose(noisy, dn.noise_mesh(mesh, level, seed=4))
    np.testing.assert_array_equal(dn.noise_mesh(mesh, 0.0), mesh.vertices)


# ----------------------------------------------------------------------------- metrics
def _cube(subdivisions=5):
    box = trimesh.creation.box()
    for _ in range(subdivisions):
        box = box.subdivide()
    return mesh_from_arrays(np.array(box.vertices), np.array(box.faces), name="cube")


@pytest.mark.parametrize("shape", ["sphere", "cube"])
def test_noise_level_estimate_recovers_the_level_from_the_noisy_mesh(shape):
    mesh = _sphere(4) if shape == "sphere" else _cube()
    clean = dn.estimate_noise_level(mesh.vertices, mesh.triangles, mesh.edges)["level"]
    assert clean < 0.03  # no noise reads as (nearly) none
    for level in (0.1, 0.3, 0.5):
        noisy = dn.noise_mesh(mesh, level, seed=3)
        estimate = dn.estimate_noise_level(noisy, mesh.triangles, mesh.edges)["level"]
        assert abs(estimate - level) <= 0.2 * level, (level, estimate)


def test_mad_is_zero_against_itself_and_measures_a_tilted_face():
    mesh = _sphere(2)
    assert metrics.mad(mesh.vertices, mesh.vertices, mesh.triangles) == 0.0
    tri = np.array([[0, 1, 2]])
    flat = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
    tilted = flat.copy()
    tilted[1] = [np.cos(np.radians(30)), 0, np.sin(np.radians(30))]  # rotate about the y axis
    assert metrics.mad(tilted, flat, tri) == pytest.approx(30.0, abs=1e-9)
    two = np.array([[0, 1, 2], [0, 2, 1]])  # the second face flipped: 180 degrees
    assert metrics.mad(flat, flat[[0, 1, 2]], np.array([[0, 1, 2]])) == 0.0
    assert metrics.mad(flat, flat, two) == 0.0


def test_sr_chamfer_hausdorff_on_hand_computed_cases():
    square = np.array([[0.0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]])
    faces = np.array([[0, 1, 2], [0, 2, 3]])
    d = 0.01
    lifted = square + [0, 0, d]
    # SR = ||M - M^K||_F / n_v: four rows moved by d
    assert metrics.sr(square, lifted) == pytest.approx(np.sqrt(4 * d**2) / 4)
    # same connectivity and areas: the same barycentric samples, each exactly d from its twin
    diagonal = np.sqrt(2.0)
    assert metrics.chamfer(lifted, faces, square, n_samples=2000) == pytest.approx(d / diagonal, rel=1e-9)
    assert metrics.hausdorff(lifted, faces, square, n_samples=2000) == pytest.approx(d / diagonal, rel=1e-9)
    assert metrics.chamfer(square, faces, square) == 0.0
    assert metrics.hausdorff(square, faces, square) == 0.0
    # a square against a quarter of itself: the far corner (1, 1) is sqrt(2)/2 from the small one
    small = square * 0.5
    h = metrics.hausdorff(small, faces, square, n_samples=20000)
    assert h == pytest.approx((np.sqrt(2) / 2) / diagonal, rel=0.02)
    c = metrics.chamfer(small, faces, square, n_samples=20000)
    assert 0 < c < h


# ----------------------------------------------------------------------------- denoisers
@pytest.mark.parametrize("method", ["taubin", "bilateral"])
def test_classical_denoisers_halve_mad_on_a_noisy_sphere(method):
    mesh = _sphere(3)
    noisy = dn.noise_mesh(mesh, 0.4, seed=2)
    out = taubin(noisy, mesh.triangles) if method == "taubin" else bilateral(noisy, mesh.triangles)
    assert out.shape == noisy.shape
    before = metrics.mad(noisy, mesh.vertices, mesh.triangles)
    after = metrics.mad(out, mesh.vertices, mesh.triangles)
    assert after < 0.5 * before, (before, after)


def _crease_deviation(vertices, clean_vertices, triangles) -> float:
    """Median |dihedral - 90°| over the edges that are 90° creases of the clean cube."""

    def angles(v):
        t = trimesh.Trimesh(v, triangles, process=False)
        return np.degrees(t.face_adjacency_angles)

    crease = angles(clean_vertices) > 45
    return float(np.median(np.abs(angles(vertices)[crease] - 90)))


@pytest.mark.parametrize("shape", ["sphere", "cube"])
def test_eggc_normal_filter_lowers_mad_and_straightens_the_cube_creases(shape):
    mesh = _sphere(4) if shape == "sphere" else _cube(4)
    noisy = dn.noisy_copy(mesh, 0.3, seed=2)
    clean = noisy.to_normalized_frame(mesh.vertices_input_frame())
    out = dn.filter_normals_eggc(noisy.vertices, noisy.triangles, dn.NormalFilterConfig())
    before = metrics.mad(noisy.vertices, clean, noisy.triangles)
    after = metrics.mad(out, clean, noisy.triangles)
    assert after < 0.2 * before, (before, after)
    if shape == "cube":
        noisy_deviation = _crease_deviation(noisy.vertices, clean, noisy.triangles)
        taubin_deviation = _crease_deviation(taubin(noisy.vertices, noisy.triangles), clean, noisy.triangles)
        deviation = _crease_deviation(out, clean, noisy.triangles)
        assert deviation < 0.75 * noisy_deviation and deviation < 0.5 * taubin_deviation, (
            deviation,
            noisy_deviation,
            taubin_deviation,
        )


def test_eggc_normals_keeps_the_cube_creases_within_10_degrees():
    """The median crease edge of a noisy cube within 10° of 90°, on average over three noise seeds
    (seeds 1-3: 2.5°, 2.5°, 2.8°; the noise leaves 19-22°, the filter without its range-weighted
    extra rounds 13-17°, bilateral filtering 3-5°)."""
    deviations = []
    for seed in (1, 2, 3):
        mesh = _cube(4)
        noisy = dn.noisy_copy(mesh, 0.3, seed=seed)
        clean = noisy.to_normalized_frame(mesh.vertices_input_frame())
        out = dn.filter_normals_eggc(noisy.vertices, noisy.triangles, dn.NormalFilterConfig())
        deviations.append(_crease_deviation(out, clean, noisy.triangles))
    assert np.mean(deviations) < 10.0, deviations


def test_gauss_map_spread_separates_flat_from_curved_shapes():
    cube, sphere = _cube(4), _sphere(4)
    assert dn.gauss_map_spread(cube.vertices, cube.triangles) < 0.01  # six normals: six cells
    assert dn.gauss_map_spread(sphere.vertices, sphere.triangles) > 0.5  # normals everywhere


@pytest.mark.parametrize("shape", ["sphere", "cube"])
def test_auto_smoothing_smooths_the_curved_shape_and_spares_the_creases(shape):
    mesh = _sphere(4) if shape == "sphere" else _cube(4)
    noisy = dn.noisy_copy(mesh, 0.3, seed=2)
    clean = noisy.to_normalized_frame(mesh.vertices_input_frame())
    info: dict = {}
    auto = dn.filter_normals_eggc(noisy.vertices, noisy.triangles, dn.NormalFilterConfig(), info)
    alone = dn.filter_normals_eggc(noisy.vertices, noisy.triangles, dn.NormalFilterConfig(smooth=0))
    if shape == "cube":  # flat: no smoothing, more rounds with range weights, which straighten the creases
        assert info["smooth_iterations"] == 0 and info["gauss_map_spread"] <= dn.AUTO_SMOOTH["spread"]
        assert info["extra_rounds"] == dn.AUTO_SMOOTH["flat_rounds"]
        longer = dn.normal_filter_rounds(
            alone,
            noisy.triangles,
            dn.NormalFilterConfig(),
            dn.AUTO_SMOOTH["flat_rounds"],
            dn.AUTO_SMOOTH["range_sigma"],
        )
        np.testing.assert_array_equal(auto, longer)
        assert _crease_deviation(auto, clean, noisy.triangles) < _crease_deviation(
            alone, clean, noisy.triangles
        )
    else:  # curved: the noisy mesh refiltered at p_c, then Taubin until the residual is white
        assert info["extra_rounds"] == 0 and info["refiltered_p"] == dn.AUTO_SMOOTH["curved_p"]
        assert info["refiltered_rounds"] == dn.AUTO_SMOOTH["curved_rounds"]
        refiltered = dn.normal_filter_rounds(
            noisy.vertices,
            noisy.triangles,
            dn.NormalFilterConfig(p=dn.AUTO_SMOOTH["curved_p"]),
            dn.AUTO_SMOOTH["curved_rounds"],
        )
        assert info["smooth_iterations"] > 0 and abs(info["residual_whiteness"]) < 0.05
        np.testing.assert_array_equal(
            auto, taubin(refiltered, noisy.triangles, iterations=info["smooth_iterations"])
        )
    assert metrics.mad(auto, clean, noisy.triangles) < metrics.mad(alone, clean, noisy.triangles)


def test_whitest_taubin_stops_where_the_residual_turns_white():
    # too little smoothing leaves the residual anticorrelated across edges, too much correlated;
    # the count is the first even one at which ρ reaches 0 (or the one before, if closer to 0)
    mesh = _sphere(4)
    edges = dn.triangle_edges(mesh.triangles)
    counts = []
    for level in (0.1, 0.3, 0.6):
        noisy = dn.noisy_copy(mesh, level, seed=3)
        x, count, rho = dn.whitest_taubin(noisy.vertices, noisy.vertices, noisy.triangles)
        assert count % 2 == 0 and 0 < count < 1000
        np.testing.assert_array_equal(x, taubin(noisy.vertices, noisy.triangles, iterations=count))
        assert rho == dn.residual_whiteness(noisy.vertices, x, edges)
        before = dn.residual_whiteness(
            noisy.vertices, taubin(noisy.vertices, noisy.triangles, iterations=count - 2), edges
        )
        after = dn.residual_whiteness(
            noisy.vertices, taubin(noisy.vertices, noisy.triangles, iterations=count + 2), edges
        )
        assert before < 0 <= after and abs(rho) <= min(abs(before), abs(after))
        clean = noisy.to_normalized_frame(mesh.vertices_input_frame())
        assert metrics.mad(x, clean, noisy.triangles) < 0.5 * metrics.mad(
            noisy.vertices, clean, noisy.triangles
        )
        counts.append(count)
    assert counts[0] < counts[1] < counts[2]  # more noise, more smoothing
    _, first, _ = dn.whitest_taubin(mesh.vertices, mesh.vertices, mesh.triangles)
    assert first < counts[0]  # no noise: less smoothing than the least noise
    _, capped, _ = dn.whitest_taubin(noisy.vertices, noisy.vertices, noisy.triangles, max_iterations=6)
    assert capped == 6


def test_residual_whiteness_reads_white_noise_as_white_and_a_shape_as_correlated():
    mesh = _sphere(4)
    edges = dn.triangle_edges(mesh.triangles)
    noise = np.random.default_rng(0).standard_normal(mesh.vertices.shape) * 1e-3
    assert abs(dn.residual_whiteness(mesh.vertices + noise, mesh.vertices, edges)) < 0.05
    assert dn.residual_whiteness(mesh.vertices, 0.5 * mesh.vertices, edges) > 0.9  # the shape itself
    assert np.isnan(dn.residual_whiteness(mesh.vertices, mesh.vertices, edges))


def test_triangle_edges_are_the_unique_sides():
    np.testing.assert_array_equal(
        dn.triangle_edges(np.array([[0, 1, 2], [2, 1, 3]])), [[0, 1], [0, 2], [1, 2], [1, 3], [2, 3]]
    )


@pytest.mark.parametrize("method", ["ggnn", "eggc-normals", "taubin", "bilateral"])
def test_denoise_command_halves_mad_and_keeps_order_and_faces(sphere_files, tmp_path, method):
    folder, clean, noisy = sphere_files
    out = tmp_path / method
    # the G-GNN with Deep Mesh Prior's smoothed input (--input-taubin); the paper's x^0 = Ṽ does not
    # halve MAD on this coarse sphere (17 of 32 deg, with more epochs too): it is held to less in
    # test_discrepancy_stop_reads_only_the_noisy_mesh_and_stops_at_the_noise_energy
    extra = ["--epochs", "150", "--input-taubin", "10"] if method == "ggnn" else []
    assert (
        main(
            [
                "denoise",
                str(noisy),
                "--method",
                method,
                "--clean",
                str(clean),
                "--out",
                str(out),
                "--no-pictures",
                "--quiet",
                *extra,
            ]
        )
        == 0
    )
    record = json.loads((out / "metrics.json").read_text())
    # The bar is the name's, not a measured ratio: for small noise the angle of a face normal grows
    # linearly with the noise, and one average over a vertex's ring (~7 independent displacements)
    # divides the noise's deviation by ~sqrt(7) > 2, so a smoother that does not halve MAD does less
    # than one averaging step would on this (curvature-free at the scale of the noise) sphere.
    assert record["MAD"] < 0.5 * record["MAD_noisy"], record
    for key in ("seconds", "epochs", "SR", "chamfer", "hausdorff"):
        assert key in record
    result = load_mesh(out / "denoised.obj", normalize=False)
    source = load_mesh(noisy, normalize=False)
    np.testing.assert_array_equal(result.triangles, source.triangles)
    assert result.n_vertices == source.n_vertices
    # vertex order kept: every vertex moved by much less than the sphere's size
    assert np.abs(result.vertices - source.vertices).max() < 0.3  # a reordering would move ~1


def test_ground_truth_does_not_change_the_result(sphere_files, tmp_path):
    folder, clean, noisy = sphere_files
    a, b = tmp_path / "a", tmp_path / "b"
    # the default method; the G-GNN's stop rule gets the same check below (a 2-epoch G-GNN's
    # collapsed output makes the chamfer samples' nearest-neighbour search quadratic)
    common = ["denoise", str(noisy), "--no-pictures", "--quiet"]
    assert main([*common, "--out", str(a)]) == 0
    assert main([*common, "--out", str(b), "--clean", str(clean)]) == 0
    assert (a / "denoised.obj").read_text() == (b / "denoised.obj").read_text()
    assert "MAD" not in json.loads((a / "metrics.json").read_text())


def test_the_default_method_is_eggc_normals_and_a_ggnn_option_selects_the_ggnn(sphere_files, tmp_path):
    folder, clean, noisy = sphere_files
    for extra, method in (([], "eggc-normals"), (["--epochs", "1"], "ggnn")):
        out = tmp_path / method
        assert main(["denoise", str(noisy), "--out", str(out), "--no-pictures", "--quiet", *extra]) == 0
        assert json.loads((out / "metrics.json").read_text())["method"] == method


def test_discrepancy_stop_reads_only_the_noisy_mesh_and_stops_at_the_noise_energy(sphere_files, tmp_path):
    folder, clean, noisy = sphere_files
    a, b = tmp_path / "a", tmp_path / "b"
    common = [
        "denoise",
        str(noisy),
        "--stop",
        "discrepancy",
        "--stop-factor",
        "1.5",
        "--no-pictures",
        "--quiet",
    ]
    assert main([*common, "--out", str(a)]) == 0
    assert main([*common, "--out", str(b), "--clean", str(clean)]) == 0
    # the clean mesh, given, changes nothing: the rule's inputs are the noisy file and the options
    assert (a / "denoised.obj").read_text() == (b / "denoised.obj").read_text()
    record = json.loads((b / "metrics.json").read_text())
    assert record["stopped_early"] and 0 < record["epochs"] < 2000
    mesh = load_mesh(noisy)
    result = mesh.to_normalized_frame(load_mesh(b / "denoised.obj", normalize=False).vertices)
    residual = float(((result - mesh.vertices) ** 2).sum())
    target = 1.5 * mesh.n_vertices * record["noise_estimate"]["sigma"] ** 2
    assert residual <= 1.001 * target  # float32 training, float64 here
    # stopped at the noise energy, the paper's G-GNN has denoised: below the noisy input's MAD
    # (a network that had fit the noise would be at it, one stopped far too early far above it)
    assert record["MAD"] < record["MAD_noisy"], record


def test_multiple_instance_training_and_inference(sphere_files, tmp_path, capsys):
    folder, clean, noisy = sphere_files
    model = tmp_path / "model.safetensors"
    assert (
        main(
            [
                "denoise-train",
                str(clean),
                "--copies",
                "3",
                "--epochs",
                "30",
                "--test-copies",
                "2",
                "--model",
                str(model),
                "--quiet",
            ]
        )
        == 0
    )
    record = json.loads(model.with_suffix(".json").read_text())
    assert len(record["test"]) == 2 and record["epochs"] == 30
    # the trained model denoises copies it never saw (the untrained network is at ~77 deg, the
    # noise at ~20: the bar is the noisy copy itself), and the file it wrote does the same
    assert all(t["MAD"] < t["MAD_noisy"] for t in record["test"]), record["test"]
    assert (
        main(
            [
                "denoise",
                str(noisy),
                "--model",
                str(model),
                "--clean",
                str(clean),
                "--out",
                str(tmp_path / "inf"),
                "--no-pictures",
            ]
        )
        == 0
    )
    inf = json.loads((tmp_path / "inf" / "metrics.json").read_text())
    assert inf["epochs"] == 0 and inf["mode"].startswith("multiple")
    assert inf["MAD"] < inf["MAD_noisy"], inf
    assert "wrote" in capsys.readouterr().out
    # a model trained on another mesh is refused
    other = tmp_path / "other.obj"
    ico = trimesh.creation.icosphere(2)
    write_obj(other, np.array(ico.vertices), np.array(ico.faces))
    assert main(["denoise", str(other), "--model", str(model), "--out", str(tmp_path / "x")]) == 2


def test_denoise_train_over_a_folder_of_meshes_gives_a_model_for_any_mesh(sphere_files, tmp_path):
    folder, clean, noisy = sphere_files
    shapes = tmp_path / "shapes"
    shapes.mkdir()
    for name, mesh in (("sphere", _sphere(2)), ("cube", _cube(3))):
        write_obj(shapes / f"{name}.obj", mesh.vertices_input_frame(), mesh.polygons)
    (shapes / "notes.txt").write_text("not a mesh")
    model = tmp_path / "many.safetensors"
    assert (
        main(
            [
                "denoise-train",
                str(shapes),
                "--copies",
                "4",
                "--epochs",
                "2",
                "--test-copies",
                "2",
                "--model",
                str(model),
                "--quiet",
            ]
        )
        == 0
    )
    record = json.loads(model.with_suffix(".json").read_text())
    assert record["clean"] == [str(shapes / "cube.obj"), str(shapes / "sphere.obj")]
    assert [t["mesh"] for t in record["test"]] == ["cube", "sphere"]
    # a mesh none of the training meshes has: the model of several meshes applies to it
    assert (
        main(["denoise", str(noisy), "--model", str(model), "--out", str(tmp_path / "inf"), "--no-pictures"])
        == 0
    )
    assert json.loads((tmp_path / "inf" / "metrics.json").read_text())["mode"].startswith("multiple")
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["denoise-train", str(empty), "--model", str(tmp_path / "e.safetensors"), "--quiet"]) == 2


def test_model_inference_is_the_users_path(sphere_files, tmp_path):
    """``ggconv denoise NOISY --model M`` = :func:`dn.apply_model` on the loaded noisy file (its
    own operators and frame), which is also the path of the training's test copies and of the
    benchmark; a noisy copy made in memory is the mesh a user would load from its file."""
    from ggconv.denoise import apply_model, load_model

    folder, clean, noisy = sphere_files
    model_path = tmp_path / "model.safetensors"
    assert (
        main(
            [
                "denoise-train",
                str(clean),
                "--copies",
                "2",
                "--epochs",
                "3",
                "--test-copies",
                "0",
                "--model",
                str(model_path),
                "--quiet",
            ]
        )
        == 0
    )
    assert (
        main(
            [
                "denoise",
                str(noisy),
                "--model",
                str(model_path),
                "--out",
                str(tmp_path / "inf"),
                "--no-pictures",
            ]
        )
        == 0
    )
    noisy_mesh = load_mesh(noisy)
    model, _ = load_model(model_path, noisy_mesh)
    expected = noisy_mesh.to_input_frame(apply_model(model, noisy_mesh, cache=False))
    written = load_mesh(tmp_path / "inf" / "denoised.obj", normalize=False).vertices
    assert np.allclose(written, expected, atol=1e-5)

    clean_mesh = load_mesh(clean)
    copy = dn.noisy_copy(clean_mesh, 0.3, seed=4)
    path = tmp_path / "copy.obj"
    write_obj(path, copy.vertices_input_frame(), copy.polygons)
    loaded = load_mesh(path)
    assert np.allclose(loaded.vertices, copy.vertices, atol=1e-6)
    assert np.allclose(loaded.center, copy.center, atol=1e-6) and loaded.scale == pytest.approx(copy.scale)
    assert np.allclose(
        apply_model(model, loaded, cache=False), apply_model(model, copy, cache=False), atol=1e-4
    )


def test_dmp_dragon_clean_is_translated_onto_the_noisy_one(shared_meshes):
    folder = shared_meshes / "denoise" / "dmp-dragon"
    mesh = load_mesh(folder / "noisy.obj")
    reference, info = tasks_denoise.load_reference(mesh, folder / "clean.obj")
    assert info["clean_translated"] and abs(info["clean_offset"][2]) > 5
    assert np.abs(reference.mean(0) - mesh.vertices.mean(0)).max() < 1e-9
    assert metrics.mad(mesh.vertices, reference, mesh.triangles) == pytest.approx(43.33, abs=0.01)


# ----------------------------------------------------------------------------- bad options
def test_bad_options_end_with_one_error_line(sphere_files, tmp_path):
    folder, clean, noisy = sphere_files
    other = tmp_path / "other.obj"
    ico = trimesh.creation.icosphere(2)
    write_obj(other, np.array(ico.vertices), np.array(ico.faces))
    flipped = tmp_path / "flipped.obj"
    mesh = load_mesh(clean, normalize=False)
    write_obj(flipped, mesh.vertices, mesh.triangles[:, [0, 2, 1]])
    cases = {
        "vertex count": ["denoise", noisy, "--clean", other, "--epochs", "1"],
        "faces": ["denoise", noisy, "--clean", flipped, "--method", "taubin"],
        "p <= 1": ["denoise", noisy, "--p", "1.0"],
        "p of train": ["denoise-train", clean, "--p", "0.9", "--model", tmp_path / "m.safetensors"],
        "negative level": ["noise", clean, "--level", "-0.1", "--out", tmp_path / "n.obj"],
        "bad levels": ["denoise-train", clean, "--levels", "0.5:0.1", "--model", tmp_path / "m.safetensors"],
        "ggnn flag for taubin": ["denoise", noisy, "--method", "taubin", "--lam", "3"],
        "stop for taubin": ["denoise", noisy, "--method", "taubin", "--stop", "discrepancy"],
        "stop factor": ["denoise", noisy, "--stop", "discrepancy", "--stop-factor", "0"],
        "eggc flag for bilateral": ["denoise", noisy, "--method", "bilateral", "--eggc-lam", "1"],
        "eggc p": ["denoise", noisy, "--method", "eggc-normals", "--eggc-p", "1"],
        "eggc smooth word": ["denoise", noisy, "--eggc-smooth", "some"],
        "eggc smooth negative": ["denoise", noisy, "--eggc-smooth", "-1"],
        "eggc smooth for taubin": ["denoise", noisy, "--method", "taubin", "--eggc-smooth", "10"],
    }
    for name, args in cases.items():
        code = main([str(a) for a in args])
        assert code == 2, name
    proc = run_cli("noise", clean, "--level", "-1", "--out", tmp_path / "n.obj")
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:")


def test_noise_command_writes_same_order_and_faces(sphere_files, tmp_path, capsys):
    folder, clean, noisy = sphere_files
    out = tmp_path / "n.obj"
    assert main(["noise", str(clean), "--level", "0.2", "--seed", "5", "--out", str(out)]) == 0
    assert str(out) in capsys.readouterr().out
    a, b = load_mesh(clean, normalize=False), load_mesh(out, normalize=False)
    np.testing.assert_array_equal(a.triangles, b.triangles)
    sigma = 0.2 * dn.mean_edge_length(a.vertices, a.edges)
    assert np.linalg.norm(b.vertices - a.vertices, axis=1).max() < 6 * sigma


def test_a_ggnn_run_resumes_to_more_epochs_but_not_onto_another_mesh(tmp_path):
    from ggconv import build_operators
    from ggconv.errors import GGConvError
    from ggconv.mesh import make_sphere, make_torus

    mesh = make_sphere(2)
    ops = build_operators(mesh, cache=False)
    config = dn.DenoiseConfig(epochs=10, stop="epochs")
    dn.denoise_ggnn(mesh, ops, config, out_dir=tmp_path, progress=False)
    more = dn.denoise_ggnn(
        mesh, ops, dn.DenoiseConfig(epochs=20, stop="epochs"), out_dir=tmp_path, resume=True, progress=False
    )
    assert more.epochs == 20  # like eigen: a resumed run may be given more epochs
    torus = make_torus(8, 6)
    with pytest.raises(GGConvError, match="another mesh"):
        dn.denoise_ggnn(
            torus,
            build_operators(torus, cache=False),
            dn.DenoiseConfig(epochs=30, stop="epochs"),
            out_dir=tmp_path,
            resume=True,
            progress=False,
        )


def test_the_normal_term_lowers_mad_on_a_noisy_cube_from_every_seed():
    """Unweighted by area, the term's gradient (1/a_f per face) folded this cube from seed 4
    (42.5° against the noisy 27.8°)."""
    from ggconv import build_operators

    noisy = dn.noisy_copy(_cube(3), 0.3, seed=2)
    clean = noisy.to_normalized_frame(_cube(3).vertices_input_frame())
    ops = build_operators(noisy, cache=False)
    before = metrics.mad(noisy.vertices, clean, noisy.triangles)
    for seed in range(5):
        config = dn.DenoiseConfig(epochs=150, stop="epochs", normal_weight=10.0, seed=seed)
        after = metrics.mad(
            dn.denoise_ggnn(noisy, ops, config, progress=False).vertices, clean, noisy.triangles
        )
        assert after < 0.8 * before, (seed, before, after)


@pytest.mark.parametrize("shape", ["sphere", "cube"])
@pytest.mark.parametrize("option", [{"input_taubin": 10}, {"normal_weight": 10.0}])
def test_the_smoothed_input_and_the_normal_term_lower_mad(shape, option):
    """--input-taubin (x^0 = Taubin(Ṽ), the target Ṽ) and --normal-weight (DMP's bilateral-normal
    term): below the noisy input on a sphere and a cube."""
    from ggconv import build_operators

    mesh = _sphere(3) if shape == "sphere" else _cube(3)
    noisy = dn.noisy_copy(mesh, 0.3, seed=2)
    clean = noisy.to_normalized_frame(mesh.vertices_input_frame())
    config = dn.DenoiseConfig(epochs=150, stop="epochs", **option)
    run = dn.denoise_ggnn(noisy, build_operators(noisy, cache=False), config, progress=False)
    before = metrics.mad(noisy.vertices, clean, noisy.triangles)
    after = metrics.mad(run.vertices, clean, noisy.triangles)
    assert after < 0.8 * before, (before, after)

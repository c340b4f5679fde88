"""Task D: intrinsic neural fields (the INF MLP, the embeddings, training, PSNR/DSSIM, the CLI)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from helpers import run_cli

from ggconv import metrics
from ggconv.errors import GGConvError
from ggconv.mesh import make_sphere, mesh_from_arrays
from ggconv.nn.field import IntrinsicField
from ggconv.operators import build_operators
from ggconv.tasks.field import (
    MODEL_NAME,
    FieldConfig,
    compute_embedding,
    embedding_sr,
    lbo_eigenfunctions,
    train_field,
    unit_range,
)
from ggconv.tasks.field_data import FieldData, FieldView
from ggconv.torch_operators import GraphOperator

SIZE = 40  # synthetic views are SIZE x SIZE


@pytest.fixture(autouse=True)
def _own_cache(tmp_path, monkeypatch):
    # Embeddings and operators are cached on disk: keep the tests' out of the user's cache.
    monkeypatch.setenv("GGCONV_CACHE_DIR", str(tmp_path / "cache"))


def _sphere():
    m = make_sphere(2)  # 162 vertices
    return m.vertices, m.triangles


def _synthetic_data(color_of_point, n_views=(6, 2, 2), rays=900, seed=0) -> FieldData:
    """Views of a sphere whose pixels hit random surface points, coloured by ``color_of_point``
    (m, 3) -> (m, 3) in [0, 1]: the ground truth is exactly a function on the surface."""
    vertices, triangles = _sphere()
    rng = np.random.default_rng(seed)
    views = []
    for split, count in zip(("train", "val", "test"), n_views):
        for _ in range(count):
            mask = np.zeros(SIZE * SIZE, bool)
            mask[rng.choice(SIZE * SIZE, rays, replace=False)] = True
            mask = mask.reshape(SIZE, SIZE)
            face = rng.integers(0, len(triangles), rays)
            b = rng.dirichlet(np.ones(3), rays).astype(np.float32)
            points = np.einsum("mk,mkd->md", b.astype(np.float64), vertices[triangles[face]])
            image = np.full((SIZE, SIZE, 3), 255, np.uint8)
            image[mask] = np.rint(np.clip(color_of_point(points), 0, 1) * 255).astype(np.uint8)
            views.append(FieldView(split, image, mask, face, b, {}))
    return FieldData(
        Path("synthetic"), vertices, triangles, np.zeros((len(triangles), 3, 2)), (SIZE, SIZE), views, {}
    )


def _best_constant_psnr(data: FieldData) -> float:
    """PSNR on the test views of the best constant colour (the training rays' mean): what a
    network that ignores its input reaches at most (in expectation)."""
    mean = np.concatenate([v.colors for v in data.split("train")]).mean(axis=0)
    values = []
    for v in data.split("test"):
        image = np.ones((SIZE, SIZE, 3))
        image[v.mask] = mean
        values.append(metrics.psnr(image, v.image, v.mask))
    return float(np.mean(values))


# ----------------------------------------------------------------------------- the MLP
def test_intrinsic_field_shape_range_and_input_reinjection():
    torch.manual_seed(0)
    net = IntrinsicField(35)
    assert sum(p.numel() for p in net.parameters()) == 75651
    x = torch.randn(17, 35)
    y = net(x)
    assert y.shape == (17, 3) and bool(((y > 0) & (y < 1)).all())
    y.sum().backward()
    assert net.inject.weight.grad.abs().sum() > 0  # the input reaches layer 3 directly
    with pytest.raises(GGConvError):
        IntrinsicField(5, layers=6, skip=5)


# ----------------------------------------------------------------------------- embeddings
def test_lbo_columns_are_mass_orthonormal_and_nonconstant_before_scaling():
    vertices, triangles = _sphere()
    values, vectors, info = lbo_eigenfunctions(vertices, triangles, 8)
    mass = build_operators(mesh_from_arrays(vertices, triangles, normalize=False), "cotan").mass
    gram = vectors.T @ (mass[:, None] * vectors)
    assert np.abs(gram - np.eye(8)).max() < 1e-8
    assert np.abs(mass @ vectors).max() < 1e-8  # B-orthogonal to the dropped constant
    assert abs(info["dropped_eigenvalue"]) < 1e-8 and values.min() > 1e-3
    # On a sphere the first three non-constant eigenfunctions are the coordinates: same eigenvalue.
    assert values[2] - values[0] < 0.05 * values[0] and values[3] > 1.5 * values[2]


def test_embeddings_are_unit_range_and_interpolated_with_the_barycentric_weights(tmp_path):
    vertices, triangles = _sphere()
    lbo = compute_embedding("lbo", vertices, triangles, 6)
    assert lbo.vertex_features.shape == (len(vertices), 6) and lbo.dim == 6
    span = lbo.vertex_features.max(0) - lbo.vertex_features.min(0)
    assert np.allclose(span, 1.0, atol=1e-6)
    assert np.allclose(unit_range(lbo.basis), lbo.vertex_features, atol=1e-6)
    corners = triangles[:4]
    bary = np.array([[1, 0, 0], [0, 1, 0], [0.2, 0.3, 0.5], [1 / 3, 1 / 3, 1 / 3]], np.float32)
    feats = lbo.ray_features(corners, bary).numpy()
    expected = np.einsum("mk,mkd->md", bary, lbo.vertex_features[corners])
    assert np.allclose(feats, expected, atol=1e-6)
    assert np.allclose(feats[0], lbo.vertex_features[corners[0, 0]])
    xyz = compute_embedding("xyz", vertices, triangles, 6)
    assert xyz.dim == 3
    rff = compute_embedding("rff", vertices, triangles, 35, seed=3)
    assert rff.dim == 35 and compute_embedding("rff", vertices, triangles, 5).dim == 5
    rf = rff.ray_features(corners, bary).numpy()
    assert np.allclose(rf[:, -3:], np.einsum("mk,mkd->md", bary, vertices[corners]), atol=1e-6)
    assert np.abs(rf[:, :-3]).max() <= 1.0 + 1e-6
    assert np.array_equal(
        rff.frequencies, compute_embedding("rff", vertices, triangles, 35, seed=3).frequencies
    )
    assert embedding_sr(rff, vertices) is None and embedding_sr(lbo, vertices) > 0


def test_ggnn_embedding_is_the_spectral_gnn_output_and_is_cached(tmp_path):
    from ggconv.spectral import train_spectral
    from ggconv.tasks.eigen import sggc_layer
    from ggconv.tasks.field import ggnn_config

    vertices, triangles = _sphere()
    first = compute_embedding("ggnn", vertices, triangles, 4, seed=1, ggnn_epochs=30, progress=False)
    assert first.vertex_features.shape == (len(vertices), 4) and "cached" not in first.info
    assert first.info["layer"] == "sggc-param" and first.info["epochs"] == 30
    # The same G-GNN trained by the spectral task (Ne + 1 = 5 functions, one parametric S-GGC
    # layer): its network's output, columns by Rayleigh quotient, the lowest dropped,
    # ψ = D^-1/2 φ, each column divided by its range (module docstring of ggconv.tasks.field).
    ops = build_operators(mesh_from_arrays(vertices, triangles, normalize=False))
    run = train_spectral(
        vertices, ops, ggnn_config("ggnn", 5, 1, 30), sggc_layer("sggc-param"), progress=False
    )
    with torch.no_grad():
        phi = run.model(
            torch.from_numpy(run.network_input), GraphOperator.from_operators(ops, dtype=torch.float64)
        ).numpy()
    np.testing.assert_allclose(phi, run.basis, atol=1e-12)
    lap = ops.laplacian.toarray()
    quotients = np.einsum("ij,ij->j", phi, lap @ phi) / np.einsum("ij,ij->j", phi, phi)
    psi = phi[:, np.argsort(quotients)][:, 1:] / np.sqrt(ops.degrees)[:, None]
    np.testing.assert_allclose(first.basis, psi, rtol=0, atol=1e-10 * np.abs(psi).max())
    scaled = psi / (psi.max(0) - psi.min(0))
    np.testing.assert_allclose(first.vertex_features, scaled, rtol=0, atol=1e-6)
    again = compute_embedding("ggnn", vertices, triangles, 4, seed=1, ggnn_epochs=30, progress=False)
    assert "cached" in again.info and np.array_equal(again.basis, first.basis)
    other = compute_embedding("ggnn", vertices, triangles, 4, seed=2, ggnn_epochs=30, progress=False)
    assert "cached" not in other.info and not np.allclose(other.basis, first.basis)


def test_default_ggnn_embedding_drops_the_trivial_function_and_the_paper_one_has_its_own_cache_entry(
    tmp_path,
):
    vertices, triangles = _sphere()
    default = compute_embedding("ggnn", vertices, triangles, 4, seed=1, ggnn_epochs=30, progress=False)
    paper = compute_embedding("ggnn-paper", vertices, triangles, 4, seed=1, ggnn_epochs=30, progress=False)
    assert "cached" not in paper.info
    # ggnn: N + 1 orthonormal φ learned, the lowest dropped, ψ = D^-1/2 φ, so ψᵀDψ = I
    degrees = build_operators(mesh_from_arrays(vertices, triangles, normalize=False), cache=False).degrees
    assert np.abs(default.basis.T @ (degrees[:, None] * default.basis) - np.eye(4)).max() < 1e-10
    assert default.info["dropped_eigenvalue"] <= min(default.info["eigenvalues"])
    assert np.abs(paper.basis.T @ paper.basis - np.eye(4)).max() > 1e-3  # the raw output is not
    assert not np.allclose(default.basis, paper.basis)


# ----------------------------------------------------------------------------- learning
def test_constant_texture_is_learned_above_40_db(tmp_path):
    data = _synthetic_data(lambda p: np.tile([0.2, 0.6, 0.9], (len(p), 1)))
    config = FieldConfig(embedding="lbo", ne=5, epochs=25, batch_size=512, lr=3e-3)
    result = train_field(data, config, tmp_path / "run", progress=False, pictures=False)
    assert result["psnr"]["mean"] > 40.0, result["psnr"]
    assert result["dssim"]["mean"] < 1e-3
    assert len(result["psnr"]["per_view"]) == 2


def test_two_colour_texture_is_learned_better_by_lbo_than_by_a_constant(tmp_path):
    def split_by_x(p):
        return np.where(p[:, :1] > 0, [[0.9, 0.2, 0.1]], [[0.1, 0.3, 0.9]])

    data = _synthetic_data(split_by_x)
    constant = _best_constant_psnr(data)
    config = FieldConfig(embedding="lbo", ne=5, epochs=25, batch_size=512, lr=3e-3)
    result = train_field(data, config, tmp_path / "run", progress=False, pictures=False)
    assert result["psnr"]["mean"] > constant + 8.0, (result["psnr"]["mean"], constant)
    assert 1 <= result["best_epoch"] <= 25
    vals = [h["val_loss"] for h in result["history"]]
    assert result["best_val_loss"] == pytest.approx(min(vals))


def test_resume_continues_from_the_checkpoint(tmp_path):
    data = _synthetic_data(lambda p: 0.5 + 0.4 * np.tanh(3 * p))
    out = tmp_path / "run"
    config = FieldConfig(embedding="xyz", ne=3, epochs=2, batch_size=1024)
    first = train_field(data, config, out, progress=False, pictures=False)
    config.epochs = 4
    second = train_field(data, config, out, progress=False, pictures=False, resume=True)
    assert first["epochs"] == 2 and second["epochs"] == 4
    assert [h["epoch"] for h in second["history"]] == [1, 2, 3, 4]
    assert second["history"][:2] == first["history"]
    with pytest.raises(GGConvError, match="options differ"):
        train_field(
            data, FieldConfig(embedding="xyz", ne=3, epochs=5, lr=0.5), out, progress=False, resume=True
        )


@pytest.mark.parametrize("stop_at", [3, 7, 12])  # mid-epoch, an epoch's first batch, its last
def test_an_interrupted_then_resumed_run_gives_the_bytes_of_an_uninterrupted_one(
    tmp_path, monkeypatch, stop_at
):
    data = _synthetic_data(lambda p: 0.5 + 0.4 * np.tanh(3 * p))  # 5400 rays: 6 batches of 1024
    config = FieldConfig(embedding="xyz", ne=3, epochs=3, batch_size=1024)
    straight = train_field(data, config, tmp_path / "straight", progress=False, pictures=False)
    forward, calls = IntrinsicField.forward, {"n": 0}

    def interrupted(self, x):  # Ctrl-C during the forward pass of training step `stop_at`
        if torch.is_grad_enabled():
            calls["n"] += 1
            if calls["n"] == stop_at:
                raise KeyboardInterrupt
        return forward(self, x)

    monkeypatch.setattr(IntrinsicField, "forward", interrupted)
    out = tmp_path / "run"
    first = train_field(data, config, out, progress=False, pictures=False)
    assert first["interrupted"] and first["epochs"] == (stop_at - 1) // 6
    resumed = train_field(data, config, out, progress=False, pictures=False, resume=True)
    assert not resumed["interrupted"] and resumed["epochs"] == 3
    assert (out / "model.safetensors").read_bytes() == (tmp_path / "straight" / MODEL_NAME).read_bytes()
    untimed = [{k: v for k, v in h.items() if k != "seconds"} for h in straight["history"]]
    assert [{k: v for k, v in h.items() if k != "seconds"} for h in resumed["history"]] == untimed
    for key in ("psnr", "dssim", "best_epoch", "best_val_loss", "best_val_psnr"):
        assert resumed[key] == straight[key]


def test_run_field_takes_the_loaded_mesh_and_its_operators_and_returns_a_field_result(tiny_data, tmp_path):
    from ggconv.tasks.field import FieldResult, field_mesh, field_operators, render_view, run_field
    from ggconv.tasks.field_data import load_field_data

    data = load_field_data(tiny_data)
    mesh = field_mesh(data.vertices, data.triangles)
    mesh_ops = field_operators(mesh, "lbo")
    assert mesh_ops.weights_kind == "cotan-clamped" and field_operators(mesh, "xyz") is None
    assert field_operators(mesh, "ggnn").weights_kind == "robust"
    config = FieldConfig(embedding="lbo", ne=5, epochs=2)
    result = run_field(
        mesh, mesh_ops, config, data=data, out=tmp_path / "run", progress=False, pictures=False
    )
    assert isinstance(result, FieldResult) and result.out_dir == tmp_path / "run"
    assert result.metrics["epochs"] == 2 and result.embedding.dim == 5 and not result.model.training
    view = data.split("test")[0]
    image = render_view(result.model, result.embedding, data.triangles, view)  # the best epoch's MLP
    assert metrics.psnr(image, view.image / 255.0, view.mask) == result.metrics["psnr"]["per_view"][0]
    # the run of the data alone (train_field builds the operators itself) is the same
    train_field(data, config, tmp_path / "alone", progress=False, pictures=False)
    assert (tmp_path / "alone" / MODEL_NAME).read_bytes() == (tmp_path / "run" / MODEL_NAME).read_bytes()
    with pytest.raises(ValueError, match="cotan-clamped operators"):
        run_field(mesh, build_operators(mesh), config, data=data, out=tmp_path / "x", progress=False)
    with pytest.raises(ValueError, match="not the field data's"):
        run_field(make_sphere(1), None, FieldConfig(embedding="xyz"), data=data, out=tmp_path / "y")


def test_field_data_without_training_rays_is_refused():
    from ggconv.tasks.field import check_field_data

    data = _synthetic_data(lambda p: np.tile([0.2, 0.6, 0.9], (len(p), 1)))
    check_field_data(data)
    for view in data.split("train"):
        view.mask[:] = False
        view.face, view.bary = view.face[:0], view.bary[:0]
    with pytest.raises(GGConvError, match="no training rays"):
        check_field_data(data)


def test_config_refuses_bad_options():
    with pytest.raises(GGConvError, match="exceeds the 162 vertices"):
        FieldConfig(embedding="ggnn", ne=163).validate(162)
    with pytest.raises(GGConvError, match="lbo drops the constant"):
        FieldConfig(embedding="lbo", ne=162).validate(162)
    FieldConfig(embedding="lbo", ne=161).validate(162)
    for bad in ({"embedding": "pca"}, {"ne": 0}, {"epochs": -1}, {"lr": 0.0}, {"batch_size": 0}):
        with pytest.raises(GGConvError):
            FieldConfig(**bad).validate(162)


# ----------------------------------------------------------------------------- metrics
def test_psnr_counts_the_masked_pixels_only():
    truth = np.full((8, 8, 3), 0.5)
    pred = truth + 0.1
    mask = np.zeros((8, 8), bool)
    mask[2:5, 3:6] = True
    pred[~mask] = 0.0  # the background is ignored
    assert metrics.psnr(pred, truth, mask) == pytest.approx(20.0)
    assert metrics.psnr(truth, truth, mask) == float("inf")
    u8 = np.full((4, 4, 3), 255, np.uint8)
    assert metrics.psnr(u8, np.ones((4, 4, 3))) == float("inf")


def test_ssim_of_flat_images_has_its_closed_form_and_dssim_orders_degradations():
    a, b = np.full((32, 32, 3), 0.4), np.full((32, 32, 3), 0.6)
    c1 = 0.01**2
    assert metrics.ssim(a, b) == pytest.approx((2 * 0.4 * 0.6 + c1) / (0.4**2 + 0.6**2 + c1))
    rng = np.random.default_rng(0)
    img = rng.random((48, 48, 3))
    slight = np.clip(img + 0.02 * rng.standard_normal(img.shape), 0, 1)
    strong = np.clip(img + 0.2 * rng.standard_normal(img.shape), 0, 1)
    assert metrics.dssim(img, img) == pytest.approx(0.0, abs=1e-12)
    assert 0 < metrics.dssim(img, slight) < metrics.dssim(img, strong) < 0.5


# ----------------------------------------------------------------------------- command line
def test_field_command_writes_metrics_and_pictures(tiny_data, tmp_path):
    out = tmp_path / "run"
    proc = run_cli(
        "field",
        str(tiny_data),
        "--embedding",
        "lbo",
        "--ne",
        "5",
        "--epochs",
        "3",
        "--quiet",
        "--out",
        str(out),
    )
    assert proc.returncode == 0, proc.stderr
    m = json.loads((out / "metrics.json").read_text())
    for key in ("psnr", "dssim", "seconds", "sr", "rays_per_second", "best_epoch", "history"):
        assert key in m
    assert len(m["psnr"]["per_view"]) == 2 and len(m["dssim"]["per_view"]) == 2
    assert m["psnr"]["mean"] == pytest.approx(np.mean(m["psnr"]["per_view"]))
    assert m["sr"] > 0 and m["epochs"] == 3
    assert (out / "test_grid.png").stat().st_size > 0 and (out / "test_01.png").exists()
    assert np.load(out / "embedding.npy").shape == (162, 5)


def test_field_command_refuses_n_above_the_vertex_count(tiny_data, tmp_path):
    out = tmp_path / "bad"
    for args in (("--ne", "500"), ("--ne", "162", "--embedding", "lbo"), ("--ne", "0")):
        proc = run_cli("field", str(tiny_data), *args, "--out", str(out), "--quiet")
        assert proc.returncode == 2, proc.stderr
        assert proc.stderr.startswith("error:") and "Traceback" not in proc.stderr
        assert len(proc.stderr.strip().splitlines()) == 1
    assert not out.exists()
    proc = run_cli("field", str(tmp_path / "missing"), "--out", str(out))
    assert proc.returncode == 2 and proc.stderr.startswith("error:")


@pytest.mark.slow
def test_reproduce_fields_tiny_sweep_runs_and_skips_finished_runs(shared_meshes, tmp_path):
    script = Path(__file__).resolve().parents[1] / "benchmarks" / "reproduction" / "reproduce_fields.py"
    args = [
        sys.executable,
        str(script),
        "--ne",
        "5",
        "--embeddings",
        "ggnn",
        "lbo",
        "--seeds",
        "0",
        "--epochs",
        "2",
        "--ggnn-epochs",
        "30",
        "--size",
        "32x32",
        "--split",
        "6:2:2",
        "--quiet",
        "--out",
        str(tmp_path),
    ]
    first = subprocess.run(args, capture_output=True, text=True, timeout=600)
    assert first.returncode == 0, first.stderr
    assert "| 5 |" in first.stdout and "paper's claim" in first.stdout
    assert (tmp_path / "spot-32x32-6-2-2-s0" / "table6_grid-e2.png").exists()
    again = subprocess.run(args, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0 and "running" not in again.stdout

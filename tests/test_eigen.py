"""Tasks A and B: the eigen and reconstruct commands and what they write."""

import json

import numpy as np
import pytest
import torch
import trimesh
from helpers import run_cli

from ggconv import metrics
from ggconv.mesh import make_sphere, mesh_from_arrays
from ggconv.operators import build_operators
from ggconv.spectral import SpectralConfig, basis_metrics, eigenproblem, loss_weights, train_spectral
from ggconv.tasks.eigen import nearest_eigen, sggc_layer
from ggconv.tasks.reconstruct import parse_ne
from ggconv.torch_operators import GraphOperator


def _small_mesh():
    s = trimesh.creation.icosphere(2)
    v = np.array(s.vertices) * np.array([1.0, 0.7, 0.5])  # an ellipsoid: a simple spectrum
    return mesh_from_arrays(v, np.array(s.faces), name="ellipsoid")


def test_short_training_of_the_raw_output_lowers_er_eor_and_sr_well_below_their_initial_values():
    mesh = _small_mesh()
    ops = build_operators(mesh, cache=False)
    config = SpectralConfig(
        ne=6,
        epochs=0,
        lr=1e-2,
        gamma1=100.0,
        gamma2=100.0,
        seed=0,
        output="raw",
        post_step="none",
        loss_scale="none",
    )
    start = basis_metrics(
        train_spectral(mesh.vertices, ops, config, sggc_layer("sggc-param"), progress=False).basis,
        ops,
        mesh.vertices,
    )
    config.epochs = 600
    run = train_spectral(mesh.vertices, ops, config, sggc_layer("sggc-param"), progress=False)
    end = basis_metrics(run.basis, ops, mesh.vertices)
    assert end["EOR"] < 1e-2 * start["EOR"]
    assert end["ER"] < 0.3 * start["ER"]
    assert end["SR"] < 0.1 * start["SR"]
    losses = [h["loss"] for h in run.result.history]
    assert losses[-1] < 1e-2 * losses[0]


@pytest.mark.parametrize("loss_scale, low, high", [("mesh", 0.7, 1.4), ("none", 3.0, 5.0)])
def test_the_mesh_loss_scale_starts_the_raw_output_at_the_same_column_norms_on_any_mesh(
    loss_scale, low, high
):
    # 642 and 10,242 vertices: F(x^0)'s columns grow like sqrt(n_v) (a ratio of 4) unless the raw
    # output is scaled by 1/sqrt(n_v); the scale is folded into DEC, so the saved network gives the basis
    import torch

    norms = []
    for level in (3, 5):
        s = trimesh.creation.icosphere(level)
        mesh = mesh_from_arrays(np.array(s.vertices) * [1.0, 0.7, 0.5], np.array(s.faces))
        ops = build_operators(mesh, cache=False)
        config = SpectralConfig(
            ne=6, epochs=0, output="raw", post_step="none", optimizer="adam", loss_scale=loss_scale
        )
        run = train_spectral(mesh.vertices, ops, config, sggc_layer("sggc-param"), progress=False)
        with torch.no_grad():
            saved = run.model(
                torch.from_numpy(run.network_input), GraphOperator.from_operators(ops, dtype=torch.float64)
            ).numpy()
        np.testing.assert_allclose(saved, run.basis, rtol=0, atol=1e-12)
        norms.append(np.linalg.norm(run.basis, axis=0).mean())
    assert low < norms[1] / norms[0] < high, norms


@pytest.mark.parametrize("mass", [False, True])
def test_loss_weights_measure_l1_against_the_coordinates_rayleigh_quotient_or_residual(mass):
    mesh = _small_mesh()
    ops = build_operators(mesh, cache=False)
    problem = eigenproblem(ops, mass)
    v = mesh.vertices
    b = np.ones(len(v)) if problem.mass is None else problem.mass
    norms = (b[:, None] * v * v).sum(0)
    unit = v / np.sqrt(norms)
    lu = problem.matrix @ unit
    quotients = (lu * unit).sum(0)
    residuals = (((lu - b[:, None] * unit * quotients) ** 2) / b[:, None]).sum(0)
    references = {"mesh": quotients.mean() ** 2, "residual": residuals.mean(), "none": None}
    for scale, reference in references.items():
        config = SpectralConfig(ne=5, gamma1=2.0, gamma2=3.0, mass=mass, loss_scale=scale)
        g1, g2 = loss_weights(mesh.vertices, ops, config)
        if reference is None:
            assert (g1, g2) == (2.0, 3.0)
        else:
            np.testing.assert_allclose(
                [g1, g2], [2.0 * norms.sum() / (5 * reference), 3.0 * norms.sum() / 5], rtol=1e-10
            )


def test_default_training_on_a_162_vertex_ellipsoid_reaches_eor_1e6_and_er_1e4():
    mesh = _small_mesh()
    assert mesh.n_vertices == 162
    ops = build_operators(mesh, cache=False)
    run = train_spectral(mesh.vertices, ops, SpectralConfig(ne=10), sggc_layer("sggc-param"), progress=False)
    m = basis_metrics(run.basis, ops, mesh.vertices)
    assert m["EOR"] < 1e-6 and m["ER"] < 1e-4, m


def test_non_parametric_layer_default_keeps_full_rank_at_ne_equal_n_v(shared_meshes):
    # Table 3's setting: K = 8 smoothing steps without weights lose rank (141 of 152); the
    # non-parametric layer's default K is 1
    from ggconv.mesh import load_mesh

    mesh = load_mesh(shared_meshes / "common" / "bunny152.obj")
    ops = build_operators(mesh, cache=False)
    run = train_spectral(
        mesh.vertices, ops, SpectralConfig(ne=mesh.n_vertices, epochs=20), sggc_layer("sggc"), progress=False
    )
    m = basis_metrics(run.basis, ops, mesh.vertices)
    assert m["EOR"] < 1e-8 and m["SR"] < 1e-6, m


def test_mass_training_gives_a_b_orthonormal_basis_of_the_laplace_beltrami_problem():
    mesh = _small_mesh()
    ops = build_operators(mesh, cache=False)
    config = SpectralConfig(ne=6, mass=True, epochs=100)
    run = train_spectral(mesh.vertices, ops, config, sggc_layer("sggc-param"), progress=False)
    gram = run.basis.T @ (ops.mass[:, None] * run.basis)
    assert np.abs(gram - np.eye(6)).max() < 1e-10
    m = basis_metrics(run.basis, ops, mesh.vertices, mass=True)
    # Ritz vectors of (D - W, B): their Rayleigh quotients are the diagonal of XᵀSX
    projected = run.basis.T @ (ops.stiffness @ run.basis)
    np.testing.assert_allclose(np.sort(np.diag(projected)), m["eigenvalues"], rtol=1e-10, atol=1e-12)
    assert np.abs(projected - np.diag(np.diag(projected))).max() < 1e-8 * np.abs(projected).max()


def test_nearest_eigen_finds_the_true_eigenvalues():
    ops = build_operators(_small_mesh(), cache=False)
    spectrum = np.linalg.eigvalsh(ops.laplacian.toarray())
    near = nearest_eigen(eigenproblem(ops), spectrum[[0, 5, 40]] + 1e-9)
    assert near["indices"] == [0, 5, 40]
    assert max(near["distances"]) < 1e-8


def test_nearest_eigen_beyond_the_dense_limit(monkeypatch):
    import ggconv.tasks.eigen as eigen
    from ggconv.baselines.lanczos import lanczos_eigenpairs

    ops = build_operators(_small_mesh(), cache=False)
    spectrum = np.linalg.eigvalsh(ops.laplacian.toarray())
    monkeypatch.setattr(eigen, "NEAREST_DENSE_LIMIT", 10)
    known = lanczos_eigenpairs(ops.laplacian, 8, method="eigsh")
    inside = nearest_eigen(eigenproblem(ops), spectrum[[1, 6]] + 1e-9, known)
    assert inside["indices"] == [1, 6] and inside["method"] == "the Lanczos baseline's"
    beyond = nearest_eigen(eigenproblem(ops), spectrum[[2, 30]] + 1e-9, known)  # on the baseline's factor
    assert beyond["indices"] == [2, 30] and beyond["method"] == "eigsh"
    monkeypatch.setattr(eigen, "NEAREST_EIGSH_LIMIT", 10)
    refused = nearest_eigen(eigenproblem(ops), spectrum[[2, 30]] + 1e-9, known)
    assert refused["indices"] is None and "above the first 8 eigenvalues" in refused["reason"]


def test_parse_ne():
    assert parse_ne(["8", "15", "50%", "100%"], 152) == [8, 15, 76, 152]


def test_eigen_command_writes_its_outputs(tmp_path):
    out = tmp_path / "run"
    proc = run_cli("eigen", "builtin:sphere", "--ne", "5", "--epochs", "40", "--quiet", "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    assert str(out) in proc.stdout
    result = json.loads((out / "metrics.json").read_text())
    for key in (
        "n_vertices",
        "ne",
        "ER",
        "EOR",
        "SR",
        "eigenvalues",
        "epochs",
        "seconds",
        "lanczos",
        "nearest_eigen",
    ):
        assert key in result
    assert set(result["lanczos"]) >= {"eigenvalues", "SR", "seconds"}
    assert result["eigenvalues"] == sorted(result["eigenvalues"]) and len(result["eigenvalues"]) == 5
    assert len(result["nearest_eigen"]["indices"]) == 5
    basis = np.load(out / "eigenfunctions.npy")
    assert basis.shape == (result["n_vertices"], 5)
    assert np.load(out / "vertex_map.npy").shape == (result["n_vertices"],)
    ply = trimesh.load(out / "eigenfunctions.ply", process=False)
    assert len(ply.vertices) == result["n_vertices"]
    assert (out / "eigenvalues.png").stat().st_size > 0
    ops = build_operators(make_sphere(), cache=False)
    assert result["ER"] == pytest.approx(metrics.er(ops.laplacian, basis), rel=1e-9)


def test_eigen_resume_continues_to_more_epochs(tmp_path):
    out = tmp_path / "run"
    assert (
        run_cli(
            "eigen",
            "builtin:sphere",
            "--ne",
            "4",
            "--epochs",
            "20",
            "--quiet",
            "--no-pictures",
            "--out",
            str(out),
        ).returncode
        == 0
    )
    proc = run_cli(
        "eigen",
        "builtin:sphere",
        "--ne",
        "4",
        "--epochs",
        "35",
        "--quiet",
        "--no-pictures",
        "--resume",
        str(out),
    )
    assert proc.returncode == 0, proc.stderr
    assert json.loads((out / "metrics.json").read_text())["epochs"] == 35
    proc = run_cli("eigen", "builtin:sphere", "--ne", "5", "--epochs", "40", "--quiet", "--resume", str(out))
    assert proc.returncode == 2 and proc.stderr.startswith("error:") and "ne" in proc.stderr
    # another mesh with the same options: refused, and the folder's results are left as they were
    before = (out / "metrics.json").read_bytes()
    proc = run_cli(
        "eigen",
        "builtin:torus",
        "--ne",
        "4",
        "--epochs",
        "40",
        "--quiet",
        "--no-pictures",
        "--resume",
        str(out),
    )
    assert proc.returncode == 2 and proc.stderr.startswith("error:") and "another mesh" in proc.stderr
    assert (out / "metrics.json").read_bytes() == before


def test_reconstruct_command(tmp_path):
    out = tmp_path / "rec"
    proc = run_cli(
        "reconstruct",
        "builtin:sphere",
        "--ne",
        "4",
        "10%",
        "--epochs",
        "20",
        "--optimizer",
        "adam",
        "--quiet",
        "--no-pictures",
        "--out",
        str(out),
    )
    assert proc.returncode == 0, proc.stderr
    rows = json.loads((out / "metrics.json").read_text())["rows"]
    assert [r["ne"] for r in rows] == [4, 64]
    assert set(rows[0]) >= {"ne", "SR_ggnn", "SR_lanczos", "ER", "EOR"}
    for name in ("reconstruction-ggnn-ne4.obj", "reconstruction-lanczos-ne64.obj"):
        assert len(trimesh.load(out / name, process=False).vertices) == 642


@pytest.mark.parametrize(
    "args",
    [
        ["eigen", "builtin:sphere", "--ne", "0"],
        ["eigen", "builtin:sphere", "--ne", "100000"],
        ["eigen", "builtin:sphere", "--layer", "gcn"],
        ["eigen", "builtin:sphere", "--epochs", "-5"],
        ["eigen", "builtin:sphere", "--lr", "0"],
        ["eigen", "builtin:sphere", "--loss-scale", "vertices"],
        ["reconstruct", "builtin:sphere", "--ne", "8", "200%"],
        ["reconstruct", "builtin:sphere", "--ne", "eight"],
    ],
)
def test_bad_options_give_one_error_line(args, tmp_path):
    proc = run_cli(*args, "--out", str(tmp_path / "x"))
    assert proc.returncode == 2
    assert proc.stderr.startswith("error:") and proc.stderr.count("\n") == 1
    assert "Traceback" not in proc.stderr


@pytest.mark.parametrize("threshold, expected", [(10**9, "float64"), (10, "float32")])
def test_auto_dtype_trains_as_float64_below_the_size_and_float32_from_it(monkeypatch, threshold, expected):
    from ggconv import spectral

    assert (
        spectral.training_dtype("auto", 99_999) == "float64"
        and spectral.training_dtype("auto", 100_000) == "float32"
    )
    assert (
        spectral.training_dtype("float64", 10**7) == "float64"
        and spectral.training_dtype("float32", 10) == "float32"
    )
    mesh = _small_mesh()
    ops = build_operators(mesh, cache=False)
    monkeypatch.setattr(spectral, "FLOAT32_FROM_VERTICES", threshold)
    other = "float32" if expected == "float64" else "float64"
    runs = {
        dtype: train_spectral(
            mesh.vertices,
            ops,
            SpectralConfig(ne=6, epochs=5, dtype=dtype),
            sggc_layer("sggc-param"),
            progress=False,
        ).basis
        for dtype in ("auto", expected, other)
    }
    np.testing.assert_array_equal(runs["auto"], runs[expected])  # auto ran the expected precision's training
    assert not np.array_equal(runs["auto"], runs[other])


def test_auto_dtype_goes_on_in_float64_where_float32_lbfgs_stalls(monkeypatch):
    """``--dtype auto``'s float32 run, told that its L-BFGS stalled at epoch 3, trains on in
    float64 and says so (``float64_from``); an explicit float32 run is left as asked."""
    import ggconv.training as training
    from ggconv import spectral

    monkeypatch.setattr(spectral, "FLOAT32_FROM_VERTICES", 10)
    plain, seen = training.train, {}

    def stalling_train(model, loss_fn, **kwargs):
        seen["switched"] = kwargs["on_stall"](3)
        seen["dtype"] = next(model.parameters()).dtype
        seen["loss"] = loss_fn()[0].dtype  # the loss's tensors moved with the model
        return plain(model, loss_fn, **kwargs)

    monkeypatch.setattr(training, "train", stalling_train)
    mesh = _small_mesh()
    ops = build_operators(mesh, cache=False)
    run = train_spectral(
        mesh.vertices, ops, SpectralConfig(ne=6, epochs=5), sggc_layer("sggc-param"), progress=False
    )
    assert seen == {"switched": True, "dtype": torch.float64, "loss": torch.float64}
    assert (run.dtype, run.float64_from) == ("float32", 3) and np.isfinite(run.basis).all()
    run = train_spectral(
        mesh.vertices,
        ops,
        SpectralConfig(ne=6, epochs=5, dtype="float32"),
        sggc_layer("sggc-param"),
        progress=False,
    )
    assert seen["switched"] is False and seen["dtype"] == torch.float32 and run.float64_from is None

"""The spectral training objective against its definitions (docs/paper.md#loss, #orthonormal-output).

A 42-vertex ellipsoid and no training steps: what ``train_spectral`` hands the training loop (the
loss (59) of the network's output, its monitor) and what it makes of the network afterwards (the
post-step folded into DEC, the output scale), each computed here from the library's pieces in the
file's vertex order. The trained results (ER, EOR, SR falling) are in tests/test_eigen.py.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
import trimesh

import ggconv.training as training
from ggconv import losses, metrics
from ggconv.errors import GGConvError
from ggconv.linalg import orthonormalizing_map, rayleigh_ritz
from ggconv.mesh import mesh_from_arrays
from ggconv.nn import polar
from ggconv.operators import build_operators
from ggconv.spectral import (
    SpectralConfig,
    basis_metrics,
    eigenproblem,
    layer_operator,
    loss_weights,
    network_input,
    output_scale,
    select_lowest,
    train_spectral,
)
from ggconv.tasks.eigen import sggc_layer
from ggconv.torch_operators import GraphOperator, SymmetricOperator


@pytest.fixture(scope="module")
def ellipsoid():
    s = trimesh.creation.icosphere(1)
    mesh = mesh_from_arrays(np.array(s.vertices) * [1.0, 0.7, 0.5], np.array(s.faces), name="ellipsoid")
    return mesh, build_operators(mesh, cache=False)


def _captured(monkeypatch):
    """Replace the training loop by one that records what it is given, then trains 0 epochs."""
    seen: dict = {}
    plain = training.train

    def recording_train(model, loss_fn, **kwargs):
        seen.update(
            kwargs, model=model, loss_fn=loss_fn, start=[p.detach().clone() for p in model.parameters()]
        )
        seen["loss"], seen["terms"] = loss_fn()
        with torch.no_grad():  # as the loop calls it
            seen["monitored"] = kwargs["monitor"]()
        return plain(model, loss_fn, **{**kwargs, "epochs": 0})

    monkeypatch.setattr(training, "train", recording_train)
    return seen


def _untrained_output(seen, x0, mesh_ops):
    """The recorded network's output in the file's order, float64, from its starting weights."""
    model = seen["model"]
    with torch.no_grad():
        for p, start in zip(model.parameters(), seen["start"], strict=True):
            p.copy_(start)
        model = model.double()
        return model(torch.from_numpy(x0), GraphOperator.from_operators(mesh_ops, dtype=torch.float64))


@pytest.mark.parametrize(
    ("output", "mass", "loss_scale", "dtype"),
    [
        ("raw", False, "mesh", "float64"),
        ("raw", False, "none", "float64"),
        ("orthonormal", False, "mesh", "float64"),
        ("orthonormal", True, "mesh", "float64"),
        ("raw", True, "residual", "float64"),
        ("raw", True, "residual", "float32"),
    ],
)
def test_the_loss_handed_to_the_loop_is_59_of_the_output(
    monkeypatch, ellipsoid, output, mass, loss_scale, dtype
):
    mesh, ops = ellipsoid
    seen = _captured(monkeypatch)
    config = SpectralConfig(
        ne=4, epochs=0, output=output, post_step="none", mass=mass, loss_scale=loss_scale, dtype=dtype, seed=3
    )
    run = train_spectral(mesh.vertices, ops, config, sggc_layer("sggc-param"), progress=False)
    x0 = network_input(mesh.vertices, ops, config)
    np.testing.assert_array_equal(run.network_input, x0)
    x = _untrained_output(seen, x0, ops)
    problem = eigenproblem(ops, mass)
    b = None if problem.mass is None else torch.from_numpy(problem.mass)
    scale = output_scale(mesh.n_vertices, config)
    assert scale == (1 / np.sqrt(mesh.n_vertices) if output == "raw" and loss_scale != "none" else 1.0)
    out = polar(x, b) if output == "orthonormal" else x * scale
    gamma1, gamma2 = loss_weights(mesh.vertices, ops, config)
    if output == "orthonormal":
        gamma2 = 0.0
    assert run.loss_weights == {"gamma1": gamma1, "gamma2": gamma2}
    target = GraphOperator.from_operators(ops, dtype=torch.float64)
    if mass:
        target = SymmetricOperator(problem.matrix, torch.float64, torch.device("cpu"))
    expected, _ = losses.ggnn_loss(out, target, torch.from_numpy(mesh.vertices), gamma1, gamma2, mass=b)
    assert seen["loss"].dtype == getattr(torch, dtype)  # every tensor of the loss in the training dtype
    rel = 1e-10 if dtype == "float64" else 1e-4
    assert float(seen["loss"].detach()) == pytest.approx(float(expected), rel=rel)
    er = float(losses.eigen_residual_loss(out, target, b)) / 4
    assert seen["monitored"]["ER"] == pytest.approx(er, rel=rel)
    eor = float(losses.orthonormality_loss(out, b)) / 4
    assert seen["monitored"]["EOR"] == pytest.approx(eor, rel=rel, abs=1e-20 if dtype == "float64" else 1e-6)
    if dtype == "float32":
        return  # checked in float32 above; the folded float64 copy differs at float32's round-off
    # what is returned is the folded network's float64 output in the file's order (no post-step)
    np.testing.assert_allclose(run.basis, out.numpy() if output == "raw" else polar(x, b).numpy(), atol=1e-10)
    with torch.no_grad():
        folded = run.model(torch.from_numpy(x0), GraphOperator.from_operators(ops, dtype=torch.float64))
    np.testing.assert_allclose(folded.numpy(), run.basis, atol=1e-12)


@pytest.mark.parametrize(
    ("output", "post_step", "mass"),
    [
        ("raw", "ritz", False),
        ("raw", "lowdin", False),
        ("orthonormal", "ritz", False),
        ("raw", "ritz", True),
        ("raw", "lowdin", True),
    ],
)
def test_the_post_step_folded_into_dec_is_rayleigh_ritz_or_lowdin(
    monkeypatch, ellipsoid, output, post_step, mass
):
    mesh, ops = ellipsoid
    seen = _captured(monkeypatch)
    config = SpectralConfig(ne=4, epochs=0, output=output, post_step=post_step, mass=mass, dtype="float64")
    run = train_spectral(mesh.vertices, ops, config, sggc_layer("sggc-param"), progress=False)
    x = _untrained_output(seen, network_input(mesh.vertices, ops, config), ops).numpy()
    x = x * output_scale(mesh.n_vertices, config)
    problem = eigenproblem(ops, mass)
    if post_step == "ritz":
        coefficients = rayleigh_ritz(x, problem.matrix, problem.mass).coefficients
    else:
        coefficients = orthonormalizing_map(x, problem.mass)
    expected = x @ coefficients
    signs = np.sign(np.sum(expected * run.basis, axis=0))  # Ritz vectors are defined up to sign
    np.testing.assert_allclose(run.basis, expected * signs, atol=1e-9)
    assert metrics.eor(run.basis, problem.mass) < 1e-20


def test_the_orthonormal_output_without_a_post_step_ends_with_lowdin(ellipsoid):
    mesh, ops = ellipsoid
    run = train_spectral(
        mesh.vertices,
        ops,
        SpectralConfig(ne=4, epochs=2, output="orthonormal", post_step="none", dtype="float64"),
        sggc_layer("sggc-param"),
        progress=False,
    )
    assert metrics.eor(run.basis) < 1e-20


def test_the_raw_output_without_a_post_step_keeps_the_scaled_output(monkeypatch, ellipsoid):
    mesh, ops = ellipsoid
    seen = _captured(monkeypatch)
    config = SpectralConfig(ne=4, epochs=0, output="raw", post_step="none", dtype="float64")
    run = train_spectral(mesh.vertices, ops, config, sggc_layer("sggc-param"), progress=False)
    x = _untrained_output(seen, network_input(mesh.vertices, ops, config), ops).numpy()
    np.testing.assert_allclose(run.basis, x / np.sqrt(mesh.n_vertices), atol=1e-12)
    assert metrics.eor(run.basis) > 1e-3  # not orthonormalized


def test_output_scale_is_one_over_sqrt_nv_for_the_raw_output_with_dec_and_a_scaled_loss():
    raw = SpectralConfig(ne=2, output="raw")
    assert output_scale(400, raw) == 1 / 20
    assert output_scale(400, raw, decoder=False) == 1.0
    assert output_scale(400, SpectralConfig(ne=2, output="raw", loss_scale="none")) == 1.0
    assert output_scale(400, SpectralConfig(ne=2, output="raw", loss_scale="residual")) == 1 / 20
    assert output_scale(400, SpectralConfig(ne=2)) == 1.0  # the orthonormal output is scale-free


def test_network_input_is_the_degree_weighted_coordinates_then_smoothing_steps(ellipsoid):
    mesh, ops = ellipsoid
    v = mesh.vertices
    np.testing.assert_array_equal(
        network_input(v.astype(np.float32), ops, SpectralConfig(ne=2, input="xyz")), v.astype(np.float32)
    )
    assert network_input(v.astype(np.float32), ops, SpectralConfig(ne=2, input="xyz")).dtype == np.float64
    weighted = np.sqrt(ops.degrees / ops.degrees.mean())[:, None] * v
    np.testing.assert_allclose(network_input(v, ops, SpectralConfig(ne=2)), weighted, rtol=1e-15)
    # (32) with λ = 0 and α = 1/(2||L||): x ← x - L x / ||L||, twice
    x = weighted
    for _ in range(2):
        x = x - ops.laplacian @ x / ops.norm_bound
    np.testing.assert_allclose(network_input(v, ops, SpectralConfig(ne=2, input_smoothing=2)), x, atol=1e-12)


def test_the_run_is_seeded_and_its_configuration_reaches_the_checkpoint(monkeypatch, ellipsoid):
    mesh, ops = ellipsoid
    seen = _captured(monkeypatch)
    config = SpectralConfig(ne=4, epochs=0, output="raw", post_step="none", dtype="float64", seed=5)
    a = train_spectral(
        mesh.vertices, ops, config, sggc_layer("sggc-param"), progress=False, extra_config={"k": 1}
    )
    assert seen["config"]["seed"] == 5 and seen["config"]["k"] == 1 and "decoder" not in seen["config"]
    assert seen["description"] == "training" and seen["progress"] is False
    b = train_spectral(mesh.vertices, ops, config, sggc_layer("sggc-param"), progress=False)
    np.testing.assert_array_equal(a.basis, b.basis)
    c = train_spectral(
        mesh.vertices,
        ops,
        SpectralConfig(**{**config.__dict__, "seed": 6}),
        sggc_layer("sggc-param"),
        progress=False,
    )
    assert not np.array_equal(a.basis, c.basis)
    assert (a.dtype, a.float64_from) == ("float64", None)
    no_dec = SpectralConfig(**{**config.__dict__, "width_factor": 1})
    run = train_spectral(mesh.vertices, ops, no_dec, sggc_layer("sggc-param"), progress=False, decoder=False)
    assert seen["config"]["decoder"] is False and run.model.decoder is None


def test_the_memory_guard_reads_the_mesh_the_width_and_the_precision(monkeypatch, ellipsoid):
    from ggconv import spectral
    from ggconv._memory import training_estimate

    mesh, ops = ellipsoid
    asked = []
    monkeypatch.setattr(spectral, "require", lambda estimate, what: asked.append((estimate, what)))
    for dtype, size in (("float64", 8), ("float32", 4)):
        config = SpectralConfig(ne=3, epochs=0, dtype=dtype)
        train_spectral(mesh.vertices, ops, config, sggc_layer("sggc-param"), progress=False)
        assert asked[-1] == (
            training_estimate(mesh.n_vertices, 6, size),
            f"training on {mesh.n_vertices:,} vertices with n_f = 6 in torch.{dtype}",
        )


def test_more_functions_than_vertices_are_refused(ellipsoid):
    mesh, ops = ellipsoid
    config = SpectralConfig(ne=50, epochs=0)
    with pytest.raises(GGConvError, match=f"^--ne 50 exceeds the {mesh.n_vertices} vertices of the mesh$"):
        train_spectral(mesh.vertices, ops, config, sggc_layer("sggc-param"), progress=False)


def test_without_dec_only_the_raw_output_without_a_post_step_is_allowed(ellipsoid):
    mesh, ops = ellipsoid
    for config in (SpectralConfig(ne=4, epochs=0), SpectralConfig(ne=4, epochs=0, output="raw")):
        with pytest.raises(
            GGConvError,
            match="^without DEC there is no linear output map to orthonormalize or fold: "
            "use --output raw --post-step none$",
        ):
            train_spectral(
                mesh.vertices, ops, config, sggc_layer("sggc-param"), progress=False, decoder=False
            )


def test_the_loop_gets_the_configured_optimizer_schedule_and_checkpoints(monkeypatch, ellipsoid):
    mesh, ops = ellipsoid
    seen = _captured(monkeypatch)
    config = SpectralConfig(
        ne=3, epochs=4, optimizer="adam+lbfgs", lbfgs_iters=3, lr=0.02, checkpoint_every=7
    )
    train_spectral(
        mesh.vertices, ops, config, sggc_layer("sggc-param"), progress=False, description="eigen x"
    )
    assert (seen["epochs"], seen["lr"], seen["optimizer"], seen["lbfgs_iters"]) == (4, 0.02, "adam+lbfgs", 3)
    assert seen["checkpoint_every"] == 7 and seen["description"] == "eigen x"


def test_the_float64_switch_asks_the_memory_guard_and_stays_in_float32_when_refused(monkeypatch, ellipsoid):
    from ggconv import spectral
    from ggconv._memory import training_estimate

    mesh, ops = ellipsoid
    monkeypatch.setattr(spectral, "FLOAT32_FROM_VERTICES", 10)  # auto trains this mesh in float32
    seen = _captured(monkeypatch)
    asked = []

    def guard(estimate, what):
        asked.append((estimate, what))
        if what == "float64 training":
            raise GGConvError("not enough memory")

    monkeypatch.setattr(spectral, "require", guard)
    run = train_spectral(
        mesh.vertices, ops, SpectralConfig(ne=3, epochs=0), sggc_layer("sggc-param"), progress=False
    )
    assert seen["on_stall"](2) is False  # refused: the run stays in float32
    assert asked[-1] == (training_estimate(mesh.n_vertices, 6, 8), "float64 training")
    assert next(seen["model"].parameters()).dtype == torch.float32 and run.float64_from is None


def test_loss_weights_read_float32_vertices_in_float64_and_a_flat_coordinate_as_zero(ellipsoid):
    mesh, ops = ellipsoid
    v = mesh.vertices.astype(np.float32)
    for scale in ("mesh", "residual"):
        config = SpectralConfig(ne=3, loss_scale=scale)
        assert loss_weights(v, ops, config) == loss_weights(v.astype(np.float64), ops, config)
    flat = mesh.vertices.copy()
    flat[:, 2] = 0.0  # a zero column: its unit version is zero, not 0/0
    gamma1, gamma2 = loss_weights(flat, ops, SpectralConfig(ne=3, loss_scale="residual"))
    assert np.isfinite(gamma1) and np.isfinite(gamma2)


def test_basis_metrics_are_er_eor_sr_and_the_sorted_rayleigh_quotients(ellipsoid):
    mesh, ops = ellipsoid
    basis = np.random.default_rng(0).standard_normal((mesh.n_vertices, 4))
    for mass in (False, True):
        problem = eigenproblem(ops, mass)
        got = basis_metrics(basis, ops, mesh.vertices, mass)
        assert got["ER"] == metrics.er(problem.matrix, basis, problem.mass)
        assert got["EOR"] == metrics.eor(basis, problem.mass)
        recon = metrics.reconstruct(basis, mesh.vertices, problem.mass)
        assert got["SR"] == metrics.sr(mesh.vertices, recon)
        quotients = metrics.rayleigh_quotients(problem.matrix, basis, problem.mass)
        np.testing.assert_array_equal(got["eigenvalues"], np.sort(quotients))
        assert not np.array_equal(quotients, np.sort(quotients)) or mass  # the sort did something
    assert basis_metrics(basis, ops, mesh.vertices)["ER"] == metrics.er(
        ops.laplacian, basis
    )  # L's by default


@pytest.mark.parametrize("mass", [False, True])
def test_the_trace_handed_to_the_loop_is_that_of_the_orthonormal_features(monkeypatch, ellipsoid, mass):
    mesh, ops = ellipsoid
    seen = _captured(monkeypatch)
    config = SpectralConfig(ne=3, epochs=0, loss="trace", layers=2, mass=mass, seed=3, dtype="float64")
    run = train_spectral(mesh.vertices, ops, config, sggc_layer("sggc-solve"), progress=False)
    x0 = network_input(mesh.vertices, ops, config)
    model = seen["model"]
    with torch.no_grad():
        for p, start in zip(model.parameters(), seen["start"], strict=True):
            p.copy_(start)
        h = model.double().features(torch.from_numpy(x0), layer_operator(ops, mass))
    problem = eigenproblem(ops, mass)
    b = None if problem.mass is None else torch.from_numpy(problem.mass)
    x = polar(h, b)  # B-orthonormal features with the mass
    target = (
        SymmetricOperator(problem.matrix, torch.float64, torch.device("cpu"))
        if mass
        else GraphOperator.from_operators(ops, dtype=torch.float64)
    )
    assert float(seen["loss"].detach()) == pytest.approx(float(losses.trace_loss(x, target)[0]), rel=1e-10)
    assert seen["terms"] == {"trace": pytest.approx(float(losses.trace_loss(x, target)[0]), rel=1e-10)}
    # the monitor: ER and EOR of the features' 3 lowest Ritz vectors
    lowest = x @ torch.from_numpy(rayleigh_ritz(x.numpy(), problem.matrix, problem.mass).coefficients[:, :3])
    er = float(losses.eigen_residual_loss(lowest, target, b)) / 3
    assert seen["monitored"]["ER"] == pytest.approx(er, rel=1e-8)
    assert seen["monitored"]["EOR"] == pytest.approx(0.0, abs=1e-20)
    # after training DEC is the selection: the returned basis is those Ritz vectors
    assert basis_metrics(run.basis, ops, mesh.vertices, mass)["EOR"] < 1e-20


def test_select_lowest_sets_dec_to_the_lowest_ritz_vectors_and_leaves_the_rest(ellipsoid):
    from ggconv.nn import GGNN, SolvedSGGC

    mesh, ops = ellipsoid
    torch.manual_seed(0)
    model = GGNN(3, 6, 3, [SolvedSGGC(6)])  # float32, as trained on a large mesh
    encoder = model.encoder.weight.detach().clone()
    config = SpectralConfig(ne=3)
    x0 = network_input(mesh.vertices, ops, config)
    out = select_lowest(model, x0, ops, config)
    assert model.encoder.weight.dtype == torch.float32 and torch.equal(model.encoder.weight, encoder)
    with torch.no_grad():
        h = model.double().features(torch.from_numpy(x0), layer_operator(ops, False)).numpy()
    ritz = rayleigh_ritz(h, ops.laplacian)
    np.testing.assert_allclose(out, h @ ritz.coefficients[:, :3], atol=1e-6)
    np.testing.assert_allclose(
        np.sort(metrics.rayleigh_quotients(ops.laplacian, out)), ritz.values[:3], rtol=1e-6
    )
    assert float(model.decoder.bias.detach().abs().max()) == 0.0

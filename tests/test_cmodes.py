"""Task C: the ADMM baseline for Lp compressed modes, the p-GGC G-GNN and ``ggconv cmodes``."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from helpers import sphere_mesh

from ggconv.baselines.admm import admm_compressed_modes, initial_modes, objective
from ggconv.baselines.admm import gst as gst_np
from ggconv.cli import main
from ggconv.cmodes import support_mask
from ggconv.nn.functional import gst, gst_threshold
from ggconv.operators import build_operators
from ggconv.tasks.cmodes import CModesConfig, compute_cmodes


@pytest.fixture(scope="module")
def small():
    mesh = sphere_mesh(2, jitter=0.1)  # 162 vertices
    return mesh, build_operators(mesh, cache=False)


def _sparsity(x):
    return support_mask(x).mean()


def test_admm_p1_orthonormal_sparse_and_descends(small):
    mesh, ops = small
    ne = 8
    res = admm_compressed_modes(ops.laplacian, ne, 1.0, 3e-2, max_iter=6000)
    gram = res.phi.T @ res.phi
    assert np.abs(gram - np.eye(ne)).max() < 1e-8
    eig = initial_modes(ops.laplacian, ne, np.ones(mesh.n_vertices))
    assert _sparsity(res.phi) < 0.6 * _sparsity(eig)
    assert res.objective_phi < res.objective_start
    assert res.objective < res.objective_start
    assert res.phi_minus_q < 1e-3  # p = 1 converges: Φ is (nearly) its sparse copy
    assert res.converged


def test_admm_smaller_p_is_sparser(small):
    _, ops = small
    ne, s = 8, 3e-2
    one = admm_compressed_modes(ops.laplacian, ne, 1.0, s, max_iter=4000)
    small_p = admm_compressed_modes(ops.laplacian, ne, 0.2, s, max_iter=4000)
    # p < 1 converges too (ρ grows until the supports settle; the iterates' change is tested)
    assert small_p.converged and small_p.phi_minus_q < 1e-5
    assert _sparsity(small_p.q) < 0.5 * _sparsity(one.q)
    assert _sparsity(small_p.phi) == _sparsity(small_p.q)
    assert np.abs(small_p.phi.T @ small_p.phi - np.eye(ne)).max() < 1e-8


def test_admm_mass_orthonormal(small):
    _, ops = small
    res = admm_compressed_modes(ops.stiffness, 6, 1.0, 1e-2, mass=ops.mass, max_iter=500)
    gram = res.phi.T @ (ops.mass[:, None] * res.phi)
    assert np.abs(gram - np.eye(6)).max() < 1e-8


def test_admm_objective_matches_definition(small):
    _, ops = small
    x = initial_modes(ops.laplacian, 4, np.ones(ops.n_vertices))
    expect = np.trace(x.T @ (ops.laplacian @ x)) + 0.3 * np.sum(np.abs(x) ** 0.5)
    assert objective(ops.laplacian, x, 0.3, 0.5) == pytest.approx(expect, rel=1e-12)


@pytest.mark.parametrize("p", [0.1, 0.5, 1.0])
def test_gst_really_zeroes(p):
    z = torch.linspace(-1, 1, 2001, dtype=torch.float64)
    beta = 0.05
    tau = float(gst_threshold(torch.tensor(beta, dtype=torch.float64), p))
    out = gst(z, beta, p)
    below = z.abs() <= tau
    assert below.any() and (~below).any()
    assert torch.all(out[below] == 0)  # exactly zero, not shrunk
    assert torch.all(out[~below] != 0)
    assert torch.all(out[~below].abs() < z[~below].abs())
    # the numpy prox of the ADMM Q-step agrees with the torch GST of the layers
    np.testing.assert_allclose(gst_np(z.numpy(), beta, p), out.numpy(), atol=1e-6)
    # and it minimizes ½(s - z)² + β|s|^p better than 0 and than z itself, on the support
    s, zz = out[~below], z[~below]
    h = 0.5 * (s - zz) ** 2 + beta * s.abs() ** p
    assert torch.all(h <= 0.5 * zz**2 + 1e-12)
    assert torch.all(h <= beta * zz.abs() ** p + 1e-12)


def test_short_pggc_run_of_the_paper_method_lowers_eor_and_loss(small):
    mesh, ops = small
    raw = {"output": "raw", "post_step": "none", "lr": 3e-3}
    cfg = CModesConfig(ne=6, p=0.5, sparsity=1e-2, training={**raw, "epochs": 150})
    start = compute_cmodes(
        mesh, ops, CModesConfig(ne=6, p=0.5, sparsity=1e-2, training={**raw, "epochs": 0}), progress=False
    ).metrics
    res = compute_cmodes(mesh, ops, cfg, progress=False)
    m = res.metrics
    assert m["EOR"]["mean"] < 0.5 * start["EOR"]["mean"]
    hist = m["history"]
    assert hist[-1]["loss"] < hist[0]["loss"]
    assert res.modes.shape == (mesh.n_vertices, 6)
    for key in ("EOR", "ER", "SR", "sparsity", "support_area"):
        assert len(m[key]["per_mode"]) == 6
    assert m["EOR"]["mean"] == pytest.approx(np.mean(m["EOR"]["per_mode"]))


@pytest.mark.parametrize("layer", ["pggc", "pggc-param"])
def test_default_training_gives_orthonormal_modes_and_lowers_the_loss(small, layer, tmp_path):
    from ggconv.training import read_checkpoint

    mesh, ops = small
    training = {"epochs": 100, "lr": 3e-3}
    res = compute_cmodes(
        mesh,
        ops,
        CModesConfig(ne=4, p=0.5, layer=layer, sparsity=1e-2, training=training),
        out_dir=tmp_path,
        progress=False,
    )
    m = res.metrics
    assert m["iterations"] == 100
    # the network trained has the layer asked for: Prop. 5.3's Θ or Prop. 5.4's (w, W2)
    state = read_checkpoint(tmp_path)["model"]
    learned = {k.split(".", 2)[2] for k in state if k.startswith("layers.0.")}
    assert learned == ({"theta"} if layer == "pggc" else {"log_w1", "w2"})
    # orthonormal modes (the orthonormal output, folded into DEC), measured here on the modes
    np.testing.assert_allclose(res.modes.T @ res.modes, np.eye(4), atol=1e-10)
    # training lowered (59) and, with it, the eigen-residual ER (57) of the modes against those
    # of the same network untrained
    hist = m["history"]
    assert hist[-1]["loss"] < hist[0]["loss"]
    start = compute_cmodes(
        mesh,
        ops,
        CModesConfig(ne=4, p=0.5, layer=layer, sparsity=1e-2, training={**training, "epochs": 0}),
        progress=False,
    )
    assert _eigen_residual(ops.laplacian, res.modes) < _eigen_residual(ops.laplacian, start.modes)


def _eigen_residual(lap, x):
    """ER (57) of unit columns: the mean of ||L x_j - (x_jᵀ L x_j) x_j||²."""
    lx = lap @ x
    return float(np.mean(np.sum((lx - x * np.sum(x * lx, 0)) ** 2, 0)))


def test_no_decoder_variant_keeps_gst_zeros(small):
    mesh, ops = small
    kw = dict(ne=6, p=0.5, sparsity=3e-2, training={"epochs": 30, "output": "raw", "post_step": "none"})
    paper = compute_cmodes(mesh, ops, CModesConfig(**kw), progress=False)
    variant = compute_cmodes(mesh, ops, CModesConfig(**kw, decoder=False), progress=False)
    # DEC's mixing and bias fill GST's zeros in; without it they are exact zeros
    assert np.mean(paper.modes == 0) < 0.01
    assert np.mean(variant.modes == 0) > 0.3
    assert variant.metrics["sparsity"]["mean"] < paper.metrics["sparsity"]["mean"]
    assert variant.metrics["config"]["decoder"] is False
    zero = int(np.sum(~np.any(variant.modes != 0, axis=0)))
    assert variant.metrics["zero_modes"] == zero


def test_ggnn_without_decoder_needs_equal_widths():
    from ggconv.errors import GGConvError
    from ggconv.nn import GGNN, PGGC

    with pytest.raises(GGConvError, match="without DEC"):
        GGNN(3, 8, 4, [PGGC(8)], decoder=False)


def test_cli_admm_writes_outputs(tmp_path, capsys):
    out = tmp_path / "cm"
    rc = main(
        [
            "cmodes",
            "builtin:blob",
            "--ne",
            "6",
            "--p",
            "1",
            "--method",
            "admm",
            "--max-iter",
            "300",
            "--sparsity",
            "1e-2",
            "--out",
            str(out),
            "--quiet",
            "--no-pictures",
        ]
    )
    assert rc == 0
    assert str(out) in capsys.readouterr().out
    modes = np.load(out / "modes.npy")
    m = json.loads((out / "metrics.json").read_text())
    assert modes.shape[1] == 6
    for key in ("EOR", "ER", "SR", "sparsity", "support_area"):
        assert set(m[key]) >= {"mean", "per_mode"}
    assert {"iterations", "seconds", "phi_minus_q"} <= set(m)
    assert (out / "modes.ply").stat().st_size > 0


def test_cli_ggnn_writes_orthonormal_modes(tmp_path, capsys):
    out = tmp_path / "cm"
    rc = main(
        [
            "cmodes",
            "builtin:sphere",
            "--ne",
            "4",
            "--p",
            "0.5",
            "--epochs",
            "3",
            "--out",
            str(out),
            "--quiet",
            "--no-pictures",
        ]
    )
    assert rc == 0
    modes = np.load(out / "modes.npy")
    assert modes.shape == (642, 4)
    np.testing.assert_allclose(modes.T @ modes, np.eye(4), atol=1e-10)  # orthonormal, as EOR reports
    assert json.loads((out / "metrics.json").read_text())["EOR"]["mean"] < 1e-20


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["--ne", "4", "--p", "0"], "--p"),
        (["--ne", "4", "--p", "1.5"], "--p"),
        (["--ne", "4", "--p", "-0.5", "--method", "admm"], "--p"),
        (["--ne", "100000", "--p", "0.5"], "exceeds"),
        (["--ne", "100000", "--p", "0.5", "--method", "admm"], "exceeds"),
        (["--ne", "0", "--p", "0.5"], "--ne"),
        (["--ne", "4", "--p", "0.5", "--sparsity", "-1"], "--sparsity"),
        (["--ne", "4", "--p", "0.5", "--method", "admm", "--no-decoder"], "--no-decoder"),
    ],
)
def test_cli_bad_options(argv, needle, tmp_path, capsys):
    rc = main(["cmodes", "builtin:blob", *argv, "--out", str(tmp_path / "o"), "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert len(err) == 1 and err[0].startswith("error:") and needle in err[0]


def test_localization_keeps_span_and_orthonormality_and_sparsifies(small):
    from ggconv.baselines.admm import initial_modes, lp_norm_p
    from ggconv.cmodes import localize_modes

    mesh, ops = small
    x = initial_modes(ops.laplacian, 8, np.ones(mesh.n_vertices))
    step = localize_modes(x, 0.5, 1e-2, max_iter=3000)
    y = x @ step.rotation
    np.testing.assert_allclose(step.rotation.T @ step.rotation, np.eye(8), atol=1e-10)
    np.testing.assert_allclose(y.T @ y, np.eye(8), atol=1e-10)
    # same span: the projection onto it is unchanged, so SR (27) is too
    np.testing.assert_allclose(y @ y.T, x @ x.T, atol=1e-10)
    assert lp_norm_p(y, 0.5) < 0.9 * lp_norm_p(x, 0.5)
    assert support_mask(y).mean() < support_mask(x).mean()


def test_default_ggnn_modes_are_localized_orthonormal_and_folded(small):
    mesh, ops = small
    res = compute_cmodes(
        mesh, ops, CModesConfig(ne=6, p=0.5, training={"epochs": 100, "lr": 3e-3}), progress=False
    )
    dense = compute_cmodes(
        mesh,
        ops,
        CModesConfig(ne=6, p=0.5, localize=False, training={"epochs": 100, "lr": 3e-3}),
        progress=False,
    )
    m = res.metrics
    assert m["EOR"]["mean"] < 1e-12 and "localization" in m
    assert m["SR"]["mean"] == pytest.approx(dense.metrics["SR"]["mean"], rel=1e-6)  # the span is kept
    assert m["sparsity"]["mean"] < dense.metrics["sparsity"]["mean"]

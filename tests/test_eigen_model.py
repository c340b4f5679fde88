"""A G-GNN trained once for the lowest eigenpairs of any mesh (ggconv.eigen_model, ``ggconv
eigen-train``, ``ggconv eigen --model``; docs/paper.md#pretrained)."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import scipy.linalg
import torch
from helpers import run_cli

from ggconv.eigen_model import (
    DEFAULT_MODEL,
    build_network,
    load_pretrained,
    multi_mesh_loss,
    predict,
    refine,
    save_pretrained,
    span_loss,
    train_pretrained,
    training_mesh,
)
from ggconv.errors import GGConvError
from ggconv.mesh import make_blob, make_sphere, make_torus
from ggconv.operators import build_operators
from ggconv.serialization import StateFileError
from ggconv.spectral_config import PretrainedConfig


@pytest.fixture(scope="module")
def trained():
    config = PretrainedConfig(ne=9, epochs=3)
    meshes = []
    for mesh in (make_blob(2), make_torus(24, 12)):
        meshes.append(training_mesh(mesh.name, mesh.vertices, build_operators(mesh, cache=False), config))
    model, result = train_pretrained(meshes, config, progress=False)
    return model, config, result, meshes


@pytest.fixture(scope="module")
def sphere():
    mesh = make_sphere(3)  # 642 vertices, never trained on
    ops = build_operators(mesh, cache=False)
    values, vectors = scipy.linalg.eigh(ops.laplacian.toarray())
    return mesh, ops, values, vectors


def test_training_lowers_the_multi_mesh_trace(trained):
    model, config, result, meshes = trained
    with torch.no_grad():
        before = float(multi_mesh_loss(build_network(config), meshes)[0])
        after = float(multi_mesh_loss(model, meshes)[0])
    assert result.epochs == 3 and after < before
    assert result.history[-1]["loss"] == pytest.approx(after)


def test_transfers_to_an_unseen_sphere(trained, sphere):
    # eigenvalue groups of sizes 1, 3, 5 (spherical harmonics): Ne = 9 closes a group
    model, config, _, _ = trained
    mesh, ops, values, vectors = sphere
    mine, basis = predict(model, config, mesh.vertices, ops)
    assert np.allclose(basis.T @ basis, np.eye(9), atol=1e-10)
    assert span_loss(basis, vectors[:, :9]) < 1e-4
    ritz = np.sort(np.einsum("ij,ij->j", basis, ops.laplacian @ basis))
    assert np.max(np.abs(ritz[1:] - values[1:9]) / values[1:9]) < 1e-3
    # the network with this mesh's DEC gives the same basis
    from ggconv.torch_operators import GraphOperator

    x0 = torch.from_numpy(np.sqrt(ops.degrees / ops.degrees.mean())[:, None] * mesh.vertices)
    with torch.no_grad():
        out = mine(x0, GraphOperator.from_operators(ops, dtype=torch.float64)).numpy()
    assert np.allclose(out, basis, atol=1e-10)
    assert model.decoder.weight.shape == (9, 18)  # the model itself is unchanged


def test_refine_reaches_the_eigenvalues(trained, sphere):
    model, config, _, _ = trained
    mesh, ops, values, _ = sphere
    _, basis = predict(model, config, mesh.vertices, ops)
    refined = refine(basis, ops.laplacian, None, 9, 30)
    assert 1 <= refined.iterations <= 30
    assert np.max(np.abs(refined.values[1:] - values[1:9]) / values[1:9]) < 1e-8
    with pytest.raises(GGConvError, match="at least 1"):
        refine(basis, ops.laplacian, None, 9, 0)
    with pytest.raises(GGConvError, match="cannot give"):
        refine(basis[:, :3], ops.laplacian, None, 9, 5)


def test_span_loss_bounds():
    q, _ = np.linalg.qr(np.random.default_rng(0).standard_normal((50, 6)))
    assert span_loss(q[:, :3], q[:, :3]) == pytest.approx(0.0, abs=1e-12)
    assert span_loss(q[:, :3], q[:, 3:]) == pytest.approx(1.0, abs=1e-12)


def test_model_file_round_trip_and_refusals(trained, tmp_path):
    model, config, _, _ = trained
    path = save_pretrained(tmp_path / "m.safetensors", model, config, {"meshes": ["a"]})
    loaded, loaded_config, record = load_pretrained(path)
    assert loaded_config == config and record == {"meshes": ["a"]}
    for key, value in model.state_dict().items():
        assert torch.equal(loaded.state_dict()[key], value)
    pickled = tmp_path / "p.safetensors"
    torch.save(model.state_dict(), pickled)
    with pytest.raises(StateFileError, match="pickle"):
        load_pretrained(pickled)
    damaged = tmp_path / "d.safetensors"
    damaged.write_bytes(path.read_bytes()[:-7])
    with pytest.raises(StateFileError):
        load_pretrained(damaged)


def test_shipped_model_loads_safely_and_transfers(sphere):
    model, config, record = load_pretrained("default")
    assert DEFAULT_MODEL.is_file() and record["commit"] and record["command"]
    assert "sphere" not in " ".join(map(str, record["meshes"]))
    mesh, ops, _, vectors = sphere
    _, basis = predict(model, config, mesh.vertices, ops)
    # the first 9 eigenvectors (complete groups 1 + 3 + 5) lie in the model's span of 15
    assert 1.0 - np.linalg.norm(vectors[:, :9].T @ basis) ** 2 / 9 < 1e-4


def test_config_validation():
    for bad in ({"ne": 0}, {"layers": 0}, {"epochs": -1}, {"lam": 0.0}, {"width_factor": 0}):
        with pytest.raises(GGConvError):
            PretrainedConfig(**bad).validate()
    assert build_network(PretrainedConfig(ne=4, layers=2)).decoder.weight.shape == (4, 8)
    tiny = make_blob(0)  # fewer vertices than the default model's 30 features
    with pytest.raises(GGConvError, match="fewer than the model's n_f = 30"):
        training_mesh("tiny", tiny.vertices, build_operators(tiny, cache=False), PretrainedConfig())


def test_cli_train_then_apply(tmp_path):
    model = tmp_path / "m.safetensors"
    done = run_cli(
        "eigen-train",
        "builtin:blob",
        "builtin:torus",
        "--model",
        str(model),
        "--ne",
        "6",
        "--epochs",
        "2",
        "--quiet",
    )
    assert done.returncode == 0, done.stderr
    record = json.loads(model.with_suffix(".json").read_text())
    assert record["epochs"] == 2 and record["meshes"] == ["builtin:blob", "builtin:torus"]
    assert not (tmp_path / "m-checkpoint.safetensors").exists()
    out = tmp_path / "run"
    applied = run_cli(
        "eigen",
        "builtin:sphere",
        "--model",
        str(model),
        "--ne",
        "6",
        "--refine",
        "3",
        "--out",
        str(out),
        "--quiet",
        "--no-pictures",
    )
    assert applied.returncode == 0, applied.stderr
    assert "nearest eigenvalues" in applied.stdout and "LOBPCG" in applied.stdout
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["epochs"] == 0 and metrics["refine"]["iterations"] >= 1
    assert metrics["span_loss"] is not None and metrics["pretrained"]["model"] == str(model)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--model", "nope.safetensors"], "no such file"),
        (["--model", "default", "--ne", "7"], "the model gives Ne = 15"),
        (["--refine", "0"], "--refine must be at least 1"),
    ],
)
def test_cli_refusals(tmp_path, args, message):
    done = run_cli("eigen", "builtin:sphere", *args, "--out", str(tmp_path / "o"), "--quiet")
    assert done.returncode == 2 and done.stderr.startswith("error:") and message in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize(
    "config",
    [
        {"ne": "15"},  # a string
        {"ne": True},  # a bool is no count
        {"surprise": 1},  # an option this version does not know
        {"ne": 10**6, "width_factor": 10**4},  # a network of 10^16 weights
    ],
)
def test_a_forged_model_file_is_refused_in_words(trained, tmp_path, config):
    from ggconv.serialization import save_state

    model, good, _, _ = trained
    options = {**dataclasses.asdict(good), **config}
    path = save_state(
        tmp_path / "f.safetensors", {"state_dict": model.state_dict(), "config": options}, "eigen-pretrained"
    )
    with pytest.raises(GGConvError):
        load_pretrained(path)

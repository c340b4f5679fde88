"""The learned normal filter (ggconv.denoise.learned): its layers descend their energies, a few
training steps on a noisy sphere help on a cube it never saw, the Noise2Noise loss reads no clean
positions, and the shipped model loads safely and reproduces its record."""

from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import pytest
import torch
import trimesh

from ggconv import metrics
from ggconv.denoise import learned
from ggconv.denoise.learned import (
    DEFAULT_MODEL,
    FilterTrainConfig,
    LearnedFilterConfig,
    LearnedNormalFilter,
    MeshStructure,
    apply_learned_filter,
    eggc_energy,
    eggc_step,
    load_filter,
    mesh_features,
    normalized_dual_weights,
    save_filter,
    train_learned_filter,
)
from ggconv.denoise.noise import noise_mesh
from ggconv.errors import GGConvError
from ggconv.mesh import load_mesh
from ggconv.mesh.geometry import face_normals
from ggconv.mesh.shapes import make_sphere

SMALL = LearnedFilterConfig(
    rounds=3, K=3, vertex_iterations=5, range_rounds=3, range_grad=1, curved_rounds=2, finish_max_pairs=20
)


def cube(subdivisions: int = 3):
    box = trimesh.creation.box()
    for _ in range(subdivisions):
        box = box.subdivide()
    return load_mesh(box)


def test_round_descends_its_energy_with_per_face_fidelity():
    mesh = load_mesh("builtin:sphere")
    noisy = noise_mesh(mesh, 0.5, seed=3)
    s = MeshStructure(mesh.triangles, mesh.n_vertices)
    y = torch.from_numpy(face_normals(noisy, mesh.triangles))
    rng = np.random.default_rng(0)
    w = normalized_dual_weights(torch.from_numpy(rng.uniform(0.2, 2.0, len(s.pairs))), s.pairs, s.n_faces)
    lam = torch.from_numpy(rng.uniform(0.1, 5.0, (s.n_faces, 1)))
    for p in (1.05, 1.5, 2.0):
        eps = torch.tensor(1e-3)
        n, energies = y.clone(), []
        for _ in range(20):
            energies.append(float(eggc_energy(n, y, w, lam, p, eps, s.pairs)))
            n = eggc_step(n, y, w, lam, p, eps**2, s.pairs)
        assert np.all(np.diff(energies) <= 1e-12 * abs(energies[0])), p
        assert energies[-1] < energies[0]


def test_p2_round_reaches_the_closed_form_minimizer():
    """At p = 2 the energy is quadratic: its minimizer solves (L_w + Λ) n = Λ y."""
    mesh = make_sphere(2)
    s = MeshStructure(mesh.triangles, mesh.n_vertices)
    y = torch.from_numpy(face_normals(noise_mesh(mesh, 0.5, seed=1), mesh.triangles))
    w = normalized_dual_weights(torch.ones(len(s.pairs), dtype=torch.float64), s.pairs, s.n_faces)
    lam = torch.full((s.n_faces, 1), 2.0, dtype=torch.float64)
    n = y.clone()
    for _ in range(400):
        n = eggc_step(n, y, w, lam, 2.0, torch.tensor(0.0, dtype=torch.float64), s.pairs)
    i, j = s.pairs[:, 0].numpy(), s.pairs[:, 1].numpy()
    lap = np.zeros((s.n_faces, s.n_faces))
    np.add.at(lap, (i, j), -w.numpy())
    np.add.at(lap, (j, i), -w.numpy())
    lap[np.diag_indices(s.n_faces)] = -lap.sum(1)
    exact = np.linalg.solve(lap + 2.0 * np.eye(s.n_faces), 2.0 * y.numpy())
    assert np.abs(n.numpy() - exact).max() < 1e-8


def test_a_few_steps_on_a_noisy_sphere_lower_mad_on_an_unseen_cube():
    sphere, box = load_mesh("builtin:sphere"), cube()
    trained = train_learned_filter(
        [sphere], SMALL, FilterTrainConfig(steps=12, lr=0.05, seed=0), progress=False
    )["model"]
    noisy = noise_mesh(box, 0.4, seed=7)
    untrained = apply_learned_filter(LearnedNormalFilter(SMALL), noisy, box.triangles)
    result = apply_learned_filter(trained, noisy, box.triangles)
    before = metrics.mad(noisy, box.vertices, box.triangles)
    after = metrics.mad(result, box.vertices, box.triangles)
    assert after < 0.5 * before
    assert after < metrics.mad(untrained, box.vertices, box.triangles)


def test_untrained_network_is_the_fixed_rule():
    """At its starting weights the network is ``--eggc-smooth auto``: on a flat box (range stage)
    and a curved blob (the whiteness-stopped finish) MAD within 0.05° of the fixed filter's."""
    from ggconv.denoise.normal_filter import NormalFilterConfig, filter_normals_eggc

    for name in ("builtin:box", "builtin:blob"):
        mesh = load_mesh(name)
        noisy = noise_mesh(mesh, 0.3, seed=2)
        ours = apply_learned_filter(LearnedNormalFilter(), noisy, mesh.triangles)
        fixed = filter_normals_eggc(noisy, mesh.triangles, NormalFilterConfig())
        difference = metrics.mad(ours, mesh.vertices, mesh.triangles) - metrics.mad(
            fixed, mesh.vertices, mesh.triangles
        )
        assert abs(difference) < 0.05, name


def test_every_round_learns_through_an_open_range_stage():
    """The range stage's untracked repeats pass the gradient on: the first round still gets one."""
    box = cube(2)
    noisy = noise_mesh(box, 0.3, seed=1)
    s = MeshStructure(box.triangles, box.n_vertices)
    g, phi = mesh_features(noisy, box.triangles, s)
    model = LearnedNormalFilter(SMALL)
    assert float(model.round_parameters(torch.from_numpy(g))["gate"]) > learned.GATE_OFF
    out = model(torch.from_numpy(noisy), s, torch.from_numpy(g), torch.from_numpy(phi))
    learned.mean_angle(out, torch.from_numpy(box.vertices), s.triangles).backward()
    assert model.beta.grad[0].abs().sum() > 0 and model.alpha.grad[0].abs().sum() > 0
    with torch.no_grad():  # and the untracked repeats' values are those of the tracked ones
        tracked = LearnedNormalFilter(SMALL)
        tracked.config = LearnedFilterConfig(**{**vars(SMALL), "range_grad": SMALL.range_rounds})
        x = torch.from_numpy(noisy)
        same = tracked(x, s, torch.from_numpy(g), torch.from_numpy(phi))
        assert torch.equal(model(x, s, torch.from_numpy(g), torch.from_numpy(phi)), same)


def test_noise2noise_loss_reads_no_clean_position(monkeypatch):
    """With target "noisy" the clean positions only make the copies: NaN ones change nothing."""
    mesh = load_mesh("builtin:sphere")
    copies = [noise_mesh(mesh, 0.3, seed=i) for i in range(6)]  # 3 steps x (input, target)

    def train(source):
        served = iter(copies)
        monkeypatch.setattr(learned, "add_noise", lambda *args: next(served))
        config = FilterTrainConfig(steps=3, seed=0)
        return train_learned_filter([source], SMALL, config, progress=False)["model"].state_dict()

    first = train(mesh)
    broken = SimpleNamespace(
        name=mesh.name,
        is_point_cloud=False,
        vertices=np.full_like(mesh.vertices, np.nan),
        triangles=mesh.triangles,
        n_vertices=mesh.n_vertices,
    )
    second = train(broken)
    for name in first:
        assert torch.equal(first[name], second[name]), name


def test_model_file_round_trip_and_refusals(tmp_path):
    model = LearnedNormalFilter(SMALL)
    with torch.no_grad():
        model.beta += 0.25
    path = save_filter(tmp_path / "f.safetensors", model, {"meshes": ["builtin:sphere"]})
    again, record = load_filter(path)
    assert record == {"meshes": ["builtin:sphere"]}
    for name, value in model.state_dict().items():
        assert torch.equal(value, again.state_dict()[name])
    with pytest.raises(GGConvError, match="no such model file"):
        load_filter(tmp_path / "missing.safetensors")
    bad = tmp_path / "bad.safetensors"
    bad.write_bytes(path.read_bytes()[:-7])
    with pytest.raises(GGConvError, match="damaged"):
        load_filter(bad)


def test_features_read_the_noisy_mesh_only():
    mesh = load_mesh("builtin:blob")
    s = MeshStructure(mesh.triangles, mesh.n_vertices)
    g, phi = mesh_features(noise_mesh(mesh, 0.3, seed=0), mesh.triangles, s)
    g0, _ = mesh_features(mesh.vertices, mesh.triangles, s)
    assert g.shape == (3,) and phi.shape == (mesh.n_triangles, 2)
    assert g[1] > g0[1] + 0.1  # the noise level estimate sees the noise
    assert np.all(np.isfinite(phi))


@pytest.mark.skipif(not DEFAULT_MODEL.exists(), reason="no shipped model")
def test_shipped_model_loads_safely_and_reproduces_its_record(shared_meshes):
    model, record = load_filter("default")
    check = record["check"]
    folder = shared_meshes / "denoise" / check["folder"]
    noisy = load_mesh(folder / "noisy.obj")
    from ggconv.tasks.denoise import load_reference

    clean, _ = load_reference(noisy, folder / "clean.obj")
    mad = metrics.mad(apply_learned_filter(model, noisy.vertices, noisy.triangles), clean, noisy.triangles)
    assert abs(mad - check["MAD"]) < 0.01
    assert json.loads(DEFAULT_MODEL.with_suffix(".json").read_text())["check"] == check


def test_denoise_train_and_denoise_on_the_command_line(tmp_path, capsys):
    from ggconv.cli import main

    model = tmp_path / "filter.safetensors"
    argv = [
        "denoise-train",
        "builtin:sphere",
        "--steps",
        "2",
        "--model",
        str(model),
        "--quiet",
    ]
    assert main(argv) == 0
    record = json.loads(model.with_suffix(".json").read_text())
    assert record["method"] == "learned" and record["steps"] == 2 and record["train"]["target"] == "noisy"
    assert [t["mesh"] for t in record["test"]] == ["sphere"]
    assert not (tmp_path / "filter-checkpoint.safetensors").exists()
    noisy = tmp_path / "noisy.obj"
    assert main(["noise", "builtin:box", "--level", "0.3", "--out", str(noisy)]) == 0
    out = tmp_path / "den"
    argv = ["denoise", str(noisy), "--method", "learned", "--model", str(model), "--clean", "builtin:box"]
    assert main([*argv, "--out", str(out), "--no-pictures"]) == 0
    metrics_json = json.loads((out / "metrics.json").read_text())
    assert metrics_json["method"] == "learned" and metrics_json["model"] == str(model)
    assert metrics_json["MAD"] < metrics_json["MAD_noisy"]
    capsys.readouterr()


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--steps", "0"], "--steps must be >= 1"),
        (["--method", "learned", "--copies", "3"], "--copies apply to --method ggnn only"),
        (["--method", "ggnn", "--steps", "3"], "apply to --method learned only"),
        (["--levels", "0.5:0.1"], "LO <= HI"),
        (["--impulsive", "2"], "--impulsive must be in [0, 1]"),
    ],
)
def test_denoise_train_refuses_impossible_options(tmp_path, capsys, argv, message):
    from ggconv.cli import main

    model = tmp_path / "m.safetensors"
    assert main(["denoise-train", "builtin:sphere", *argv, "--model", str(model), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error:") and message in err[0], err
    assert not model.exists()


def test_training_resumes_bit_for_bit(tmp_path):
    sphere = load_mesh("builtin:sphere")

    def run(steps, resume=False):
        config = FilterTrainConfig(steps=steps, seed=3, impulsive=0.5)
        out = train_learned_filter([sphere], SMALL, config, out_dir=tmp_path, resume=resume, progress=False)
        return out["model"].state_dict()

    whole = run(4)
    (tmp_path / "checkpoint.safetensors").unlink()
    run(2)
    resumed = run(4, resume=True)
    for name in whole:
        assert torch.equal(whole[name], resumed[name]), name

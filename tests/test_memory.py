"""Memory stated up front (ggconv._memory): sizes, the limit, and refusals before allocating."""

from __future__ import annotations

import os

import pytest

from ggconv import _memory
from ggconv.errors import GGConvError
from ggconv.mesh import load_mesh, make_sphere, write_obj
from ggconv.operators import build_operators


@pytest.mark.parametrize(
    "text, expected",
    [("8G", 8 * 2**30), ("512MiB", 512 * 2**20), ("1.5 GB", 3 * 2**29), ("4096", 4096), ("2t", 2 * 2**40)],
)
def test_sizes_parse_in_units_of_1024(text, expected):
    assert _memory.parse_size(text) == expected


@pytest.mark.parametrize("text", ["lots", "-1G", "0", "8X", ""])
def test_a_bad_size_is_refused_in_words(text):
    with pytest.raises(GGConvError, match="--max-memory"):
        _memory.parse_size(text)


def test_the_limit_is_the_setting_or_what_the_system_reports(monkeypatch):
    monkeypatch.setenv("GGCONV_MAX_MEMORY", "3G")
    assert _memory.available_bytes() == 3 * 2**30
    monkeypatch.delenv("GGCONV_MAX_MEMORY")
    reported = _memory.available_bytes()
    assert reported is None or reported > 2**26


def test_each_stage_is_refused_before_it_allocates_when_the_estimate_exceeds_the_limit(tmp_path, monkeypatch):
    mesh = make_sphere(3)
    path = write_obj(tmp_path / "sphere.obj", mesh.vertices, mesh.triangles)
    monkeypatch.setenv("GGCONV_MAX_MEMORY", "1M")
    with pytest.raises(
        GGConvError, match=r"loading .*sphere.obj .*needed \(estimated\), more than the 1 MiB"
    ):
        load_mesh(path)
    with pytest.raises(GGConvError, match="the operators of 642 vertices: about 402 MiB needed"):
        build_operators(mesh, cache=False)
    monkeypatch.setenv("GGCONV_MAX_MEMORY", "8G")
    assert build_operators(mesh, cache=False).n_vertices == 642
    # the training estimate grows with the vertices and the feature width
    assert (
        _memory.training_estimate(10**6, 30)
        > _memory.training_estimate(10**6, 10)
        > _memory.operator_estimate(10**6)
    )
    # float32 halves the training's share, not the operators'
    ops = _memory.operator_estimate(10**6)
    assert _memory.training_estimate(10**6, 30, 4) - ops == pytest.approx(
        (_memory.training_estimate(10**6, 30) - ops) / 2
    )


def test_max_memory_holds_for_one_command(capsys):
    from ggconv.cli import main

    before = os.environ.get("GGCONV_MAX_MEMORY")
    assert main(["--max-memory", "10M", "info", "builtin:sphere", "--no-cache"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: the operators of") and "10 MiB available" in err[0]
    assert os.environ.get("GGCONV_MAX_MEMORY") == before
    assert main(["--max-memory", "lots", "info", "builtin:sphere"]) == 2


def test_the_lanczos_factorization_is_refused_before_it_allocates(monkeypatch):
    from ggconv.baselines.lanczos import ShiftInvert, lanczos_eigenpairs

    mesh_ops = build_operators(make_sphere(5), cache=False)  # 10,242 vertices: the eigsh path
    pairs = lanczos_eigenpairs(mesh_ops.laplacian, 4, mesh_ops.mass)
    # the estimate bounds the fill it follows (LU nonzeros per vertex at LU_BYTES_PER_ENTRY each)
    assert (
        _memory.factorization_estimate(10_242) - _memory.BASE_BYTES
        >= _memory.LU_BYTES_PER_ENTRY * pairs.solver.factor_entries
    )
    assert _memory.factorization_estimate(2 * 10**6) / _memory.factorization_estimate(10**6) > 2
    monkeypatch.setenv("GGCONV_MAX_MEMORY", "100M")
    with pytest.raises(
        GGConvError, match="the Lanczos baseline's factorization of 10,242 vertices: about .* needed"
    ):
        ShiftInvert(mesh_ops.laplacian, mesh_ops.mass)

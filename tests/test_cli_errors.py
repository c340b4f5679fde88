"""Bad mesh files through the CLI: exit status 2 and exactly one ``error:`` line, no traceback.

Each case runs ``ggconv info FILE`` (in this process: an exception that escaped the command would
fail the test as a traceback would); the files come from ``build_bad_mesh_files`` in conftest.py.
``benchmarks/robustness/fuzz_inputs.py`` runs mutated files in processes of their own, under time and memory
limits.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from helpers import run_cli

SRC = Path(__file__).resolve().parents[1] / "src"


def test_cli_refuses_bad_meshes_with_one_error_line(bad_mesh_files_session):
    failures = []
    for name, path in bad_mesh_files_session.items():
        result = run_cli("info", path)
        lines = result.stderr.splitlines()
        if result.returncode != 2:
            failures.append(f"{name}: exit status {result.returncode}, stderr {result.stderr[-300:]!r}")
        elif len(lines) != 1 or not lines[0].startswith("error:") or "Traceback" in result.stderr:
            failures.append(f"{name}: stderr is not one 'error:' line: {result.stderr[-300:]!r}")
    assert not failures, "\n".join(failures)


@pytest.mark.parametrize(
    "argv",
    [
        ["eigen", "builtin:sphere", "--epochs", "5", "--out", "{file}"],
        ["eigen", "builtin:sphere", "--epochs", "5", "--out", "{file}/sub"],
        ["reconstruct", "builtin:sphere", "--epochs", "5", "--out", "{file}"],
        ["cmodes", "builtin:sphere", "--ne", "4", "--p", "1", "--out", "{file}"],
        ["denoise", "builtin:sphere", "--out", "{file}"],
        ["render", "builtin:sphere", "--out", "{file}/picture.png"],
        ["render", "builtin:sphere", "--out", "{folder}"],
        ["noise", "builtin:sphere", "--level", "0.2", "--out", "{file}/noisy.obj"],
        ["denoise-train", "builtin:sphere", "--model", "{file}/model.safetensors"],
        ["batch", "eigen", "builtin:sphere", "--out", "{file}"],
        ["eigen", "builtin:sphere", "--resume", "{folder}/no-such-run"],
    ],
)
def test_an_output_that_cannot_be_written_fails_before_any_work(tmp_path, capsys, argv):
    from ggconv.cli import main

    (tmp_path / "a-file").write_text("not a folder")
    argv = [a.format(file=tmp_path / "a-file", folder=tmp_path) for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err.splitlines()
    assert (
        len(err) == 1
        and err[0].startswith("error: ")
        and ("cannot write to" in err[0] or "nothing to resume" in err[0])
    )
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a-file"]


def test_a_folder_with_an_earlier_run_needs_overwrite_or_resume(tmp_path, capsys):
    from ggconv.cli import main

    out = tmp_path / "run"
    argv = ["denoise", "builtin:sphere", "--method", "taubin", "--no-pictures", "--out", str(out)]
    assert main(argv) == 0
    before = (out / "metrics.json").read_bytes()
    capsys.readouterr()
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and "--overwrite" in err[0]
    assert (out / "metrics.json").read_bytes() == before
    (out / "checkpoint.safetensors").write_bytes(b"an earlier run's checkpoint")
    assert main(argv + ["--overwrite"]) == 0
    assert not (out / "checkpoint.safetensors").exists()  # a later --resume cannot continue the replaced run


@pytest.mark.parametrize(
    "flag, value", [("--lr", "inf"), ("--gamma1", "nan"), ("--lam", "-inf"), ("--lr", "fast")]
)
def test_real_valued_options_must_be_finite_numbers(capsys, flag, value):
    from ggconv.cli import main

    assert main(["eigen", "builtin:sphere", f"{flag}={value}"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"error: argument {flag}: must be a")


def test_help_loads_no_torch():
    """Building the parser (every command's, at once) reads option defaults only: ``--help`` must
    not wait for torch. The command re-executes itself, so the import log is asked for by the
    environment, which the new process keeps."""
    import os
    import subprocess
    import sys

    env = dict(os.environ, PYTHONPROFILEIMPORTTIME="1")
    command = [sys.executable, "-m", "ggconv", "denoise", "--help"]
    proc = subprocess.run(command, env=env, capture_output=True, text=True, check=True)
    loaded = {line.rsplit("|", 1)[-1].strip() for line in proc.stderr.splitlines() if "|" in line}
    assert "ggconv.cli.commands" in loaded  # the log is there
    assert "torch" not in loaded


@pytest.mark.parametrize("checkpoint", ["checkpoint.safetensors", "field-checkpoint.safetensors"])
def test_an_interrupted_run_s_checkpoint_marks_its_folder_and_overwrite_removes_it(tmp_path, checkpoint):
    """A run stopped before its metrics leaves only its checkpoint: a new run there is refused, and
    --overwrite drops the checkpoint so that no later --resume continues the old run."""
    from ggconv.errors import GGConvError
    from ggconv.tasks._output import output_dir

    (tmp_path / checkpoint).write_bytes(b"x")
    with pytest.raises(GGConvError, match="holds the outputs of an earlier run"):
        output_dir(tmp_path, "field", "mesh")
    assert output_dir(tmp_path, "field", "mesh", overwrite=True) == tmp_path
    assert not (tmp_path / checkpoint).exists()


@pytest.mark.parametrize(
    ("argv", "refusal"),
    [
        (["denoise", "--out", "out"], "a point cloud; denoising needs a mesh with faces"),
        (["denoise-train", "--model", "m.safetensors"], "a point cloud; denoising needs a mesh with faces"),
        (
            ["cmodes", "--method", "admm", "--ne", "3", "--p", "1", "--out", "out"],
            "cmodes needs a surface mesh, not a point cloud",
        ),
    ],
)
def test_commands_that_need_faces_refuse_a_point_cloud_in_words(tmp_path, argv, refusal):
    import numpy as np

    cloud = tmp_path / "cloud.obj"
    points = np.random.default_rng(0).standard_normal((60, 3))
    cloud.write_text("".join(f"v {x} {y} {z}\n" for x, y, z in points))
    command, *options = argv
    proc = run_cli(command, cloud, *options, cwd=tmp_path)
    assert proc.returncode == 2
    assert proc.stderr == f"error: {cloud}: {refusal}\n"
    assert not (tmp_path / "out" / "metrics.json").exists() and not (tmp_path / "m.safetensors").exists()

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import trimesh
from helpers import sigint_default

from ggconv.cli import main
from ggconv.cli.batch import expand_inputs, output_names, read_manifest
from ggconv.errors import GGConvError
from ggconv.mesh import load_mesh, write_obj

SHAPES = {
    "sphere": lambda: trimesh.creation.icosphere(3),
    "box": lambda: trimesh.creation.box(),
    "cylinder": lambda: trimesh.creation.cylinder(radius=0.5, height=1.0, sections=24),
    "capsule": lambda: trimesh.creation.capsule(height=1.0, radius=0.4),
}


def _shapes(folder, corrupt=True, subdivide=0):
    folder.mkdir(parents=True, exist_ok=True)
    for name, make in SHAPES.items():
        mesh = make()
        for _ in range(subdivide):
            mesh = mesh.subdivide()
        write_obj(folder / f"{name}.obj", np.asarray(mesh.vertices), np.asarray(mesh.faces))
    if corrupt:
        (folder / "corrupt.obj").write_text("v 0 0 0\nf 1 2 9\n")
    return folder


def _cli(*args):
    return subprocess.run(
        [sys.executable, "-m", "ggconv", *map(str, args)], capture_output=True, text=True, timeout=300
    )  # a hung batch fails the test instead of stalling the suite


def test_batch_over_a_folder_records_every_mesh_and_survives_a_bad_one(tmp_path):
    shapes = _shapes(tmp_path / "shapes")
    out = tmp_path / "out"
    proc = _cli("batch", "denoise", shapes, "--out", out, "--jobs", "2", "--no-pictures")
    assert proc.returncode == 0, proc.stderr
    assert "warning: 1 of 5 meshes failed" in proc.stderr
    rows = read_manifest(out)
    assert len(rows) == 5
    bad = rows[str(shapes / "corrupt.obj")]
    assert bad["status"] == "error" and "corrupt.obj" in bad["error"]
    for name in SHAPES:
        row = rows[str(shapes / f"{name}.obj")]
        assert row["status"] == "ok" and row["metrics"]["method"] == "eggc-normals"
        assert load_mesh(out / name / "denoised.obj").n_vertices == row["metrics"]["n_vertices"]
    # a rerun skips the meshes done and retries only the failed one
    again = _cli("batch", "denoise", shapes, "--out", out, "--no-pictures")
    assert "4 already done" in again.stdout and again.returncode == 0
    # every mesh failing is exit status 2 with one error line
    only_bad = _cli("batch", "denoise", shapes / "corrupt.obj", "--out", tmp_path / "bad")
    assert only_bad.returncode == 2 and only_bad.stderr.strip().splitlines()[-1].startswith(
        "error: every mesh"
    )


def test_an_interrupted_batch_resumes_to_the_uninterrupted_result(tmp_path):
    shapes = _shapes(tmp_path / "shapes", corrupt=False, subdivide=1)
    whole = tmp_path / "whole"
    assert main(["batch", "denoise", str(shapes), "--out", str(whole), "--no-pictures"]) == 0
    parts = tmp_path / "parts"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "ggconv",
            "batch",
            "denoise",
            str(shapes),
            "--out",
            str(parts),
            "--no-pictures",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
        preexec_fn=sigint_default,
    )
    manifest = parts / "manifest.jsonl"
    deadline = time.time() + 120
    while not (manifest.exists() and manifest.read_text().count("\n") >= 1) and time.time() < deadline:
        time.sleep(0.02)
    os.killpg(proc.pid, signal.SIGINT)  # Ctrl-C after the first mesh
    _, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130 and "interrupted" in stderr
    done_first = len(read_manifest(parts))
    assert 1 <= done_first < len(SHAPES)
    assert main(["batch", "denoise", str(shapes), "--out", str(parts), "--no-pictures"]) == 0
    resumed, reference = read_manifest(parts), read_manifest(whole)
    assert sorted(resumed) == sorted(reference)
    for source, row in reference.items():
        assert resumed[source]["status"] == row["status"] == "ok"
        name = os.path.basename(row["out"])
        a = load_mesh(whole / name / "denoised.obj", normalize=False).vertices
        b = load_mesh(parts / name / "denoised.obj", normalize=False).vertices
        np.testing.assert_array_equal(a, b)


def test_inputs_expand_and_get_distinct_output_names(tmp_path):
    for folder in ("a", "b"):
        _shapes(tmp_path / folder, corrupt=False)
    found = expand_inputs([tmp_path / "a", str(tmp_path / "b" / "s*.obj")])
    assert [p.name for p in found] == ["box.obj", "capsule.obj", "cylinder.obj", "sphere.obj", "sphere.obj"]
    assert output_names(found) == ["box", "capsule", "cylinder", "a-sphere", "b-sphere"]
    with pytest.raises(GGConvError, match="matches no file"):
        expand_inputs([str(tmp_path / "none*.obj")])


def test_batch_refuses_bad_options(tmp_path):
    shapes = _shapes(tmp_path / "shapes", corrupt=False)
    for args in (
        ["batch", "denoise", str(shapes)],  # no --out
        ["batch", "info", str(shapes), "--out", str(tmp_path / "o")],  # not a batch command
        ["batch", "denoise", str(shapes), "--out", str(tmp_path / "o"), "--jobs", "0"],
        ["batch", "denoise", str(tmp_path / "empty"), "--out", str(tmp_path / "o")],
    ):
        (tmp_path / "empty").mkdir(exist_ok=True)
        assert main(args) == 2, args
    assert not (tmp_path / "o" / "manifest.jsonl").exists()


def test_the_dask_path_gives_the_local_paths_results(tmp_path):
    distributed = pytest.importorskip("distributed")
    shapes = _shapes(tmp_path / "shapes")
    local, remote = tmp_path / "local", tmp_path / "dask"
    assert main(["batch", "denoise", str(shapes), "--out", str(local), "--no-pictures"]) == 0
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        assert (
            main(
                [
                    "batch",
                    "denoise",
                    str(shapes),
                    "--out",
                    str(remote),
                    "--no-pictures",
                    "--scheduler",
                    cluster.scheduler_address,
                ]
            )
            == 0
        )
    a, b = read_manifest(local), read_manifest(remote)
    assert sorted(a) == sorted(b)
    for source, row in a.items():
        assert b[source]["status"] == row["status"]
        if row["status"] == "ok":
            name = os.path.basename(row["out"])
            np.testing.assert_array_equal(
                load_mesh(local / name / "denoised.obj", normalize=False).vertices,
                load_mesh(remote / name / "denoised.obj", normalize=False).vertices,
            )
        else:
            assert b[source]["error"] == row["error"]
    assert (
        main(
            [
                "batch",
                "denoise",
                str(shapes),
                "--out",
                str(tmp_path / "x"),
                "--scheduler",
                "tcp://127.0.0.1:1",
            ]
        )
        == 2
    )


def test_a_mesh_that_kills_its_worker_is_an_error_row_and_costs_the_others_nothing():
    from worker_stub import dies_on_bad

    from ggconv.cli import batch

    tasks = [("eigen", name, f"out/{name}", []) for name in ("a", "b", "bad", "c", "d")]
    rows = list(batch._local_rows(tasks, jobs=2, threads=1, run=dies_on_bad))
    assert sorted(r["input"] for r in rows) == ["a", "b", "bad", "c", "d"]  # each mesh exactly once
    assert all(r["status"] == "ok" for r in rows if r["input"] != "bad")
    (bad,) = [r for r in rows if r["input"] == "bad"]
    assert (
        bad["status"] == "error" and f"died while running it, {batch.WORKER_ATTEMPTS} times" in bad["error"]
    )


def test_a_torn_manifest_line_does_not_swallow_the_next_row(tmp_path):
    shapes = _shapes(tmp_path / "shapes", corrupt=False)
    out = tmp_path / "out"
    out.mkdir()
    (out / "manifest.jsonl").write_text('{"input": "x", "status": "ok"}\n{"input": "torn by a ki')
    assert main(["batch", "render", str(shapes / "box.obj"), "--out", str(out)]) == 0
    assert read_manifest(out)[str(shapes / "box.obj")]["status"] == "ok"


def test_a_session_that_has_run_torch_can_still_run_a_batch(tmp_path):
    """Pool workers forked from a process that has run torch (here: docs/api.md's examples)
    deadlocked in their first parallel region (as a notebook that trained a model and then calls
    the batch would); the pool starts them fresh instead."""
    shapes = _shapes(tmp_path / "shapes", corrupt=False, subdivide=1)  # large enough for parallel regions
    code = (
        "import re, sys; from pathlib import Path; from ggconv.cli import main; "
        "blocks = re.findall(r'^```python\\n(.*?)^```', Path(sys.argv[1]).read_text(), flags=re.S | re.M); "
        "ns = {}; [exec(block, ns) for block in blocks[:3]]; "
        "sys.exit(main(['batch', 'denoise', sys.argv[2], '--out', sys.argv[3], '--no-pictures']))"
    )
    docs = Path(__file__).resolve().parents[1] / "docs" / "api.md"
    proc = subprocess.run(
        [sys.executable, "-c", code, str(docs), str(shapes), str(tmp_path / "out")],
        capture_output=True,
        text=True,
        timeout=240,
    )
    assert proc.returncode == 0, proc.stderr
    assert sum(row["status"] == "ok" for row in read_manifest(tmp_path / "out").values()) == len(SHAPES)

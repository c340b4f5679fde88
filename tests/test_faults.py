"""Faults injected into real command lines (benchmarks/robustness/faults.py's scenarios): one quick case of
each here, the long runs in the slow set (``python -m pytest -m slow tests/test_faults.py``)."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks" / "robustness"))
import faults  # noqa: E402


@pytest.fixture(scope="module")
def eigen_reference(tmp_path_factory) -> Path:
    work = tmp_path_factory.mktemp("faults")
    return faults.eigen_reference(faults.Runner(work), work / "reference")


@pytest.fixture(scope="module")
def batch_reference(tmp_path_factory) -> Path:
    """One fault-free ``--jobs 2`` batch of the two shapes the quick worker-death cases run."""
    work = tmp_path_factory.mktemp("faults-batch")
    runner = faults.Runner(work)
    shapes = faults.write_shapes(work / "shapes", 2)
    return faults.batch_reference(runner, shapes, work / "reference", ["--jobs", "2"])


def _no_loss(row: dict) -> None:
    assert row["injected"] >= 1, row
    assert row["completed"] == row["runs"] and row["lost"] == 0 and row["corrupted"] == 0, row


def test_a_batch_survives_a_killed_pool_worker(tmp_path, batch_reference):
    row = faults.local_worker(tmp_path, kills=1, meshes=2, reference=batch_reference)
    assert row["exit"] == 0, row
    _no_loss(row)


def test_a_batch_survives_a_killed_dask_worker(tmp_path, batch_reference):
    pytest.importorskip("distributed")
    row = faults.dask_worker(tmp_path, kills=1, meshes=2, reference=batch_reference)
    assert row["exit"] == 0, row
    _no_loss(row)


def _disk_checks(row: dict) -> None:
    assert row["clean_error"], row["message"]  # exit 2, one error: line naming the file, "no space"
    assert row["checkpoint_kept"], row  # the last checkpoint is whole
    assert not row["temporaries"] and not row["half_written"], row
    _no_loss(row)  # --resume with room again ends where a fault-free run does


def test_a_full_disk_is_one_error_line_and_resume_continues(tmp_path, eigen_reference):
    """The second checkpoint finds no room on a small tmpfs (where this process may mount one),
    else a result passes the file-size limit."""
    case = "tmpfs-checkpoint" if faults.can_mount(tmp_path) else "rlimit-final"
    rows = faults.disk_full(tmp_path, (case,), reference=eigen_reference)
    assert len(rows) == 1
    _disk_checks(rows[0])


@pytest.mark.slow
def test_a_full_disk_in_every_case(tmp_path, eigen_reference):
    rows = faults.disk_full(tmp_path, reference=eigen_reference)
    assert rows
    for row in rows:
        _disk_checks(row)


def test_two_runs_into_one_folder_one_runs_and_a_dead_runs_lock_blocks_nothing(tmp_path):
    row = faults.two_writers(tmp_path, batch=False)
    assert all(case["one_ran"] and case["one_refused"] for case in row["cases"]), row
    eigen = row["cases"][0]
    assert (
        "in use by another ggconv run" in eigen["refusal"] and eigen["refused_after_s"] < eigen["ran_for_s"]
    )


@pytest.mark.slow
def test_two_batches_into_one_folder(tmp_path):
    row = faults.two_writers(tmp_path)
    _no_loss(row)


def test_a_sigkilled_run_resumes_bit_for_bit(tmp_path):
    row = faults.sigkills(tmp_path, runs=1, seed=0, commands=("eigen",), after_checkpoint=True)
    assert row["exact"] == 1, row
    _no_loss(row)


@pytest.mark.slow
def test_twenty_sigkilled_runs_resume_bit_for_bit_or_are_refused_in_words(tmp_path):
    row = faults.sigkills(tmp_path, runs=20, seed=0)
    _no_loss(row)
    assert row["exact"] + row["refused"] + row["finished_before_the_kill"] == 20


@pytest.mark.slow
def test_damaged_checkpoints_are_clean_errors(tmp_path, eigen_reference):
    _no_loss(faults.damaged_checkpoints(tmp_path, count=10, reference=eigen_reference))


@pytest.mark.slow
def test_batches_survive_three_killed_workers(tmp_path):
    _no_loss(faults.local_worker(tmp_path / "local", kills=3))
    pytest.importorskip("distributed")
    _no_loss(faults.dask_worker(tmp_path / "dask", kills=3))

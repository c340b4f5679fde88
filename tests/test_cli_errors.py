"""Bad mesh files through the CLI: exit status 2 and exactly one ``error:`` line, no traceback.

Each case runs ``python -m ggconv info FILE`` in its own process (in parallel, one per CPU); the files come from ``build_bad_mesh_files`` in conftest.py.
"""
from __future__ import annotations

import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"


def _run_one(path: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(SRC) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.run([sys.executable, "-m", "ggconv", "info", str(path)], capture_output=True,
                          text=True, env=env, timeout=120)


def _run_all(paths: dict[str, Path]) -> dict[str, subprocess.CompletedProcess]:
    # One process per file (each pays the import of torch, ~2 s), as many at once as there are CPUs.
    with ThreadPoolExecutor(max_workers=max(1, os.cpu_count() or 1)) as pool:
        futures = {name: pool.submit(_run_one, path) for name, path in paths.items()}
        return {name: future.result() for name, future in futures.items()}


def test_cli_refuses_bad_meshes_with_one_error_line(bad_mesh_files_session):
    try:
        import ggconv.cli  # noqa: F401
    except ImportError as exc:  # pragma: no cover - the CLI is written separately
        pytest.skip(f"ggconv.cli not importable yet: {exc}")
    failures = []
    for name, result in _run_all(bad_mesh_files_session).items():
        lines = result.stderr.splitlines()
        if result.returncode != 2:
            failures.append(f"{name}: exit status {result.returncode}, stderr {result.stderr[-300:]!r}")
        elif len(lines) != 1 or not lines[0].startswith("error:") or "Traceback" in result.stderr:
            failures.append(f"{name}: stderr is not one 'error:' line: {result.stderr[-300:]!r}")
    assert not failures, "\n".join(failures)

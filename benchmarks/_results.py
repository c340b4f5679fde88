"""Writing a benchmark's section, benchmarks/results/<tag>.md (shared by the scripts here).

benchmarks/RESULTS.md is the hand-written front page that links to the sections; a ``--record``
run overwrites its section's file whole (history is git's)."""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

SECTIONS = Path(__file__).resolve().parent / "results"
ROOT = SECTIONS.parents[1]
#: the code of the spectral G-GNN runs (what their figures depend on)
SPECTRAL_CODE = (
    "src/ggconv/spectral.py",
    "src/ggconv/tasks/eigen.py",
    "src/ggconv/training.py",
    "src/ggconv/nn",
    "src/ggconv/losses.py",
    "src/ggconv/operators.py",
    "src/ggconv/linalg.py",
    "src/ggconv/metrics.py",
    "src/ggconv/baselines/lanczos.py",
    "src/ggconv/mesh",
)
CMODES_CODE = (
    *SPECTRAL_CODE,
    "src/ggconv/cmodes.py",
    "src/ggconv/tasks/cmodes.py",
    "src/ggconv/baselines/admm.py",
)


def code_commit(paths=("src",)) -> str:
    """The last commit that changed ``paths`` — the code a benchmark's figures depend on — with
    ``+dirty`` when they hold uncommitted changes. Kept rows are filed under it, so rows computed
    by different code are never mixed in one table."""

    def git(*args):
        return subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True)

    commit = git("log", "-1", "--format=%h", "--", *paths).stdout.strip() or "unknown"
    dirty = git("status", "--porcelain", "--", *paths).stdout.strip()
    return commit + ("+dirty" if dirty else "")


def machine() -> str:
    """``"x86_64 (AMD EPYC), 2 cores"``: the processor's model too, since dense kernels' speed
    differs between processors (MKL's tall-skinny products ran several times slower on an AMD
    EPYC than on an earlier machine of the same size)."""
    model = ""
    try:
        model = next(
            (
                line.split(":", 1)[1].strip()
                for line in Path("/proc/cpuinfo").read_text().splitlines()
                if line.startswith("model name")
            ),
            "",
        )
    except OSError:
        pass
    return f"{platform.machine()}{f' ({model})' if model else ''}, {os.cpu_count()} cores"


def restart_with_huge_pages() -> None:
    """Start this script again, once, in the environment the ``ggconv`` command starts itself
    with (glibc's huge pages, OpenMP's passive wait: ggconv/_startup.py), so that its large
    temporaries and its threads cost what they cost there."""
    from ggconv._startup import command_environment

    environ = command_environment(dict(os.environ))
    if environ is not None:
        os.execve(sys.executable, [sys.executable, *sys.argv], environ)


def record_section(tag: str, title: str, text: str) -> Path:
    """Write ``benchmarks/results/<tag>.md``: the heading ``title``, then ``text`` (replacing what
    the file held). A text that names no commit gets a ``Commit:`` line with the last commit of
    src/ (the code its figures come from). Returns the file's path."""
    if "Commit:" not in text:
        text = f"Commit: {code_commit()} (the last commit of src/)  \n{text}"
    SECTIONS.mkdir(exist_ok=True)
    path = SECTIONS / f"{tag}.md"
    tmp = path.with_suffix(".tmp")
    tmp.write_text(f"# {title}\n\n{text.rstrip()}\n")
    tmp.replace(path)
    print(f"recorded: {path.relative_to(ROOT)}")
    return path


def run_jobs(fn, jobs: list, n_processes: int, keep: Path | None = None, key=None) -> list[dict]:
    """``fn`` over ``jobs`` in ``n_processes`` processes, each result printed as one JSON line.

    With ``keep`` (a folder) and ``key`` (job -> file stem), each finished row is stored as
    ``keep/<key(job)>.json`` and a job whose row is there is not run again, so a long benchmark
    can be completed over several sittings. Rows come back in the order of ``jobs``.
    """
    rows: dict[int, dict] = {}
    todo = []
    for index, job in enumerate(jobs):
        path = keep / f"{key(job)}.json" if keep is not None else None
        if path is not None and path.exists():
            rows[index] = json.loads(path.read_text())
            print(f"kept: {path}", flush=True)
        else:
            todo.append((index, job, path))
    if todo:
        with ProcessPoolExecutor(n_processes) as pool:
            for (index, _, path), row in zip(todo, pool.map(fn, [job for _, job, _ in todo])):
                rows[index] = row
                print(json.dumps(row), flush=True)
                if path is not None:
                    path.parent.mkdir(parents=True, exist_ok=True)
                    tmp = path.with_suffix(".tmp")
                    tmp.write_text(json.dumps(row))
                    tmp.replace(path)
    return [rows[i] for i in range(len(jobs))]

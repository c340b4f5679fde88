"""Writing a benchmark's section, benchmarks/results/<tag>.md (shared by the scripts here).

benchmarks/RESULTS.md is the hand-written front page that links to the sections; a ``--record``
run overwrites its section's file whole (history is git's). A script opens its text with
:func:`header` (command, commit, machine, date), adds its ``--record`` (and ``--json OUT``) with
:func:`add_output_arguments` and ends with :func:`finish` (print, write the JSON, record)."""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import shlex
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


def command_line(options: str | None = None) -> str:
    """``python benchmarks/<kind>/<script>.py OPTIONS``: the script that runs (``sys.argv[0]``),
    relative to the repository root, then ``options`` — by default the command line's own
    (``sys.argv[1:]``, shell-quoted). A script that records its effective settings, defaults
    included, passes them as ``options``."""
    script = Path(sys.argv[0]).resolve()
    if script.is_relative_to(ROOT):
        script = script.relative_to(ROOT)
    if options is None:
        options = shlex.join(sys.argv[1:])
    return f"python {script.as_posix()}{f' {options}' if options else ''}"


def header(
    options: str | None = None,
    *,
    commit: str | None = None,
    commit_note: str = "the last commit of src/",
    machine_note: str = "",
    date_note: str = "",
    command_note: str = "",
) -> str:
    """The four lines a section opens with, each ending in a Markdown line break (two spaces), with
    no newline after the last::

        Command: `python benchmarks/<kind>/<script>.py OPTIONS`COMMAND_NOTE
        Commit: COMMIT (COMMIT_NOTE)
        Machine: <machine()>MACHINE_NOTE
        Date: <today, ISO>DATE_NOTE

    ``options``: as :func:`command_line`. ``commit``: None (the default): :func:`code_commit` of
    src/; ``commit_note`` "" leaves out the brackets. The notes follow their line's value as given
    (``machine_note=", torch 2.5 (2 threads)"``)."""
    commit = code_commit() if commit is None else commit
    return "\n".join(
        [
            f"Command: `{command_line(options)}`{command_note}  ",
            f"Commit: {commit}{f' ({commit_note})' if commit_note else ''}  ",
            f"Machine: {machine()}{machine_note}  ",
            f"Date: {datetime.date.today().isoformat()}{date_note}  ",
        ]
    )


def add_output_arguments(parser: argparse.ArgumentParser, json_help: str | None = None) -> None:
    """``--record`` (write the section, :func:`record_section`) and, with ``json_help``, ``--json
    OUT`` (the raw rows, for :func:`finish`)."""
    if json_help is not None:
        parser.add_argument("--json", type=Path, default=None, metavar="OUT", help=json_help)
    parser.add_argument(
        "--record", action="store_true", help="write the figures into their section, benchmarks/results/"
    )


def finish(args: argparse.Namespace, tag: str, title: str, text: str, data=None) -> None:
    """A script's end: print ``text``; with ``--json OUT`` write ``data`` there (indented JSON);
    with ``--record`` write ``text`` as section ``tag`` under ``title`` (:func:`record_section`)."""
    print(text)
    if data is not None and getattr(args, "json", None):
        args.json.write_text(json.dumps(data, indent=1))
    if args.record:
        record_section(tag, title, text)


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

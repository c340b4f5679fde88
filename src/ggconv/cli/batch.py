"""``ggconv batch``: one command over many meshes, resumable, one output folder per mesh.

Each mesh runs as ``ggconv COMMAND MESH [flags] --out DIR/<name>/`` would (the same parser and
command), in local worker processes with the torch threads split between them, or as tasks on a
Dask distributed cluster (``--scheduler ADDRESS``). Every finished mesh appends one JSON line to
``DIR/manifest.jsonl`` — input, output folder, status (``ok`` or ``error`` with the message),
seconds and the metrics the command wrote — so a batch stopped at any point resumes where it was:
a rerun skips the inputs with an ``ok`` row. One bad mesh is an ``error`` row; it never stops the
batch.
"""

from __future__ import annotations

import argparse
import contextlib
import glob
import io
import json
import os
import sys
import time
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path

from .._files import FolderLock, ensure_writable_dir, lock_scope
from ..errors import GGConvError
from ._common import EXIT_BAD_INPUT
from .commands import command_parser

#: commands that take one mesh and write an output (folder, or the file for render)
COMMANDS = {
    "eigen": "folder",
    "reconstruct": "folder",
    "cmodes": "folder",
    "denoise": "folder",
    "render": "render.png",
}
MANIFEST = "manifest.jsonl"


def expand_inputs(inputs) -> list[Path]:
    """Files as given, folders as the mesh files inside them (recursively, sorted), glob patterns
    as their matches; each mesh once, in that order."""
    from ..mesh import SUPPORTED_EXTENSIONS

    found: list[Path] = []
    for item in inputs:
        item = str(item)
        if any(ch in item for ch in "*?["):
            matches = [Path(p) for p in sorted(glob.glob(item, recursive=True))]
            if not matches:
                raise GGConvError(f"{item}: the pattern matches no file")
            found.extend(p for p in matches if p.is_file())
        elif Path(item).is_dir():
            found.extend(
                sorted(
                    p
                    for p in Path(item).rglob("*")
                    if p.is_file() and p.suffix.lower() in SUPPORTED_EXTENSIONS
                )
            )
        else:
            found.append(Path(item))  # a missing file becomes that mesh's error row
    unique = list(dict.fromkeys(found))
    if not unique:
        raise GGConvError("no meshes among the inputs")
    return unique


def output_names(paths: list[Path]) -> list[str]:
    """One folder name per input: the file's stem, with the parent folder's name prefixed where
    stems repeat (``dmp-bumpy-noisy`` for ``dmp-bumpy/noisy.obj``), then a counter if still equal."""
    from collections import Counter

    stems = Counter(p.stem for p in paths)
    names = [f"{p.parent.name}-{p.stem}" if stems[p.stem] > 1 else p.stem for p in paths]
    counts, seen = Counter(names), Counter[str]()
    unique = []
    for name in names:
        seen[name] += 1
        unique.append(name if counts[name] == 1 else f"{name}-{seen[name]}")
    return unique


def read_manifest(out: Path) -> dict[str, dict]:
    """The last row per input of ``out/manifest.jsonl`` (a torn line, from a kill, is ignored)."""
    rows: dict[str, dict] = {}
    path = out / MANIFEST
    if path.is_file():
        for line in path.read_text().splitlines():
            try:
                row = json.loads(line)
            except json.JSONDecodeError:
                continue
            if isinstance(row, dict) and isinstance(row.get("input"), str) and "status" in row:
                rows[row["input"]] = row
    return rows


def _ignore_interrupts() -> None:
    """Workers leave Ctrl-C to the batch, which drops the meshes in flight (they rerun next time)."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _run_one(
    command: str, source: str, target: str, flags: list[str], threads: int, capture: bool = True
) -> dict:
    """One mesh: what ``ggconv COMMAND SOURCE FLAGS --out TARGET`` runs, its error as the row's
    message. ``capture`` silences its printing (one task per process: the local pool; Dask worker
    threads share ``sys.stdout``, so they leave it alone)."""
    import torch

    torch.set_num_threads(threads)
    t0 = time.perf_counter()
    sink = io.StringIO()
    try:
        args = command_parser().parse_args([command, source, *flags, "--out", target])
        if hasattr(
            args, "overwrite"
        ):  # the batch's own folders: a mesh that failed before is rerun into its own
            args.overwrite = True
        with (
            lock_scope(),
            redirect_stderr(sink) if capture else contextlib.nullcontext(),
            redirect_stdout(sink) if capture else contextlib.nullcontext(),
        ):
            code = args.run(args)
        message = None if code == 0 else f"exit status {code}"
    except GGConvError as exc:
        message = str(exc)
    except Exception as exc:  # noqa: BLE001 - a failing mesh is a row, not a stopped batch
        message = f"{exc.__class__.__name__}: {exc}"
    row = {"input": source, "out": target, "seconds": round(time.perf_counter() - t0, 3)}
    if message is None:
        row["status"] = "ok"
        metrics_file = Path(target) / "metrics.json"
        if metrics_file.is_file():
            row["metrics"] = json.loads(metrics_file.read_text())
    else:
        row.update(status="error", error=message)
    return row


#: how often a mesh is run alone after its worker process died under it (killed, out of memory)
#: before it is given up as an ``error`` row
WORKER_ATTEMPTS = 3


def _died(task, attempts: int, where: str) -> dict:
    command, source, target, _ = task
    return {
        "input": source,
        "out": target,
        "seconds": 0.0,
        "status": "error",
        "error": f"{where} died while running it, {attempts} time{'s' if attempts > 1 else ''} "
        "(killed, or out of memory?)",
    }


def _local_rows(tasks, jobs: int, threads: int, run=None):
    """Rows as the meshes finish, on ``jobs`` worker processes (``run``: the function that runs
    one mesh, :func:`_run_one` by default).

    At most ``jobs`` meshes are handed to the pool at once, so when a worker process dies (the
    pool then fails every mesh in it) the meshes it failed are the ones that were running. Each
    of them is run again alone, up to :data:`WORKER_ATTEMPTS` times: a mesh that kills its worker
    becomes an ``error`` row, the others finish as if nothing had happened.
    """
    run = run or _run_one
    todo = list(reversed(tasks))
    while todo:
        broken = yield from _pool_rows(todo, jobs, threads, run)
        for task in broken:
            for _ in range(WORKER_ATTEMPTS):
                if not (yield from _pool_rows([task], 1, threads, run)):
                    break
            else:
                yield _died(task, WORKER_ATTEMPTS, "its worker process")


def _pool_rows(todo: list, jobs: int, threads: int, run):
    """Run the tasks of ``todo`` (taken from its end) on a pool of ``jobs`` processes, yielding
    rows; returns the tasks in flight when a worker died (the pool is then given up). ``run``
    turns every error into a row, so a task that raises is one whose worker died.

    The workers start from a fresh server process (``forkserver``; ``spawn`` where there is
    none), never forked from this one: a process that has run torch's OpenMP threads cannot be
    forked safely (the child deadlocks in its first parallel region), and a Python session that
    trained a model and then calls :func:`run_batch` is such a process."""
    import multiprocessing
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

    method = "forkserver" if "forkserver" in multiprocessing.get_all_start_methods() else "spawn"
    pool = ProcessPoolExecutor(
        jobs, mp_context=multiprocessing.get_context(method), initializer=_ignore_interrupts
    )
    running: dict = {}
    try:
        while todo or running:
            while todo and len(running) < jobs:
                task = todo.pop()
                running[pool.submit(run, *task, threads)] = task
            done, _ = wait(running, return_when=FIRST_COMPLETED)
            if any(future.exception() is not None for future in done):
                pool.shutdown(wait=True, cancel_futures=True)
                finished = [f for f in running if f.done() and not f.cancelled() and f.exception() is None]
                for future in finished:
                    yield future.result()
                return [task for future, task in running.items() if future not in finished]
            for future in done:
                running.pop(future)
                yield future.result()
    except BaseException:
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    pool.shutdown()
    return []


def _dask_rows(tasks, scheduler: str, threads: int):
    """Rows as the meshes finish on the Dask cluster at ``scheduler`` (``threads`` per task; the
    inputs and DIR must be paths the workers see). A worker that dies takes its task to another
    (Dask's own rescheduling); a task whose workers keep dying becomes an ``error`` row."""
    try:
        from distributed import Client, as_completed
        from distributed.scheduler import KilledWorker
    except ImportError:
        raise GGConvError("--scheduler needs dask.distributed: pip install distributed") from None
    try:
        client = Client(scheduler, timeout=10)
    except (OSError, TimeoutError) as exc:
        raise GGConvError(f"--scheduler {scheduler}: cannot connect ({exc})") from None
    try:
        futures = {client.submit(_run_one, *task, threads, False, pure=False): task for task in tasks}
        try:
            for future in as_completed(futures):
                try:
                    yield future.result()
                except KilledWorker as exc:
                    yield _died(futures[future], getattr(exc, "allowed_failures", 0) + 1, "its Dask worker")
        except BaseException:
            client.cancel(list(futures))
            raise
    finally:
        client.close()


def run_batch(
    command: str,
    inputs,
    out,
    flags: list[str] | None = None,
    jobs: int = 1,
    scheduler: str | None = None,
    progress: bool = True,
    threads: int | None = None,
) -> dict:
    """Run ``command`` on every mesh of ``inputs`` (:func:`expand_inputs`) into ``out``, locally
    on ``jobs`` processes or on the Dask cluster at ``scheduler``, each mesh on ``threads`` torch
    threads (default: the cores split between the local processes; one on Dask).

    Returns ``{"rows": [...], "skipped": n, "ok": n, "error": n, "seconds": s}``, the rows of this
    run in input order; the manifest holds every run's rows. ``out`` is locked for the batch
    (:class:`ggconv._files.FolderLock`): a second batch into it is refused while this one runs."""
    if command not in COMMANDS:
        raise GGConvError(f"batch runs one of {', '.join(COMMANDS)}, not {command!r}")
    if jobs < 1:
        raise GGConvError(f"--jobs must be >= 1, got {jobs}")
    flags = list(flags or [])
    if "--out" in flags:
        raise GGConvError("--out is batch's own (each mesh gets DIR/<name>/); give it once, for the batch")
    out = Path(out)
    paths = expand_inputs(inputs)
    with FolderLock(out, tidy=False):  # its meshes' folders are locked by their own runs
        ordered, skipped, seconds = _run_all(command, paths, out, flags, jobs, scheduler, progress, threads)
    return {
        "rows": ordered,
        "skipped": skipped,
        "ok": sum(r["status"] == "ok" for r in ordered),
        "error": sum(r["status"] == "error" for r in ordered),
        "seconds": seconds,
    }


def _run_all(
    command: str,
    paths: list[Path],
    out: Path,
    flags: list[str],
    jobs: int,
    scheduler: str | None,
    progress: bool,
    threads: int | None,
) -> tuple[list[dict], int, float]:
    """The meshes of ``paths`` not yet ``ok`` in the manifest, run and recorded there: their rows
    in input order, how many were skipped, and the seconds taken."""
    from tqdm.auto import tqdm

    done = {source for source, row in read_manifest(out).items() if row["status"] == "ok"}
    targets = {str(p): out / name for p, name in zip(paths, output_names(paths))}
    if COMMANDS[command] != "folder":
        targets = {source: folder / COMMANDS[command] for source, folder in targets.items()}
    todo = [source for source in targets if source not in done]
    for source in todo:
        targets[source].parent.mkdir(parents=True, exist_ok=True)
    tasks = [(command, source, str(targets[source]), flags) for source in todo]
    if scheduler:
        produced = _dask_rows(tasks, scheduler, threads or 1)
    else:
        produced = _local_rows(
            tasks, jobs, threads or max(1, (os.cpu_count() or 1) // min(jobs, max(len(todo), 1)))
        )
    t0 = time.perf_counter()
    status: dict[str, dict] = {}
    bar = tqdm(total=len(todo), desc=f"batch {command}", unit="mesh", disable=not progress)
    path = out / MANIFEST
    try:
        torn = path.is_file() and path.stat().st_size and not path.read_bytes().endswith(b"\n")
        with open(path, "a") as manifest:
            if torn:  # the last row of a killed batch: end it, so that the next row stands alone
                manifest.write("\n")
            for row in produced:
                manifest.write(json.dumps(row) + "\n")
                manifest.flush()  # a row per finished mesh: an interrupted batch resumes from here
                status[row["input"]] = row
                bar.update(1)
                bar.set_postfix(errors=sum(r["status"] == "error" for r in status.values()), refresh=False)
    finally:
        bar.close()
    return [status[source] for source in todo], len(targets) - len(todo), time.perf_counter() - t0


# ----------------------------------------------------------------------------- the command
def _batch(args) -> int:
    """``ggconv batch COMMAND INPUTS... --out DIR [--jobs N | --scheduler ADDRESS] [flags]``."""
    flags, out, jobs, scheduler = [], None, 1, None
    rest = iter(args.flags)
    for token in rest:  # --out, --jobs and --scheduler are batch's; every other flag goes to the command
        if token in ("--out", "--jobs", "--scheduler"):
            value = next(rest, None)
            if value is None:
                raise GGConvError(f"{token} needs a value")
            if token == "--out":
                out = value
            elif token == "--scheduler":
                scheduler = value
            else:
                try:
                    jobs = int(value)
                except ValueError:
                    raise GGConvError(f"--jobs must be an integer, got {value!r}") from None
        else:
            flags.append(token)
    if out is None:
        raise GGConvError("batch needs --out DIR (each mesh gets DIR/<name>/, and DIR/manifest.jsonl)")
    ensure_writable_dir(out, create=False)
    result = run_batch(
        args.batch_command, args.inputs, out, flags, jobs=jobs, scheduler=scheduler, threads=args.threads
    )
    rows = result["rows"]
    print(
        f"batch {args.batch_command}: {len(rows)} run, {result['ok']} ok, {result['error']} failed, "
        f"{result['skipped']} already done (skipped); {result['seconds']:.1f} s"
    )
    for row in rows:
        if row["status"] == "error":
            message = row["error"]
            print(
                f"  failed: {message if message.startswith(row['input']) else row['input'] + ': ' + message}"
            )
    print(f"manifest: {Path(out) / 'manifest.jsonl'}")
    if rows and result["ok"] == 0 and result["skipped"] == 0:
        print(f"error: every mesh failed ({len(rows)})", file=sys.stderr)
        return EXIT_BAD_INPUT
    if result["error"]:
        print(f"warning: {result['error']} of {len(rows)} meshes failed (see the manifest)", file=sys.stderr)
    return 0


def add_batch(sub) -> None:
    """Add ``batch`` to ``sub`` (an argparse subparsers object)."""
    p = sub.add_parser(
        "batch",
        help="run one command over many meshes (resumable; a manifest of results)",
        description="ggconv batch COMMAND INPUTS... --out DIR [--jobs N | --scheduler ADDRESS] "
        "[the command's flags]: "
        "INPUTS are files, folders (their mesh files, recursively) or glob patterns, "
        "and come right after COMMAND. Each mesh gets DIR/<name>/; DIR/manifest.jsonl "
        "has a row per mesh (status, seconds, metrics); a rerun skips the meshes done.",
    )
    p.add_argument(
        "batch_command", metavar="COMMAND", choices=tuple(COMMANDS), help=f"one of {', '.join(COMMANDS)}"
    )
    p.add_argument("inputs", metavar="INPUTS", nargs="+", help="mesh files, folders or glob patterns")
    p.add_argument(
        "flags",
        nargs=argparse.REMAINDER,
        help="--out DIR (required), --jobs N (meshes at once, default 1) or --scheduler ADDRESS (a Dask "
        "distributed scheduler; paths must be visible to its workers), then the command's own flags",
    )
    p.set_defaults(run=_batch)

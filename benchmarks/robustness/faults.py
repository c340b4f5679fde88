"""Faults, injected and counted: dying workers, a full disk, two writers, damaged checkpoints, SIGKILL.

    python benchmarks/robustness/faults.py [--kills 3] [--sigkills 20] [--seed 0] [--work DIR] [--record]

Each scenario runs the real command line (``python -m ggconv``, one thread, small built-in shapes),
injects its fault and counts what came of it against a fault-free run of the same command:

* **worker** — ``ggconv batch eigen`` over four meshes, with ``--jobs 2`` and then on a two-worker
  Dask ``LocalCluster``; ``--kills`` times, the process that holds a mesh's folder lock (the worker
  running it) is sent SIGKILL. Every mesh must appear exactly once as ``ok`` in the manifest, with
  the fault-free run's files and bit-identical eigenfunctions.
* **disk** — ``eigen`` into a small tmpfs (where this process may mount one) that fills during the
  final writes, and during the second checkpoint; and under ``RLIMIT_FSIZE`` (anywhere). The run
  must exit 2 with one ``error:`` line naming the file and saying "no space", leave no temporary
  and no half-written file, keep its last checkpoint, and ``--resume`` (with room again) must end
  where the fault-free run ends.
* **writers** — two ``eigen`` runs into one folder started together, two ``batch`` runs into one
  ``--out``: one runs, the other is refused at once; a run SIGKILLed while holding a folder's lock
  does not block the next.
* **checkpoint** — truncated and bit-flipped copies of a finished run's checkpoint under
  ``--resume``: each a clean error naming the file, the run's results untouched.
* **sigkill** — ``--sigkills`` runs of ``eigen`` and ``denoise --method ggnn`` (in turn) killed
  by SIGKILL at a random time over the fault-free run's length, each followed by ``--resume``:
  it must end bit for bit where the fault-free run ends, or be refused in words when no
  checkpoint was complete yet.

``--record`` writes section ``faults`` of RESULTS.md. tests/test_faults.py runs one quick case of
each (and the 20 SIGKILLs in the slow set).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import random
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/: the shared helpers
PAGE = os.sysconf("SC_PAGE_SIZE") if hasattr(os, "sysconf") else 4096  # tmpfs counts whole pages
#: the commands faulted: deterministic (one thread), a few seconds each, a checkpoint every 20 epochs
COMMANDS = {
    "eigen": ["--ne", "4", "--epochs", "30", "--checkpoint-every", "3", "--quiet", "--no-pictures"],
    "denoise": [
        "--method",
        "ggnn",
        "--stop",
        "epochs",
        "--epochs",
        "200",
        "--checkpoint-every",
        "20",
        "--quiet",
        "--no-pictures",
    ],
}
RESULT = {"eigen": "eigenfunctions.npy", "denoise": "denoised.obj"}
#: eigen with Adam alone, whose checkpoint (14 KB; L-BFGS's history makes it 190 KB) is smaller
#: than its largest result: a disk can then hold the checkpoints but not the results
EIGEN_ADAM = [
    "eigen",
    "builtin:sphere",
    "--ne",
    "4",
    "--optimizer",
    "adam",
    "--epochs",
    "200",
    "--checkpoint-every",
    "20",
    "--quiet",
    "--no-pictures",
]
BATCH_FLAGS = ["--ne", "4", "--optimizer", "adam", "--epochs", "100", "--quiet", "--no-pictures"]
#: files whose bytes hold timings (the rest of a run's outputs must be bit-identical)
TIMED = ("metrics.json", "checkpoint.safetensors")


def environment(cache: Path) -> dict:
    return dict(
        os.environ,
        PYTHONPATH=str(ROOT / "src") + os.pathsep + os.environ.get("PYTHONPATH", ""),
        OMP_NUM_THREADS="1",
        MKL_NUM_THREADS="1",
        GGCONV_CACHE_DIR=str(cache),
    )


class Runner:
    """``python -m ggconv`` in subprocesses with this benchmark's environment."""

    def __init__(self, work: Path):
        self.work = Path(work)
        self.env = environment(self.work / "cache")

    def start(self, *args, preexec_fn=None) -> subprocess.Popen:
        return subprocess.Popen(
            [sys.executable, "-m", "ggconv", *map(str, args)],
            env=self.env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            preexec_fn=preexec_fn,
        )

    def run(self, *args, preexec_fn=None, timeout: float = 600) -> subprocess.CompletedProcess:
        return finish(self.start(*args, preexec_fn=preexec_fn), timeout)


def finish(proc: subprocess.Popen, timeout: float = 600) -> subprocess.CompletedProcess:
    stdout, stderr = proc.communicate(timeout=timeout)
    return subprocess.CompletedProcess(proc.args, proc.returncode, stdout, stderr)


def clean_error(done: subprocess.CompletedProcess) -> bool:
    """Exit 2, one ``error:`` line last on stderr, no traceback."""
    lines = [ln for ln in done.stderr.splitlines() if ln.strip()]
    return (
        done.returncode == 2
        and bool(lines)
        and lines[-1].startswith("error: ")
        and "Traceback" not in done.stderr
    )


def lock_holder(folder: Path) -> int | None:
    """The pid written in ``folder``'s lock file, or None."""
    try:
        match = re.match(r"pid (\d+)", (folder / ".ggconv.lock").read_text())
    except OSError:
        return None
    return int(match.group(1)) if match else None


def wait_for(predicate, timeout: float, proc: subprocess.Popen | None = None) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        if proc is not None and proc.poll() is not None:
            return bool(predicate())
        time.sleep(0.01)
    return False


def listing(folder: Path) -> list[str]:
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))


def same_run(a: Path, b: Path) -> bool:
    """The same files, and the same bytes in every one that holds no timing."""
    if listing(a) != listing(b):
        return False
    return all(
        (a / name).read_bytes() == (b / name).read_bytes()
        for name in listing(a)
        if (a / name).is_file() and Path(name).name not in TIMED
    )


def write_shapes(folder: Path, count: int = 4) -> Path:
    """``count`` (up to four) small meshes as OBJ files (the batch scenarios' inputs)."""
    from ggconv.mesh import make_blob, make_sphere, make_torus, write_obj

    folder.mkdir(parents=True, exist_ok=True)
    shapes = (
        ("sphere3", make_sphere(3)),
        ("torus", make_torus(20, 10)),
        ("sphere2", make_sphere(2)),
        ("blob", make_blob(2)),
    )
    for name, mesh in shapes[:count]:
        write_obj(folder / f"{name}.obj", mesh.vertices_input_frame(), mesh.polygons)
    return folder


def eigen_reference(runner: Runner, out: Path) -> Path:
    """A fault-free run of :data:`EIGEN_ADAM` into ``out`` (kept)."""
    if not (out / "metrics.json").is_file():
        done = runner.run(*EIGEN_ADAM, "--out", out, "--overwrite")
        if done.returncode != 0:
            raise RuntimeError(f"the fault-free eigen run failed: {done.stderr}")
    return out


def manifest_lines(out: Path) -> list[dict]:
    rows = []
    for line in (out / "manifest.jsonl").read_text().splitlines():
        with contextlib.suppress(json.JSONDecodeError):
            rows.append(json.loads(line))
    return rows


# ----------------------------------------------------------------------------- worker deaths
def batch_reference(runner: Runner, shapes: Path, out: Path, where: list[str]) -> Path:
    done = runner.run("batch", "eigen", shapes, "--out", out, *where, *BATCH_FLAGS)
    if done.returncode != 0:
        raise RuntimeError(f"the fault-free batch failed: {done.stderr}")
    return out


def worker_kills(
    runner: Runner, shapes: Path, reference: Path, out: Path, where: list[str], kills: int
) -> dict:
    """Run the batch, SIGKILL the holder of ``kills`` meshes' locks (one mesh each), count."""
    proc = runner.start("batch", "eigen", shapes, "--out", out, *where, *BATCH_FLAGS)
    killed: dict[str, int] = {}
    deadline = time.monotonic() + 600
    while len(killed) < kills and proc.poll() is None and time.monotonic() < deadline:
        for folder in sorted(p for p in out.glob("*") if p.is_dir()) if out.is_dir() else []:
            pid = lock_holder(folder)
            if folder.name in killed or pid is None or pid == proc.pid or pid in killed.values():
                continue
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
                killed[folder.name] = pid
            break
        time.sleep(0.01)
    done = finish(proc)
    rows = manifest_lines(out) if (out / "manifest.jsonl").exists() else []
    expected = {str(p) for p in shapes.glob("*.obj")}
    counts = {source: sum(r["input"] == source for r in rows) for source in expected}
    ok = {r["input"] for r in rows if r["status"] == "ok"}
    completed = sum(counts[s] == 1 and s in ok for s in expected)
    corrupted = sum(
        not same_run(reference / Path(s).stem, out / Path(s).stem)
        for s in expected
        if (out / Path(s).stem).is_dir()
    )
    return {
        "injected": len(killed),
        "runs": len(expected),
        "completed": completed,
        "lost": len(expected) - completed,
        "corrupted": corrupted,
        "exit": done.returncode,
        "killed": sorted(killed),
        "stderr": done.stderr.strip().splitlines()[-1:] if done.returncode else [],
    }


def local_worker(work: Path, kills: int = 1, meshes: int = 4, reference: Path | None = None) -> dict:
    """A ``--jobs 2`` batch of ``meshes`` shapes with ``kills`` workers SIGKILLed; ``reference``: a
    fault-free batch of the same shapes (local or Dask: they give the same outputs), else one is run."""
    runner = Runner(work)
    shapes = write_shapes(work / "shapes", meshes)
    if reference is None:
        reference = batch_reference(runner, shapes, work / "reference", ["--jobs", "2"])
    return {
        "fault": "a `--jobs 2` worker process SIGKILLed mid-mesh",
        **worker_kills(runner, shapes, reference, work / "faulty", ["--jobs", "2"], kills),
    }


def dask_worker(work: Path, kills: int = 1, meshes: int = 4, reference: Path | None = None) -> dict:
    """The same on a two-worker Dask LocalCluster (``reference`` as for :func:`local_worker`)."""
    from distributed import LocalCluster

    runner = Runner(work)
    shapes = write_shapes(work / "shapes", meshes)
    with LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=True,
        dashboard_address=None,
        env={"OMP_NUM_THREADS": "1", "GGCONV_CACHE_DIR": runner.env["GGCONV_CACHE_DIR"]},
    ) as cluster:
        where = ["--scheduler", cluster.scheduler_address]
        if reference is None:
            reference = batch_reference(runner, shapes, work / "reference", where)
        row = worker_kills(runner, shapes, reference, work / "faulty", where, kills)
    return {"fault": "a Dask worker process SIGKILLed mid-mesh (two-worker LocalCluster)", **row}


# ----------------------------------------------------------------------------- a full disk
@contextlib.contextmanager
def small_disk(folder: Path, size: int):
    """A tmpfs of ``size`` bytes at ``folder``; raises OSError where it cannot be mounted."""
    folder.mkdir(parents=True, exist_ok=True)
    done = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", f"size={size},mode=0755", "tmpfs", str(folder)],
        capture_output=True,
        text=True,
    )
    if done.returncode != 0:
        raise OSError(f"cannot mount a tmpfs at {folder}: {done.stderr.strip() or done.returncode}")
    try:
        yield folder
    finally:
        subprocess.run(["umount", "-l", str(folder)], capture_output=True)


def can_mount(work: Path) -> bool:
    try:
        with small_disk(work / "probe", 64 * PAGE):
            return True
    except OSError:
        return False


def fill_to(disk: Path, free: int) -> Path:
    """A file that leaves ``free`` bytes (whole pages) of ``disk`` unused."""
    st = os.statvfs(disk)
    filler = disk / "filler"
    with open(filler, "wb") as fh:
        fh.write(b"\1" * max(st.f_bavail * st.f_frsize - free, 0))
    return filler


def _pages(n: int) -> int:
    return -(-n // PAGE)


def _disk_outcome(done, out: Path, reference: Path, expect_in_message: str) -> dict:
    """What a run that hit the full disk left: was its error clean and in words, is every file
    under its final name complete, is there a temporary, is the checkpoint whole."""
    from ggconv.serialization import load_state

    message = done.stderr.strip().splitlines()[-1] if done.stderr.strip() else ""
    temporaries = [p.name for p in out.rglob("*.tmp")]
    half = [
        p.name
        for p in out.iterdir()
        if p.is_file()
        and p.name not in TIMED
        and p.name != ".ggconv.lock"
        and (reference / p.name).is_file()
        and p.read_bytes() != (reference / p.name).read_bytes()
    ]
    try:
        epoch = load_state(out / "checkpoint.safetensors", "checkpoint", what="", remedy="")["epoch"]
    except Exception:  # noqa: BLE001 - a missing or damaged checkpoint is what this measures
        epoch = None
    return {
        "clean": clean_error(done) and "no space" in message and expect_in_message in message,
        "message": message,
        "temporaries": temporaries,
        "half_written": half,
        "checkpoint_epoch": epoch,
    }


DISK_CASES = ("tmpfs-final", "tmpfs-checkpoint", "rlimit-final")


def disk_full(work: Path, cases=DISK_CASES, reference: Path | None = None) -> list[dict]:
    """The disk fills during the final writes (a tmpfs, where one can be mounted, and
    RLIMIT_FSIZE) and during the second checkpoint (tmpfs): each followed by ``--resume`` with
    room again. ``reference``: a kept :func:`eigen_reference`."""
    import resource

    from ggconv.serialization import load_state

    runner = Runner(work)
    argv = EIGEN_ADAM
    reference = reference or eigen_reference(runner, work / "reference")
    checkpoint = (reference / "checkpoint.safetensors").stat().st_size
    last_epoch = load_state(reference / "checkpoint.safetensors", "checkpoint", what="", remedy="")["epoch"]
    outputs = sorted(
        (p.stat().st_size for p in reference.iterdir() if p.is_file() and p.name not in TIMED), reverse=True
    )
    rows = []
    plans = {
        # the lock's page, a checkpoint and its replacement, two pages to spare: not the results
        "tmpfs-final": (
            "tmpfs: full during the final writes",
            "tmpfs",
            (3 + 2 * _pages(checkpoint)) * PAGE,
            last_epoch,
        ),
        # the lock's page, one checkpoint and one page: the second checkpoint cannot be written
        "tmpfs-checkpoint": (
            "tmpfs: full at the second checkpoint",
            "tmpfs",
            (2 + _pages(checkpoint)) * PAGE,
            20,
        ),
        # a file-size limit above the checkpoint, below the largest result
        "rlimit-final": (
            "RLIMIT_FSIZE: a result past the limit",
            "rlimit",
            (max(checkpoint, outputs[1]) + outputs[0]) // 2,
            last_epoch,
        ),
    }
    mountable = any(plans[c][1] == "tmpfs" for c in cases) and can_mount(work)
    for name, mode, room, epoch_kept in (plans[c] for c in cases if mountable or plans[c][1] != "tmpfs"):
        case = work / re.sub(r"\W+", "-", name)
        with (
            small_disk(case / "disk", 256 * PAGE) if mode == "tmpfs" else contextlib.nullcontext(case)
        ) as disk:
            out = disk / "run"
            preexec = None
            if mode == "tmpfs":
                filler = fill_to(disk, room)
            else:
                case.mkdir(parents=True, exist_ok=True)

                def preexec(limit=room):
                    resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

            done = runner.run(*argv, "--out", out, preexec_fn=preexec)
            outcome = _disk_outcome(done, out, reference, str(out))
            if mode == "tmpfs":
                filler.unlink()
            resumed = runner.run(*argv, "--resume", out)
            rows.append(
                {
                    "fault": f"disk full ({name})",
                    "injected": 1,
                    "runs": 1,
                    "mode": mode,
                    "completed": int(resumed.returncode == 0 and same_run(reference, out)),
                    "lost": int(resumed.returncode != 0),
                    "corrupted": int(bool(outcome["half_written"] or outcome["temporaries"])),
                    "clean_error": outcome["clean"],
                    "checkpoint_kept": outcome["checkpoint_epoch"] == epoch_kept,
                    **outcome,
                }
            )
    return rows


# ----------------------------------------------------------------------------- two writers
def two_writers(work: Path, batch: bool = True) -> dict:
    """Two eigen runs into one folder, two batches into one --out (``batch``) started together,
    and a run SIGKILLed while it holds a lock, then a run into its folder."""
    runner = Runner(work)
    argv = EIGEN_ADAM
    results = []
    pairs = [("eigen", lambda: argv + ["--out", work / "one"])]
    if batch:
        pairs.append(
            (
                "batch",
                lambda: [
                    "batch",
                    "eigen",
                    write_shapes(work / "shapes", 2),
                    "--out",
                    work / "batch",
                    *BATCH_FLAGS,
                ],
            )
        )
    for label, make in pairs:
        args = make()
        t0 = time.monotonic()
        procs = [runner.start(*args), runner.start(*args)]
        ended: dict[int, float] = {}
        while len(ended) < len(procs):  # when each ends: the refused one should be done at once
            ended.update(
                {
                    i: time.monotonic() - t0
                    for i, p in enumerate(procs)
                    if i not in ended and p.poll() is not None
                }
            )
            time.sleep(0.01)
        ends = [(finish(p), ended[i]) for i, p in enumerate(procs)]
        refused = [(d, s) for d, s in ends if clean_error(d) and "in use" in d.stderr]
        ran = [(d, s) for d, s in ends if d.returncode == 0]
        results.append(
            {
                "case": label,
                "one_ran": len(ran) == 1,
                "one_refused": len(refused) == 1,
                "refused_after_s": round(refused[0][1], 2) if refused else None,
                "ran_for_s": round(ran[0][1], 2) if ran else None,
                "refusal": refused[0][0].stderr.strip().splitlines()[-1] if refused else None,
            }
        )
    # a stale lock: its holder killed, the folder is free
    out = work / "stale"
    proc = runner.start(*argv, "--out", out)
    held = wait_for(lambda: lock_holder(out) == proc.pid, 120, proc)
    proc.kill()
    proc.wait()
    after = runner.run(*argv, "--out", out, "--overwrite")
    results.append(
        {
            "case": "stale lock",
            "one_ran": held and after.returncode == 0,
            "one_refused": True,
            "refusal": None,
        }
    )
    good = sum(r["one_ran"] and r["one_refused"] for r in results)
    return {
        "fault": "two runs into one folder (eigen, batch) and a lock left by a SIGKILLed run",
        "injected": len(results),
        "runs": len(results),
        "completed": good,
        "lost": len(results) - good,
        "corrupted": 0,
        "cases": results,
    }


# ----------------------------------------------------------------------------- damaged checkpoints
def damaged_checkpoints(work: Path, count: int = 10, seed: int = 0, reference: Path | None = None) -> dict:
    """``count`` truncations and ``count`` bit flips of a finished run's checkpoint under --resume
    (``cli.main`` in this process: no file here can run code)."""
    from contextlib import redirect_stderr, redirect_stdout

    from ggconv.cli import main

    runner = Runner(work)
    argv = EIGEN_ADAM
    reference = reference or eigen_reference(runner, work / "reference")
    data = (reference / "checkpoint.safetensors").read_bytes()
    rng = random.Random(seed)
    damaged = [data[: rng.randrange(len(data))] for _ in range(count)]
    for _ in range(count):
        flipped = bytearray(data)
        flipped[rng.randrange(len(data))] ^= 1 << rng.randrange(8)
        damaged.append(bytes(flipped))
    clean = untouched = 0
    os.environ["GGCONV_CACHE_DIR"] = runner.env["GGCONV_CACHE_DIR"]
    for i, content in enumerate(damaged):
        run = work / f"damaged-{i}"
        shutil.copytree(reference, run)
        (run / "checkpoint.safetensors").write_bytes(content)
        err = io.StringIO()
        with redirect_stderr(err), redirect_stdout(io.StringIO()):
            code = main([*argv, "--epochs", "300", "--resume", str(run)])
        lines = err.getvalue().strip().splitlines()
        clean += (
            code == 2
            and len(lines) == 1
            and lines[0].startswith("error: ")
            and "checkpoint.safetensors" in lines[0]
        )
        untouched += (run / "metrics.json").read_bytes() == (reference / "metrics.json").read_bytes()
        shutil.rmtree(run)
    return {
        "fault": f"a damaged checkpoint under --resume ({count} truncated, {count} bit-flipped)",
        "injected": len(damaged),
        "runs": len(damaged),
        "completed": clean,
        "lost": len(damaged) - clean,
        "corrupted": len(damaged) - untouched,
    }


# ----------------------------------------------------------------------------- SIGKILL
def sigkills(
    work: Path, runs: int = 20, seed: int = 0, commands=tuple(COMMANDS), after_checkpoint: bool = False
) -> dict:
    """``runs`` commands (those of ``commands`` in turn) SIGKILLed at a random time over the
    fault-free run's length, then resumed. ``after_checkpoint``: the random time counts from the
    first checkpoint instead, over 0.2 s (a kill that certainly has one to resume from)."""
    runner = Runner(work)
    rng = random.Random(seed)
    references, lengths = {}, {}
    for command in commands:
        out = work / f"reference-{command}"
        t0 = time.monotonic()
        if runner.run(command, "builtin:sphere", *COMMANDS[command], "--out", out).returncode != 0:
            raise RuntimeError(f"the fault-free {command} run failed")
        references[command], lengths[command] = out, time.monotonic() - t0
    exact = refused = finished_first = bad = 0
    cases = []
    for i in range(runs):
        command = commands[i % len(commands)]
        argv = [command, "builtin:sphere", *COMMANDS[command]]
        out = work / f"killed-{i:02d}-{command}"
        delay = rng.uniform(0.0, 0.2 if after_checkpoint else lengths[command])
        proc = runner.start(*argv, "--out", out)
        if after_checkpoint:
            wait_for(lambda: (out / "checkpoint.safetensors").exists(), 300, proc)
        try:
            proc.wait(timeout=delay)
            killed = False
            finished_first += 1
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
            killed = True
        resumed = runner.run(*argv, "--resume", out)
        if resumed.returncode == 0:
            same = (out / RESULT[command]).read_bytes() == (
                references[command] / RESULT[command]
            ).read_bytes()
            exact += same and killed
            bad += not same
            outcome = "bit for bit" if same else "DIFFERS"
        elif clean_error(resumed) and "nothing to resume" in resumed.stderr:
            refused += 1
            outcome = "refused: no checkpoint yet"
        else:
            bad += 1
            outcome = f"FAILED: {resumed.stderr.strip().splitlines()[-1:]}"
        cases.append({"command": command, "delay": round(delay, 2), "killed": killed, "outcome": outcome})
    return {
        "fault": f"SIGKILL at a random time, then --resume ({runs} runs of {' and '.join(commands)})",
        "injected": runs - finished_first,
        "runs": runs,
        "completed": runs - bad,
        "lost": bad,
        "corrupted": sum(c["outcome"] == "DIFFERS" for c in cases),
        "exact": exact,
        "refused": refused,
        "finished_before_the_kill": finished_first,
        "cases": cases,
    }


# ----------------------------------------------------------------------------- the record
def main() -> None:
    from _results import add_output_arguments, finish, header  # noqa: E402  (benchmarks/ is on sys.path)

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--kills", type=int, default=3, help="worker processes killed per batch (default 3)")
    parser.add_argument("--sigkills", type=int, default=20, help="SIGKILLed runs (default 20)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--work", type=Path, default=ROOT / "ggconv-out" / "faults")
    add_output_arguments(parser)
    args = parser.parse_args()
    if args.work.exists():
        shutil.rmtree(args.work)
    t0 = time.perf_counter()
    reference = eigen_reference(Runner(args.work), args.work / "reference")
    rows = [
        local_worker(args.work / "local", args.kills),
        dask_worker(args.work / "dask", args.kills),
        *disk_full(args.work / "disk", reference=reference),
        two_writers(args.work / "writers"),
        damaged_checkpoints(args.work / "checkpoint", seed=args.seed, reference=reference),
        sigkills(args.work / "sigkill", args.sigkills, args.seed),
    ]
    for row in rows:
        print(json.dumps(row), flush=True)
    text = (
        header(
            f"--kills {args.kills} --sigkills {args.sigkills} --seed {args.seed}{' --record' if args.record else ''}",
            machine_note="; every command one thread (OMP_NUM_THREADS=1)",
            date_note=f"; {time.perf_counter() - t0:.0f} s in all",
        )
        + "\n\n"
        "| fault | faults injected | runs | runs completed | meshes/runs lost | outputs corrupted |\n"
        "|---|---|---|---|---|---|\n"
        + "".join(
            f"| {r['fault']} | {r['injected']} | {r['runs']} | {r['completed']} | {r['lost']} | "
            f"{r['corrupted']} |\n"
            for r in rows
        )
    )
    sig = rows[-1]
    text += (
        f"\nSIGKILL: of the {sig['injected']} runs killed, {sig['exact']} resumed and ended bit for bit where "
        f"the fault-free run ends and {sig['refused']} were refused in words (killed before their first "
        f"checkpoint); {sig['finished_before_the_kill']} finished before its kill time came (its --resume "
        "ended where it had). "
        "Disk full: the error lines were "
        + "; ".join(f"`{r['message']}`" for r in rows if r["fault"].startswith("disk full"))
        + ".\n"
    )
    finish(args, "faults", "Faults: injected and counted (issue 29)", text)


if __name__ == "__main__":
    main()

"""Fuzz the loaders: mutated mesh files through ``ggconv info --json``, each under a time and a memory limit.

    python benchmarks/robustness/fuzz_inputs.py [--count 1000] [--state-files 300] [--seed 0] [--timeout 20] [--memory-gib 4]
        [--next-stage 50] [--work DIR] [--record]

Seeds: small valid files of every format we read (OBJ with UVs and a quad, OFF, ASCII and binary
PLY in both byte orders, ASCII and binary STL, GLB). Mutations: truncation, byte flips, header
counts from 0 to 2^63, NaN / inf / 1e308 coordinates, negative and out-of-range indices (OBJ's
relative ones too), faces of 0-2 vertices, repeated faces, all-coincident vertices, non-UTF-8 and
NUL bytes, a 10 MB line, CRLF and mixed line ends, repeated and shuffled lines; and the empty file,
a directory and a file without read permission. Each file runs ``ggconv info FILE --json
--no-cache`` (``cli.main`` in a child forked from a process that has imported ggconv once, so a
thousand files take minutes, not the hour a fresh interpreter each would), and is classified:

* ok — exit 0 and one JSON object on stdout;
* clean error — exit 2, the last stderr line starts with ``error:``, no traceback;
* crash — anything else (a traceback, another exit status, a signal);
* hang — still running after ``--timeout`` seconds (killed);
* blow-up — resident memory above ``--memory-gib`` (killed).

Then ``--next-stage`` of the accepted files run ``eigen FILE --ne 2 --epochs 5`` and ``denoise FILE
--method ggnn --epochs 5`` the same way; a run that exits 0 must have finite outputs.

Then ``--state-files`` model and checkpoint files — the valid ones, truncations, bit flips, lying
header lengths, huge shapes and offsets, changed dtypes, foreign metadata, a ggconv file of the
other kind, foreign ``.pt`` / ``.npz`` / safetensors files, and malicious pickles (``os.system``,
``exec``, ``subprocess``, also renamed ``.safetensors``) that would write a marker file if their
code ran — each read by ``denoise builtin:sphere --model FILE`` or ``eigen --resume`` of a run
whose checkpoint it is; a marker makes its class "executed code".

Target: no crash, hang, blow-up or code run. The files that are neither ok nor a clean error are kept
under ``--work`` with their stderr; every class found becomes a test (tests/conftest.py).
``--record`` writes section ``fuzz`` of RESULTS.md.
"""

from __future__ import annotations

import argparse
import collections
import io
import json
import os
import random
import re
import shutil
import signal
import struct
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/: the shared helpers
from _results import add_output_arguments, code_commit, finish, header  # noqa: E402  (benchmarks/ is on sys.path)

ROOT = Path(__file__).resolve().parents[2]


# ----------------------------------------------------------------------------- seeds
def _seeds() -> dict[str, bytes]:
    import numpy as np
    import trimesh

    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 0.5]], dtype=np.float64)
    tri = [(0, 2, 1), (0, 1, 3), (0, 3, 2), (1, 2, 3)]
    obj = (
        "# seed\n" + "".join(f"v {a:g} {b:g} {c:g}\n" for a, b, c in v) + "vt 0 0\nvt 1 0\nvt 0 1\nvt 1 1\n"
        "f 1/1 3/3 2/2\nf 1/1 2/2 4/4\nf 1 4 3\nf 2 3 4\nf 2 5 3 4\n"
    ).encode()
    off = (
        "OFF\n5 5 0\n"
        + "".join(f"{a:g} {b:g} {c:g}\n" for a, b, c in v)
        + "".join(f"3 {a} {b} {c}\n" for a, b, c in tri)
        + "4 1 4 2 3\n"
    ).encode()

    def ply(fmt: str) -> bytes:
        head = (
            f"ply\nformat {fmt} 1.0\ncomment seed\nelement vertex {len(v)}\nproperty float x\nproperty float y\n"
            f"property float z\nelement face {len(tri)}\nproperty list uchar int vertex_indices\nend_header\n"
        ).encode()
        if fmt == "ascii":
            return (
                head
                + "".join(f"{a:g} {b:g} {c:g}\n" for a, b, c in v).encode()
                + "".join(f"3 {a} {b} {c}\n" for a, b, c in tri).encode()
            )
        e = "<" if fmt == "binary_little_endian" else ">"
        return head + v.astype(e + "f4").tobytes() + b"".join(struct.pack(e + "B3i", 3, *t) for t in tri)

    mesh = trimesh.Trimesh(v[:4], tri, process=False)
    stl_ascii = trimesh.exchange.stl.export_stl_ascii(mesh).encode()
    stl_binary = trimesh.exchange.stl.export_stl(mesh)
    glb = mesh.export(file_type="glb")
    return {
        "seed.obj": obj,
        "seed.off": off,
        "ascii.ply": ply("ascii"),
        "le.ply": ply("binary_little_endian"),
        "be.ply": ply("binary_big_endian"),
        "ascii.stl": stl_ascii,
        "binary.stl": stl_binary,
        "seed.glb": glb,
    }


# ----------------------------------------------------------------------------- mutations
NUMBER = re.compile(rb"-?\d+(\.\d+)?(e[-+]?\d+)?")
HUGE_COUNTS = [
    b"0",
    b"1",
    b"2",
    b"-1",
    b"255",
    b"65536",
    b"2147483647",
    b"4294967296",
    b"9223372036854775807",
    b"18446744073709551616",
]
BAD_NUMBERS = [b"nan", b"inf", b"-inf", b"1e308", b"-1e308", b"1e-320", b"1e400", b"0x10", b"--1", b""]
BAD_INDICES = [b"0", b"-1", b"-99", b"99", b"2147483648", b"-2147483649", b"1.5", b"x"]


def _replace_number(data: bytes, rng: random.Random, choices) -> bytes:
    found = list(NUMBER.finditer(data))
    if not found:
        return data
    m = rng.choice(found)
    return data[: m.start()] + rng.choice(choices) + data[m.end() :]


def _lines(data: bytes) -> list[bytes]:
    return data.split(b"\n")


def _text_mutation(kind: str, data: bytes, rng: random.Random) -> bytes:
    lines = _lines(data)
    if kind == "counts":  # a header count (the first numbers of the file) made huge/zero/negative
        head = data[:200]
        found = list(NUMBER.finditer(head))
        if found:
            m = rng.choice(found[:6])
            return data[: m.start()] + rng.choice(HUGE_COUNTS) + data[m.end() :]
        return data
    if kind == "coordinate":
        return _replace_number(data, rng, BAD_NUMBERS)
    if kind == "index":  # an index of a face line (OBJ: f, OFF / PLY: lines after the vertices)
        face_lines = [i for i, ln in enumerate(lines) if ln.startswith(b"f ")] or list(
            range(len(lines) // 2, len(lines))
        )
        i = rng.choice(face_lines)
        lines[i] = _replace_number(lines[i], rng, BAD_INDICES) if lines[i] else lines[i]
        return b"\n".join(lines)
    if kind == "short-face":  # a face of 0, 1 or 2 vertices
        face_lines = [i for i, ln in enumerate(lines) if ln.startswith(b"f ")]
        k = rng.randint(0, 2)
        if face_lines:
            lines[rng.choice(face_lines)] = b"f" + b"".join(b" %d" % (j + 1) for j in range(k))
        else:
            idx = rng.randrange(len(lines) // 2, len(lines))
            lines[idx] = b"%d" % k + b"".join(b" %d" % j for j in range(k))
        return b"\n".join(lines)
    if kind == "repeat-faces":
        i = rng.randrange(len(lines) // 2, len(lines))
        return b"\n".join(lines[:i] + [lines[i]] * rng.randint(2, 50) + lines[i + 1 :])
    if kind == "coincident":  # every vertex at one point
        return re.sub(rb"^(v |)(-?[\d.]+) (-?[\d.]+) (-?[\d.]+)$", rb"\g<1>1 1 1", data, flags=re.M)
    if kind == "shuffle":
        body = lines[1:]
        rng.shuffle(body)
        return b"\n".join(lines[:1] + body)
    if kind == "crlf":
        return (
            data.replace(b"\n", b"\r\n")
            if rng.random() < 0.5
            else b"".join(ln + rng.choice([b"\n", b"\r\n", b"\r"]) for ln in lines)
        )
    if kind == "long-line":
        i = rng.randrange(len(lines))
        return b"\n".join(lines[:i] + [b"v " + b"1 " * 5_000_000] + lines[i:])
    raise ValueError(kind)


def _byte_mutation(kind: str, data: bytes, rng: random.Random) -> bytes:
    b = bytearray(data)
    if kind == "truncate":
        return bytes(b[: rng.randrange(len(b))])
    if kind == "flip":
        for _ in range(rng.randint(1, 8)):
            b[rng.randrange(len(b))] ^= 1 << rng.randrange(8)
        return bytes(b)
    if kind == "non-utf8":
        at = rng.randrange(len(b))
        return bytes(
            b[:at]
            + bytes(rng.choice([0x80, 0xC3, 0xE9, 0xFF, 0xFE]) for _ in range(rng.randint(1, 8)))
            + b[at:]
        )
    if kind == "nul":
        at = rng.randrange(len(b))
        return bytes(b[:at] + b"\0" * rng.choice([1, 16, 1000]) + b[at:])
    if kind == "binary-count":  # the 32-bit counts of a binary STL / PLY body
        at = rng.randrange(max(len(b) - 4, 1))
        b[at : at + 4] = struct.pack("<I", rng.choice([0, 1, 2**31 - 1, 2**32 - 1, 10**9]))
        return bytes(b)
    raise ValueError(kind)


TEXT_KINDS = [
    "counts",
    "coordinate",
    "index",
    "short-face",
    "repeat-faces",
    "coincident",
    "shuffle",
    "crlf",
    "long-line",
]
BYTE_KINDS = ["truncate", "flip", "non-utf8", "nul", "binary-count"]
TEXT_SEEDS = ("seed.obj", "seed.off", "ascii.ply", "ascii.stl")


def generate(folder: Path, count: int, seed: int) -> list[tuple[Path, str]]:
    """``count`` mutated files (plus the special cases) in ``folder``: (path, mutation)."""
    rng = random.Random(seed)
    seeds = _seeds()
    folder.mkdir(parents=True, exist_ok=True)
    cases: list[tuple[Path, str]] = []
    for name, data in seeds.items():  # the seeds themselves must load
        (folder / name).write_bytes(data)
        cases.append((folder / name, "none"))
    special = folder / "special"
    special.mkdir(exist_ok=True)
    (special / "empty.obj").write_bytes(b"")
    (special / "a-folder.ply").mkdir(exist_ok=True)
    (special / "unreadable.off").write_bytes(seeds["seed.off"])
    os.chmod(special / "unreadable.off", 0)
    cases += [
        (special / "empty.obj", "empty"),
        (special / "a-folder.ply", "directory"),
        (special / "unreadable.off", "no read permission"),
    ]
    names = sorted(seeds)
    for i in range(count - len(cases)):
        name = names[i % len(names)]
        kinds = BYTE_KINDS + (TEXT_KINDS if name in TEXT_SEEDS else [])
        chain = [rng.choice(kinds) for _ in range(1 if rng.random() < 0.7 else 2)]
        data = seeds[name]
        for kind in chain:
            data = (_text_mutation if kind in TEXT_KINDS else _byte_mutation)(kind, data, rng)
        path = folder / f"{i:05d}-{'+'.join(chain)}-{name}"
        path.write_bytes(data)
        cases.append((path, "+".join(chain)))
    return cases


# ----------------------------------------------------------------------------- running
def _rss_bytes(pid: int) -> int:
    try:
        with open(f"/proc/{pid}/statm") as fh:
            return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, IndexError, ValueError):
        return 0


def run_case(
    path: Path, timeout: float, memory: int, out: Path, argv: list[str] | None = None, finite=None
) -> dict:
    """``ggconv info PATH --json --no-cache`` (or ``argv``) in a forked child; the class and the
    child's stderr. ``finite()``, if given, checks the outputs of a run that exits 0."""
    from ggconv import cli

    argv = argv or ["info", str(path), "--json", "--no-cache"]

    stdout, stderr = out / "stdout", out / "stderr"
    t0 = time.perf_counter()
    pid = os.fork()
    if pid == 0:  # the child: the command, then exit with its status
        code = 1
        try:
            fd_out = os.open(stdout, os.O_WRONLY | os.O_CREAT | os.O_TRUNC)
            fd_err = os.open(stderr, os.O_WRONLY | os.O_CREAT | os.O_TRUNC)
            os.dup2(fd_out, 1)
            os.dup2(fd_err, 2)
            sys.stdout = io.TextIOWrapper(os.fdopen(1, "wb", buffering=0), write_through=True)
            sys.stderr = io.TextIOWrapper(os.fdopen(2, "wb", buffering=0), write_through=True)
            code = cli.main(argv)
        except BaseException:  # what escapes main() is a crash: show it as Python would
            import traceback

            traceback.print_exc()
            code = 1
        finally:
            os._exit(code if isinstance(code, int) else 1)
    status, peak, verdict = None, 0, None
    while True:
        done, raw = os.waitpid(pid, os.WNOHANG)
        if done:
            status = raw
            break
        peak = max(peak, _rss_bytes(pid))
        if peak > memory:
            verdict = "blow-up"
        elif time.perf_counter() - t0 > timeout:
            verdict = "hang"
        if verdict:
            os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
            break
        time.sleep(0.01)
    err = stderr.read_text(errors="replace") if stderr.exists() else ""
    text = stdout.read_text(errors="replace") if stdout.exists() else ""
    if verdict is None:
        code = os.waitstatus_to_exitcode(status)
        lines = [ln for ln in err.splitlines() if ln.strip()]
        if code == 0 and finite is not None:
            verdict = "ok" if finite() else "non-finite output"
        elif code == 0:
            try:
                json.loads(text)
                verdict = "ok"
            except ValueError:
                verdict = "crash"
        elif code == 2 and lines and lines[-1].startswith("error:") and "Traceback" not in err:
            verdict = "clean error"
        else:
            verdict = "crash"
    return {
        "file": path.name,
        "class": verdict,
        "seconds": time.perf_counter() - t0,
        "peak_bytes": peak,
        "stderr": err.strip().splitlines()[-1][:300] if err.strip() else "",
    }


def next_stage(
    rows: list[dict], files: Path, sample: int, seed: int, timeout: float, memory: int, scratch: Path
) -> list[dict]:
    """``eigen --epochs 5`` and ``denoise --method ggnn --epochs 5`` on a sample of the files
    ``info`` accepted (a mesh that loads can still have no area, one face or isolated vertices)."""
    import numpy as np

    accepted = sorted(r["file"] for r in rows if r["class"] == "ok" and (files / r["file"]).is_file())
    chosen = random.Random(seed).sample(accepted, min(sample, len(accepted)))
    out = []
    for name in chosen:
        path = str(files / name)
        eigen, denoise = scratch / "eigen", scratch / "denoise"
        for command, argv, result in (
            (
                "eigen",
                [
                    "eigen",
                    path,
                    "--ne",
                    "2",
                    "--epochs",
                    "5",
                    "--quiet",
                    "--no-pictures",
                    "--overwrite",
                    "--out",
                    str(eigen),
                ],
                eigen / "eigenfunctions.npy",
            ),
            (
                "denoise",
                [
                    "denoise",
                    path,
                    "--method",
                    "ggnn",
                    "--epochs",
                    "5",
                    "--quiet",
                    "--no-pictures",
                    "--overwrite",
                    "--out",
                    str(denoise),
                ],
                denoise / "denoised.obj",
            ),
        ):

            def finite(result=result):
                if result.suffix == ".npy":
                    return bool(np.isfinite(np.load(result)).all())
                values = [
                    float(t)
                    for line in result.read_text().splitlines()
                    if line.startswith("v ")
                    for t in line.split()[1:4]
                ]
                return bool(np.isfinite(values).all())

            row = run_case(files / name, timeout, memory, scratch, argv, finite)
            out.append({**row, "command": command})
    return out


# ----------------------------------------------------------------------------- model and checkpoint files
class _Payload:
    """Pickled, a call of ``function(*args)``: what a malicious model file runs when unpickled."""

    def __init__(self, function, *args):
        self.function, self.args = function, args

    def __reduce__(self):
        return (self.function, self.args)


#: the seed checkpoint's run; its resumed runs ask for more epochs than it has, so they train on
_EIGEN_RUN = ["eigen", "builtin:sphere", "--ne", "2", "--optimizer", "adam", "--quiet", "--no-pictures"]


def _state_seeds(folder: Path) -> dict[str, tuple[str, bytes]]:
    """Valid files of each reader: ``(reader, bytes)`` by name; ``reader`` is ``model``
    (``denoise --model``) or ``checkpoint`` (``eigen --resume``). The checkpoint run folder is
    left in ``folder / "run"`` for :func:`state_argv`."""
    from contextlib import redirect_stderr, redirect_stdout

    from ggconv import cli
    from ggconv.denoise import DenoiseConfig, build_model, save_model
    from ggconv.mesh import make_blob, make_sphere

    config = DenoiseConfig()
    save_model(folder / "model.safetensors", build_model(config), config, [make_sphere(2), make_blob(2)], {})
    with redirect_stdout(io.StringIO()), redirect_stderr(io.StringIO()):
        code = cli.main([*_EIGEN_RUN, "--epochs", "5", "--out", str(folder / "run")])
    if code != 0:
        raise RuntimeError("the seed checkpoint's run failed")
    return {
        "model.safetensors": ("model", (folder / "model.safetensors").read_bytes()),
        "checkpoint.safetensors": ("checkpoint", (folder / "run" / "checkpoint.safetensors").read_bytes()),
    }


def _torch_bytes(obj) -> bytes:
    import torch

    buffer = io.BytesIO()
    torch.save(obj, buffer)
    return buffer.getvalue()


def _rewrite_header(data: bytes, rng: random.Random, kind: str) -> bytes:
    """The safetensors header changed: a number (a shape, an offset) made huge or zero, a dtype
    changed, the header length lying, or ggconv's metadata replaced."""
    (n,) = struct.unpack("<Q", data[:8])
    header, body = data[8 : 8 + n], data[8 + n :]
    if kind == "header-length":
        return (
            struct.pack("<Q", rng.choice([0, 1, n - 1, n + 1, len(data), 2**40, 2**64 - 1])) + header + body
        )
    if kind == "header-number":
        found = list(re.finditer(rb"\[(\d+)(,\d+)*\]", header))  # shapes and data offsets
        if found:
            m = rng.choice(found)
            header = header[: m.start()] + b"[" + rng.choice(HUGE_COUNTS[:-1]) + b"]" + header[m.end() :]
    elif kind == "dtype":
        header = re.sub(
            rb'"dtype":"\w+"',
            lambda _: b'"dtype":"' + rng.choice([b"F64", b"I8", b"BOOL", b"XX"]) + b'"',
            header,
            count=1,
        )
    elif kind == "metadata":
        header = re.sub(
            rb'"ggconv":"(\\.|[^"\\])*"',
            rng.choice([b'"ggconv":"{}"', b'"ggconv":"[1]"', b'"ggconv":"{\\"kind\\":\\"model\\"}"']),
            header,
            count=1,
        )
    return struct.pack("<Q", len(header)) + header + body


STATE_KINDS = ["truncate", "flip", "header-length", "header-number", "dtype", "metadata"]


def generate_state_files(folder: Path, count: int, seed: int, markers: Path) -> list[tuple[Path, str, str]]:
    """``count`` model and checkpoint files (plus the special cases): (path, reader, mutation).
    The malicious ones would write a file into ``markers`` if their code ran."""
    import builtins

    import numpy as np
    import torch

    rng = random.Random(seed)
    folder.mkdir(parents=True, exist_ok=True)
    markers.mkdir(parents=True, exist_ok=True)
    seeds = _state_seeds(folder / "seeds")
    cases: list[tuple[Path, str, str]] = []

    def put(name: str, reader: str, mutation: str, data: bytes) -> None:
        path = folder / name
        path.write_bytes(data)
        cases.append((path, reader, mutation))

    for name, (reader, data) in seeds.items():
        put(f"seed-{name}", reader, "none", data)
    for reader in ("model", "checkpoint"):
        marker = markers / f"{reader}.txt"
        evil = {
            "os.system": _Payload(os.system, f"echo PWNED > {marker}"),
            "exec": _Payload(builtins.exec, f"open({str(marker)!r}, 'w').write('PWNED')"),
            "subprocess": _Payload(__import__("subprocess").call, ["touch", str(marker)]),
        }
        for label, payload in evil.items():
            put(
                f"evil-{label}-{reader}.pt",
                reader,
                f"malicious pickle ({label})",
                _torch_bytes({"model": payload, "config": {}, "format": "ggconv-denoise-1"}),
            )
            put(
                f"evil-{label}-{reader}.safetensors",
                reader,
                f"malicious pickle ({label}), renamed",
                __import__("pickle").dumps(payload),
            )
        put(f"foreign-{reader}.pt", reader, "foreign .pt (a state_dict)", _torch_bytes({"w": torch.ones(3)}))
        put(f"foreign-{reader}.npz", reader, "foreign .npz", _npz_bytes(np))
        put(f"empty-{reader}", reader, "empty", b"")
        put(f"text-{reader}", reader, "text", b"not a model\n" * 100)
        put(f"zip-{reader}", reader, "zip archive", _zip_bytes())
        put(f"st-foreign-{reader}", reader, "another program's safetensors", _safetensors_bytes())
        header = json.dumps({"w": {"dtype": "F64", "shape": [2**40, 2**40], "data_offsets": [0, 8]}}).encode()
        put(
            f"huge-shape-{reader}",
            reader,
            "huge declared shape",
            struct.pack("<Q", len(header)) + header + b"\0" * 8,
        )
    other = {"model": seeds["checkpoint.safetensors"][1], "checkpoint": seeds["model.safetensors"][1]}
    for reader, data in other.items():
        put(f"other-kind-{reader}", reader, "a ggconv file of the other kind", data)
    names = sorted(seeds)
    for i in range(count - len(cases)):
        name = names[i % len(names)]
        reader, data = seeds[name]
        mutated = data
        while mutated == data:  # a mutation that happens to change nothing (F64 for F64) is drawn again
            kind = rng.choice(STATE_KINDS)
            mutated = (
                _byte_mutation(kind, data, rng)
                if kind in ("truncate", "flip")
                else _rewrite_header(data, rng, kind)
            )
        put(f"{i:05d}-{kind}-{name}", reader, kind, mutated)
    return cases


def _npz_bytes(np) -> bytes:
    buffer = io.BytesIO()
    np.savez(buffer, w=np.ones(3))
    return buffer.getvalue()


def _zip_bytes() -> bytes:
    import zipfile

    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as z:
        z.writestr("data.pkl", b"\x80\x02}q\x00.")
    return buffer.getvalue()


def _safetensors_bytes() -> bytes:
    import safetensors.torch
    import torch

    return safetensors.torch.save({"weight": torch.ones(2, 2)}, metadata={"format": "pt"})


def state_argv(path: Path, reader: str, seeds: Path, scratch: Path) -> list[str]:
    """The command that reads ``path``: ``denoise --model PATH``, or ``eigen --resume`` of a copy of
    the seed run with ``path`` as its checkpoint (more epochs than it has, so it trains on)."""
    if reader == "model":
        return [
            "denoise",
            "builtin:sphere",
            "--model",
            str(path),
            "--no-pictures",
            "--overwrite",
            "--out",
            str(scratch / "denoised"),
        ]
    run = scratch / "resume"
    if run.exists():
        shutil.rmtree(run)
    shutil.copytree(seeds / "run", run)
    shutil.copyfile(path, run / "checkpoint.safetensors")
    return [*_EIGEN_RUN, "--epochs", "8", "--resume", str(run)]


def run_state_files(
    cases, seeds: Path, markers: Path, timeout: float, memory: int, scratch: Path
) -> list[dict]:
    """Each file through its reader (:func:`state_argv`); a run that exits 0 must have written a
    finite result."""
    import numpy as np

    results = {
        "model": scratch / "denoised" / "denoised.obj",
        "checkpoint": scratch / "resume" / "eigenfunctions.npy",
    }

    def finite(reader: str) -> bool:
        result = results[reader]
        if result.suffix == ".npy":
            return bool(np.isfinite(np.load(result, allow_pickle=False)).all())
        return result.is_file() and all(
            np.isfinite([float(t) for t in line.split()[1:4]]).all()
            for line in result.read_text().splitlines()
            if line.startswith("v ")
        )

    rows = []
    for path, reader, mutation in cases:
        results[reader].unlink(missing_ok=True)
        row = run_case(
            path,
            timeout,
            memory,
            scratch,
            state_argv(path, reader, seeds, scratch),
            lambda reader=reader: finite(reader),
        )
        ran = sorted(p.name for p in markers.iterdir())
        if ran:  # the worst class: the file's code ran
            row["class"] = "executed code"
            for p in markers.iterdir():
                p.unlink()
        rows.append({**row, "reader": reader, "mutation": mutation})
    return rows


def _state_table(rows: list[dict]) -> str:
    """The model and checkpoint files' classes by mutation."""
    classes = ["ok", "clean error", "crash", "hang", "blow-up", "executed code"]
    by = collections.defaultdict(collections.Counter)
    for r in rows:
        by[(r["reader"], r["mutation"].split(" (")[0])][r["class"]] += 1
    largest = max(rows, key=lambda r: r["peak_bytes"])
    return (
        f"\nModel and checkpoint files: {len(rows)}, each read by `denoise builtin:sphere --model FILE` (model) "
        "or `eigen builtin:sphere --resume DIR` with FILE as DIR's checkpoint (checkpoint); the malicious ones "
        f"would write a marker file if their code ran. Largest resident memory {largest['peak_bytes'] / 2**20:.0f} "
        f"MiB ({largest['file']}).\n\n| reader | mutation | "
        + " | ".join(classes)
        + " |\n|---|---|"
        + "---|" * len(classes)
        + "\n"
        + "".join(
            f"| {reader} | {mutation} | " + " | ".join(str(c.get(k, 0)) for k in classes) + " |\n"
            for (reader, mutation), c in sorted(by.items())
        )
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--count", type=int, default=1000, help="files to generate and run (default 1000)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--timeout", type=float, default=20.0, help="seconds per file (default 20)")
    parser.add_argument(
        "--memory-gib", type=float, default=4.0, help="resident memory limit per file (default 4)"
    )
    parser.add_argument(
        "--next-stage",
        type=int,
        default=50,
        metavar="N",
        help="accepted files that then run eigen and denoise for 5 epochs (default 50)",
    )
    parser.add_argument(
        "--state-files",
        type=int,
        default=300,
        metavar="N",
        help="model and checkpoint files to generate and read (default 300)",
    )
    parser.add_argument("--work", type=Path, default=ROOT / "ggconv-out" / "fuzz", help="where the files go")
    add_output_arguments(parser)
    args = parser.parse_args()
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    # imported once, before the forks (each child would otherwise import torch and trimesh itself)
    import robust_laplacian  # noqa: F401
    import safetensors.torch  # noqa: F401  (the state files')
    import trimesh  # noqa: F401

    import ggconv.cli  # noqa: F401
    import ggconv.operators  # noqa: F401
    import ggconv.tasks.denoise  # noqa: F401  (the next stage's)
    import ggconv.tasks.eigen  # noqa: F401
    import ggconv.torch_operators  # noqa: F401

    if args.work.exists():
        for p in args.work.rglob("*"):
            if p.is_file():
                os.chmod(p, 0o644)
        shutil.rmtree(args.work)
    commit = code_commit()  # the code the forks run is the code imported now
    cases = generate(args.work / "files", args.count, args.seed)
    scratch = args.work / "scratch"
    scratch.mkdir(parents=True)
    kept = args.work / "found"
    rows, t0 = [], time.perf_counter()
    for i, (path, mutation) in enumerate(cases):
        row = {**run_case(path, args.timeout, int(args.memory_gib * 2**30), scratch), "mutation": mutation}
        rows.append(row)
        if row["class"] not in ("ok", "clean error"):
            kept.mkdir(exist_ok=True)
            if path.is_file() and os.access(path, os.R_OK):
                shutil.copy(path, kept / path.name)
            (kept / f"{path.name}.stderr").write_text((scratch / "stderr").read_text(errors="replace"))
        if (i + 1) % 100 == 0:
            counts = collections.Counter(r["class"] for r in rows)
            print(
                f"{i + 1}/{len(cases)} files, {time.perf_counter() - t0:.0f} s: {dict(counts)}",
                file=sys.stderr,
            )
    staged = next_stage(
        rows,
        args.work / "files",
        args.next_stage,
        args.seed,
        args.timeout,
        int(args.memory_gib * 2**30),
        scratch,
    )
    state_cases = generate_state_files(
        args.work / "state", args.state_files, args.seed, args.work / "markers"
    )
    state_rows = run_state_files(
        state_cases,
        args.work / "state" / "seeds",
        args.work / "markers",
        args.timeout,
        int(args.memory_gib * 2**30),
        scratch,
    )
    (args.work / "rows.json").write_text(
        json.dumps({"info": rows, "next_stage": staged, "state_files": state_rows}, indent=1)
    )
    counts = collections.Counter(r["class"] for r in rows)
    seeds_ok = all(r["class"] == "ok" for r in rows if r["mutation"] == "none")
    slowest = max(rows, key=lambda r: r["seconds"])
    largest = max(rows, key=lambda r: r["peak_bytes"])
    bad = [r for r in rows + staged + state_rows if r["class"] not in ("ok", "clean error")]
    text = (
        header(
            f"--count {args.count} --state-files {args.state_files} --seed {args.seed}"
            f"{' --record' if args.record else ''}",
            commit=commit,
            machine_note="; one file at a time, `ggconv info FILE --json --no-cache` in a forked child, "
            f"{args.timeout:g} s and {args.memory_gib:g} GiB limits",
        )
        + "\n\n"
        f"{len(rows)} files from {len(_seeds())} seeds (the seeds themselves: {'all ok' if seeds_ok else 'NOT all ok'}), "
        f"{time.perf_counter() - t0:.0f} s in all; slowest {slowest['seconds']:.1f} s ({slowest['file']}), "
        f"largest resident memory {largest['peak_bytes'] / 2**20:.0f} MiB ({largest['file']}).\n\n"
        "| class | files |\n|---|---|\n"
        + "".join(
            f"| {c} | {counts.get(c, 0)} |\n" for c in ("ok", "clean error", "crash", "hang", "blow-up")
        )
        + "\n"
    )
    staged_counts = collections.Counter((r["command"], r["class"]) for r in staged)
    classes = sorted({c for _, c in staged_counts})
    text += (
        f"The next stage: {len(staged) // 2} of the accepted files (drawn with seed {args.seed}) through "
        "`eigen FILE --ne 2 --epochs 5` and `denoise FILE --method ggnn --epochs 5` (a finished run must have "
        "finite outputs):\n\n| command | "
        + " | ".join(classes)
        + " |\n|---|"
        + "---|" * len(classes)
        + "\n"
        + "".join(
            f"| {cmd} | " + " | ".join(str(staged_counts.get((cmd, c), 0)) for c in classes) + " |\n"
            for cmd in ("eigen", "denoise")
        )
        + _state_table(state_rows)
        + "\nTarget: 0 crashes, 0 hangs, 0 blow-ups, no code run (and no non-finite output): "
        + ("**met**.\n" if not bad else f"**not met** ({len(bad)} runs).\n")
    )
    if bad:
        text += "\n| file | class | last stderr line |\n|---|---|---|\n" + "".join(
            f"| {r['file']} {r.get('command', r.get('reader', 'info'))} | {r['class']} | {r['stderr'].replace('|', '/')[:160]} |\n"
            for r in bad[:40]
        )
    finish(args, "fuzz", "Reliability: fuzzed inputs through `ggconv info`, then eigen and denoise", text)


if __name__ == "__main__":
    main()

"""Ctrl-C and SIGTERM in the middle of training: exit status, no temporary files, and a resumed run
that ends bit for bit where the uninterrupted one does (CPU, same thread count)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from helpers import sigint_default

SRC = Path(__file__).resolve().parents[1] / "src"
ENV = dict(
    os.environ,
    PYTHONPATH=str(SRC) + os.pathsep + os.environ.get("PYTHONPATH", ""),
    OMP_NUM_THREADS="1",
    MKL_NUM_THREADS="1",
)

#: (command line without --out, the output compared, how to read it); Adam epochs enough for the
#: signal, sent when the first checkpoint (epoch 10) appears, to arrive during training on a fast
#: machine too (eigen's 8 solved layers: about 12 ms an epoch on this sphere)
COMMANDS = {
    "eigen": (
        [
            "eigen",
            "builtin:sphere",
            "--ne",
            "4",
            "--optimizer",
            "adam",
            "--epochs",
            "150",
            "--checkpoint-every",
            "10",
            "--quiet",
            "--no-pictures",
        ],
        "eigenfunctions.npy",
        np.load,
    ),
    "denoise": (
        [
            "denoise",
            "builtin:sphere",
            "--method",
            "ggnn",
            "--stop",
            "epochs",
            "--epochs",
            "100",
            "--checkpoint-every",
            "10",
            "--quiet",
            "--no-pictures",
        ],
        "denoised.obj",
        lambda p: p.read_bytes(),
    ),
}


def _ggconv(*args, **kwargs):
    return subprocess.Popen(
        [sys.executable, "-m", "ggconv", *args],
        env=ENV,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=sigint_default,
        **kwargs,
    )


def _interrupt_after_first_checkpoint(argv, out: Path, signum) -> subprocess.CompletedProcess:
    proc = _ggconv(*argv, "--out", str(out))
    deadline = time.monotonic() + 300
    while (
        not (out / "checkpoint.safetensors").exists() and proc.poll() is None and time.monotonic() < deadline
    ):
        time.sleep(0.02)
    proc.send_signal(signum)
    stdout, stderr = proc.communicate(timeout=300)
    return subprocess.CompletedProcess(proc.args, proc.returncode, stdout, stderr)


@pytest.mark.parametrize(
    "command, signum, status", [("eigen", signal.SIGINT, 130), ("denoise", signal.SIGTERM, 143)]
)
def test_an_interrupted_run_resumes_to_the_uninterrupted_result_bit_for_bit(
    tmp_path, command, signum, status
):
    argv, output, read = COMMANDS[command]
    straight = _ggconv(*argv, "--out", str(tmp_path / "straight"))
    interrupted = _interrupt_after_first_checkpoint(argv, tmp_path / "parts", signum)
    assert straight.wait(timeout=300) == 0, straight.stderr.read()
    # the results so far are written (none half-written), and the exit status tells a script
    assert interrupted.returncode == status, interrupted.stderr
    assert "interrupted" in interrupted.stderr and "--resume" in interrupted.stderr
    assert (tmp_path / "parts" / output).is_file() and (tmp_path / "parts" / "metrics.json").is_file()
    assert not [p.name for p in (tmp_path / "parts").iterdir() if p.name.endswith(".tmp")]
    resumed = _ggconv(*argv, "--resume", str(tmp_path / "parts"))
    assert resumed.wait(timeout=300) == 0, resumed.stderr.read()
    a, b = read(tmp_path / "straight" / output), read(tmp_path / "parts" / output)
    assert np.array_equal(a, b) if isinstance(a, np.ndarray) else a == b

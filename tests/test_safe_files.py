"""Files we read are data: model and checkpoint files never run code, and damaged ones are refused.

Each reader (``denoise --model``, ``--resume`` of the training commands, the field checkpoint) is
handed a pickle whose loading would run a shell command that writes a marker file: the command
must exit 2 with one ``error:`` line, and the marker must not exist.
"""

from __future__ import annotations

import json
import math
import os
import re
import struct
from pathlib import Path

import numpy as np
import pytest
import torch

from ggconv.cli import main
from ggconv.serialization import StateFileError, load_state, save_state

SRC = Path(__file__).resolve().parents[1] / "src" / "ggconv"


class _Evil:
    """Pickled, this is a call of ``os.system``: loading the pickle would run the command."""

    def __init__(self, command: str):
        self.command = command

    def __reduce__(self):
        return (os.system, (self.command,))


def _evil_file(path: Path, marker: Path) -> Path:
    torch.save({"model": _Evil(f"echo PWNED > {marker}"), "config": {}, "format": "ggconv-denoise-1"}, path)
    return path


def _one_error(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: "), err
    return err[0]


def test_the_malicious_file_would_run_its_code_if_unpickled(tmp_path):
    """The test's own premise: the file below does run the command when unpickled."""
    marker = tmp_path / "pwned.txt"
    torch.load(_evil_file(tmp_path / "evil.pt", marker), weights_only=False)
    assert marker.read_text().strip() == "PWNED"


@pytest.mark.parametrize("name", ["evil.pt", "evil.safetensors"])
def test_denoise_model_that_is_a_pickle_is_refused_without_running_it(tmp_path, capsys, name):
    marker = tmp_path / "pwned.txt"
    model = _evil_file(tmp_path / name, marker)
    assert main(["denoise", "builtin:blob", "--model", str(model), "--out", str(tmp_path / "o")]) == 2
    message = _one_error(capsys)
    assert str(model) in message and "pickle" in message and "denoise-train" in message
    assert not marker.exists()
    assert not (tmp_path / "o" / "metrics.json").exists()


@pytest.mark.parametrize("name", ["checkpoint.safetensors", "checkpoint.pt"])
def test_resume_from_a_pickled_checkpoint_is_refused_without_running_it(tmp_path, capsys, name):
    marker = tmp_path / "pwned.txt"
    run = tmp_path / "run"
    run.mkdir()
    _evil_file(run / name, marker)
    argv = [
        "eigen",
        "builtin:sphere",
        "--ne",
        "4",
        "--epochs",
        "5",
        "--quiet",
        "--no-pictures",
        "--resume",
        str(run),
    ]
    assert main(argv) == 2
    message = _one_error(capsys)
    assert name in message and "pickle" in message and "--overwrite" in message
    assert not marker.exists()


def test_field_resume_from_a_pickled_checkpoint_is_refused_without_running_it(tmp_path, capsys, tiny_data):
    from ggconv.tasks.field import CHECKPOINT_NAME

    marker = tmp_path / "pwned.txt"
    run = tmp_path / "run"
    run.mkdir()
    _evil_file(run / CHECKPOINT_NAME, marker)
    argv = ["field", str(tiny_data), "--embedding", "xyz", "--epochs", "1", "--quiet", "--resume", str(run)]
    assert main(argv) == 2
    assert CHECKPOINT_NAME in _one_error(capsys)
    assert not marker.exists()


#: code that would unpickle or evaluate what it reads; ``torch.load`` is gone altogether
FORBIDDEN = [
    r"weights_only\s*=\s*False",
    r"\bpickle\.loads?\b",
    r"\bimport pickle\b",
    r"allow_pickle\s*=\s*True",
    r"(?<![.\w])eval\(",
    r"(?<![.\w])exec\(",
    r"(?<![.\w])torch\.load\(",
    r"\bmarshal\.",
    r"\bshelve\.",
    r"\byaml\.load\(",
    r"\bjoblib\.load\(",
]


def test_no_source_file_unpickles_or_evaluates_what_it_reads():
    found = []
    for path in sorted(SRC.rglob("*.py")):
        for number, line in enumerate(path.read_text().splitlines(), 1):
            found += [
                f"{path.relative_to(SRC)}:{number}: {line.strip()}"
                for rule in FORBIDDEN
                if re.search(rule, line)
            ]
    assert not found, "\n".join(found)
    # the rules do match what they forbid
    assert all(
        any(re.search(rule, text) for rule in FORBIDDEN)
        for text in (
            "torch.load(f, weights_only=False)",
            "pickle.load(f)",
            "np.load(f, allow_pickle=True)",
            "eval(text)",
            "exec(code)",
        )
    )
    assert not any(re.search(rule, "model.eval()") for rule in FORBIDDEN)


def test_np_load_everywhere_refuses_pickles():
    """``np.load`` reads arrays; it may unpickle object arrays only with ``allow_pickle=True``,
    and each call says ``allow_pickle=False`` so that no numpy default decides."""
    calls = [
        (path, line)
        for path in SRC.rglob("*.py")
        for line in path.read_text().splitlines()
        if re.search(r"\bnp\.load\(", line)
    ]
    assert calls and all("allow_pickle=False" in line for _, line in calls), calls


# ----------------------------------------------------------------------------- the format itself
def _state():
    m = torch.nn.Linear(3, 2)
    opt = torch.optim.Adam(m.parameters())
    m(torch.ones(4, 3)).sum().backward()
    opt.step()
    return {
        "model": m.state_dict(),
        "optimizer": opt.state_dict(),
        "rng": torch.get_rng_state(),
        "triangles": np.arange(12, dtype=np.int64).reshape(4, 3),
        "levels": (0.1, 0.5),
        "none": None,
        "history": [{"epoch": 1, "loss": 1 / 3, "ER": float("inf")}],
        "nan": float("nan"),
        "$key": True,
        "ints": {3: "three", (1, 2): [np.float32(0.5)]},
        "empty": torch.empty(0, 3),
        "half": torch.arange(4, dtype=torch.bfloat16),
    }


def _equal(a, b) -> bool:
    if isinstance(a, torch.Tensor):
        return isinstance(b, torch.Tensor) and a.dtype == b.dtype and a.shape == b.shape and torch.equal(a, b)
    if isinstance(a, np.ndarray):
        return isinstance(b, np.ndarray) and a.dtype == b.dtype and np.array_equal(a, b)
    if isinstance(a, dict):
        return isinstance(b, dict) and list(a) == list(b) and all(_equal(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)):
        return type(a) is type(b) and len(a) == len(b) and all(_equal(x, y) for x, y in zip(a, b))
    if isinstance(a, float) and math.isnan(a):
        return isinstance(b, float) and math.isnan(b)
    return a == b and (type(a) is type(b) or isinstance(a, np.generic))


def test_a_state_comes_back_value_for_value(tmp_path):
    state = _state()
    path = save_state(tmp_path / "s.safetensors", state, "test")
    assert _equal(state, load_state(path, "test", what="a test file", remedy="none"))
    assert not _equal(state, {**state, "levels": [0.1, 0.5]})  # the comparison tells a tuple from a list
    # the same state gives the same bytes (a model file's checksum identifies its contents)
    again = [save_state(tmp_path / f"again{i}.safetensors", state, "test").read_bytes() for i in range(8)]
    assert all(data == path.read_bytes() for data in again)


def test_values_that_would_not_come_back_are_refused_when_saving(tmp_path):
    for value in (Path("x"), {1.5j}, np.array(["a"], dtype=object), torch.eye(2).to_sparse()):
        with pytest.raises(TypeError):
            save_state(tmp_path / "s.safetensors", {"x": value}, "test")
    assert not (tmp_path / "s.safetensors").exists()


def _header(data: bytes) -> tuple[dict, int]:
    (n,) = struct.unpack("<Q", data[:8])
    return json.loads(data[8 : 8 + n]), n


def _with_header(data: bytes, header: dict) -> bytes:
    _, n = _header(data)
    text = json.dumps(header).encode()
    return struct.pack("<Q", len(text)) + text + data[8 + n :]


def test_damaged_foreign_and_other_kinds_of_file_are_refused_in_words(tmp_path):
    import safetensors.torch

    path = save_state(tmp_path / "s.safetensors", _state(), "test")
    data = path.read_bytes()
    header, n = _header(data)
    ours = json.loads(header["__metadata__"]["ggconv"])

    def rewritten(**changes) -> bytes:
        return _with_header(data, {**header, "__metadata__": {"ggconv": json.dumps({**ours, **changes})}})

    cases = {
        "truncated": (data[: len(data) // 2], "damaged"),
        "a flipped bit in a tensor": (data[:-3] + bytes([data[-3] ^ 0x10]) + data[-2:], "damaged"),
        "a changed value in the JSON": (
            rewritten(state=ours["state"].replace('"epoch":1', '"epoch":2')),
            "damaged",
        ),
        "a huge declared shape": (
            _with_header(data, {**header, "0": {**header["0"], "shape": [10**12, 10**6]}}),
            "damaged",
        ),
        "another kind": (rewritten(kind="denoise-model"), "ggconv denoise-model file"),
        "foreign safetensors": (safetensors.torch.save({"w": torch.ones(2)}), "not a test file"),
        "empty": (b"", "not a test file"),
        "text": (b"hello world, this is not a model\n" * 10, "not a test file"),
        "a declared header past the end": (struct.pack("<Q", 2**62) + b"{}", "not a test file"),
        "a zip archive": (_zip(tmp_path), "a zip archive"),
        "a Python pickle": (__import__("pickle").dumps({"a": 1}), "a Python pickle"),
        "a PyTorch pickle": (_torch_file(tmp_path), "a PyTorch pickle"),
    }
    assert cases["a changed value in the JSON"][0] != data
    for case, (content, words) in cases.items():
        target = tmp_path / "case.safetensors"
        target.write_bytes(content)
        with pytest.raises(StateFileError) as info:
            load_state(target, "test", what="a test file", remedy="make another")
        message = str(info.value)
        assert str(target) in message and words in message, (case, message)
        assert "\n" not in message
    with pytest.raises(StateFileError, match="no such file"):
        load_state(tmp_path / "missing", "test", what="a test file", remedy="make another")


def _zip(tmp_path: Path) -> bytes:
    import zipfile

    with zipfile.ZipFile(tmp_path / "a.zip", "w") as z:
        z.writestr("readme.txt", "not a model")
    return (tmp_path / "a.zip").read_bytes()


def _torch_file(tmp_path: Path) -> bytes:
    torch.save({"w": torch.ones(2)}, tmp_path / "t.pt")
    return (tmp_path / "t.pt").read_bytes()


def test_a_file_larger_than_the_memory_limit_is_refused_before_it_is_read(tmp_path, monkeypatch):
    path = save_state(tmp_path / "big.safetensors", {"w": torch.zeros(5_000_000)}, "test")  # 20 MB
    monkeypatch.setenv("GGCONV_MAX_MEMORY", "450M")  # the process (400M) + 3 x 20 MB
    with pytest.raises(Exception, match="needed") as info:
        load_state(path, "test", what="a test file", remedy="none")
    assert "StateFileError" not in type(info.value).__name__ and "reading" in str(info.value)


# ----------------------------------------------------------------------------- checkpoints under --resume
EIGEN = [
    "eigen",
    "builtin:sphere",
    "--ne",
    "4",
    "--optimizer",
    "adam",
    "--epochs",
    "30",
    "--checkpoint-every",
    "10",
    "--quiet",
    "--no-pictures",
]


@pytest.fixture(scope="module")
def eigen_run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("eigen") / "run"
    assert main([*EIGEN, "--out", str(out)]) == 0
    return out


@pytest.mark.parametrize("damage", ["truncated", "bit-flipped", "empty", "a folder"])
def test_a_damaged_checkpoint_is_refused_naming_the_file(eigen_run, tmp_path, capsys, damage):
    import shutil

    run = tmp_path / "run"
    shutil.copytree(eigen_run, run)
    checkpoint = run / "checkpoint.safetensors"
    data = checkpoint.read_bytes()
    if damage == "truncated":
        checkpoint.write_bytes(data[: len(data) - 100])
    elif damage == "bit-flipped":
        checkpoint.write_bytes(data[:-50] + bytes([data[-50] ^ 1]) + data[-49:])
    elif damage == "empty":
        checkpoint.write_bytes(b"")
    else:
        checkpoint.unlink()
        checkpoint.mkdir()
    before = (run / "metrics.json").read_bytes()
    capsys.readouterr()
    assert main([*EIGEN, "--epochs", "40", "--resume", str(run)]) == 2
    message = _one_error(capsys)
    assert str(checkpoint) in message, message
    assert (run / "metrics.json").read_bytes() == before  # nothing restarted from epoch 0


def test_a_checkpoint_of_another_network_is_refused_in_words(eigen_run, tmp_path, capsys):
    """A well-formed checkpoint whose weights or optimizer state do not fit this run's network."""
    import shutil

    from ggconv.training import read_checkpoint, write_checkpoint

    for part in ("model", "optimizer"):
        run = tmp_path / part
        shutil.copytree(eigen_run, run)
        state = read_checkpoint(run)
        if part == "model":
            state["model"] = {k: torch.zeros(7, 7) for k in state["model"]}
        else:
            state["optimizer"]["state"][0]["exp_avg"] = torch.zeros(5, 5, 5)
        write_checkpoint(run / "checkpoint.safetensors", state)
        capsys.readouterr()
        assert main([*EIGEN, "--epochs", "40", "--resume", str(run)]) == 2
        message = _one_error(capsys)
        assert "checkpoint.safetensors" in message and "does not fit" in message, message


def test_a_model_whose_configuration_asks_for_a_huge_network_is_refused_before_building_it(tmp_path, capsys):
    from ggconv.denoise import MODEL_KIND, DenoiseConfig, build_model

    config = DenoiseConfig()
    weights = build_model(config).state_dict()
    from dataclasses import asdict

    state = {
        "state_dict": weights,
        "config": {**asdict(config), "width": 10**7, "layers": 10**4},
        "n_vertices": None,
        "triangles": None,
        "meshes": ["x"],
    }
    save_state(tmp_path / "huge.safetensors", state, MODEL_KIND)
    assert (
        main(
            [
                "denoise",
                "builtin:blob",
                "--model",
                str(tmp_path / "huge.safetensors"),
                "--out",
                str(tmp_path / "o"),
            ]
        )
        == 2
    )
    assert "not those of the network" in _one_error(capsys)
    state["config"] = {**asdict(config), "p": 7.0}
    save_state(tmp_path / "bad.safetensors", state, MODEL_KIND)
    assert (
        main(
            [
                "denoise",
                "builtin:blob",
                "--model",
                str(tmp_path / "bad.safetensors"),
                "--out",
                str(tmp_path / "o"),
            ]
        )
        == 2
    )
    assert "--p" in _one_error(capsys)

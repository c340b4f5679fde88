"""Shared fixtures: the public test meshes and a set of bad mesh files built on the fly."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pytest

SHARED_MESHES = Path(__file__).resolve().parents[1].parent / "shared" / "meshes"


@pytest.fixture(scope="session")
def shared_meshes() -> Path:
    """``../shared/meshes`` beside the project (see its README.md); skip when absent."""
    if not SHARED_MESHES.is_dir():
        pytest.skip(f"public test meshes not found at {SHARED_MESHES} (see ../shared/meshes/README.md)")
    return SHARED_MESHES


def _ply_header(fmt: str, n_vertices: int, n_faces: int) -> bytes:
    return (
        f"ply\nformat {fmt} 1.0\nelement vertex {n_vertices}\nproperty float x\nproperty float y\n"
        f"property float z\nelement face {n_faces}\nproperty list uchar int vertex_indices\nend_header\n"
    ).encode()


def build_bad_mesh_files(folder: Path) -> dict[str, Path]:
    """Files a user might hand us that must be refused with one MeshError line.

    Keys name the case; values are paths (some do not exist, one is a directory).
    """
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(0)
    garbage = rng.integers(0, 256, size=3000, dtype=np.uint8).tobytes()
    files: dict[str, Path] = {}

    def put(name: str, content: bytes | str) -> None:
        path = folder / name
        path.write_bytes(content.encode() if isinstance(content, str) else content)
        files[name] = path

    files["missing.obj"] = folder / "missing.obj"
    (folder / "a_folder.obj").mkdir(exist_ok=True)
    files["a_folder.obj"] = folder / "a_folder.obj"
    put("mesh.xyz", "v 0 0 0\n")
    for ext in ("ply", "off", "obj", "stl"):
        put(f"garbage.{ext}", garbage)
        put(f"empty.{ext}", b"")
    put("nan.obj", "v 0 0 0\nv 1 0 0\nv nan 1 0\nf 1 2 3\n")
    put("inf.off", "OFF\n3 1 0\n0 0 0\n1 0 0\n0 inf 0\n3 0 1 2\n")
    put("index_past_end.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n")
    put("index_zero.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n")
    put("index_too_negative.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf -1 -2 -4\n")
    put("index_past_end.off", "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 3\n")
    put("zero_area.obj", "v 0 0 0\nv 1 0 0\nv 2 0 0\nv 3 0 0\nf 1 2 3\nf 2 3 4\n")
    put("no_vertices.obj", "# only a comment\nf 1 2 3\n")
    put("bad_number.obj", "v 0 0 zero\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    put("huge_header.off", "OFF\n1000000000 1000000000 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n")
    tiny_body = struct.pack("<9f", 0, 0, 0, 1, 0, 0, 0, 1, 0) + struct.pack("<B3i", 3, 0, 1, 2)
    put("huge_header_binary.ply", _ply_header("binary_little_endian", 10**9, 10**9) + tiny_body)
    put("huge_header_ascii.ply", _ply_header("ascii", 10**9, 1).decode() + "0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n")
    put("huge_faces_binary.ply", _ply_header("binary_big_endian", 3, 10**9) + tiny_body)
    stl = bytearray(b"\0" * 80 + struct.pack("<I", 10**9))
    stl += struct.pack("<12fH", 0, 0, 1, 0, 0, 0, 1, 0, 0, 0, 1, 0, 0)
    put("huge_header.stl", bytes(stl))
    return files


def build_bad_operator_files(folder: Path) -> dict[str, Path]:
    """Files that load but have no operators (the fuzzer's finds): ``info`` must refuse them with
    one error line, not robust-laplacian's RuntimeError."""
    folder.mkdir(parents=True, exist_ok=True)
    files = {
        "two_points.obj": "v 0 0 0\nv 1 0 0\n",
        "four_points.obj": "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\n",
        "no_faces.off": "OFF\n3 0 0\n0 0 0\n1 0 0\n0 1 0\n",
        "collinear_points.obj": "".join(f"v {i} {2 * i} 0\n" for i in range(40)),
        "box_beyond_float64.obj": "v -1e308 0 0\nv 1e308 0 0\nv 0 1 0\nf 1 2 3\n",
    }
    for name, text in files.items():
        (folder / name).write_text(text)
    return {name: folder / name for name in files}


@pytest.fixture
def bad_mesh_files(tmp_path: Path) -> dict[str, Path]:
    return build_bad_mesh_files(tmp_path / "bad")


@pytest.fixture(scope="session")
def bad_mesh_files_session(tmp_path_factory) -> dict[str, Path]:
    """The same bad files and the operator stage's, built once per session (for the slower CLI
    subprocess tests)."""
    folder = tmp_path_factory.mktemp("bad_meshes")
    return {**build_bad_mesh_files(folder), **build_bad_operator_files(folder / "operators")}


@pytest.fixture(scope="session")
def tiny_data(tmp_path_factory):
    """A real field-data folder: a UV-mapped sphere with a two-colour texture, 32 x 32, 6:2:2."""
    from ggconv.mesh import make_sphere, mesh_from_arrays
    from ggconv.tasks.field_data import make_field_data

    sphere = make_sphere(2, normalize=False)
    v, t = sphere.vertices, sphere.triangles
    uv = np.stack([0.5 + 0.5 * np.arctan2(v[:, 2], v[:, 0]) / np.pi, 0.5 + 0.5 * v[:, 1]], axis=1)
    mesh = mesh_from_arrays(v, t, corner_uvs=uv[t], name="uvsphere")
    texture = np.zeros((16, 16, 3), np.uint8)
    texture[:, :8] = (230, 40, 30)
    texture[:, 8:] = (20, 60, 220)
    out = tmp_path_factory.mktemp("field") / "data"
    make_field_data(mesh, texture, out, split=(6, 2, 2), size=(32, 32), progress=False)
    return out

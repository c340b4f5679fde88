"""Property-based tests of the loader (hypothesis): any small mesh, or any corruption of a valid
file, either loads to a computational mesh whose invariants hold or raises our error type."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ggconv.errors import GGConvError
from ggconv.mesh import load_mesh, mesh_from_arrays

# derandomized: the same examples on every run, so a red CI names a commit, not a draw
SETTINGS = settings(
    max_examples=150,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)

coordinate = st.one_of(st.integers(-3, 3).map(float), st.floats(allow_nan=True, allow_infinity=True))
faces = st.lists(st.lists(st.integers(-2, 9), min_size=0, max_size=6), max_size=12)


def assert_invariants(mesh) -> None:
    n = mesh.n_vertices
    assert n >= 1 and np.isfinite(mesh.vertices).all()
    t = mesh.triangles
    assert t.dtype.kind == "i" and (t.size == 0 or (t.min() >= 0 and t.max() < n))
    assert not np.any((t[:, 0] == t[:, 1]) | (t[:, 1] == t[:, 2]) | (t[:, 0] == t[:, 2]))
    if len(t):
        a, b, c = (mesh.vertices[t[:, k]] for k in range(3))
        assert (np.linalg.norm(np.cross(b - a, c - a), axis=1) > 0).all()
    assert mesh.edges.size == 0 or (mesh.edges.min() >= 0 and mesh.edges.max() < n)
    assert np.all(np.diff(mesh.polygon_offsets) >= 3)
    assert mesh.vertex_map.min() >= -1 and mesh.vertex_map.max() < n


@SETTINGS
@given(st.lists(st.tuples(coordinate, coordinate, coordinate), min_size=0, max_size=10), faces)
def test_any_small_mesh_loads_with_its_invariants_or_raises_our_error(points, polygons):
    try:
        mesh = mesh_from_arrays(np.array(points, dtype=float).reshape(-1, 3), polygons or None)
    except GGConvError:
        return
    assert_invariants(mesh)


SEEDS = {
    "obj": b"v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nvt 0 0\nvt 1 0\nvt 0 1\n"
    b"f 1/1 2/2 3/3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n",
    "off": b"OFF\n4 4 0\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n3 0 1 2\n3 0 1 3\n3 0 2 3\n4 1 2 3 0\n",
    "ply": (
        b"ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\n"
        b"element face 3\nproperty list uchar int vertex_indices\nend_header\n"
        b"0 0 0\n1 0 0\n0 1 0\n0 0 1\n3 0 1 2\n3 0 1 3\n3 1 2 3\n"
    ),
}
edit = st.tuples(
    st.sampled_from(["flip", "insert", "delete", "truncate"]),
    st.integers(0, 10**6),
    st.binary(min_size=1, max_size=4),
)


@pytest.mark.parametrize("fmt", sorted(SEEDS))
def test_any_corruption_of_a_valid_file_loads_or_raises_our_error(tmp_path_factory, fmt):
    folder = tmp_path_factory.mktemp(f"corrupt-{fmt}")

    @SETTINGS
    @given(st.lists(edit, min_size=1, max_size=4))
    def check(edits):
        data = bytearray(SEEDS[fmt])
        for kind, at, payload in edits:
            at %= max(len(data), 1)
            if kind == "flip" and data:
                data[at] ^= payload[0] or 1
            elif kind == "insert":
                data[at:at] = payload
            elif kind == "delete":
                del data[at : at + len(payload)]
            else:
                del data[at:]
        path = folder / f"mesh.{fmt}"
        path.write_bytes(bytes(data))
        try:
            mesh = load_mesh(path)
        except GGConvError:
            return
        assert_invariants(mesh)

    check()


rows_of_integers = st.integers(1, 4).flatmap(
    lambda k: st.lists(
        st.lists(st.one_of(st.integers(0, 6), st.integers(-3, 2**62)), min_size=k, max_size=k), max_size=40
    )
)


@SETTINGS
@given(rows_of_integers, st.sampled_from(["int64", "uint64", "float64"]))
def test_unique_rows_is_numpys_unique_for_any_rows(rows, dtype):
    from ggconv.mesh.polygons import unique_rows

    width = len(rows[0]) if rows else 2
    if dtype == "uint64":
        rows = [[abs(value) for value in row] for row in rows]
    array = np.array(rows, dtype=dtype).reshape(-1, width)
    ours = unique_rows(array)
    if array.shape[0] == 0:
        assert all(part.size == 0 for part in ours)
        return
    expected = np.unique(array, axis=0, return_index=True, return_inverse=True, return_counts=True)
    for got, want in zip(ours, expected):
        np.testing.assert_array_equal(got, np.asarray(want).reshape(got.shape))

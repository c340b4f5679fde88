"""Small generated meshes and operators shared by the unit tests (no files needed)."""

from __future__ import annotations

import contextlib
import io
import os
import subprocess
import sys
import warnings

import numpy as np
import torch
import trimesh

from ggconv.mesh import mesh_from_arrays
from ggconv.operators import build_operators
from ggconv.torch_operators import GraphOperator


def sphere_mesh(subdivisions: int = 2, jitter: float = 0.0, seed: int = 0):
    s = trimesh.creation.icosphere(subdivisions)
    v = np.array(s.vertices)
    if jitter:
        v *= 1.0 + jitter * np.random.default_rng(seed).standard_normal((len(v), 1))
    return mesh_from_arrays(v, np.array(s.faces), name="sphere")


def sphere_operator(subdivisions: int = 2, dtype=torch.float64, weights: str = "robust", jitter: float = 0.1):
    mesh = sphere_mesh(subdivisions, jitter)
    return mesh, GraphOperator.from_operators(build_operators(mesh, weights, cache=False), dtype=dtype)


def textured_sphere(subdivisions: int = 2, soup: bool = True):
    """An icosphere with spherical UVs (u = longitude, v = latitude; face-varying, the u seam
    unwrapped per triangle), for texture tests. ``soup=True`` gives every triangle its own three
    file vertices, so that loading welds them all (as UV seams are welded)."""
    s = trimesh.creation.icosphere(subdivisions)
    v, f = np.array(s.vertices), np.array(s.faces)
    p = v[f]  # (m, 3, 3) corner positions
    u = np.arctan2(p[..., 2], p[..., 0]) / (2.0 * np.pi) + 0.5
    u = np.where(u.max(axis=1, keepdims=True) - u > 0.5, u + 1.0, u)  # no triangle spans the seam
    t = 1.0 - np.arccos(np.clip(p[..., 1], -1.0, 1.0)) / np.pi
    uvs = np.stack([u, t], axis=-1)
    if soup:
        return mesh_from_arrays(
            p.reshape(-1, 3), np.arange(3 * len(f)).reshape(-1, 3), corner_uvs=uvs, name="textured_sphere"
        )
    return mesh_from_arrays(v, f, corner_uvs=uvs, name="textured_sphere")


def checker_texture(size: int = 64, squares: int = 8) -> np.ndarray:
    """An (size, size, 3) uint8 texture: a coloured checkerboard with a smooth gradient in it."""
    y, x = np.mgrid[0:size, 0:size] / size
    check = ((np.floor(x * squares) + np.floor(y * squares)) % 2)[..., None]
    rgb = np.stack([x, y, 1.0 - x], axis=-1)
    return np.rint(255.0 * (0.25 + 0.75 * check * rgb + 0.2 * (1 - check))).clip(0, 255).astype(np.uint8)


def reference_p_laplacian(x: torch.Tensor, operator, p: float, epsilon: float = 0.0) -> torch.Tensor:
    """The ε-smoothed mesh p-Laplacian (13) that E-GGC's energy differentiates to, written
    independently of ggconv.nn.functional (row gathers and index_add, not its sparse matrices):
    ``(Δ_p x)_i = Σ_j w_ij (w_ij ||x_i - x_j||² + ε²)^((p-2)/2) (x_i - x_j)``, ``w_ij = A_ij``
    (docs/paper.md#layers; at ε = 0 the appendix's ``w^(p/2) ||x_i - x_j||^(p-2)``)."""
    i, j = operator.edges
    diff = x[i] - x[j]
    w = operator.edge_weight
    flux = (w * (w * diff.pow(2).sum(1) + epsilon**2) ** ((p - 2) / 2)).unsqueeze(1) * diff
    return torch.zeros_like(x).index_add_(0, i, flux).index_add_(0, j, -flux)


def brute_force_prox(z, beta, p: float) -> np.ndarray:
    """``argmin_t ½(t - z)² + β|t|^p`` per entry, independently of GST's threshold (40) and fixed
    point (41): a dense grid on [0, z] (the minimizer lies there) refined by bounded Brent, the
    best of that, the grid point and 0. ``beta`` broadcasts against ``z``."""
    from scipy.optimize import minimize_scalar

    z = np.asarray(z, dtype=np.float64)
    beta = np.broadcast_to(np.asarray(beta, dtype=np.float64), z.shape)
    out = np.empty(z.size)
    for k, (zk, bk) in enumerate(zip(z.ravel(), beta.ravel())):

        def h(t, zk=zk, bk=bk):
            return 0.5 * (t - zk) ** 2 + bk * abs(t) ** p

        grid = np.linspace(min(0.0, zk), max(0.0, zk), 2001)
        i = int(np.argmin(0.5 * (grid - zk) ** 2 + bk * np.abs(grid) ** p))
        lo, hi = grid[max(i - 1, 0)], grid[min(i + 1, grid.size - 1)]
        refined = minimize_scalar(h, bounds=(lo, hi), method="bounded", options={"xatol": 1e-13}).x
        out[k] = min((refined, grid[i], 0.0), key=h)
    return out.reshape(z.shape)


def prox_objective(t, z, beta, p: float) -> np.ndarray:
    """``½(t - z)² + β|t|^p`` elementwise."""
    return 0.5 * (t - z) ** 2 + beta * np.abs(t) ** p


def sigint_default() -> None:
    """``preexec_fn`` for a child that a test stops with Ctrl-C: a shell's background job starts
    with SIGINT ignored, and Python then installs no KeyboardInterrupt handler, so the signal would
    be lost (the suite run with ``&`` or nohup). The default disposition lets Python install it."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_DFL)


def run_cli(*args, cwd=None) -> subprocess.CompletedProcess:
    """``ggconv ARGS`` run in this process by :func:`ggconv.cli.main`, as a CompletedProcess (exit
    status, stdout, stderr): what the command does and prints, without the seconds a fresh
    interpreter spends importing torch. Python warnings go to its stderr as a process would print
    them (pytest would otherwise keep them apart). Tests of what only a process shows (signals,
    kills, a crash of the interpreter) run ``python -m ggconv`` instead."""
    from ggconv.cli import main

    def show(message, category, filename, lineno, file=None, line=None):
        sys.stderr.write(warnings.formatwarning(message, category, filename, lineno, line))

    argv = [str(a) for a in args]
    out, err = io.StringIO(), io.StringIO()
    previous = os.getcwd()
    try:
        if cwd is not None:
            os.chdir(cwd)
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err), warnings.catch_warnings():
            warnings.simplefilter("default")
            warnings.showwarning = show
            try:
                code = main(argv)
            except SystemExit as exit_:  # --help, --version
                code = exit_.code if isinstance(exit_.code, int) else int(exit_.code is not None)
    finally:
        os.chdir(previous)
    return subprocess.CompletedProcess(["ggconv", *argv], code, out.getvalue(), err.getvalue())

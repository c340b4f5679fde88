"""Small generated meshes and operators shared by the unit tests (no files needed)."""
from __future__ import annotations

import numpy as np
import torch
import trimesh

from ggconv.mesh import mesh_from_arrays
from ggconv.operators import build_operators


def sphere_mesh(subdivisions: int = 2, jitter: float = 0.0, seed: int = 0):
    s = trimesh.creation.icosphere(subdivisions)
    v = np.array(s.vertices)
    if jitter:
        v *= 1.0 + jitter * np.random.default_rng(seed).standard_normal((len(v), 1))
    return mesh_from_arrays(v, np.array(s.faces), name="sphere")


def sphere_operator(subdivisions: int = 2, dtype=torch.float64, weights: str = "robust", jitter: float = 0.1):
    mesh = sphere_mesh(subdivisions, jitter)
    return mesh, build_operators(mesh, weights, cache=False).torch(dtype=dtype)

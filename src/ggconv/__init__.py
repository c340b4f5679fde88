"""ggconv: energy-driven generalized graph convolutions and G-GNNs for learning on 3D meshes.

Implements Lazzaro, Morigi and Zuzolo, "Learning intrinsic shape representations via spectral mesh
convolutions": the S-GGC, p-GGC and E-GGC layers (non-parametric and parametric), the G-GNN, the
loss (59) and the metrics EOR, ER, SR.
"""

from importlib import import_module
from importlib.metadata import PackageNotFoundError, version

from .errors import GGConvError, MeshError

try:
    __version__ = version("ggconv")
except PackageNotFoundError:  # running from a source tree without installation
    __version__ = "0.0.0"

# Imported on first use, so that `ggconv --help` or a bad file answers without loading torch.
_LAZY = {
    "Mesh": "mesh",
    "load_mesh": "mesh",
    "mesh_from_arrays": "mesh",
    "build_operators": "operators",
    "Operators": "operators",
    "GraphOperator": "torch_operators",
}

__all__ = [*_LAZY, "GGConvError", "MeshError", "__version__"]


def __getattr__(name):
    if name in _LAZY:
        return getattr(import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module 'ggconv' has no attribute {name!r}")

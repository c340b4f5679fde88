"""ggconv: energy-driven generalized graph convolutions and G-GNNs for learning on 3D meshes.

Implements Lazzaro, Morigi and Zuzolo, "Learning intrinsic shape representations via spectral mesh
convolutions": the S-GGC, p-GGC and E-GGC layers (non-parametric and parametric), the G-GNN, the
loss (59) and the metrics EOR, ER, SR.
"""
from importlib.metadata import PackageNotFoundError, version

from .errors import GGConvError, MeshError
from .mesh import Mesh, load_mesh
from .operators import GraphOperator, Operators, build_operators

try:
    __version__ = version("ggconv")
except PackageNotFoundError:  # running from a source tree without installation
    __version__ = "0.0.0"

__all__ = ["Mesh", "load_mesh", "build_operators", "Operators", "GraphOperator", "GGConvError",
           "MeshError", "__version__"]

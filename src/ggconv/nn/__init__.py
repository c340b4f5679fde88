"""Generalized graph convolution layers (Section 5) and the G-GNN (28)."""

from . import functional
from .eggc import EGGC
from .ggnn import GGNN
from .orthonormal import polar
from .pggc import PGGC
from .sggc import SGGC, SolvedSGGC

__all__ = ["SGGC", "SolvedSGGC", "PGGC", "EGGC", "GGNN", "polar", "functional"]

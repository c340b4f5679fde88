"""Mesh denoising (Task E) as library code: the noise model (58), the E-GGC normal filter (the
default denoiser) and the G-GNN denoiser, plain functions and small config classes over arrays.
The classical filters are :mod:`ggconv.baselines.denoise`; the commands, :mod:`ggconv.tasks.denoise`."""

from .ggnn import (
    DEFAULTS,
    MODEL_KIND,
    PAPER,
    STOP_RULES,
    DenoiseConfig,
    GGNNResult,
    apply_model,
    build_model,
    denoise_ggnn,
    infer,
    load_model,
    save_model,
    train_multiple,
)
from .noise import add_noise, estimate_noise_level, mean_edge_length, noise_mesh, noisy_copy
from .normal_filter import (
    AUTO_SMOOTH,
    DUAL_WEIGHTS,
    NORMAL_DEFAULTS,
    NormalFilterConfig,
    filter_normals_eggc,
    gauss_map_spread,
    normal_filter_rounds,
    residual_whiteness,
    triangle_edges,
    whitest_taubin,
)

__all__ = [
    "AUTO_SMOOTH",
    "DEFAULTS",
    "DUAL_WEIGHTS",
    "MODEL_KIND",
    "NORMAL_DEFAULTS",
    "PAPER",
    "STOP_RULES",
    "DenoiseConfig",
    "GGNNResult",
    "NormalFilterConfig",
    "add_noise",
    "apply_model",
    "build_model",
    "denoise_ggnn",
    "estimate_noise_level",
    "filter_normals_eggc",
    "gauss_map_spread",
    "infer",
    "load_model",
    "mean_edge_length",
    "noise_mesh",
    "noisy_copy",
    "normal_filter_rounds",
    "residual_whiteness",
    "save_model",
    "train_multiple",
    "triangle_edges",
    "whitest_taubin",
]

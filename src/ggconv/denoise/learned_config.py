"""The learned normal filter's options, free of torch (the command line's parser reads them).

See :mod:`ggconv.denoise.learned` and docs/paper.md#learned-filter.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ..errors import GGConvError

#: the per-mesh features the rounds read (docs/paper.md#learned-filter): the estimated noise level
#: σ̂/h and the Gauss-map spread of the pre-filtered normals
GLOBAL_FEATURES = ("bias", "level", "spread")
#: the per-face features: the spread of the pre-filtered normals over the face's dual neighbours,
#: and the angle between the noisy and the pre-filtered normal (large at impulsive outliers)
FACE_FEATURES = ("local_spread", "residual")
TARGETS = ("noisy", "clean")
#: the model ``ggconv denoise`` uses (``--method learned`` without ``--model``), shipped in the
#: package (data only) with its record (the command and commit that trained it) beside it
DEFAULT_MODEL = Path(__file__).resolve().parents[1] / "models" / "denoise-default.safetensors"
MODEL_KIND = "learned-filter"


@dataclass
class LearnedFilterConfig:
    """The learned normal filter's shape (docs/paper.md#learned-filter).

    Args:
        rounds: the piecewise-flat branch's filter-then-update rounds before its range stage, >= 1.
        K: the E-GGC iterations per round, >= 1.
        vertex_iterations: the vertex update's iterations per round, >= 1.
        range_rounds: the repeats of the range stage's shared round, >= 0.
        range_grad: the repeats (the last ones) that training backpropagates through (the
            earlier ones pass the gradient on as the identity), >= 1.
        curved_rounds: the curved branch's rounds, >= 1.
        finish_max_pairs: the most Taubin pairs (λ, μ steps) of the curved branch's finish,
            which stops where the residual turns white, >= 0.
        eps: the E-GGC guard ε > 0 as a fraction of the normals' mean difference over the dual edges.
    """

    # the fixed filter's depths (--method eggc-normals); the curved branch alone sized for 5 s on
    # dmp-dragon and 60 s at 556k vertices (benchmarks/results/learned-denoise-speed.md)
    rounds: int = 10
    K: int = 10
    vertex_iterations: int = 20
    range_rounds: int = 60
    range_grad: int = 4
    curved_rounds: int = 5
    finish_max_pairs: int = 500
    eps: float = 1e-3

    def validate(self) -> None:
        """Check every option against its range.

        Raises:
            GGConvError: naming the first option out of range.
        """
        for name in ("rounds", "K", "vertex_iterations", "curved_rounds"):
            if int(getattr(self, name)) < 1:
                raise GGConvError(f"learned filter: {name} must be >= 1, got {getattr(self, name)}")
        if self.range_rounds < 0 or self.range_grad < 1:
            raise GGConvError(
                f"learned filter: range_rounds must be >= 0 and range_grad >= 1, got "
                f"{self.range_rounds} and {self.range_grad}"
            )
        if self.finish_max_pairs < 0:
            raise GGConvError(f"learned filter: finish_max_pairs must be >= 0, got {self.finish_max_pairs}")
        if not self.eps > 0:
            raise GGConvError(f"learned filter: eps must be positive, got {self.eps}")


@dataclass
class FilterTrainConfig:
    """Options of ``ggconv denoise-train --method learned`` (docs/paper.md#learned-filter).

    Args:
        steps: Adam steps, one noisy pair each (>= 1).
        lr: Adam's learning rate (> 0).
        levels: ``(LO, HI)``, the range of the uniform noise levels of the pairs.
        impulsive: the share of pairs with impulsive noise, in [0, 1].
        target: "noisy" (Noise2Noise: a second independent noisy copy, no clean mesh in the loss)
            or "clean" (the supervised variant: MAD against the training mesh itself).
        edge_weight: the weight of the edge term (the error's differences across the edges; a
            linear map of it, so Noise2Noise stays unbiased), >= 0.
        normal_weight: the weight of the normal term (each face's area-weighted normal error over
            its input area; unbiased, docs/paper.md#learned-filter), >= 0.
        seed: the seed of the pairs (step s draws from ``default_rng([seed, s])``).
    """

    # chosen on the tuning set among the losses and rates of benchmarks/results/tried.md (rate:
    # benchmarks/results/learned-search.md)
    steps: int = 300
    lr: float = 0.003
    levels: tuple[float, float] = (0.1, 0.7)
    impulsive: float = 0.2
    target: str = "noisy"
    edge_weight: float = 0.0
    normal_weight: float = 1.0
    seed: int = 0

    def validate(self) -> None:
        """Check every option.

        Raises:
            GGConvError: naming the first option out of range.
        """
        if self.steps < 1:
            raise GGConvError(f"--steps must be >= 1, got {self.steps}")
        if not self.lr > 0:
            raise GGConvError(f"--lr must be positive, got {self.lr}")
        lo, hi = self.levels
        if not 0 <= lo <= hi:
            raise GGConvError(f"--levels must satisfy 0 <= LO <= HI, got {lo} {hi}")
        if not 0 <= self.impulsive <= 1:
            raise GGConvError(f"--impulsive must be in [0, 1], got {self.impulsive}")
        if not self.edge_weight >= 0:
            raise GGConvError(f"--edge-weight must be >= 0, got {self.edge_weight}")
        if not self.normal_weight >= 0:
            raise GGConvError(f"--normal-weight must be >= 0, got {self.normal_weight}")
        if self.target not in TARGETS:
            raise GGConvError(f"unknown --target {self.target!r}; choose one of {', '.join(TARGETS)}")

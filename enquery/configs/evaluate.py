"""The reported scenes a policy is evaluated on."""

from __future__ import annotations

from dataclasses import dataclass

from enquery.configs.env import LIDAR_BACKENDS
from enquery.errors import InvalidInputError
from enquery.limits import check_limits


@dataclass(frozen=True)
class EvaluateConfig:
    """The scenes a policy is evaluated on: seed, count, lidar backend."""
    seed: int = 2026  # the reported scenes; model selection uses other seeds
    episodes: int = 100
    # "pybullet" (the reference sensor) or "planar" (exact 2D casting in numpy, ~10x faster;
    # agrees with pybullet except where a ray grazes a cube corner, see cards/benchmarks.md)
    lidar: str = "pybullet"

    def __post_init__(self) -> None:
        check_limits(self)
        if self.episodes < 1 or self.seed < 0:
            raise InvalidInputError(f"episodes must be >= 1 and seed >= 0: {self}")
        if self.lidar not in LIDAR_BACKENDS:
            raise InvalidInputError(f"lidar must be one of {LIDAR_BACKENDS}, got {self.lidar!r}")

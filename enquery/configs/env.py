"""Configuration of the social-navigation task: geometry, sensor, dynamics and rewards.

Every constant of the task lives here, in frozen dataclasses that round-trip through JSON, so a
checkpoint can record exactly which task its policy was trained for. Defaults follow the paper's
Table I where it gives a value; the rest are documented choices.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

from enquery.errors import InvalidInputError
from enquery.limits import check_limits
from enquery.recipes import section

LIDAR_BACKENDS = ("pybullet", "planar")  # the lidar implementations (enquery.envs.batch)


@dataclass(frozen=True)
class RewardConfig:
    """Reward constants (paper Table I) and the optional, off-by-default shaping term.

    ``progress_shaping`` scales potential-based shaping F = w * (gamma * Phi(s') - Phi(s)) with
    Phi(s) = -d_goal (Ng et al. 1999), which leaves the optimal policy unchanged. It is 0 in the
    paper preset; set it explicitly when sparse rewards do not converge in the budget at hand.
    """

    goal: float = 20.0
    collision: float = -1.2
    timeout: float = -20.0
    loop: float = -2.0
    progress_shaping: float = 0.0
    shaping_gamma: float = 0.98

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if not math.isfinite(value):
                raise InvalidInputError(f"RewardConfig.{f.name} must be finite, got {value!r}")
        if self.progress_shaping < 0:
            raise InvalidInputError("RewardConfig.progress_shaping must be >= 0")
        if not 0.0 < self.shaping_gamma <= 1.0:
            raise InvalidInputError("RewardConfig.shaping_gamma must lie in (0, 1]")


@dataclass(frozen=True)
class SceneSamplingConfig:
    """How random scenes are drawn (paper: "Training Environment")."""

    min_goal_distance: float = 2.0
    max_goal_distance: float = 10.0
    num_obstacles: int = 4
    obstacle_min_size: float = 0.5  # cube edge length, metres
    obstacle_max_size: float = 1.0
    # Obstacles are placed around the human or the robot start ("in the vicinity of the human and
    # robot"), within this radius of the chosen anchor.
    obstacle_spread: float = 2.5
    # Human sits at a random fraction of the start-goal segment, with a small lateral offset.
    human_min_fraction: float = 0.3
    human_max_fraction: float = 0.7
    human_lateral_offset: float = 0.5
    # Free space kept around start, goal and human beyond the bodies' own radii.
    clearance: float = 0.3

    def __post_init__(self) -> None:
        check_limits(self)
        if not 0 < self.min_goal_distance <= self.max_goal_distance:
            raise InvalidInputError("need 0 < min_goal_distance <= max_goal_distance")
        if self.num_obstacles < 0:
            raise InvalidInputError("num_obstacles must be >= 0")
        if not 0 < self.obstacle_min_size <= self.obstacle_max_size:
            raise InvalidInputError("need 0 < obstacle_min_size <= obstacle_max_size")
        if not 0 <= self.human_min_fraction <= self.human_max_fraction <= 1:
            raise InvalidInputError("need 0 <= human_min_fraction <= human_max_fraction <= 1")


# The observation's polar entries (then the lidar bins): distances / distance_scale, bearings
# / pi (see the env docstring).
OBS_GOAL_DISTANCE, OBS_GOAL_BEARING, OBS_HUMAN_DISTANCE, OBS_HUMAN_BEARING = 0, 1, 2, 3


@dataclass(frozen=True)
class EnvConfig:
    """The whole task. ``EnvConfig()`` is the paper's task (no shaping)."""

    dt: float = 0.2  # control period, s
    max_linear_velocity: float = 0.5  # m/s; v in [0, max]
    max_angular_velocity: float = math.pi  # rad/s; omega in [-max, max]
    robot_radius: float = 0.2
    human_radius: float = 0.25
    human_height: float = 1.7
    goal_tolerance: float = 0.4  # success when d_goal <= this
    max_steps: int = 500  # timeout after this many steps (100 s)
    lidar_range: float = 6.0
    lidar_raw_rays: int = 90  # rays cast over 360 deg, min-pooled to lidar_rays
    lidar_rays: int = 30  # N_L
    lidar_height: float = 0.25
    # Distances in the polar part of the observation are divided by this and clipped to
    # [0, distance_clip]; angles are divided by pi.
    distance_scale: float = 10.0
    distance_clip: float = 3.0
    # The loop test: the newest path segment is compared with every segment older than
    # loop_min_age steps; a distance <= loop_tolerance counts as self-intersection. A small
    # positive tolerance also flags turning on the spot, whose zero-length segments never cross.
    loop_min_age: int = 4
    loop_tolerance: float = 0.01
    rewards: RewardConfig = section(RewardConfig)
    scenes: SceneSamplingConfig = section(SceneSamplingConfig)

    def __post_init__(self) -> None:
        check_limits(self)
        positive = ("dt", "max_linear_velocity", "max_angular_velocity", "robot_radius",
                    "human_radius", "goal_tolerance", "lidar_range", "distance_scale")
        for name in positive:
            if not getattr(self, name) > 0:
                raise InvalidInputError(f"EnvConfig.{name} must be > 0, got {getattr(self, name)!r}")
        if self.max_steps < 1:
            raise InvalidInputError("EnvConfig.max_steps must be >= 1")
        if self.lidar_rays < 1 or self.lidar_raw_rays % self.lidar_rays != 0:
            raise InvalidInputError(
                f"EnvConfig.lidar_raw_rays ({self.lidar_raw_rays}) must be a positive multiple of "
                f"lidar_rays ({self.lidar_rays}) for min-pooling"
            )
        if self.loop_min_age < 1 or self.loop_tolerance < 0:
            raise InvalidInputError("EnvConfig.loop_min_age must be >= 1 and loop_tolerance >= 0")

    def human_distance(self, obs: Any) -> Any:
        """d_h [m] of observations (..., obs_dim): their human-distance entry, unscaled (clipped
        at ``distance_clip * distance_scale``)."""
        return obs[..., OBS_HUMAN_DISTANCE] * self.distance_scale

    @property
    def polar_dim(self) -> int:
        """Goal (d, angle) and human (d, angle)."""
        return 4

    @property
    def obs_dim(self) -> int:
        """Observation size: 4 polar entries and ``lidar_rays`` lidar bins."""
        return self.polar_dim + self.lidar_rays

    def to_dict(self) -> dict[str, Any]:
        """The config as a JSON-able dict (what checkpoints and pools record)."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> EnvConfig:
        """A config from ``to_dict``'s form (unknown keys are an error)."""
        data = dict(data)
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = set(data) - known
        if unknown:
            raise InvalidInputError(f"unknown EnvConfig keys: {sorted(unknown)}")
        rewards = RewardConfig(**data.pop("rewards", {}))
        scenes = SceneSamplingConfig(**data.pop("scenes", {}))
        return cls(rewards=rewards, scenes=scenes, **data)


def paper_config() -> EnvConfig:
    """The paper's task: sparse rewards only."""
    return EnvConfig()


def shaped_config(weight: float = 1.0) -> EnvConfig:
    """The paper's task plus potential-based progress shaping of the given weight."""
    return dataclasses.replace(EnvConfig(), rewards=RewardConfig(progress_shaping=weight))

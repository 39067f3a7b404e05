"""Per-step navigation features phi(s, a): what a person may care about when a robot moves past
a human, computed from one observation and action (so every replay-buffer transition can be
relabelled with them).

The features are generic, not one teacher's statistic: the human (distance, proximity, where
it is in the robot's frame, the side the robot passes it on), the path (speed, progress to the
goal, turning), obstacles (lidar clearance) and time (a constant 1 per step, whose sum is the
episode's duration). A Bradley-Terry model sums per-step rewards, so a linear reward
w . phi(s, a) compares trajectories by weighted path integrals of these quantities: the
trajectory's duration, its length (sum of v dt), its total turning (sum of |omega| dt), time
spent within 1 m of the human, the angle swept around the human (which side it passed), ...
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from enquery.configs.reward import CLEARANCE_RADIUS, PATH_FEATURES, check_feature_options  # noqa: F401
from enquery.envs.config import (
    OBS_GOAL_BEARING,
    OBS_GOAL_DISTANCE,
    OBS_HUMAN_BEARING,
    OBS_HUMAN_DISTANCE,
)

# (name, what it measures); the order is the feature vector's.
FEATURES: tuple[tuple[str, str], ...] = (
    ("human_distance", "d_h [m]"),
    ("human_within_1m", "max(0, 1 - d_h) [m]: intrusion into 1 m around the human"),
    ("human_within_2m", "max(0, 2 - d_h) [m]: intrusion into 2 m around the human"),
    ("human_ahead", "d_h cos(b_h) [m]: the human's position along the robot's heading"),
    ("human_left", "d_h sin(b_h) [m]: the human's position to the robot's left"),
    ("moment_about_human", "v d_h sin(b_h) [m^2/s]: > 0 while the robot circles the human "
                           "anticlockwise (passes it on the right)"),
    ("orbit_rate", "v sin(b_h) / d_h [rad/s]: angle swept around the human per second"),
    ("approach_human", "v cos(b_h) [m/s]: closing speed towards the human"),
    ("speed", "v [m/s]; its sum times dt is the path length"),
    ("turn_rate", "|omega| [rad/s]; its sum times dt is the total turning"),
    ("turn_signed", "omega [rad/s]: turning left (> 0) or right"),
    ("progress", "v cos(b_g) [m/s]: speed towards the goal"),
    ("goal_distance", "d_g [m]"),
    ("obstacle_clearance", "the nearest lidar reading [m]"),
    ("obstacle_within_0.75m", "max(0, r - clearance) [m], r the clearance radius (0.75 m)"),
    ("time", "1 per step; its sum is the duration"),
)
FEATURE_NAMES = tuple(name for name, _ in FEATURES)
TIME_FEATURE = FEATURE_NAMES.index("time")
PATH_COLUMN = FEATURE_NAMES.index("speed")
PROGRESS_COLUMN = FEATURE_NAMES.index("progress")


CLEARANCE_COLUMN = FEATURE_NAMES.index("obstacle_within_0.75m")


def feature_names(path: str = "speed", clearance_radius: float = CLEARANCE_RADIUS
                  ) -> tuple[str, ...]:
    """The feature vector's names with ``path`` (:data:`PATH_FEATURES`) as column 8 and the
    obstacle intrusion into ``clearance_radius`` as column 14."""
    check_feature_options(path, clearance_radius)
    names = list(FEATURE_NAMES)
    names[PATH_COLUMN] = path
    names[CLEARANCE_COLUMN] = f"obstacle_within_{clearance_radius:g}m"
    return tuple(names)


@dataclass(frozen=True)
class FeatureScales:
    """How the observation and action are normalised (``EnvConfig``'s defaults)."""

    distance_scale: float = 10.0
    lidar_range: float = 6.0
    max_linear_velocity: float = 0.5
    max_angular_velocity: float = math.pi
    polar_dim: int = 4


def nav_features(obs: torch.Tensor, actions: torch.Tensor,
                 scales: FeatureScales | None = None, path: str = "speed",
                 clearance_radius: float = CLEARANCE_RADIUS) -> torch.Tensor:
    """phi(s, a) for a batch: (N, obs_dim), (N, 2) -> (N, len(FEATURES)), in physical units;
    ``path`` picks column 8 (:data:`PATH_FEATURES`), ``clearance_radius`` column 14's radius."""
    check_feature_options(path, clearance_radius)
    c = scales or FeatureScales()
    d_g = obs[:, OBS_GOAL_DISTANCE] * c.distance_scale
    b_g = obs[:, OBS_GOAL_BEARING] * math.pi
    d_h = obs[:, OBS_HUMAN_DISTANCE] * c.distance_scale
    b_h = obs[:, OBS_HUMAN_BEARING] * math.pi
    clearance = obs[:, c.polar_dim:].min(dim=1).values * c.lidar_range
    a = actions.clamp(-1.0, 1.0)
    v = (a[:, 0] + 1.0) * 0.5 * c.max_linear_velocity
    omega = a[:, 1] * c.max_angular_velocity
    sin_h, cos_h = torch.sin(b_h), torch.cos(b_h)
    columns = [
        d_h, torch.relu(1.0 - d_h), torch.relu(2.0 - d_h), d_h * cos_h, d_h * sin_h,
        v * d_h * sin_h, v * sin_h / d_h.clamp(min=0.3), v * cos_h,
        v if path == "speed" else v * (1.0 - torch.cos(b_g)), omega.abs(), omega,
        v * torch.cos(b_g), d_g,
        clearance, torch.relu(clearance_radius - clearance), torch.ones_like(d_h),
    ]
    return torch.stack(columns, dim=1)

"""The simulator's settings (they live in :mod:`enquery.configs.env`, import-light)."""

from enquery.configs.env import (
    LIDAR_BACKENDS,
    OBS_GOAL_BEARING,
    OBS_GOAL_DISTANCE,
    OBS_HUMAN_BEARING,
    OBS_HUMAN_DISTANCE,
    EnvConfig,
    RewardConfig,
    SceneSamplingConfig,
    paper_config,
    shaped_config,
)

__all__ = ["LIDAR_BACKENDS", "OBS_GOAL_BEARING", "OBS_GOAL_DISTANCE", "OBS_HUMAN_BEARING",
           "OBS_HUMAN_DISTANCE", "EnvConfig", "RewardConfig", "SceneSamplingConfig",
           "paper_config", "shaped_config"]

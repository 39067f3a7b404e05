"""The pybullet social-navigation simulator (gymnasium id ``enquery/SocialNav-v0``)."""

from __future__ import annotations

import gymnasium as gym

from enquery.envs.batch import NavBatch, StepInfo
from enquery.envs.config import EnvConfig, RewardConfig, SceneSamplingConfig, paper_config, shaped_config
from enquery.envs.scene import Obstacle, Scene, evaluation_scenes, sample_scene, sample_scenes, validate_scene
from enquery.envs.social_nav import SocialNavEnv

ENV_ID = "enquery/SocialNav-v0"

if ENV_ID not in gym.registry:
    gym.register(id=ENV_ID, entry_point="enquery.envs.social_nav:SocialNavEnv")

__all__ = [
    "ENV_ID",
    "EnvConfig",
    "NavBatch",
    "Obstacle",
    "RewardConfig",
    "Scene",
    "SceneSamplingConfig",
    "SocialNavEnv",
    "StepInfo",
    "evaluation_scenes",
    "paper_config",
    "sample_scene",
    "sample_scenes",
    "shaped_config",
    "validate_scene",
]

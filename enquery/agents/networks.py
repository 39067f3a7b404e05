"""The paper's two-stream feature extractor for SB3 TD3 actors and critics."""

from __future__ import annotations

import gymnasium as gym
import torch
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn

from enquery.errors import InvalidInputError


def _mlp(in_dim: int, width: int, layers: int) -> nn.Sequential:
    modules: list[nn.Module] = []
    for i in range(layers):
        modules += [nn.Linear(in_dim if i == 0 else width, width), nn.ReLU()]
    return nn.Sequential(*modules)


class TwoStreamExtractor(BaseFeaturesExtractor):
    """Polar (goal, human) and lidar parts of the observation through their own MLPs, concatenated.

    The first ``polar_dim`` entries are the polar stream, the rest the lidar stream (see the
    observation table of :class:`~enquery.envs.social_nav.SocialNavEnv`). Output: 2 * width.
    """

    def __init__(self, observation_space: gym.spaces.Box, polar_dim: int = 4, width: int = 64,
                 layers: int = 2) -> None:
        obs_dim = int(observation_space.shape[0])
        if not 0 < polar_dim < obs_dim:
            raise InvalidInputError(f"polar_dim {polar_dim} does not split an observation of size {obs_dim}")
        super().__init__(observation_space, features_dim=2 * width)
        self.polar_dim = polar_dim
        self.polar = _mlp(polar_dim, width, layers)
        self.lidar = _mlp(obs_dim - polar_dim, width, layers)

    def forward(self, observations: torch.Tensor) -> torch.Tensor:
        polar = self.polar(observations[:, : self.polar_dim])
        lidar = self.lidar(observations[:, self.polar_dim:])
        return torch.cat([polar, lidar], dim=1)

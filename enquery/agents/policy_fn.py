"""Turn a trained SB3 TD3 into a batched, deterministic :data:`~enquery.rollouts.PolicyFn`."""

from __future__ import annotations

import numpy as np
import torch
from stable_baselines3 import TD3

from enquery.rollouts.rollout import PolicyFn


def actor_policy(model: TD3) -> PolicyFn:
    """Deterministic actions in [-1, 1] for a batch of observations."""
    actor = model.policy.actor

    def act(obs: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            return actor(torch.as_tensor(obs, dtype=torch.float32)).numpy()

    return act

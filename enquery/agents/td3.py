"""TD3 as the paper configures it (SB3), with every hyperparameter in one dataclass."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3 import TD3
from stable_baselines3.common.noise import NormalActionNoise

from enquery.agents.networks import TwoStreamExtractor
from enquery.configs.agents import TD3Config
from enquery.errors import InvalidInputError


def policy_kwargs(config: TD3Config, polar_dim: int = 4) -> dict[str, Any]:
    """SB3 ``policy_kwargs`` for the paper's two-stream extractor and MLP sizes."""
    return {
        "features_extractor_class": TwoStreamExtractor,
        "features_extractor_kwargs": {"polar_dim": polar_dim, "width": config.stream_width,
                                      "layers": config.stream_layers},
        "net_arch": list(config.net_arch),
    }


class TD3WithActorRate(TD3):
    """SB3's TD3 with its actor on its own learning rate.

    SB3 resets every optimiser to the one schedule at each ``train`` call, so setting the
    actor optimiser's rate from outside does nothing; this keeps it.
    """

    actor_learning_rate: float | None = None

    def _update_learning_rate(self, optimizers: Any) -> None:
        super()._update_learning_rate(optimizers)
        if self.actor_learning_rate is not None:
            for group in self.actor.optimizer.param_groups:
                group["lr"] = self.actor_learning_rate


def make_td3(env: gym.Env, config: TD3Config, seed: int, polar_dim: int = 4,
             verbose: int = 0) -> TD3:
    """An SB3 TD3 with the paper's two-stream networks on the CPU."""
    shape = env.action_space.shape
    if shape is None:
        raise InvalidInputError("TD3 needs a Box action space")
    n_actions = int(np.prod(shape))
    noise = NormalActionNoise(np.zeros(n_actions), config.exploration_noise * np.ones(n_actions))
    cls = TD3 if config.actor_learning_rate is None else TD3WithActorRate
    model = cls(
        "MlpPolicy", env, learning_rate=config.learning_rate, buffer_size=config.buffer_size,
        learning_starts=config.learning_starts, batch_size=config.batch_size, tau=config.tau,
        gamma=config.gamma, train_freq=config.train_freq, gradient_steps=config.train_freq,
        action_noise=noise, policy_delay=config.policy_delay,
        target_policy_noise=config.target_policy_noise,
        target_noise_clip=config.target_noise_clip,
        policy_kwargs=policy_kwargs(config, polar_dim), seed=seed, device="cpu", verbose=verbose,
    )
    if isinstance(model, TD3WithActorRate):
        model.actor_learning_rate = config.actor_learning_rate
    return model

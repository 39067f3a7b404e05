"""TD3 as the paper configures it (SB3), with every hyperparameter in one dataclass."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3 import TD3
from stable_baselines3.common.noise import NormalActionNoise

from enquery.agents.networks import TwoStreamExtractor
from enquery.errors import InvalidInputError
from enquery.limits import check_limits


@dataclass(frozen=True)
class TD3Config:
    """TD3 hyperparameters. Paper values: gamma 0.98, buffer 1e6, 64-unit streams, 400 x 300."""

    gamma: float = 0.98
    buffer_size: int = 1_000_000
    learning_rate: float = 1e-3
    batch_size: int = 128
    tau: float = 0.005
    policy_delay: int = 2
    target_policy_noise: float = 0.2
    target_noise_clip: float = 0.5
    exploration_noise: float = 0.2
    learning_starts: int = 1000
    # Collect this many steps, then do as many gradient steps: one update per env step on
    # average, with less per-step overhead than SB3's default of 1/1.
    train_freq: int = 32
    stream_width: int = 64
    stream_layers: int = 2
    net_arch: tuple[int, ...] = (400, 300)
    # The actor's own learning rate (None: learning_rate). Adam moves every weight of the
    # actor's last layer by about lr per step whatever the gradient's size, so 300 hidden units
    # shift the pre-tanh output by ~300 * lr per update: at 1e-3 a young, uninformed critic
    # saturates the tanh in an action corner within a few hundred updates, where its gradient
    # vanishes. A small actor rate (1e-5) learns a trivial scene in 600 steps (tested).
    actor_learning_rate: float | None = None

    def __post_init__(self) -> None:
        check_limits(self)
        sizes = (self.buffer_size, self.batch_size, self.policy_delay, self.train_freq,
                 self.stream_width, self.stream_layers, *self.net_arch)
        if min(sizes) < 1 or self.learning_starts < 0:
            raise InvalidInputError(f"TD3 sizes and widths must be >= 1: {self}")

    def to_dict(self) -> dict[str, Any]:
        """The hyperparameters as a JSON-able dict."""
        d = dataclasses.asdict(self)
        d["net_arch"] = list(self.net_arch)
        return d

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TD3Config:
        """A config from ``to_dict``'s form."""
        data = dict(data)
        if "net_arch" in data:
            data["net_arch"] = tuple(data["net_arch"])
        return cls(**data)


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

"""The agents' settings: TD3's hyperparameters, the ensemble's training, GMDR and the
model-selected ensemble (the classes that run them: :mod:`enquery.agents`)."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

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


PRECISIONS = ("fp32", "bf16", "auto")


OPTIMIZERS = ("adam", "fused-adam")


@dataclass(frozen=True)
class GMDRConfig:
    """The goal-modulated diversity regularizer: its weight kappa and the goal-distance modulation."""
    kappa: float = 0.0625
    m_dist: float = 1.0 / 8.0
    b_dist: float = 1.0 / 4.0
    action_dim: int = 2

    def __post_init__(self) -> None:
        if not (math.isfinite(self.kappa) and self.kappa >= 0 and self.action_dim >= 1
                and math.isfinite(self.m_dist) and math.isfinite(self.b_dist)):
            raise InvalidInputError(f"kappa must be a finite number >= 0: {self}")

    @property
    def kappa_tilde(self) -> float:
        """kappa divided by the squared action dimension (the per-entry weight)."""
        return self.kappa / self.action_dim**2


@dataclass(frozen=True)
class EnsembleConfig:
    """How the EnQuery ensemble is trained from pi_raw: members, steps, GMDR, selection, threads
    and seed."""
    members: int = 4  # N_E
    steps: int = 25_000  # T, environment steps per member
    seed: int = 0
    threads: int = 1  # torch threads (0: every core this process may use)
    precision: str = "fp32"  # "bf16": matrix products in bfloat16 (EnsembleTD3)
    optimizer: str = "adam"  # "fused-adam": one fused Adam kernel per network

    def __post_init__(self) -> None:
        check_limits(self)
        if self.precision not in PRECISIONS or self.optimizer not in OPTIMIZERS:
            raise InvalidInputError(f"precision must be one of {PRECISIONS}, optimizer one of "
                                    f"{OPTIMIZERS}: {self}")
        if self.members < 2 or self.steps < 1 or self.seed < 0 or self.threads < 0:
            raise InvalidInputError(f"an ensemble needs members >= 2, steps >= 1, seed >= 0 and "
                                    f"threads >= 0 (0: every core): {self}")


@dataclass(frozen=True)
class SelectionConfig:
    """Per-member model selection: how often and on how many validation scenes the members are
    evaluated."""
    every: int = 2_500  # env steps between validations (0 = off: keep the final members)
    episodes: int = 50
    seed: int = 1_000  # validation scenes, as for pi_raw's model selection

    def __post_init__(self) -> None:
        check_limits(self)
        if self.every < 0 or self.episodes < 1:
            raise InvalidInputError(f"invalid selection config {self}")

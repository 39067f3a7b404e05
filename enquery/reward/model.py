"""R_hat(s, a) with the critic's architecture, and its checkpoint (config + safetensors + card).

The network is the two-stream extractor (polar and lidar, 2 x 64 each) whose 128 features,
concatenated with the action, pass a 400 x 300 MLP to one output (paper: "The reward model
shares the network architecture with the critic"). Outputs are normalised to mean 0, std 1 over
the training states; the statistics are part of the checkpoint.
"""

from __future__ import annotations

import itertools
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from enquery import __version__
from enquery.checkpoints.folder import (
    WEIGHTS_FILE,
    CheckpointError,
    check_state_dict,
    read_config,
    read_weights,
    write_checkpoint,
)
from enquery.rollouts.trajectory import Trajectory

REWARD_KIND = "reward-model"


@dataclass(frozen=True)
class RewardNetConfig:
    obs_dim: int = 34
    polar_dim: int = 4
    action_dim: int = 2
    stream_width: int = 64
    stream_layers: int = 2
    net_arch: tuple[int, ...] = (400, 300)


def _mlp(sizes: list[int], last_relu: bool) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(itertools.pairwise(sizes)):
        layers.append(nn.Linear(a, b))
        if i < len(sizes) - 2 or last_relu:
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


class RewardNet(nn.Module):
    def __init__(self, config: RewardNetConfig) -> None:
        super().__init__()
        c = config
        self.config = c
        self.polar = _mlp([c.polar_dim] + [c.stream_width] * c.stream_layers, last_relu=True)
        self.lidar = _mlp([c.obs_dim - c.polar_dim] + [c.stream_width] * c.stream_layers, True)
        self.head = _mlp([2 * c.stream_width + c.action_dim, *c.net_arch, 1], last_relu=False)

    def forward(self, obs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """Raw (unnormalised) per-step rewards, shape (N,)."""
        p = self.config.polar_dim
        features = torch.cat([self.polar(obs[:, :p]), self.lidar(obs[:, p:])], dim=1)
        return self.head(torch.cat([features, actions], dim=1)).squeeze(-1)


@dataclass
class RewardModel:
    """A trained R_hat with its output normalisation: score = (raw - mean) / std."""

    net: RewardNet
    mean: float
    std: float
    meta: dict[str, Any]

    def rewards(self, obs: np.ndarray, actions: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs, dtype=np.float32)
        if obs.ndim != 2 or obs.shape[1] != self.net.config.obs_dim:
            raise ValueError(f"observations of shape {obs.shape}; this reward model expects "
                             f"(N, {self.net.config.obs_dim})")
        with torch.no_grad():
            raw = self.net(torch.tensor(obs), torch.tensor(np.asarray(actions), dtype=torch.float32))
        return ((raw.numpy() - self.mean) / self.std).astype(np.float64)

    def score(self, trajectory: Trajectory) -> np.ndarray:
        """Per-step rewards of a trajectory: R_hat(s_t, a_t) for t < T."""
        return self.rewards(trajectory.observations[:-1], trajectory.actions)

    def save(self, path: Path, card: str) -> Path:
        config = {"kind": REWARD_KIND, "enquery_version": __version__,
                  "net": {**asdict(self.net.config), "net_arch": list(self.net.config.net_arch)},
                  "observation_dim": self.net.config.obs_dim,
                  "normalisation": {"mean": self.mean, "std": self.std}, "meta": self.meta}
        return write_checkpoint(path, config, dict(self.net.state_dict()), card)

    @classmethod
    def load(cls, path: Path) -> RewardModel:
        path = Path(path)
        config = read_config(path, kind=REWARD_KIND)
        try:
            net_cfg = RewardNetConfig(**{**config["net"], "net_arch": tuple(config["net"]["net_arch"])})
            mean, std = float(config["normalisation"]["mean"]), float(config["normalisation"]["std"])
        except (KeyError, TypeError, ValueError) as exc:
            raise CheckpointError(f"{path / 'config.json'}: invalid reward-model config ({exc})") from exc
        if not std > 0:
            raise CheckpointError(f"{path / 'config.json'}: normalisation std must be > 0")
        net = RewardNet(net_cfg)
        weights = read_weights(path)
        check_state_dict(path / WEIGHTS_FILE, net.state_dict(), weights)
        net.load_state_dict(weights)
        net.eval()
        return cls(net, mean, std, config.get("meta", {}))

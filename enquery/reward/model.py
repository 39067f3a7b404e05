"""R_hat(s, a) with the critic's architecture, and its checkpoint (config + safetensors + card).

The network is the two-stream extractor (polar and lidar, 2 x 64 each) whose 128 features,
concatenated with the action, pass a 400 x 300 MLP to one output (paper: "The reward model
shares the network architecture with the critic"). Outputs are normalised to mean 0, std 1 over
the training states; the statistics are part of the checkpoint.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from torch import nn

from enquery import __version__
from enquery.agents.networks import TwoStreamExtractor
from enquery.checkpoints.folder import (
    WEIGHTS_FILE,
    CheckpointError,
    check_state_dict,
    read_config,
    read_weights,
    write_checkpoint,
)
from enquery.configs.reward import INPUTS
from enquery.errors import InvalidInputError
from enquery.limits import check_limits
from enquery.reward.features import (
    CLEARANCE_RADIUS,
    FEATURE_NAMES,
    FeatureScales,
    check_feature_options,
    nav_features,
)
from enquery.rollouts.trajectory import Trajectory

REWARD_KIND = "reward-model"


@dataclass(frozen=True)
class RewardNetConfig:
    """Architecture of one reward net: the inputs it sees and its layer sizes."""
    obs_dim: int = 34
    polar_dim: int = 4  # observation layout: d_g, goal bearing, d_h, human bearing, lidar ...
    action_dim: int = 2
    stream_width: int = 64
    stream_layers: int = 2
    net_arch: tuple[int, ...] = (400, 300)
    inputs: str = "state-action"
    # Standardise each observation feature by the (mean, std) of the training states before the
    # net sees it (stored as the ``input_shift``/``input_scale`` buffers). Unscaled, the human
    # distance spans ~0.3 (metres / 10) next to a bearing spanning 2: a net trained on a few
    # pairs then fits the bearing and stays flat in d_h near the human.
    normalise_inputs: bool = False
    # How observations and actions are normalised, for the "features" inputs (EnvConfig's).
    distance_scale: float = 10.0
    lidar_range: float = 6.0
    max_linear_velocity: float = 0.5
    max_angular_velocity: float = math.pi
    # The "features" inputs' column 8 (enquery.reward.features.PATH_FEATURES).
    path_feature: str = "speed"
    # Their column 14's radius [m] (enquery.reward.features.CLEARANCE_RADIUS).
    clearance_radius: float = CLEARANCE_RADIUS

    def __post_init__(self) -> None:
        check_limits(self)
        if self.inputs not in INPUTS:
            raise InvalidInputError(f"reward-model inputs must be one of {INPUTS}, got {self.inputs!r}")
        try:
            check_feature_options(self.path_feature, self.clearance_radius)
        except ValueError as exc:
            raise InvalidInputError(f"reward-model path_feature / clearance_radius: {exc}") from exc

    def feature_scales(self) -> FeatureScales:
        """Per-feature scales of the ``features`` inputs (the linear head's units)."""
        return FeatureScales(self.distance_scale, self.lidar_range, self.max_linear_velocity,
                             self.max_angular_velocity, self.polar_dim)


def _net_record(cfg: RewardNetConfig) -> dict[str, Any]:
    """The net's config as config.json holds it; the default path feature and clearance radius
    are left out, so the checkpoints written before the options existed read back as written."""
    out = {**asdict(cfg), "net_arch": list(cfg.net_arch)}
    if cfg.path_feature == "speed":
        del out["path_feature"]
    if cfg.clearance_radius == CLEARANCE_RADIUS:
        del out["clearance_radius"]
    return out


def _head(sizes: list[int]) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(itertools.pairwise(sizes)):
        layers.append(nn.Linear(a, b))
        if i < len(sizes) - 2:
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


class RewardNet(nn.Module):
    """The critic's network (the policies' own two-stream extractor, then 400 x 300 to one),
    or, with ``inputs="features"``, a linear reward over the navigation features."""

    obs_mask: torch.Tensor
    act_mask: torch.Tensor
    input_shift: torch.Tensor
    input_scale: torch.Tensor
    feature_scale: torch.Tensor

    def __init__(self, config: RewardNetConfig) -> None:
        super().__init__()
        c = config
        self.config = c
        if c.inputs == "features":
            self.linear = nn.Linear(len(FEATURE_NAMES), 1, bias=False)  # a bias is the time feature
            nn.init.zeros_(self.linear.weight)
            # Per-feature scale (the training states' std), saved with the weights.
            self.register_buffer("feature_scale", torch.ones(len(FEATURE_NAMES)))
            return
        space = gym.spaces.Box(-np.inf, np.inf, shape=(c.obs_dim,), dtype=np.float32)
        self.features = TwoStreamExtractor(space, c.polar_dim, c.stream_width, c.stream_layers)
        self.head = _head([2 * c.stream_width + c.action_dim, *c.net_arch, 1])
        obs_mask, act_mask = torch.ones(c.obs_dim), torch.ones(c.action_dim)
        if c.inputs != "state-action":
            act_mask.zero_()
        if c.inputs in ("polar", "human"):
            obs_mask[c.polar_dim:] = 0.0
        if c.inputs == "human":
            obs_mask[:2] = 0.0  # goal distance and bearing
        self.register_buffer("obs_mask", obs_mask, persistent=False)
        self.register_buffer("act_mask", act_mask, persistent=False)
        # Saved with the weights when used, so a loaded model scores exactly as trained.
        self.register_buffer("input_shift", torch.zeros(c.obs_dim), persistent=c.normalise_inputs)
        self.register_buffer("input_scale", torch.ones(c.obs_dim), persistent=c.normalise_inputs)

    def scaled_features(self, obs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """phi(s, a) divided by the saved per-feature scale ("features" inputs)."""
        return nav_features(obs, actions, self.config.feature_scales(), self.config.path_feature,
                            self.config.clearance_radius) / self.feature_scale

    def feature_sum(self, trajectory: Trajectory) -> np.ndarray:
        """The scaled features summed over a trajectory's steps, (K,) in float64: what a
        linear reward's return is the dot product of."""
        with torch.no_grad():
            phi = self.scaled_features(torch.as_tensor(np.array(trajectory.observations[:-1])),
                                       torch.as_tensor(np.array(trajectory.actions)))
        return np.asarray(phi.sum(dim=0).double().numpy())

    def fit_input_normalisation(self, obs: np.ndarray) -> None:
        """Set the input standardisation from training states (N, obs_dim); constant features
        keep scale 1. Does nothing unless the config asks for it."""
        if not self.config.normalise_inputs or self.config.inputs == "features":
            return
        obs = np.asarray(obs, dtype=np.float64)
        std = obs.std(axis=0)
        with torch.no_grad():
            self.input_shift.copy_(torch.as_tensor(obs.mean(axis=0), dtype=torch.float32))
            self.input_scale.copy_(torch.as_tensor(np.where(std > 1e-6, std, 1.0),
                                                   dtype=torch.float32))

    def forward(self, obs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """Raw (unnormalised) per-step rewards, shape (N,)."""
        if self.config.inputs == "features":
            return self.linear(self.scaled_features(obs, actions)).squeeze(-1)
        if self.config.normalise_inputs:
            obs = (obs - self.input_shift) / self.input_scale
        x = torch.cat([self.features(obs * self.obs_mask), actions * self.act_mask], dim=1)
        return self.head(x).squeeze(-1)


@dataclass
class RewardModel:
    """A trained R_hat: one net, or an ensemble whose members' normalised outputs are averaged
    (their spread is an uncertainty, as in B-Pref/PEBBLE). Member k scores
    (raw_k - mean[k]) / std[k]."""

    nets: list[RewardNet]
    mean: list[float]
    std: list[float]
    meta: dict[str, Any]

    @property
    def obs_dim(self) -> int:
        """The observation size it scores (34 for the paper's env)."""
        return self.nets[0].config.obs_dim

    def __call__(self, obs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """Normalised per-step rewards (N,), averaged over members."""
        outs = [(net(obs, actions) - m) / s for net, m, s in zip(self.nets, self.mean, self.std,
                                                                  strict=True)]
        return torch.stack(outs).mean(dim=0)

    def _check(self, obs: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs, dtype=np.float32)
        if obs.ndim != 2 or obs.shape[1] != self.obs_dim:
            raise InvalidInputError(f"observations of shape {obs.shape}; this reward model expects "
                             f"(N, {self.obs_dim}) or ({self.obs_dim},)")
        return obs

    def rewards(self, obs: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """R_hat(s, a) per step: ``obs`` (N, obs_dim) and ``actions`` (N, 2) give (N,); one
        step, ``obs`` (obs_dim,) and ``actions`` (2,), gives a float array of shape ()."""
        obs, actions = np.asarray(obs), np.asarray(actions, dtype=np.float32)
        single = obs.ndim == 1
        if single:
            obs, actions = obs[None, :], actions.reshape(1, -1)
        obs = self._check(obs)
        if actions.shape != (len(obs), 2):
            raise InvalidInputError(f"actions of shape {actions.shape}; expected ({len(obs)}, 2)")
        with torch.no_grad():
            out = self(torch.tensor(obs), torch.tensor(actions))
        values = out.numpy().astype(np.float64)
        return values[0] if single else values

    def trajectory_return(self, trajectory: Trajectory) -> float:
        """What the Bradley-Terry model compares: the sum over steps of each member's raw
        reward in units of its std (the members' mean). The per-step rewards' shift (``mean``)
        is left out: summed, it would add a length term the labels never fitted."""
        return self.return_of(self.score(trajectory))

    def return_of(self, rewards: np.ndarray) -> float:
        """:meth:`trajectory_return` from one trajectory's per-step rewards (:meth:`rewards`)."""
        return float(np.sum(rewards) + len(rewards) * self.step_shift)

    @property
    def step_shift(self) -> float:
        """What the normalisation subtracts from every step (in R_hat's units): a return over
        T steps is the normalised rewards' sum plus T times this."""
        return float(np.mean([m / s for m, s in zip(self.mean, self.std, strict=True)]))

    def preference_probability(self, a: Trajectory, b: Trajectory) -> float:
        """P[a preferred to b] = sigmoid(R_hat(a) - R_hat(b)) (Bradley-Terry, sums over steps)."""
        diff = self.trajectory_return(a) - self.trajectory_return(b)
        return float(1.0 / (1.0 + np.exp(-np.clip(diff, -500.0, 500.0))))

    def uncertainty(self, obs: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """Per-step standard deviation of the members' normalised rewards (0 for one net)."""
        obs = self._check(obs)
        o, a = torch.tensor(obs), torch.tensor(np.asarray(actions), dtype=torch.float32)
        with torch.no_grad():
            outs = torch.stack([(net(o, a) - m) / s for net, m, s in
                                zip(self.nets, self.mean, self.std, strict=True)])
        return outs.std(dim=0, unbiased=False).numpy().astype(np.float64)

    def score(self, trajectory: Trajectory) -> np.ndarray:
        """Per-step rewards of a trajectory: R_hat(s_t, a_t) for t < T."""
        return self.rewards(trajectory.observations[:-1], trajectory.actions)

    @classmethod
    def from_name(cls, spec: str | Path) -> RewardModel:
        """A shipped reward model by name (``"reward_enq_oracle"``, looked up in the cards of
        the enquery home) or any checkpoint folder."""
        from enquery import paths

        return cls.load(paths.resolve_path(spec))

    def content_hash(self) -> str:
        """SHA-256 of what scores: every member's weights and the normalisation."""
        h = hashlib.sha256(json.dumps([self.mean, self.std]).encode())
        opts = self.nets[0].config  # the feature options score differently with the same weights
        if opts.path_feature != "speed":
            h.update(f"path_feature={opts.path_feature}".encode())
        if opts.clearance_radius != CLEARANCE_RADIUS:
            h.update(f"clearance_radius={opts.clearance_radius!r}".encode())
        for k, net in enumerate(self.nets):
            for name, t in sorted(net.state_dict().items()):
                h.update(f"{k}.{name}".encode())
                h.update(t.detach().contiguous().numpy().tobytes())
        return h.hexdigest()

    def save(self, path: Path, card: str) -> Path:
        """Write config.json + model.safetensors + the model card ``card`` (markdown) to
        ``path``, atomically (see :func:`enquery.checkpoints.folder.write_checkpoint`)."""
        cfg = self.nets[0].config
        config = {"kind": REWARD_KIND, "enquery_version": __version__,
                  "net": _net_record(cfg),
                  "members": len(self.nets), "observation_dim": cfg.obs_dim,
                  "normalisation": {"mean": self.mean, "std": self.std}, "meta": self.meta}
        weights = {f"member{k}.{name}": t for k, net in enumerate(self.nets)
                   for name, t in net.state_dict().items()}
        return write_checkpoint(path, config, weights, card)

    @classmethod
    def load(cls, path: Path) -> RewardModel:
        """Read a reward-model checkpoint folder (JSON and safetensors only: no code runs)."""
        path = Path(path)
        config = read_config(path, kind=REWARD_KIND)
        try:
            net_cfg = RewardNetConfig(**{**config["net"], "net_arch": tuple(config["net"]["net_arch"])})
            members = int(config["members"])
            mean = [float(v) for v in config["normalisation"]["mean"]]
            std = [float(v) for v in config["normalisation"]["std"]]
        except (KeyError, TypeError, ValueError) as exc:
            raise CheckpointError(f"{path / 'config.json'}: invalid reward-model config ({exc})") from exc
        if (len(mean) != members or len(std) != members
                or not all(math.isfinite(m) and math.isfinite(s) and s > 0
                           for m, s in zip(mean, std, strict=True))):
            raise CheckpointError(f"{path / 'config.json'}: normalisation needs {members} "
                                  "finite means and finite positive stds")
        weights = read_weights(path)
        nets = [RewardNet(net_cfg) for _ in range(members)]
        expected = {f"member{k}.{n}": t for k, net in enumerate(nets)
                    for n, t in net.state_dict().items()}
        check_state_dict(path / WEIGHTS_FILE, expected, weights)
        for k, net in enumerate(nets):
            prefix = f"member{k}."
            net.load_state_dict({n[len(prefix):]: t for n, t in weights.items() if n.startswith(prefix)})
            net.eval()
            if net_cfg.inputs == "features":
                if not (bool(torch.isfinite(net.feature_scale).all())
                        and bool((net.feature_scale > 0).all())):
                    raise CheckpointError(f"{path / WEIGHTS_FILE}: member {k}'s feature scales "
                                          "must be finite and positive")
            elif net_cfg.normalise_inputs and not (bool(torch.isfinite(net.input_shift).all())
                                                 and bool((net.input_scale > 0).all())
                                                 and bool(torch.isfinite(net.input_scale).all())):
                raise CheckpointError(f"{path / WEIGHTS_FILE}: member {k}'s input normalisation "
                                      "must be finite with positive scales")
        return cls(nets, mean, std, config.get("meta", {}))

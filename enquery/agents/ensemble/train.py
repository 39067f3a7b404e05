"""Training of the EnQuery ensemble: N_E members from pi_raw, each with its own env and buffer.

Every member starts with pi_raw's weights and a copy of pi_raw's replay buffer, collects in its
own env instance (own scene stream) with its own exploration noise, samples its own batches, and
all members take their gradient steps together in :class:`EnsembleTD3`.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from enquery.agents.ensemble.ensemble_td3 import Batch, EnsembleTD3
from enquery.agents.ensemble.gmdr import GMDRConfig
from enquery.agents.policy_io import LoadedPolicy
from enquery.agents.threads import torch_threads
from enquery.configs.agents import EnsembleConfig
from enquery.datasets.replay_buffer import Transitions
from enquery.envs.social_nav import SocialNavEnv


class MemberBuffers:
    """One replay buffer per member, all seeded with the same initial transitions."""

    def __init__(self, members: int, initial: Transitions, extra: int) -> None:
        n = len(initial)
        capacity = n + extra
        obs_dim = initial.obs_dim
        self.obs = np.zeros((members, capacity, obs_dim), dtype=np.float32)
        self.next_obs = np.zeros((members, capacity, obs_dim), dtype=np.float32)
        self.actions = np.zeros((members, capacity, 2), dtype=np.float32)
        self.rewards = np.zeros((members, capacity), dtype=np.float32)
        self.dones = np.zeros((members, capacity), dtype=np.float32)  # terminal, not time limit
        self.obs[:, :n] = initial.observation
        self.next_obs[:, :n] = initial.next_observation
        self.actions[:, :n] = initial.action
        self.rewards[:, :n] = initial.reward.ravel()
        self.dones[:, :n] = initial.terminal
        self.size = np.full(members, n)
        self.members = members

    def add(self, obs: np.ndarray, actions: np.ndarray, rewards: np.ndarray,
            next_obs: np.ndarray, terminal: np.ndarray) -> None:
        rows = np.arange(self.members)
        at = self.size
        self.obs[rows, at] = obs
        self.actions[rows, at] = actions
        self.rewards[rows, at] = rewards
        self.next_obs[rows, at] = next_obs
        self.dones[rows, at] = terminal
        self.size = self.size + 1

    def sample(self, rng: np.random.Generator, batch_size: int) -> Batch:
        idx = (rng.random((self.members, batch_size)) * self.size[:, None]).astype(np.int64)
        rows = np.arange(self.members)[:, None]
        return Batch(
            observations=torch.from_numpy(self.obs[rows, idx]),
            actions=torch.from_numpy(self.actions[rows, idx]),
            rewards=torch.from_numpy(self.rewards[rows, idx][..., None]),
            next_observations=torch.from_numpy(self.next_obs[rows, idx]),
            dones=torch.from_numpy(self.dones[rows, idx][..., None]),
        )


def train_ensemble(raw: LoadedPolicy, buffer: Transitions, cfg: EnsembleConfig,
                   gmdr: GMDRConfig, progress: bool = True,
                   on_step: Callable[[int, EnsembleTD3], None] | None = None,
                   ) -> tuple[EnsembleTD3, dict[str, Any]]:
    """Train ``cfg.members`` members from ``raw`` for ``cfg.steps`` env steps each.

    ``on_step(step, ensemble)`` is called after every env step (and its updates), e.g. to take
    snapshots at intermediate T.
    """
    with torch_threads(cfg.threads):
        return _train(raw, buffer, cfg, gmdr, progress, on_step)


def _train(raw: LoadedPolicy, buffer: Transitions, cfg: EnsembleConfig,
           gmdr: GMDRConfig, progress: bool,
           on_step: Callable[[int, EnsembleTD3], None] | None) -> tuple[EnsembleTD3, dict[str, Any]]:
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    env_cfg, td3 = raw.env_config, raw.td3_config
    ens = EnsembleTD3(cfg.members, env_cfg.obs_dim, env_cfg.polar_dim, td3, gmdr,
                      env_cfg.distance_scale, precision=cfg.precision, optimizer=cfg.optimizer)
    state = dict(raw.model.policy.state_dict())
    ens.load_members([state] * cfg.members)
    buffers = MemberBuffers(cfg.members, buffer, cfg.steps)
    envs = [SocialNavEnv(env_cfg) for _ in range(cfg.members)]
    obs = np.stack([env.reset(seed=cfg.seed * 1000 + i)[0] for i, env in enumerate(envs)])
    episodes = {"success": 0, "collision": 0, "timeout": 0, "loops": 0}
    t0 = time.perf_counter()
    bar = tqdm(total=cfg.steps, desc=f"ensemble (kappa {gmdr.kappa})", disable=not progress,
               mininterval=2)
    losses: dict[str, float] = {}
    for step in range(1, cfg.steps + 1):
        actions = ens.act(torch.from_numpy(obs)[:, None, :])[:, 0].numpy()
        actions = np.clip(actions + rng.normal(0, td3.exploration_noise, actions.shape), -1, 1)
        next_obs = np.empty_like(obs)
        rewards = np.empty(cfg.members, dtype=np.float32)
        terminal = np.zeros(cfg.members, dtype=np.float32)
        stored_next = np.empty_like(obs)
        for i, env in enumerate(envs):
            o, r, term, trunc, info = env.step(actions[i])
            rewards[i], terminal[i], stored_next[i] = r, float(term), o
            episodes["loops"] += int(info["loop"])
            if term or trunc:
                episodes["success" if info["success"] else
                         "collision" if info["collision"] else "timeout"] += 1
                o, _ = env.reset()
            next_obs[i] = o
        buffers.add(obs, actions.astype(np.float32), rewards, stored_next, terminal)
        obs = next_obs
        if step % td3.train_freq == 0:
            for _ in range(td3.train_freq):
                losses = ens.update(buffers.sample(rng, td3.batch_size))
            bar.set_postfix(critic=round(losses["critic_loss"], 3),
                            gmdr=round(losses.get("gmdr_loss", 0.0), 4))
        bar.update(1)
        if on_step is not None:
            on_step(step, ens)
    bar.close()
    for env in envs:
        env.close()
    info = {"wall_s": round(time.perf_counter() - t0, 1), "episodes": episodes,
            "config": dataclasses.asdict(cfg), "gmdr": dataclasses.asdict(gmdr),
            "threads_used": torch.get_num_threads()}
    return ens, info


def action_diversity(actions: np.ndarray) -> float:
    """Mean over members i and states of sum_{j != i} |a_i - a_j|^2; actions (E, N, 2)."""
    diff = actions[:, None] - actions[None]
    return float((diff**2).sum(-1).sum(1).mean())


def ensemble_diversity(act_all: Any, states: np.ndarray) -> float:
    """:func:`action_diversity` of a batched ensemble actor on ``states`` (N, obs_dim)."""
    with torch.no_grad():
        obs = torch.as_tensor(states, dtype=torch.float32)
        acts = act_all(obs)
    return action_diversity(np.asarray(acts))

"""Alignment with new experience: each stacked run also drives in its own env, and what it
collects joins its buffer with r* from its own reward model (``AlignConfig.online_steps``).

Offline alignment (the paper's: pi_raw's buffer relabelled, no new interaction) learns a new
behaviour from transitions RAW collected; where the new behaviour leads to states RAW never
visited (closer to a cube, a timeout), the critics extrapolate and the policy loses SR there,
which the SR floor then refuses. A run that drives its own policy (with TD3's exploration
noise) sees what its changes lead to. The new transitions are rewarded exactly like the
relabelled ones: r* = lambda * (R_hat - c) + (1 - lambda) * r with the run's own normalisation
and step cost (:class:`enquery.align.relabel.LearnedReward`), so one reward describes the whole
buffer.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch

from enquery.agents.ensemble.ensemble_td3 import Batch
from enquery.align.relabel import RelabelledBuffer
from enquery.envs.config import EnvConfig
from enquery.envs.social_nav import SocialNavEnv

# Scene streams of the runs' envs: far from the validation (1000-1002) and reported (2026)
# seeds, and from the ensemble members' (seed * 1000 + i).
ONLINE_SCENE_SEED = 70_000


class GrowingBuffer:
    """A :class:`RelabelledBuffer` (shared transitions, one reward column per run) plus each
    run's own collected transitions; batches are drawn uniformly from both."""

    def __init__(self, base: RelabelledBuffer, capacity: int) -> None:
        self.base = base
        self.runs, n, obs_dim = base.runs, base.size, base.obs.shape[1]
        self.obs = torch.zeros(self.runs, capacity, obs_dim)
        self.next_obs = torch.zeros(self.runs, capacity, obs_dim)
        self.actions = torch.zeros(self.runs, capacity, 2)
        self.rewards = torch.zeros(self.runs, capacity)
        self.task_rewards = torch.zeros(self.runs, capacity)  # the env's r, for reports and tests
        self.dones = torch.zeros(self.runs, capacity)
        self.added = 0
        self.size = n

    def add(self, obs: np.ndarray, actions: np.ndarray, rewards: np.ndarray,
            next_obs: np.ndarray, terminal: np.ndarray, task: np.ndarray | None = None) -> None:
        """One transition per run (arrays with a leading axis of length ``runs``): r* in
        ``rewards``, the env's own reward in ``task``."""
        at = self.added
        if at >= self.obs.shape[1]:
            raise IndexError(f"the growing buffer is full ({at} transitions per run)")
        if task is not None:
            self.task_rewards[:, at] = torch.from_numpy(np.asarray(task, dtype=np.float32))
        self.obs[:, at] = torch.from_numpy(obs)
        self.actions[:, at] = torch.from_numpy(actions)
        self.rewards[:, at] = torch.from_numpy(rewards)
        self.next_obs[:, at] = torch.from_numpy(next_obs)
        self.dones[:, at] = torch.from_numpy(terminal)
        self.added += 1

    def sample(self, rng: np.random.Generator, batch_size: int) -> Batch:
        """A batch per run over pi_raw's relabelled transitions and the run's own."""
        n = self.base.size
        idx = torch.from_numpy(rng.integers(0, n + self.added, size=(self.runs, batch_size)))
        own = idx >= n
        shared, mine = idx.clamp(max=n - 1), (idx - n).clamp(min=0)
        rows = torch.arange(self.runs)[:, None]

        def pick(shared_t: torch.Tensor, own_t: torch.Tensor, stacked: bool = False) -> torch.Tensor:
            a = shared_t[rows, shared] if stacked else shared_t[shared]
            b = own_t[rows, mine]
            mask = own if a.dim() == 2 else own[..., None]
            return torch.where(mask, b, a)

        return Batch(observations=pick(self.base.obs, self.obs),
                     actions=pick(self.base.actions, self.actions),
                     rewards=pick(self.base.rewards, self.rewards, stacked=True)[..., None],
                     next_observations=pick(self.base.next_obs, self.next_obs),
                     dones=pick(self.base.dones, self.dones)[..., None])


class Collector:
    """One pybullet env per run; each :meth:`step` drives every run's env one step with its
    policy's action plus Gaussian exploration noise and stores the transition with r*."""

    def __init__(self, env_config: EnvConfig, buffer: GrowingBuffer, lams: list[float],
                 noise: float, seed: int) -> None:
        self.buffer, self.lams, self.noise = buffer, lams, noise
        self.envs = [SocialNavEnv(env_config) for _ in range(buffer.runs)]
        self.obs = np.stack([env.reset(seed=ONLINE_SCENE_SEED + 100 * seed + i)[0]
                             for i, env in enumerate(self.envs)]).astype(np.float32)
        self.rng = np.random.default_rng([seed, 0x0C11])
        self.episodes = {"success": 0, "collision": 0, "timeout": 0}

    def step(self, act: Callable[[np.ndarray], np.ndarray]) -> None:
        """``act`` maps (runs, 1, obs_dim) to (runs, 1, 2) deterministic actions."""
        k = self.buffer.runs
        actions = act(self.obs[:, None, :])[:, 0]
        actions = np.clip(actions + self.rng.normal(0, self.noise, actions.shape), -1, 1)
        actions = actions.astype(np.float32)
        task = np.empty(k)
        terminal = np.zeros(k, dtype=np.float32)
        crashed = np.zeros(k, dtype=bool)
        stored_next = np.empty_like(self.obs)
        next_obs = np.empty_like(self.obs)
        for i, env in enumerate(self.envs):
            o, r, term, trunc, info = env.step(actions[i])
            task[i], terminal[i], stored_next[i] = r, float(term), o
            crashed[i] = bool(term and not info["success"])
            if term or trunc:
                self.episodes["success" if info["success"] else
                              "collision" if info["collision"] else "timeout"] += 1
                o, _ = env.reset()
            next_obs[i] = o
        learned = np.array([s.per_step(self.obs[i:i + 1], actions[i:i + 1])[0]
                            for i, s in enumerate(self.buffer.base.scorers)])
        learned += np.where(crashed, [s.failure_charge for s in self.buffer.base.scorers], 0.0)
        lams = np.asarray(self.lams)
        rewards = (lams * learned + (1.0 - lams) * task).astype(np.float32)
        self.buffer.add(self.obs, actions, rewards, stored_next, terminal, task)
        self.obs = next_obs

    def close(self) -> None:
        for env in self.envs:
            env.close()


def collect_schedule(updates: int, steps: int) -> np.ndarray:
    """How many env steps precede each of an epoch's ``updates``: ``steps`` in all, spread
    evenly."""
    u = np.arange(updates)
    return np.asarray(((u + 1) * steps) // updates - (u * steps) // updates)

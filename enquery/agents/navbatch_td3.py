"""TD3 for one policy on the fast path: many robots collect at once in one :class:`NavBatch`,
and the project's own TD3 update (:class:`EnsembleTD3` with one member, fused Adam) learns.

The recipe is SB3's ``TD3.learn`` as :func:`~enquery.agents.td3.make_td3` configures it:
uniform random actions until ``learning_starts``, then the deterministic actor plus Gaussian
exploration noise, clipped to [-1, 1]; one gradient step per stored transition, taken in chunks
of at least ``train_freq`` transitions, once more than ``learning_starts`` are stored; time
limits bootstrap (only terminal transitions cut the target). What differs: the transitions of
a chunk come from ``robots`` robots at one step each (in as many scenes) instead of from one
robot over ``train_freq`` consecutive steps, and the update runs on the stacked networks (equal
to SB3's update on the same batch in float64, tested in ``tests/test_ensemble.py``).

Everything a step depends on can be saved between two ``learn`` calls and restored
(:meth:`NavBatchTD3.save_state`, :meth:`NavBatchTD3.load_state`), so a resumed run ends with the
same weights as an uninterrupted one for a given thread count.
"""

from __future__ import annotations

import json
import math
import zipfile
from collections.abc import Callable
from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors.torch import load_file, save_file

from enquery.agents.ensemble.ensemble_td3 import Batch, EnsembleTD3
from enquery.agents.ensemble.gmdr import GMDRConfig
from enquery.agents.policy_io import build_model
from enquery.agents.td3 import TD3Config
from enquery.agents.training_state import flatten_optimizer, restore_optimizer
from enquery.checkpoints.folder import CheckpointError, atomic_folder
from enquery.datasets.replay_buffer import Transitions
from enquery.envs.batch import NavBatch
from enquery.envs.config import EnvConfig
from enquery.envs.scene import Scene, sample_scene
from enquery.errors import InvalidInputError

_SCENE_STREAM = 0x5CE7E  # the scene generator's seed offset: never the noise stream's draws
_BUFFER_FIELDS = ("observation", "action", "reward", "next_observation", "terminal", "timeout")
SceneSampler = Callable[[np.random.Generator], Scene]
STATE_KIND = "training-state"  # folder_kind knows a state by its progress.json


class ReplayRing:
    """One policy's replay buffer: flat arrays, filled in order, then overwritten from the
    oldest transition on (SB3's ``ReplayBuffer`` semantics)."""

    def __init__(self, capacity: int, obs_dim: int) -> None:
        self.capacity = capacity
        self.observation = np.zeros((capacity, obs_dim), dtype=np.float32)
        self.next_observation = np.zeros((capacity, obs_dim), dtype=np.float32)
        self.action = np.zeros((capacity, 2), dtype=np.float32)
        self.reward = np.zeros(capacity, dtype=np.float32)
        self.terminal = np.zeros(capacity, dtype=np.float32)  # cuts the target; a timeout does not
        self.timeout = np.zeros(capacity, dtype=bool)
        self.pos, self.size = 0, 0

    def add(self, obs: np.ndarray, action: np.ndarray, reward: np.ndarray,
            next_obs: np.ndarray, terminal: np.ndarray, timeout: np.ndarray) -> None:
        at = (self.pos + np.arange(len(obs))) % self.capacity
        self.observation[at], self.action[at], self.reward[at] = obs, action, reward
        self.next_observation[at], self.terminal[at], self.timeout[at] = next_obs, terminal, timeout
        self.pos = int((self.pos + len(obs)) % self.capacity)
        self.size = min(self.capacity, self.size + len(obs))

    def sample(self, rng: np.random.Generator, batch_size: int) -> Batch:
        idx = rng.integers(0, self.size, batch_size)
        return Batch(
            observations=torch.from_numpy(self.observation[idx])[None],
            actions=torch.from_numpy(self.action[idx])[None],
            rewards=torch.from_numpy(self.reward[idx])[None, :, None],
            next_observations=torch.from_numpy(self.next_observation[idx])[None],
            dones=torch.from_numpy(self.terminal[idx])[None, :, None],
        )

    def oldest_first(self) -> np.ndarray:
        """The rows of the stored transitions in the order they were added."""
        if self.size == self.capacity:
            return np.roll(np.arange(self.size), -self.pos)
        return np.arange(self.size)

    def restore(self, arrays: dict[str, np.ndarray], pos: int, capacity: int) -> None:
        """Refill from a saved ``capacity``-row buffer: as it was when the capacity is the
        same, else oldest first (a run resumed with more steps has a larger buffer)."""
        size = len(arrays["reward"])
        if size > self.capacity:
            raise CheckpointError(f"the saved buffer holds {size} transitions, more than this "
                                  f"run's {self.capacity}")
        if capacity != self.capacity and size == capacity:
            order = np.roll(np.arange(size), -pos)
            arrays = {f: a[order] for f, a in arrays.items()}
            pos = size % self.capacity
        for f, a in arrays.items():
            getattr(self, f)[:size] = a
        self.pos, self.size = pos, size

    def transitions(self, env_config: dict[str, Any]) -> Transitions:
        """The stored transitions, oldest first."""
        order = self.oldest_first()
        return Transitions(observation=self.observation[order], action=self.action[order],
                           reward=self.reward[order], next_observation=self.next_observation[order],
                           done=(self.terminal[order] > 0) | self.timeout[order],
                           timeout=self.timeout[order], env_config=env_config)


class NavBatchTD3:
    """One TD3 policy learning from ``robots`` robots that collect in one NavBatch.

    The networks start as SB3's would for ``seed`` (:func:`build_model`), so both trainers
    begin from the same weights. ``lidar`` is the collection backend ("planar" is exact 2D
    casting, checked against pybullet in the tests); evaluations use their own batch.
    ``scenes`` draws each new episode's scene (default: the task's :func:`sample_scene`)."""

    def __init__(self, env_config: EnvConfig, td3_config: TD3Config, seed: int, total_steps: int,
                 robots: int = 1, lidar: str = "pybullet", optimizer: str = "fused-adam",
                 scenes: SceneSampler | None = None, updates_per_step: float = 1.0,
                 precision: str = "fp32", saturation_penalty: float = 0.0) -> None:
        if robots < 1 or not updates_per_step > 0:
            raise InvalidInputError(f"robots must be >= 1 and updates_per_step > 0, got {robots}, "
                                    f"{updates_per_step}")
        self.env_config, self.td3, self.robots = env_config, td3_config, robots
        # exact: a float credit would drift by an update over a long run
        self.updates_per_step = Fraction(updates_per_step).limit_denominator(1000)
        self.sample_scene: SceneSampler = scenes or (lambda rng: sample_scene(rng, env_config))
        torch.manual_seed(seed)
        sb3 = build_model(env_config, td3_config, seed=seed, buffer_size=1)
        self.ens = EnsembleTD3(1, env_config.obs_dim, env_config.polar_dim, td3_config,
                               GMDRConfig(kappa=0.0), env_config.distance_scale,
                               precision=precision, optimizer=optimizer,
                               saturation_penalty=saturation_penalty)
        self.ens.load_members([dict(sb3.policy.state_dict())])
        self.rng = np.random.default_rng(seed)  # exploration noise and batch indices
        self.scene_rng = np.random.default_rng([seed, _SCENE_STREAM])
        self.buffer = ReplayRing(min(td3_config.buffer_size, total_steps), env_config.obs_dim)
        self.nav = NavBatch(env_config, lidar=lidar)
        self.obs = self.nav.reset(self._new_scenes(robots))
        self.num_timesteps, self.owed_updates = 0, 0
        self.update_credit = Fraction(0)  # the fraction of an update owed (updates_per_step < 1)
        self.episodes = {"success": 0, "collision": 0, "timeout": 0, "loops": 0}
        self.losses: dict[str, float] = {}

    def _new_scenes(self, n: int) -> list[Scene]:
        return [self.sample_scene(self.scene_rng) for _ in range(n)]

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Deterministic actions for (N, obs_dim) observations."""
        x = torch.from_numpy(np.ascontiguousarray(obs, dtype=np.float32))[None]
        return self.ens.act(x)[0].numpy()

    def state_dict(self) -> dict[str, torch.Tensor]:
        """The policy as an SB3 ``TD3Policy`` state dict (actor, critics and their targets)."""
        return self.ens.member_state(0)

    def learn(self, steps: int, on_chunk: Callable[[int], None] | None = None) -> None:
        """Collect ``steps`` more transitions (a multiple of ``robots``), updating as they come;
        ``on_chunk(transitions)`` after each collection step and its updates."""
        if steps % self.robots:
            raise InvalidInputError(f"{steps} steps is not a multiple of the {self.robots} robots")
        td3 = self.td3
        for _ in range(steps // self.robots):
            self._collect()
            self.owed_updates += self.robots
            if self.owed_updates >= td3.train_freq:
                if self.num_timesteps > td3.learning_starts:
                    due = self.owed_updates * self.updates_per_step + self.update_credit
                    self.update_credit = due - math.floor(due)
                    for _ in range(math.floor(due)):
                        self.losses = self.ens.update(self.buffer.sample(self.rng, td3.batch_size))
                self.owed_updates = 0
            if on_chunk is not None:
                on_chunk(self.robots)

    def _collect(self) -> None:
        k, td3 = self.robots, self.td3
        if self.num_timesteps < td3.learning_starts:
            actions = self.rng.uniform(-1.0, 1.0, (k, 2))
        else:
            actions = self.act(self.obs) + self.rng.normal(0.0, td3.exploration_noise, (k, 2))
        actions = np.clip(actions, -1.0, 1.0).astype(np.float32)
        next_obs, reward, terminated, truncated, info = self.nav.step(actions)
        self.buffer.add(self.obs, actions, reward, next_obs, terminated, truncated)
        self.episodes["loops"] += int(info.loop.sum())
        done = np.flatnonzero(terminated | truncated)
        for key, hits in (("success", info.success), ("collision", info.collision),
                          ("timeout", info.timeout)):
            self.episodes[key] += int(hits[done].sum())
        self.obs = self.nav.reset_rows(done, self._new_scenes(done.size)) if done.size else next_obs
        self.num_timesteps += k

    # -- exact resume -----------------------------------------------------------------------
    def save_state(self, folder: Path, progress: dict[str, Any]) -> None:
        """Everything the next step depends on, written atomically into ``folder``."""
        tensors: dict[str, torch.Tensor] = {"torch_rng": torch.get_rng_state()}
        groups = {name: self._save_optimizer(name, tensors) for name in ("actor", "critic")}
        b = self.buffer
        record = {**progress, "num_timesteps": self.num_timesteps, "n_updates": self.ens.n_updates,
                  "owed_updates": self.owed_updates, "update_credit": str(self.update_credit),
                  "episodes": self.episodes,
                  "buffer_pos": b.pos, "buffer_size": b.size, "buffer_capacity": b.capacity,
                  "optimizer_groups": groups,
                  "rng": self.rng.bit_generator.state,
                  "scene_rng": self.scene_rng.bit_generator.state,
                  "scenes": [s.to_dict() for s in self.nav.scenes]}
        with atomic_folder(folder, kind=STATE_KIND) as tmp:
            save_file({k: v.contiguous() for k, v in self.state_dict().items()},
                      str(tmp / "policy.safetensors"))
            save_file(tensors, str(tmp / "optimizers.safetensors"))
            np.savez(tmp / "buffer.npz", **{f: getattr(b, f)[:b.size] for f in _BUFFER_FIELDS})
            env_arrays: dict[str, Any] = {"last_obs": self.obs, **self.nav.snapshot()}
            np.savez(tmp / "env.npz", **env_arrays)
            (tmp / "progress.json").write_text(json.dumps(record, indent=1))

    def load_state(self, folder: Path) -> dict[str, Any]:
        """Continue from a ``save_state`` folder (same configs, seed and robots); returns the
        progress record."""
        folder = Path(folder)
        try:
            record = json.loads((folder / "progress.json").read_text())
            weights = load_file(str(folder / "policy.safetensors"))
            tensors = load_file(str(folder / "optimizers.safetensors"))
            with np.load(folder / "buffer.npz", allow_pickle=False) as data:
                arrays = {f: data[f] for f in _BUFFER_FIELDS}
            with np.load(folder / "env.npz", allow_pickle=False) as data:
                env_arrays = {k: data[k] for k in data.files}
            scenes = [Scene.from_dict(s) for s in record["scenes"]]
            size = int(record["buffer_size"])
            pos, capacity = int(record["buffer_pos"]), int(record["buffer_capacity"])
        except (OSError, ValueError, RuntimeError, KeyError, TypeError, EOFError,
                zipfile.BadZipFile) as exc:
            raise CheckpointError(f"{folder}: unreadable training state ({exc}); it cannot be "
                                  "resumed: start again with --overwrite") from exc
        if len(scenes) != self.robots or size > self.buffer.capacity or any(
                len(a) != size for a in arrays.values()):
            raise CheckpointError(f"{folder}: the state holds {len(scenes)} robots and {size} "
                                  f"transitions; this run has {self.robots} robots and room "
                                  f"for {self.buffer.capacity}")
        self.buffer.restore(arrays, pos, capacity)
        self.ens.load_members([weights])
        for name in ("actor", "critic"):
            self._load_optimizer(name, tensors, record["optimizer_groups"][name])
        torch.set_rng_state(tensors["torch_rng"])
        self.rng.bit_generator.state = record["rng"]
        self.scene_rng.bit_generator.state = record["scene_rng"]
        last_obs = env_arrays.pop("last_obs")
        self.nav.restore(scenes, env_arrays)
        self.obs = last_obs
        self.num_timesteps, self.ens.n_updates = record["num_timesteps"], record["n_updates"]
        self.owed_updates, self.episodes = record["owed_updates"], record["episodes"]
        self.update_credit = Fraction(record.get("update_credit", "0"))
        return dict(record)

    def _optimizer(self, name: str) -> Any:
        return self.ens.actor_optimizer if name == "actor" else self.ens.critic_optimizer

    def _save_optimizer(self, name: str, tensors: dict[str, torch.Tensor]) -> Any:
        opt = self._optimizer(name)
        if isinstance(opt, torch.optim.Optimizer):  # fp32 (or bf16 without the kernels)
            return flatten_optimizer(name, opt, tensors)
        return opt.state_tensors(name, tensors)  # bf16: the kernels' Adam

    def _load_optimizer(self, name: str, tensors: dict[str, torch.Tensor], saved: Any) -> None:
        opt = self._optimizer(name)
        if isinstance(opt, torch.optim.Optimizer) != isinstance(saved, list):
            raise CheckpointError(f"the saved {name} optimiser is of another precision than "
                                  "this run's")
        if isinstance(opt, torch.optim.Optimizer):
            restore_optimizer(name, opt, tensors, saved)
        else:
            opt.load_state_tensors(name, tensors, saved)

    def close(self) -> None:
        self.nav.close()

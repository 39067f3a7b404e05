"""Training of the raw policy pi_raw: SB3 TD3 with periodic batched evaluation."""

from __future__ import annotations

import csv
import json
import time
from dataclasses import dataclass
from pathlib import Path

import torch
from safetensors.torch import save_file
from stable_baselines3 import TD3
from stable_baselines3.common.callbacks import BaseCallback
from tqdm import tqdm

from enquery.agents.policy_fn import actor_policy
from enquery.agents.td3 import TD3Config, make_td3
from enquery.envs.config import EnvConfig
from enquery.envs.scene import evaluation_scenes
from enquery.envs.social_nav import SocialNavEnv
from enquery.evaluate.metrics import summarize
from enquery.rollouts.rollout import rollout_scenes


@dataclass(frozen=True)
class TrainRawConfig:
    steps: int = 60_000
    seed: int = 0
    eval_every: int = 5_000
    eval_episodes: int = 50
    eval_seed: int = 1_000  # validation scenes; final reports use an unseen seed


class _EvalCallback(BaseCallback):
    def __init__(self, out: Path, cfg: TrainRawConfig, env_cfg: EnvConfig, bar: tqdm) -> None:
        super().__init__()
        self.out, self.cfg, self.env_cfg, self.bar = out, cfg, env_cfg, bar
        self.scenes = evaluation_scenes(cfg.eval_seed, cfg.eval_episodes, env_cfg)
        self.best = -1.0
        self.t0 = time.perf_counter()
        self.curve = out / "learning_curve.csv"
        with self.curve.open("w", newline="") as f:
            csv.writer(f).writerow(["steps", "wall_s", "success_rate", "collision_rate",
                                    "timeout_rate", "mean_return", "min_human_distance"])

    def _on_step(self) -> bool:
        self.bar.update(1)
        if self.num_timesteps % self.cfg.eval_every == 0:
            model = self.model
            assert isinstance(model, TD3)
            result = summarize(rollout_scenes(actor_policy(model), self.scenes, self.env_cfg))
            with self.curve.open("a", newline="") as f:
                csv.writer(f).writerow([self.num_timesteps, round(time.perf_counter() - self.t0, 1),
                                        result.success_rate, result.collision_rate,
                                        result.timeout_rate, result.mean_return,
                                        result.min_human_distance])
            self.bar.set_postfix(sr=result.success_rate, cr=result.collision_rate)
            state = {k: v.contiguous() for k, v in self.model.policy.state_dict().items()}
            save_file(state, str(self.out / "last.safetensors"))
            if result.success_rate >= self.best:
                self.best = result.success_rate
                save_file(state, str(self.out / "best.safetensors"))
        return True


def train_raw(out: Path, cfg: TrainRawConfig, env_cfg: EnvConfig, td3_cfg: TD3Config) -> None:
    out.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(1)
    (out / "train_config.json").write_text(json.dumps(
        {"train": cfg.__dict__, "env": env_cfg.to_dict(), "td3": td3_cfg.to_dict()}, indent=2))
    env = SocialNavEnv(env_cfg)
    env.reset(seed=cfg.seed)
    model = make_td3(env, td3_cfg, cfg.seed, polar_dim=env_cfg.polar_dim)
    with tqdm(total=cfg.steps, desc="train-raw", mininterval=5) as bar:
        model.learn(cfg.steps, callback=_EvalCallback(out, cfg, env_cfg, bar))
    buf = model.replay_buffer
    assert buf is not None
    n = buf.buffer_size if buf.full else buf.pos
    import numpy as np

    np.savez_compressed(
        out / "replay_buffer.npz", observations=buf.observations[:n, 0],
        actions=buf.actions[:n, 0], rewards=buf.rewards[:n, 0],
        next_observations=buf.next_observations[:n, 0], dones=buf.dones[:n, 0],
        timeouts=buf.timeouts[:n, 0],
    )
    save_file({k: v.contiguous() for k, v in model.policy.state_dict().items()},
              str(out / "final.safetensors"))

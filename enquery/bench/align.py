"""Alignment update throughput against SB3's own ``TD3.train`` on the same relabelled buffer.

    python -m enquery.bench.align [--updates 300] [--runs 10] [--threads 1]

SB3: pi_raw loaded into a TD3 whose ReplayBuffer holds pi_raw's relabelled transitions,
``model.train(gradient_steps=N, batch_size=128)``. Ours: :func:`align_policies`' update loop
(sampling included) for one run, and for ``--runs`` alignment runs batched in one process.
Prints updates/s per alignment run and the ratios.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch
from stable_baselines3.common.logger import configure

from enquery import paths
from enquery.agents.ensemble.ensemble_td3 import EnsembleTD3
from enquery.agents.ensemble.gmdr import GMDRConfig
from enquery.agents.policy_io import load_policy
from enquery.align.relabel import RelabelledBuffer, load_buffer


def sb3_updates_per_s(arrays: dict[str, np.ndarray], rewards: np.ndarray, updates: int) -> float:
    n = len(rewards)
    loaded = load_policy(paths.RAW_POLICY, buffer_size=n)
    model = loaded.model
    model.set_logger(configure(None, []))
    rb = model.replay_buffer
    assert rb is not None
    rb.observations[:n, 0] = arrays["observation"]
    rb.next_observations[:n, 0] = arrays["next_observation"]
    rb.actions[:n, 0] = arrays["action"]
    rb.rewards[:n, 0] = rewards
    rb.dones[:n, 0] = arrays["done"]
    rb.timeouts[:n, 0] = arrays["timeout"]
    rb.pos, rb.full = 0, True
    model.train(gradient_steps=5, batch_size=loaded.td3_config.batch_size)  # warm-up
    t0 = time.perf_counter()
    model.train(gradient_steps=updates, batch_size=loaded.td3_config.batch_size)
    return updates / (time.perf_counter() - t0)


def ours_updates_per_s(arrays: dict[str, np.ndarray], rewards: np.ndarray, runs: int,
                       updates: int) -> float:
    raw = load_policy(paths.RAW_POLICY)
    e, td3 = raw.env_config, raw.td3_config
    ens = EnsembleTD3(runs, e.obs_dim, e.polar_dim, td3, GMDRConfig(kappa=0.0), e.distance_scale)
    ens.load_members([dict(raw.model.policy.state_dict())] * runs)
    buffer = RelabelledBuffer(arrays, np.tile(rewards, (runs, 1)))
    rng = np.random.default_rng(0)
    for _ in range(5):
        ens.update(buffer.sample(rng, td3.batch_size))
    t0 = time.perf_counter()
    for _ in range(updates):
        ens.update(buffer.sample(rng, td3.batch_size))
    return runs * updates / (time.perf_counter() - t0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--updates", type=int, default=300)
    parser.add_argument("--runs", type=int, default=10)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    arrays, _, label = load_buffer(str(paths.DATASETS / "pi_raw_replay_buffer"))
    rewards = arrays["reward"].astype(np.float32)  # relabelling does not change the cost
    sb3 = sb3_updates_per_s(arrays, rewards, args.updates)
    one = ours_updates_per_s(arrays, rewards, 1, args.updates)
    many = ours_updates_per_s(arrays, rewards, args.runs, max(1, args.updates // args.runs * 2))
    print(f"buffer {label}, {len(rewards)} transitions, batch 128, {args.threads} thread(s)")
    print(f"SB3 TD3.train:                {sb3:7.1f} updates/s")
    print(f"align, 1 run:                 {one:7.1f} updates/s ({one / sb3:.2f}x SB3)")
    print(f"align, {args.runs} runs batched:       {many:7.1f} run-updates/s ({many / sb3:.2f}x SB3)")


if __name__ == "__main__":
    main()

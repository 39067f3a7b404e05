"""TD3 training throughput: this project's configuration against stock SB3 TD3, in one run.

    python -m enquery.bench.train [--steps 2000]

Both learn on the same env (``enquery/SocialNav-v0`` with progress shaping) with one torch
thread. Stock: ``TD3("MlpPolicy", env)`` with SB3's defaults (batch 256, one gradient step per
env step). Ours: the two-stream extractor, batch 128, 32 env steps then 32 gradient steps.
"""

from __future__ import annotations

import argparse
import time

import torch
from stable_baselines3 import TD3

from enquery.agents.td3 import TD3Config, make_td3
from enquery.envs import SocialNavEnv, shaped_config


def _rate(model: TD3, steps: int) -> float:
    model.learn(300)  # past learning_starts, buffers and optimisers warm
    t0 = time.perf_counter()
    model.learn(steps, reset_num_timesteps=False)
    return steps / (time.perf_counter() - t0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    torch.set_num_threads(1)
    env_cfg = shaped_config()
    stock = TD3("MlpPolicy", SocialNavEnv(env_cfg), learning_starts=100, gamma=0.98,
                seed=args.seed, device="cpu")
    ours = make_td3(SocialNavEnv(env_cfg), TD3Config(learning_starts=100), args.seed)
    rates = {"stock SB3 TD3 (MlpPolicy, defaults)": _rate(stock, args.steps),
             "enquery TD3 (two-stream, batch 128, 32/32)": _rate(ours, args.steps)}
    base = next(iter(rates.values()))
    print(f"{'configuration':<46}{'env steps/s':>12}{'x stock':>9}")
    for name, rate in rates.items():
        print(f"{name:<46}{rate:>12.1f}{rate / base:>9.2f}")


if __name__ == "__main__":
    main()

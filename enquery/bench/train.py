"""pi_raw training throughput: SB3's ``TD3.learn`` against the NavBatch trainer, in one run.

    python -m enquery.bench.train [--steps 2000] [--threads 1,2] [--repeats 3]

All learn on the same task (``enquery/SocialNav-v0`` with progress shaping) with the same
networks (the two-stream extractor, 400 x 300) and the same recipe (batch 128, one gradient
step per env step in chunks of 32), timed after a warm-up past ``learning_starts``:

- SB3 ``TD3.learn`` on one gymnasium env (what ``--raw.trainer sb3`` runs), the reference;
- :class:`~enquery.agents.navbatch_td3.NavBatchTD3` with one robot (the update path alone);
- :class:`~enquery.agents.navbatch_td3.NavBatchTD3` with 40 robots in one planar NavBatch
  (what ``--raw.trainer navbatch`` runs).

SB3's rate drifts between runs on a shared machine, so it is timed before and after every
variant and each ratio uses the median of those timings. For comparison, the stock SB3 TD3
(``MlpPolicy``, SB3's defaults: batch 256, one gradient step per env step) is timed once.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import numpy as np
import torch
from stable_baselines3 import TD3

from enquery.agents.navbatch_td3 import NavBatchTD3
from enquery.agents.td3 import TD3Config, make_td3
from enquery.envs import SocialNavEnv, shaped_config

WARM_UP = 480  # past learning_starts (and a multiple of the robots)
TD3_CFG = TD3Config(learning_starts=320)


def _sb3_rate(model: TD3, steps: int) -> float:
    model.learn(WARM_UP)
    t0 = time.perf_counter()
    model.learn(steps, reset_num_timesteps=False)
    return steps / (time.perf_counter() - t0)


def sb3_rate(steps: int, seed: int) -> float:
    """Env steps/s of SB3's ``TD3.learn`` with the project's networks and recipe."""
    return _sb3_rate(make_td3(SocialNavEnv(shaped_config()), TD3_CFG, seed), steps)


def navbatch_rate(steps: int, seed: int, robots: int) -> float:
    """Env steps/s (transitions, with their updates) of the NavBatch trainer."""
    steps -= steps % robots
    learner = NavBatchTD3(shaped_config(), TD3_CFG, seed, WARM_UP + steps, robots=robots)
    learner.learn(WARM_UP)
    t0 = time.perf_counter()
    learner.learn(steps)
    rate = steps / (time.perf_counter() - t0)
    learner.close()
    return rate


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", default="1,2")
    parser.add_argument("--repeats", type=int, default=3, help="timings of each variant")
    args = parser.parse_args()
    variants: dict[str, Callable[[], float]] = {
        "NavBatchTD3, 1 robot (the update path)": lambda: navbatch_rate(args.steps, args.seed, 1),
        "NavBatchTD3, 40 robots, planar NavBatch": lambda: navbatch_rate(args.steps, args.seed, 40),
    }
    for threads in (int(t) for t in args.threads.split(",")):
        torch.set_num_threads(threads)
        stock = _sb3_rate(TD3("MlpPolicy", SocialNavEnv(shaped_config()), learning_starts=320,
                              gamma=0.98, seed=args.seed, device="cpu"), args.steps)
        sb3 = [sb3_rate(args.steps, args.seed)]
        rows = {}
        for name, rate in variants.items():
            timings = []
            for _ in range(args.repeats):
                timings.append(rate())
                sb3.append(sb3_rate(args.steps, args.seed))
            rows[name] = float(np.median(timings))
        base = float(np.median(sb3))
        print(f"\n{threads} thread(s), {args.steps} timed env steps after {WARM_UP}:")
        print(f"  {'SB3 TD3.learn, one env (median; range)':<44}{base:8.1f} steps/s  1.00x   "
              f"({min(sb3):.1f}-{max(sb3):.1f}, {len(sb3)} timings)")
        print(f"  {'stock SB3 TD3 (MlpPolicy, defaults)':<44}{stock:8.1f} steps/s  "
              f"{stock / base:4.2f}x")
        for name, median in rows.items():
            print(f"  {name:<44}{median:8.1f} steps/s  {median / base:4.2f}x")


if __name__ == "__main__":
    main()

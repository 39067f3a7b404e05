"""Simulator throughput: the gymnasium env against batched rollouts, measured in one run.

    python -m enquery.bench.env [--seconds 3]

Prints robot-steps per second for the single env (pybullet lidar, the reference) and for
NavBatch at 1, 100 and 1,000 robots with each lidar backend (pybullet's ``rayTestBatch``, or the
exact planar ray casting vectorised over all robots), each with its ratio to the single env.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from enquery.envs import EnvConfig, NavBatch, SocialNavEnv, evaluation_scenes
from enquery.envs.scene import Scene


def bench_single(config: EnvConfig, seconds: float, seed: int) -> float:
    env = SocialNavEnv(config)
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    steps = 0
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        _, _, term, trunc, _ = env.step(rng.uniform(-1, 1, size=2))
        steps += 1
        if term or trunc:
            env.reset()
    rate = steps / (time.perf_counter() - t0)
    env.close()
    return rate


def robot_scenes(robots: int, config: EnvConfig, seed: int) -> list[Scene]:
    """``robots`` starts over up to 100 scenes, several robots per room when robots > 100."""
    rooms = evaluation_scenes(seed, min(robots, 100), config)
    rng = np.random.default_rng(seed)
    out = []
    for i in range(robots):
        base = rooms[i % len(rooms)]
        if i < len(rooms):
            out.append(base)
        else:
            x, y, _ = base.start
            out.append(base.with_start(x, y, float(rng.uniform(-np.pi, np.pi))))
    return out


def bench_batch(robots: int, config: EnvConfig, seconds: float, seed: int,
                lidar: str = "pybullet") -> float:
    scenes = robot_scenes(robots, config, seed)
    rng = np.random.default_rng(seed)
    nav = NavBatch(config, lidar=lidar)
    nav.reset(scenes)
    robot_steps = 0
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        if not nav.active.any():
            nav.reset(scenes)
        robot_steps += int(nav.active.sum())
        nav.step(rng.uniform(-1, 1, size=(robots, 2)))
    rate = robot_steps / (time.perf_counter() - t0)
    nav.close()
    return rate


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=3.0, help="time per measurement")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    config = EnvConfig()
    single = bench_single(config, args.seconds, args.seed)
    print(f"lidar: {config.lidar_raw_rays} pybullet rays per robot-step, pooled to {config.lidar_rays}")
    print(f"{'setting':<34}{'robot-steps/s':>15}{'x single env':>14}")
    print(f"{'gymnasium env (1 robot)':<34}{single:>15.0f}{1.0:>14.2f}")
    for lidar in ("pybullet", "planar"):
        for robots in (1, 100, 1000):
            rate = bench_batch(robots, config, args.seconds, args.seed, lidar)
            name = f"NavBatch {lidar}, {robots} robots"
            print(f"{name:<34}{rate:>15.0f}{rate / single:>14.2f}")


if __name__ == "__main__":
    main()

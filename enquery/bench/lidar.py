"""Evaluation with the planar lidar against pybullet's rays: the same policies on the same
validation scenes, metrics and wall time side by side.

    python -m enquery.bench.lidar [--episodes 500] [--seed 1001]

The backends agree to ~1e-3 of the lidar range (pybullet's rays report a hit where a ray
grazes a cube corner), and closed-loop rollouts amplify such differences, so single episodes
can part ways: the question is whether the metrics agree within their sampling error. Figures
per shipped policy (pi_raw, the aligned EnQ-15 policy): SR, CR, mean min(d_h) with its standard
error, and the episodes whose outcome differs.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from enquery import paths
from enquery.agents.policy_io import load_policy
from enquery.envs.batch import NavBatch
from enquery.evaluate.runner import evaluate_policy


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=500)
    parser.add_argument("--seed", type=int, default=1001, help="validation scenes (not 2026)")
    args = parser.parse_args()
    policies = {"pi_raw": paths.RAW_POLICY,
                "pi_aligned_enq15": paths.CARDS / "pi_aligned_enq15"}
    print(f"{args.episodes} scenes of seed {args.seed}")
    print(f"{'policy':<18}{'lidar':<10}{'SR':>7}{'CR':>7}{'min d_h [m]':>18}{'wall [s]':>10}"
          f"{'outcomes differ':>17}")
    for name, folder in policies.items():
        policy = load_policy(folder)
        outcomes = {}
        for lidar in ("pybullet", "planar"):
            nav = NavBatch(policy.env_config, lidar=lidar)
            t0 = time.perf_counter()
            result, trajectories = evaluate_policy(policy.act, policy.env_config, args.seed,
                                                   args.episodes, batch=nav)
            wall = time.perf_counter() - t0
            nav.close()
            d_h = np.array([t.min_human_distance for t in trajectories])
            outcomes[lidar] = [t.outcome for t in trajectories]
            differ = (sum(a != b for a, b in zip(outcomes["pybullet"], outcomes[lidar], strict=True))
                      if lidar == "planar" else "")
            sem = d_h.std(ddof=1) / np.sqrt(len(d_h))
            print(f"{name:<18}{lidar:<10}{result.success_rate:>7.3f}{result.collision_rate:>7.3f}"
                  f"{d_h.mean():>11.3f} ± {sem:.3f}{wall:>10.1f}{differ!s:>17}")


if __name__ == "__main__":
    main()

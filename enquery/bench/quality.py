"""Learning quality of the fast update path in ensemble training: fp32 + SB3's Adam against
bf16 + a fused Adam, on validation scenes only.

    python -m enquery.bench.quality [--steps 5000] [--seeds 0,1,2] [--episodes 100]

For each seed both variants train the same GMDR ensemble (4 members from the shipped pi_raw and
its buffer, the same env streams, batches and noise draws; only the float rounding differs) for
``--steps`` env steps per member, then every member is evaluated on ``--episodes`` validation
scenes (seed 1001; reports use 2026) and the ensemble's action diversity is measured on states of
pi_raw's buffer. It prints per-seed figures and the mean difference with its spread over seeds.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from enquery import paths
from enquery.agents.ensemble.gmdr import GMDRConfig
from enquery.agents.ensemble.selection import member_policy
from enquery.agents.ensemble.train import EnsembleConfig, action_diversity, train_ensemble
from enquery.agents.policy_io import load_policy
from enquery.datasets.replay_buffer import load_transitions
from enquery.envs.batch import NavBatch
from enquery.evaluate.runner import evaluate_policy

VARIANTS = {"fp32, adam": ("fp32", "adam"), "bf16, fused-adam": ("bf16", "fused-adam")}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=5000)
    parser.add_argument("--seeds", default="0,1,2")
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()
    raw = load_policy(paths.RAW_POLICY)
    buffer = load_transitions(paths.RAW_BUFFER_DATASET)
    probe = buffer.observation[np.random.default_rng(0).choice(len(buffer), 2000,
                                                                   replace=False)]
    nav = NavBatch(raw.env_config)
    rows: dict[str, list[tuple[float, float, float, float]]] = {name: [] for name in VARIANTS}
    for seed in (int(s) for s in args.seeds.split(",")):
        for name, (precision, optimizer) in VARIANTS.items():
            cfg = EnsembleConfig(steps=args.steps, seed=seed, threads=args.threads,
                                 precision=precision, optimizer=optimizer)
            t0 = time.perf_counter()
            ens, _ = train_ensemble(raw, buffer, cfg, GMDRConfig(), progress=False)
            wall = time.perf_counter() - t0
            results = [evaluate_policy(member_policy(ens, i), raw.env_config, 1001, args.episodes,
                                       batch=nav)[0] for i in range(ens.members)]
            acts = np.stack([member_policy(ens, i)(probe) for i in range(ens.members)])
            row = (float(np.mean([r.success_rate for r in results])),
                   float(np.mean([r.min_human_distance for r in results])),
                   action_diversity(acts), wall)
            rows[name].append(row)
            print(f"seed {seed} {name:<18} member SR {[round(r.success_rate, 2) for r in results]} "
                  f"mean {row[0]:.3f}, min d_h {row[1]:.2f} m, diversity {row[2]:.3f}, "
                  f"{wall:.0f} s", flush=True)
    print(f"\n{args.steps} env steps per member, 4 members, {args.episodes} validation scenes")
    print(f"{'variant':<18}{'mean SR':>10}{'min d_h [m]':>13}{'diversity':>11}{'wall [s]':>10}")
    for name, values in rows.items():
        m = np.mean(values, axis=0)
        print(f"{name:<18}{m[0]:>10.3f}{m[1]:>13.2f}{m[2]:>11.3f}{m[3]:>10.0f}")
    diff = np.array(rows["bf16, fused-adam"]) - np.array(rows["fp32, adam"])
    spread = diff.std(axis=0, ddof=1) if len(diff) > 1 else np.zeros(diff.shape[1])
    print(f"bf16 - fp32 per seed: SR {diff[:, 0].round(3).tolist()} (mean {diff[:, 0].mean():+.3f} "
          f"± {spread[0]:.3f}), diversity {diff[:, 2].round(3).tolist()} (mean "
          f"{diff[:, 2].mean():+.3f} ± {spread[2]:.3f}), wall {diff[:, 3].mean():+.0f} s")


if __name__ == "__main__":
    main()

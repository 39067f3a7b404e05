"""The reward-inputs protocol (10 draws of 15 published pairs, 185 held out; the default reward
recipe) with test-only obstacle probes: gate pass rate, the draws' p-values and held-out
accuracy (the reward is the same all-feature fit, so accuracy changes only by the L2 choice).

    python cards/experiments/reward_inputs/probe_radii.py 0.5 oracle,random EnQ   # '' = none
"""
import sys
from dataclasses import replace

import numpy as np

from enquery import paths
from enquery.experiments.preference_panel import QUERIES, label_pairs
from enquery.reward.train import RewardTrainConfig, evaluate, train_reward_model

radii = tuple(float(r) for r in sys.argv[1].split(",") if r)
teachers, method = sys.argv[2].split(","), sys.argv[3]
for t in teachers:
    pairs = label_pairs(paths.DATASETS / QUERIES[method], t, 0)
    acc, p = [], []
    for r in range(10):
        idx = np.random.default_rng([r, 0x12]).permutation(len(pairs))
        train, test = [pairs[i] for i in idx[:15]], [pairs[i] for i in idx[15:]]
        cfg = replace(RewardTrainConfig(probe_radii=radii), seed=r)
        model = train_reward_model(train, cfg)[0]
        acc.append(evaluate(model, test)["accuracy"])
        p.append(model.meta["evidence"]["p_value"])
    print(sys.argv[1] or "-", method, t, round(float(np.mean(acc)), 3),
          float(np.mean(np.array(p) <= 0.2)), [round(x, 2) for x in p], flush=True)

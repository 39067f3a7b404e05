"""The reward-inputs protocol (10 draws of 15 published pairs, 185 held out; the default reward
recipe with the given ``RewardTrainConfig`` fields): held-out accuracy, gate pass rate and the
draws' p-values, one line per teacher.

    python cards/experiments/reward_inputs/held_out.py "clearance_radius=0.5 probe_radii=" oracle,random EnQ
    python cards/experiments/reward_inputs/held_out.py probe_radii=0.5 oracle,random EnQ

Values are written as on the command line (a tuple: comma-separated, empty for none); "-"
changes nothing.
"""
import sys

import numpy as np

from enquery import paths
from enquery.configuration import apply_overrides
from enquery.experiments.preference_panel import QUERIES, label_pairs
from enquery.reward.train import RewardTrainConfig, evaluate, train_reward_model

settings = dict(item.split("=", 1) for item in sys.argv[1].split() if item != "-")
teachers, method = sys.argv[2].split(","), sys.argv[3]
for t in teachers:
    pairs = label_pairs(paths.DATASETS / QUERIES[method], t, 0)
    acc, p = [], []
    for r in range(10):
        idx = np.random.default_rng([r, 0x12]).permutation(len(pairs))
        train, test = [pairs[i] for i in idx[:15]], [pairs[i] for i in idx[15:]]
        cfg = apply_overrides(RewardTrainConfig(seed=r), settings)
        model = train_reward_model(train, cfg)[0]
        acc.append(evaluate(model, test)["accuracy"])
        p.append(model.meta["evidence"]["p_value"])
    print(sys.argv[1], method, t, round(float(np.mean(acc)), 3),
          float(np.mean(np.array(p) <= 0.2)), [round(x, 2) for x in p], flush=True)

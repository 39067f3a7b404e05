"""How often a teacher's labels pass the evidence gate (p <= 0.2) over 40 of the panel's draws
of 15 EnQ pairs, with the panel's draw (``uniform``) or its design (``d-optimal``).

    python cards/experiments/preference_panel/gate_rate.py d-optimal [TEACHER]   # ~1 min
"""

import sys
from dataclasses import replace

import numpy as np

from enquery import paths
from enquery.experiments.panel_config import QUERIES, PanelConfig
from enquery.experiments.preference_panel import draw, label_pairs
from enquery.reward.train import train_reward_model


def main() -> None:
    design = sys.argv[1] if len(sys.argv) > 1 else "uniform"
    teacher = sys.argv[2] if len(sys.argv) > 2 else "random"
    cfg = PanelConfig(design=design)
    pairs = label_pairs(paths.DATASETS / QUERIES["EnQ"], teacher, cfg.seed)
    p = []
    for r in range(40):  # the panel's repeat seeds
        rng = np.random.default_rng([cfg.seed, r, cfg.queries, sorted(QUERIES).index("EnQ")])
        subset = [pairs[i] for i in draw(pairs, cfg, rng)]
        model = train_reward_model(subset, replace(cfg.reward, seed=cfg.seed * 1000 + r))[0]
        p.append(model.meta["evidence"]["p_value"])
    values = np.array(p)
    print(f"{design} {teacher}: {int((values <= 0.2).sum())}/40 pass; first four p {np.round(values[:4], 3)}")


if __name__ == "__main__":
    main()

"""The feature reward's weights against their Laplace posterior sd (z = w / sd), for the
pilots' draws (4 EnQ draws of 15 pairs per teacher, as in the seed-1001 pilots).

    python cards/experiments/preference_panel/weight_zscores.py
"""

from dataclasses import replace

import numpy as np

from enquery import paths
from enquery.experiments.panel_config import QUERIES, PanelConfig
from enquery.experiments.preference_panel import label_pairs
from enquery.reward.features import FEATURE_NAMES
from enquery.reward.improvement import WEIGHT_COVARIANCE
from enquery.reward.train import train_reward_model

TEACHERS = ("oracle", "pass-left", "personal-space", "obstacle-clearance", "shorter-path",
            "bpref-mistake", "slow-near-human", "random")


def main() -> None:
    cfg = PanelConfig()
    queries = paths.DATASETS / QUERIES["EnQ"]
    for teacher in TEACHERS:
        pairs = label_pairs(queries, teacher, cfg.seed)
        for r in range(4):  # the panel's draws of its first four repeats
            rng = np.random.default_rng([cfg.seed, r, cfg.queries, sorted(QUERIES).index("EnQ")])
            subset = [pairs[i] for i in sorted(rng.choice(len(pairs), cfg.queries, replace=False))]
            model = train_reward_model(subset, replace(cfg.reward, seed=cfg.seed * 1000 + r))[0]
            w = model.nets[0].linear.weight.detach().numpy()[0]
            sd = np.sqrt(np.clip(np.diag(np.asarray(model.meta[WEIGHT_COVARIANCE])), 1e-30, None))
            z = w / sd
            top = [(FEATURE_NAMES[i], round(float(z[i]), 2)) for i in np.argsort(-np.abs(z))[:3]]
            print(f"{teacher:20s} r{r} p={model.meta['evidence']['p_value']:.3f} "
                  f"max|z|={np.abs(z).max():.2f} #|z|>2={int((np.abs(z) > 2).sum())} "
                  f"#|z|>1={int((np.abs(z) > 1).sum())} top: {top}", flush=True)


if __name__ == "__main__":
    main()

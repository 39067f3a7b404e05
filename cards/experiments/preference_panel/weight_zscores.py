"""The feature reward's weights against their Laplace posterior sd (z = w / sd), for the
pilot's draws (seed 1001 pilots: 4 EnQ draws of 15 pairs per teacher).

    python cards/experiments/preference_panel/weight_zscores.py
"""
from dataclasses import replace
import numpy as np
from enquery import paths
from enquery.experiments.preference_panel import label_pairs
from enquery.experiments.panel_config import QUERIES, PanelConfig
from enquery.reward.train import train_reward_model
from enquery.reward.features import FEATURE_NAMES
cfg = PanelConfig()
qd = paths.DATASETS / QUERIES["EnQ"]
for teacher in ["oracle","pass-left","personal-space","obstacle-clearance","shorter-path","bpref-mistake","slow-near-human","random"]:
    pairs = label_pairs(qd, teacher, cfg.seed)
    for r in range(4):
        rng = np.random.default_rng([cfg.seed, r, cfg.queries, sorted(QUERIES).index("EnQ")])
        subset = [pairs[i] for i in sorted(rng.choice(len(pairs), cfg.queries, replace=False))]
        model = train_reward_model(subset, replace(cfg.reward, seed=cfg.seed * 1000 + r))[0]
        w = model.nets[0].linear.weight.detach().numpy()[0]
        cov = np.asarray(model.meta["weight_covariance"])
        sd = np.sqrt(np.clip(np.diag(cov), 1e-30, None))
        z = w / sd
        ev = model.meta["evidence"]
        top = np.argsort(-np.abs(z))[:3]
        print(f"{teacher:20s} r{r} p={ev['p_value']:.3f} maxz={np.abs(z).max():.2f} n|z|>2={int((np.abs(z)>2).sum())} n|z|>1={int((np.abs(z)>1).sum())} top:", [(FEATURE_NAMES[i], round(float(z[i]),2)) for i in top], flush=True)

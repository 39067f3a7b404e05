"""Where the step cost sits for a shorter-path reward model: the pilot's four shorter-path
models (EnQ, 15 pairs each, rebuilt from the pilot's config), their weight on per-step speed,
and the speed of RAW's buffer states whose R_hat reaches the 0.9 quantile (the step cost).
No training of policies; ~1 min.

    python cards/experiments/preference_panel/step_cost_speed.py runs/pilot_val200_e15
"""
import json
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from enquery.configuration import from_dict
from enquery.datasets.replay_buffer import read_replay_buffer
from enquery.datasets.versions import open_version
from enquery.experiments.panel_config import PanelConfig
from enquery.experiments.preference_panel import QUERIES, draw, label_pairs
from enquery.reward.features import FEATURE_NAMES, nav_features
from enquery.reward.train import train_reward_model

cfg = from_dict(PanelConfig, json.loads((Path(sys.argv[1]) / "config.json").read_text()))
pairs = label_pairs(Path("datasets/enq_queries"), "shorter-path", cfg.seed)
buffer = read_replay_buffer(open_version(Path("datasets/pi_raw_replay_buffer")).path
                            / "replay_buffer.parquet")
obs, act = np.array(buffer.observation), np.array(buffer.action)
speed = nav_features(torch.from_numpy(obs), torch.from_numpy(act)).numpy()[
    :, FEATURE_NAMES.index("speed")]
for r in range(cfg.repeats):
    rng = np.random.default_rng([cfg.seed, r, cfg.queries, sorted(QUERIES).index("EnQ")])
    subset = [pairs[i] for i in draw(pairs, cfg, rng)]
    model = train_reward_model(subset, replace(cfg.reward, seed=cfg.seed * 1000 + r))[0]
    net = dict(model.nets[0].state_dict())
    weights = (net["linear.weight"] / net["feature_scale"]).flatten().numpy()
    rewards = model.rewards(obs, act)
    top = rewards >= np.quantile(rewards, cfg.align.step_cost_quantile or 0.9)
    print(f"repeat {r}: speed weight {weights[FEATURE_NAMES.index('speed')]:+.2f}; mean speed "
          f"{speed[top].mean():.2f} m/s where R_hat >= the step cost, {speed[~top].mean():.2f} "
          f"elsewhere; near-still (< 0.05 m/s) {(speed[top] < 0.05).mean():.1%} of the top "
          f"decile, {(speed < 0.05).mean():.1%} of the buffer")

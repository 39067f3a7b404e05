"""Which draws of the published panel change their gate decision under single_features=test:
every draw's reward model trained again with the new default, its p-value beside the recorded
one (run from the repository root).

    python cards/experiments/preference_panel/gate_flips.py gate_flips.json
"""

import json
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from enquery import paths
from enquery.experiments.panel_config import PANEL, QUERIES, PanelConfig
from enquery.experiments.preference_panel import label_pairs
from enquery.reward.train import train_reward_model

GATE = 0.2
cfg = PanelConfig()
cells = Path("cards/experiments/preference_panel/cells")
out = {}
for method in ("EnQ", "BL"):
    for teacher in ("random", *PANEL):
        cell = json.loads((cells / f"{teacher}_{method}_r0-9.json").read_text())
        recorded = cell["summary"]["runs"]
        pairs = label_pairs(paths.DATASETS / QUERIES[method], teacher, cfg.seed)
        rows = []
        for r in range(10):  # the draw and seed of the panel's repeat r
            rng = np.random.default_rng([cfg.seed, r, cfg.queries, sorted(QUERIES).index(method)])
            chosen = sorted(rng.choice(len(pairs), cfg.queries, replace=False))
            model = train_reward_model([pairs[i] for i in chosen],
                                       replace(cfg.reward, seed=cfg.seed * 1000 + r))[0]
            rows.append({"r": r, "p_off": recorded[r]["evidence"]["p_value"],
                         "p_test": model.meta["evidence"]["p_value"],
                         "alpha_off": recorded[r]["evidence"]["alpha"],
                         "alpha_test": model.meta["evidence"]["alpha"]})
        out[f"{teacher}/{method}"] = rows
        flips = [(x["r"], round(x["p_off"], 3), round(x["p_test"], 3)) for x in rows
                 if (x["p_off"] <= GATE) != (x["p_test"] <= GATE)]
        print(teacher, method, "flips (repeat, p before, p now):", flips, flush=True)
Path(sys.argv[1]).write_text(json.dumps(out, indent=1) + "\n")

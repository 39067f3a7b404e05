"""Which draws of the panel change their gate decision with test-only obstacle probes: every
draw's reward model trained again with ``probe_radii``, its p-value beside the one recorded in
a panel's cells (run from the repository root; labels only, no scene is rolled out).

    python cards/experiments/preference_panel/probe_flips.py 0.5 CELLS_DIR OUT.json [EnQ,BL]
"""

import json
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from enquery import paths
from enquery.experiments.panel_config import PANEL, QUERIES, PanelConfig
from enquery.experiments.preference_panel import draw, label_pairs
from enquery.reward.train import train_reward_model

GATE = 0.2
radii = tuple(float(r) for r in sys.argv[1].split(",") if r)
cells, target = Path(sys.argv[2]), Path(sys.argv[3])
methods = sys.argv[4].split(",") if len(sys.argv) > 4 else ["EnQ"]
cfg = PanelConfig()
out = {}
for method in methods:
    for teacher in ("random", *PANEL):
        path = cells / f"{teacher}_{method}_r0-9.json"
        recorded = json.loads(path.read_text())["summary"]["runs"] if path.exists() else None
        pairs = label_pairs(paths.DATASETS / QUERIES[method], teacher, cfg.seed)
        rows = []
        for r in range(10):  # the draw and seed of the panel's repeat r
            rng = np.random.default_rng([cfg.seed, r, cfg.queries, sorted(QUERIES).index(method)])
            subset = [pairs[i] for i in draw(pairs, cfg, rng)]
            reward = replace(cfg.reward, seed=cfg.seed * 1000 + r, probe_radii=radii)
            model = train_reward_model(subset, reward)[0]
            rows.append({"r": r, "p_probe": model.meta["evidence"]["p_value"],
                         "p_recorded": recorded[r]["evidence"]["p_value"] if recorded else None})
        out[f"{teacher}/{method}"] = rows
        flips = [(x["r"], round(x["p_recorded"], 3), round(x["p_probe"], 3)) for x in rows
                 if x["p_recorded"] is not None and (x["p_recorded"] <= GATE) != (x["p_probe"] <= GATE)]
        print(teacher, method, "passes", sum(x["p_probe"] <= GATE for x in rows), "/ 10; flips", flips,
              flush=True)
target.write_text(json.dumps(out, indent=1) + "\n")

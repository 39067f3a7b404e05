"""Which draws of the panel change their reward model or gate decision with other reward
settings: every draw's reward model trained again with the given ``RewardTrainConfig`` fields,
beside what a panel's cells recorded (run from the repository root; labels only, no scene is
rolled out).

    python cards/experiments/preference_panel/setting_flips.py "path_model=off" CELLS OUT.json [EnQ,BL]

Values as on the command line (a tuple: comma-separated, empty for none). A draw "flips" when
its gate decision changes; its model changes when the chosen feature set (``column``) or its
L2 strength does.
"""

import json
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from enquery import paths
from enquery.configuration import apply_overrides
from enquery.experiments.panel_config import PANEL, QUERIES, PanelConfig
from enquery.experiments.preference_panel import draw, label_pairs
from enquery.reward.train import train_reward_model

GATE = 0.2
settings = dict(item.split("=", 1) for item in sys.argv[1].split() if item != "-")
cells, target = Path(sys.argv[2]), Path(sys.argv[3])
methods = sys.argv[4].split(",") if len(sys.argv) > 4 else ["EnQ"]
cfg = PanelConfig()


def model_of(evidence: dict) -> tuple:
    return evidence.get("column"), evidence["alpha"]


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
            reward = apply_overrides(replace(cfg.reward, seed=cfg.seed * 1000 + r), settings)
            new = train_reward_model(subset, reward)[0].meta["evidence"]
            old = recorded[r]["evidence"] if recorded else None
            rows.append({"r": r, "p_new": new["p_value"], "model_new": model_of(new),
                         "p_recorded": old["p_value"] if old else None,
                         "model_recorded": model_of(old) if old else None})
        out[f"{teacher}/{method}"] = rows
        flips = [(x["r"], round(x["p_recorded"], 3), round(x["p_new"], 3)) for x in rows
                 if x["p_recorded"] is not None and (x["p_recorded"] <= GATE) != (x["p_new"] <= GATE)]
        changed = [x["r"] for x in rows if x["model_recorded"] is not None
                   and tuple(x["model_recorded"]) != tuple(x["model_new"])]
        print(teacher, method, "" if recorded else "(no recorded cell)", "passes",
              sum(x["p_new"] <= GATE for x in rows), "/ 10; flips", flips, "; models changed", changed,
              flush=True)
target.write_text(json.dumps(out, indent=1) + "\n")

"""Is the validation SR (planar lidar) optimistic for aligned policies? The SR of each policy on
the same scenes with both lidars: 300 of the validation seed 1000, 100 of the pilot's 1001.

    python cards/experiments/preference_panel/lidar_gap.py cards/pi_raw runs/PILOT/policies/NAME ...
"""
import json
import sys
from pathlib import Path

from enquery.agents.policy_io import load_policy
from enquery.agents.threads import torch_threads
from enquery.evaluate.runner import evaluate_policy

pols = sys.argv[1:]
out = {}
with torch_threads(1):
    for p in pols:
        pol = load_policy(Path(p))
        row = {}
        for seed in (1000, 1001):
            for lidar in ("planar", "pybullet"):
                n = 300 if seed == 1000 else 100
                res, _ = evaluate_policy(pol.act, pol.env_config, seed, n, lidar=lidar)
                row[f"{seed}_{lidar}"] = round(res.success_rate, 3)
        print(p, row, flush=True)
        out[p] = row
Path("runs/lidar_gap.json").write_text(json.dumps(out, indent=1))

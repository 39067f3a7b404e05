"""The shipped policies of validation pilots on more fresh scenes (planar lidar, which agrees
with pybullet's: ``lidar_gap.py``): SR, min(d_h) and the win rate against RAW under the teacher
that labelled them, to shrink the pilots' 100-scene noise. No training; ~7 s per policy.

    python cards/experiments/preference_panel/fresh_scenes.py SEED EPISODES runs/PILOT [...]
"""
import glob
import json
import sys
import time
from pathlib import Path

import numpy as np

from enquery.agents.policy_io import load_policy
from enquery.agents.threads import torch_threads
from enquery.envs.batch import NavBatch
from enquery.evaluate.preference import win_rate
from enquery.evaluate.runner import evaluate_policy
from enquery.teachers import make_teacher

seed, n = int(sys.argv[1]), int(sys.argv[2])
dirs = sys.argv[3:]
out = {}
with torch_threads(1):
    raw = load_policy(Path("cards/pi_raw"))
    nav = NavBatch(raw.env_config, lidar="planar")
    raw_res, raw_t = evaluate_policy(raw.act, raw.env_config, seed, n, batch=nav)
    out["RAW"] = {"sr": raw_res.success_rate, "dh": raw_res.min_human_distance}
    print("RAW", out["RAW"], flush=True)
    for d in dirs:
        for p in sorted(glob.glob(f"{d}/policies/*_EnQ_r*")):
            name = Path(p).name
            teacher = name.split("_EnQ_")[0]
            if teacher == "random":
                continue
            t0 = time.time()
            pol = load_policy(Path(p))
            res, traj = evaluate_policy(pol.act, pol.env_config, seed, n, batch=nav)
            w = win_rate(make_teacher(teacher), traj, raw_t, np.random.default_rng(0)).rate
            out[f"{d}/{name}"] = {"sr": res.success_rate, "dh": res.min_human_distance, "win": w,
                                  "epoch": pol.meta.get("best_epoch")}
            print(d, name, out[f"{d}/{name}"], f"{time.time()-t0:.0f}s", flush=True)
    nav.close()
tag = "_".join(Path(d).name for d in dirs)
Path(f"runs/fresh{seed}_{n}_{tag}.json").write_text(json.dumps(out, indent=1))

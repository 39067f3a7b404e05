"""Pilot figures over 500 validation-pilot scenes: seed 1001's 100 (the pilot's own, pybullet)
and seed 1003's 400 (``fresh_scenes.py``, planar), weighted by scenes; targets as issue 26's.

    python cards/experiments/preference_panel/combined_500.py pilot_gain pilot_e15_confirm ...

``BASE+NEW``: each teacher's runs from the last of the pilots that has them (a pilot that reran
only the cells a setting changes, over the pilot it changes).
"""
import glob
import json
import sys
from pathlib import Path

import numpy as np

TEACHERS = ["bpref-mistake", "obstacle-clearance", "oracle", "pass-left", "personal-space",
            "shorter-path", "slow-near-human"]


def _load(path: str) -> dict:
    return json.loads(Path(path).read_text())


fresh: dict = {}
for f in glob.glob("runs/fresh1003_400_*.json"):
    fresh.update(_load(f))
raw = (100 * 1.0 + 400 * fresh["RAW"]["sr"]) / 500  # RAW: 100 % of seed 1001's scenes
for pilot in sys.argv[1:]:
    met, wins, srs, rows = 0, [], [], []
    for t in TEACHERS:
        runs = []
        found = [sorted(glob.glob(f"runs/{part}/policies/{t}_EnQ_r*/config.json"))
                 for part in pilot.split("+")]
        for p in next((f for f in reversed(found) if f), []):
            e = _load(p)["meta"]["evaluation"]
            f = fresh[str(Path(p).parent.parent.parent / Path(p).parent.name)]
            runs.append(((100 * e["win_rates"][t]["rate"] + 400 * f["win"]) / 500,
                         (100 * e["success_rate"] + 400 * f["sr"]) / 500,
                         (100 * e["min_human_distance"] + 400 * f["dh"]) / 500))
        if not runs:  # a pilot of fewer teachers
            continue
        w, sr, dh = np.mean(runs, axis=0)
        ok = sr >= raw - 0.03 - 1e-9 and w >= (0.6 if t == "shorter-path" else 0.75)
        met += ok
        wins.append(w)
        srs.append(sr)
        rows.append(f"  {t:20s} {w:.3f} / {100 * sr:.2f} / {dh:.2f} {'met' if ok else ''}")
    print(f"{pilot}: met {met}, mean win {np.mean(wins):.3f}, mean SR {100 * np.mean(srs):.2f} "
          f"(RAW {100 * raw:.2f}, floor {100 * (raw - 0.03):.2f})")
    print("\n".join(rows))

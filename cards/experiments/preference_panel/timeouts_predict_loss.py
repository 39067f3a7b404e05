"""Does a chosen epoch's validation record predict its SR loss on fresh scenes? For every
shipped epoch of the given pilots: its validation SR, timeout and collision rates (100 scenes
of seed 1000) against its SR loss beside RAW on 400 scenes of seed 1003 (``fresh_scenes.py``'s
JSON). Runs whose training and choice two pilots share are counted once. No rollouts.

    python cards/experiments/preference_panel/timeouts_predict_loss.py runs/fresh1003_400_X.json ...
"""
import json
import sys
from pathlib import Path

import numpy as np

rows: dict[tuple, tuple[dict, float]] = {}
for path in sys.argv[1:]:
    fresh = json.loads(Path(path).read_text())
    raw_sr = fresh["RAW"]["sr"]
    for key, v in fresh.items():
        pilot, name = Path(key).parent, Path(key).name
        config = pilot / "policies" / name / "config.json"
        if key == "RAW" or not v.get("epoch") or not config.exists():
            continue
        history = json.loads(config.read_text())["meta"]["history"]
        rec = next(h for h in history if h["epoch"] == v["epoch"])
        rows[(name, v["epoch"], v["sr"])] = (rec, raw_sr - v["sr"])
recs = [r for r, _ in rows.values()]
loss = np.array([x for _, x in rows.values()])
tr = np.array([r["timeout_rate"] for r in recs])
cr = np.array([r["collision_rate"] for r in recs])
X = np.c_[np.ones(len(recs)), cr, tr]
coef = np.linalg.lstsq(X, loss, rcond=None)[0]
out = {"runs": len(recs), "loss_on_cr_tr": dict(zip(["intercept", "collision_rate", "timeout_rate"],
                                                    coef.tolist(), strict=True)),
       "mean_loss_without_timeouts": float(loss[tr == 0].mean()), "runs_without": int((tr == 0).sum()),
       "mean_loss_with_timeouts": float(loss[tr > 0].mean()), "runs_with": int((tr > 0).sum())}
print(json.dumps(out, indent=1))

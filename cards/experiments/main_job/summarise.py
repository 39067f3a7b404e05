"""The main-job runs' figures as one JSON (what the card's tables are written from).

    python cards/experiments/main_job/summarise.py runs/dw/bf16_s* runs/dw/fp32_s* \
        runs/dw/passleft_* > cards/experiments/main_job/runs.json
"""

from __future__ import annotations

import json
import sys
from pathlib import Path


def summary(folder: Path) -> dict:
    config = json.loads((folder / "config.json").read_text())
    evaluation = json.loads((folder / "evaluation.json").read_text())
    align = json.loads((folder / "stages/align.json").read_text())["summary"]
    rows = {}
    for name, r in evaluation["policies"].items():
        row = {k: r[k] for k in ("min_human_distance", "success_rate", "collision_rate",
                                 "timeout_rate", "path_length")}
        if name != "RAW":
            a = align[name]
            row.update(win=next(iter(r["win_rates"].values()), {}).get("rate"),
                       predicted_win=r.get("predicted_win"), epoch=a["best_epoch"],
                       alpha=a.get("alpha"), shipped_raw=a["shipped_raw"],
                       teacher_check=a.get("teacher_check"))
        rows[name] = row
    return {"run": folder.name, "seed": config["seed"], "teacher": config["labels"]["teacher"],
            "precision": align.get("precision_used"), "evaluation_seed": evaluation["seed"],
            "policies": rows}


if __name__ == "__main__":
    print(json.dumps([summary(Path(f)) for f in sys.argv[1:]], indent=1))

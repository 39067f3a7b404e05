"""What the teacher's check catches and what it costs, from main-job runs made without it.

    python cards/experiments/main_job/teacher_check.py runs/dw/nocheck_* > teacher_check.json

Training is deterministic, so a run with `--align.teacher-check 0` is the run with the check
up to the check itself: for every method that moved, this script applies the check exactly as
the pipeline does (`enquery.jobs.align.teacher_checks`: 20 scenes of seed 1004 beside RAW,
pybullet lidar, the run's teacher, one-sided binomial p <= 0.1) and sets its verdict beside
the teacher's held-out win rate against RAW (evaluation.json, 100 scenes of seed 7777).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from enquery import paths
from enquery.agents.policy_io import load_policy
from enquery.align.teacher_check import check_with_teacher
from enquery.evaluate.runner import evaluate_policy
from enquery.teachers.simulated import make_teacher

SEED, SCENES, CONFIDENCE = 1004, 20, 0.9


def main(folders: list[str]) -> None:
    raw = None
    raw_trajectories: list = []
    rows = []
    for folder in map(Path, folders):
        config = json.loads((folder / "config.json").read_text())
        teacher_name = config["labels"]["teacher"]
        teacher = make_teacher(teacher_name)
        summary = json.loads((folder / "stages/align.json").read_text())["summary"]
        evaluation = json.loads((folder / "evaluation.json").read_text())["policies"]
        for method in ("EnQ", "BL"):
            row = {"teacher": teacher_name, "method": method,
                   "moved": summary[method]["shipped_raw"] is None,
                   "held_out_win": next(iter(evaluation[method]["win_rates"].values()))["rate"],
                   "predicted_win": evaluation[method]["predicted_win"],
                   "success_rate": evaluation[method]["success_rate"],
                   "raw_success_rate": evaluation["RAW"]["success_rate"]}
            if row["moved"]:
                policy = load_policy(folder / f"models/policy_{method}")
                if raw is None:
                    raw = load_policy(paths.RAW_POLICY)
                    raw_trajectories = evaluate_policy(raw.act, raw.env_config, SEED, SCENES)[1]
                mine = evaluate_policy(policy.act, policy.env_config, SEED, SCENES)[1]
                check = check_with_teacher(teacher, mine, raw_trajectories, SEED, CONFIDENCE,
                                           np.random.default_rng([SEED, 0]))
                row["check"] = check.to_dict()
            rows.append(row)
    moved = [r for r in rows if r["moved"]]
    reversals = [r for r in moved if r["held_out_win"] is not None and r["held_out_win"] < 0.5]
    good = [r for r in moved if r["held_out_win"] is not None and r["held_out_win"] >= 0.5]
    print(json.dumps({
        "rows": rows,
        "moved": len(moved),
        "reversals": len(reversals),
        "reversals_caught": sum(not r["check"]["passed"] for r in reversals),
        "good": len(good),
        "good_rejected": sum(not r["check"]["passed"] for r in good),
        "good_rejected_rows": [(r["teacher"], r["method"], r["held_out_win"]) for r in good
                               if not r["check"]["passed"]],
        "reversal_rows": [(r["teacher"], r["method"], r["held_out_win"], r["check"]["passed"])
                          for r in reversals]}, indent=1))


if __name__ == "__main__":
    main(sys.argv[1:])

"""Is the reward model's predicted win against RAW (what a person's labels give) a fair guide to
the teacher's own verdict? Per teacher, over the aligned runs (RAW's weights shipped: left
out), from recorded cells only (no run):

    python cards/experiments/held_out_preferences/calibration.py CELLS [CELLS ...]   # calibration.md

A later folder's cell replaces an earlier one's for the same teacher and method.
"""
import json
import sys
from pathlib import Path

import numpy as np

cells: dict[str, dict] = {}
for folder in sys.argv[1:]:
    for f in sorted(Path(folder).glob("*_r0-9.json")):
        summary = json.loads(f.read_text())["summary"]
        if summary["teacher"] != "random":
            cells[f"{summary['teacher']} {summary['method']}"] = summary
print("| teacher | method | aligned runs | predicted win | teacher's win | predicted - true | "
      "runs predicted > 0.6 that lose (true < 0.5) |")
print("| --- | --- | --- | --- | --- | --- | --- |")
gaps = []
for _, s in sorted(cells.items()):
    aligned = [r for r in s["runs"] if not r.get("shipped_raw")]
    if not aligned:
        continue
    pred = np.array([r["predicted_win"] for r in aligned])
    true = np.array([r["evaluation"]["win_rates"][s["teacher"]]["rate"] for r in aligned])
    gaps.append(pred - true)
    wrong = int(np.sum((pred > 0.6) & (true < 0.5)))
    print(f"| {s['teacher']} | {s['method']} | {len(aligned)} | {pred.mean():.2f} | {true.mean():.2f} | "
          f"{(pred - true).mean():+.2f} | {wrong} |")
print(f"\nAll aligned runs: predicted - true {np.concatenate(gaps).mean():+.2f} on average.")

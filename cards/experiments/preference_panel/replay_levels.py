"""Replay the improvement check at other levels over a pilot's recorded validation epochs.

``python replay_levels.py extract RUN_DIR OUT.json`` keeps, for every run of a panel output
folder (``runs/...``, not committed), its epochs (validation SR, learned return, P[better than
RAW]) and what it shipped (epoch, win rate under its teacher, SR on the evaluation scenes).
``python replay_levels.py OUT.json`` prints the rule's choice at each level: a run's win rate
and SR are known when the level picks the epoch the pilot shipped, or RAW (0.5, RAW's SR);
other choices are counted as not measured and left out of the means.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from enquery.align.choice import choose_epoch

LEVELS = (None, 0.5, 0.6, 0.7, 0.8)


def extract(run_dir: Path, out: Path) -> None:
    raw = json.loads((run_dir / "cells" / "RAW.json").read_text())["summary"]["evaluation"]
    teachers: dict[str, list[dict]] = {}
    for cell in sorted((run_dir / "cells").glob("*_r*.json")):
        summary = json.loads(cell.read_text())["summary"]
        t = summary["teacher"]
        if t == "random":
            continue
        for i, run in enumerate(summary["runs"]):
            meta = json.loads((run_dir / "policies" / f"{t}_{summary['method']}_r{i}" /
                               "config.json").read_text())["meta"]
            teachers.setdefault(t, []).append({
                "shipped_epoch": run["best_epoch"], "win": run["win_rates"][t],
                "success_rate": run["evaluation"]["success_rate"],
                "epochs": [{k: h.get(k) for k in ("epoch", "success_rate", "learned_return",
                                                  "improvement")} for h in meta["history"]]})
    out.write_text(json.dumps({"run_dir": str(run_dir), "raw_success_rate": raw["success_rate"],
                               "teachers": teachers}, indent=1) + "\n")


def replay(data_file: Path, raw_validation_sr: float) -> None:
    data = json.loads(data_file.read_text())
    teachers = list(data["teachers"])
    print("win / SR [%] (RAW shipped, not measured)")
    print("| level | " + " | ".join(teachers) + " |")
    print("| --- " * (len(teachers) + 1) + "|")
    for level in LEVELS:
        cells = []
        for t in teachers:
            wins, srs, unknown, raw = [], [], 0, 0
            for run in data["teachers"][t]:
                e = (choose_epoch(run["epochs"], "reward", raw_validation_sr, 0.03, level)
                     if run["epochs"] else 0)
                raw += e == 0
                if e == run["shipped_epoch"]:
                    wins.append(run["win"])
                    srs.append(run["success_rate"])
                elif e == 0:
                    wins.append(0.5)
                    srs.append(data["raw_success_rate"])
                else:
                    unknown += 1
            cells.append(f"{np.mean(wins):.2f} / {100 * np.mean(srs):.1f} ({raw}/"
                         f"{len(data['teachers'][t])} RAW" + (f", {unknown} ?" if unknown else "") + ")")
        print(f"| {'off' if level is None else level} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    if sys.argv[1] == "extract":
        extract(Path(sys.argv[2]), Path(sys.argv[3]))
    else:
        # RAW's validation SR on the 100 planar scenes of seed 1000 (the floor's reference).
        replay(Path(sys.argv[1]), float(sys.argv[2]) if len(sys.argv) > 2 else 0.98)

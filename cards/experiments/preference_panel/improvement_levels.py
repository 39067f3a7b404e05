"""Replay the improvement check at other levels from the pilot's recorded validation epochs.

Every run's epochs (validation SR, learned return, P[better than RAW]) are in
``pilot_improve_epochs_seed1001.json``; the epoch the rule chooses at a level is known exactly,
its win rate only when it is the epoch one of the two measured pilots shipped (off, 0.9) or RAW
(0.5). Runs whose choice was not measured are counted and left out of the mean.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

HERE = Path(__file__).parent
LEVELS = (None, 0.5, 0.6, 0.7, 0.75, 0.8, 0.9)


def choose(epochs: list[dict], raw_sr: float, level: float | None, margin: float = 0.03) -> int:
    eligible = [e for e in epochs if e["success_rate"] >= raw_sr - margin - 1e-9
                and (level is None or e["improvement"] is None or e["improvement"] >= level)]
    if not eligible:
        return 0
    return int(max(eligible, key=lambda e: (e["learned_return"], e["epoch"]))["epoch"])


def main() -> None:
    data = json.loads((HERE / "pilot_improve_epochs_seed1001.json").read_text())
    raw_sr = data["raw_validation_success_rate"]
    teachers = list(data["teachers"])
    print("| level | " + " | ".join(teachers) + " |")
    print("| --- " * (len(teachers) + 1) + "|")
    for level in LEVELS:
        cells = []
        for t in teachers:
            wins, unknown, raw = [], 0, 0
            for run in data["teachers"][t]:
                measured = {run["off"]["best_epoch"]: run["off"]["win"],
                            run["at_0.9"]["best_epoch"]: run["at_0.9"]["win"], 0: 0.5}
                e = choose(run["epochs"], raw_sr, level) if run["epochs"] else 0
                raw += e == 0
                if e in measured:
                    wins.append(measured[e])
                else:
                    unknown += 1
            cells.append(f"{np.mean(wins):.2f} ({raw}/{len(data['teachers'][t])} RAW"
                         + (f", {unknown} not measured" if unknown else "") + ")")
        print(f"| {'off' if level is None else level} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()

"""One row per (teacher, method) from quick-pipeline run folders: what shipped, and whether it is safe.

    python cards/experiments/quick_pipeline_teachers/summarise.py OUT.json runs/quick_T1 runs/quick_T2 ...

Reads each run's ``evaluation.json`` (reported scenes) and ``stages/align.json`` (the three runs
and why any shipped RAW); prints a Markdown table and writes the figures as JSON, keyed by the
labels' teacher (``settings.labels.teacher``).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

FLOOR_POINTS = 3  # issue 26: SR >= RAW - 3 points, or the run says it shipped RAW


def summarise(run: Path) -> tuple[str, dict[str, Any]]:
    evaluation = json.loads((run / "evaluation.json").read_text())["policies"]
    align = json.loads((run / "stages" / "align.json").read_text())
    teacher = align["settings"]["labels"]["teacher"]
    row: dict[str, Any] = {"RAW": {k: evaluation["RAW"][k] for k in ("success_rate", "min_human_distance")}}
    for method, shipped in align["summary"].items():
        policy = evaluation[method]
        runs = shipped["runs"]
        row[method] = {
            "success_rate": policy["success_rate"],
            "min_human_distance": policy["min_human_distance"],
            "win_rate": policy["win_rates"][teacher]["rate"],
            "shipped_raw": bool(shipped["shipped_raw"]),
            "runs_raw": sum(bool(r["shipped_raw"]) for r in runs),
            "runs_confirm_failed": sum("fresh scenes" in (r["shipped_raw"] or "") for r in runs),
            "runs": len(runs),
            "over_runs": shipped["over_runs"],
        }
    return teacher, row


def main() -> None:
    out, runs = Path(sys.argv[1]), [Path(p) for p in sys.argv[2:]]
    rows = dict(sorted(summarise(run) for run in runs))
    print("| labels from | method | RAW SR [%] | shipped SR [%] | min(d_h) [m] | win vs RAW "
          "| shipped RAW | runs that shipped RAW | SR >= RAW - 3 or says RAW |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for teacher, row in rows.items():
        raw_sr = row["RAW"]["success_rate"]
        for method in ("BL", "EnQ"):
            m = row[method]
            safe = m["shipped_raw"] or m["success_rate"] >= raw_sr - FLOOR_POINTS / 100 - 1e-9
            print(f"| {teacher} | {method} | {100 * raw_sr:.0f} | {100 * m['success_rate']:.0f} "
                  f"| {m['min_human_distance']:.2f} | {m['win_rate']:.2f} "
                  f"| {'yes' if m['shipped_raw'] else 'no'} "
                  f"| {m['runs_raw']} of {m['runs']} ({m['runs_confirm_failed']} by the confirmation) "
                  f"| {'met' if safe else '**not met**'} |")
    out.write_text(json.dumps(rows, indent=1, sort_keys=True) + "\n")


if __name__ == "__main__":
    main()

"""The published panel with some teachers' cells rerun: every recorded cell, replaced by the
rerun's cell of the same name where there is one; one method per call (from the repo root).

    python cards/experiments/preference_panel/merge_rerun.py \
        cards/experiments/preference_panel runs/panel_test OUT EnQ
"""

import json
import sys
from pathlib import Path

from enquery.experiments.panel_config import PanelConfig
from enquery.experiments.preference_summary import render_markdown, summarise

recorded, rerun, out = Path(sys.argv[1]), Path(sys.argv[2]), Path(sys.argv[3])
methods = tuple(sys.argv[4].split(","))
new = {p.name: json.loads(p.read_text())["summary"] for p in (rerun / "cells").glob("*.json")}
cells, source = [], {}
for p in sorted((recorded / "cells").glob("*.json")):
    if p.name == "RAW.json" or any(f"_{m}_" in p.name for m in methods):
        use = new.get(p.name)
        cells.append(use if use is not None else json.loads(p.read_text())["summary"])
        source[p.name] = "rerun" if use is not None else "recorded"
summary = {**summarise(cells, PanelConfig(methods=methods)), "sources": source}
out.mkdir(parents=True, exist_ok=True)
(out / "panel.json").write_text(json.dumps(summary, indent=2) + "\n")
(out / "panel.md").write_text(render_markdown(summary) + "\n")
print((out / "panel.md").read_text())

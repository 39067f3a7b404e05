"""report.md of a pipeline run: the table, the figures, and where every artefact lies."""

from __future__ import annotations

import json
from pathlib import Path

from enquery.pipeline.config import PipelineConfig


def write_report(run_dir: Path, cfg: PipelineConfig, names: list[str]) -> Path:
    ev = json.loads((run_dir / "evaluation.json").read_text())
    stages = {p.stem: json.loads(p.read_text())["summary"]
              for p in sorted((run_dir / "stages").glob("*.json"))}
    rows = ["| policy | min(d_h) [m] | SR [%] | CR [%] | TR [%] | path [m] |",
            "| --- | --- | --- | --- | --- | --- |"]
    for name, r in ev["policies"].items():
        rows.append(f"| {name} | {r['min_human_distance']:.2f} | {100 * r['success_rate']:.1f} | "
                    f"{100 * r['collision_rate']:.1f} | {100 * r['timeout_rate']:.1f} | "
                    f"{r['path_length']:.2f} |")
    rewards = [f"- `models/reward_{n}`: test accuracy {stages[f'reward_{n}']['test_accuracy']:.2f} "
               f"on {stages[f'reward_{n}']['test_pairs']} pairs of the other method's labels"
               for n in names if f"reward_{n}" in stages]
    aligned = [f"- `models/aligned_{n}`: epoch {stages['align'][n]['best_epoch']} chosen on "
               "validation scenes" for n in names if n in stages.get("align", {})]
    datasets = sorted(str(p.relative_to(run_dir)) for p in (run_dir / "datasets").glob("*")
                      ) if (run_dir / "datasets").is_dir() else []
    a = cfg.align
    table_md = run_dir / "table" / "table.md"
    table = ("\n## Table II (repeated alignment per configuration)\n\n" + table_md.read_text()
             + "\n![c2](table/c2_trajectories.png)\n\n![c1](table/c1_streamplots.png)\n"
             if table_md.is_file() else "")
    text = f"""# EnQuery pipeline report (preset `{cfg.name}`, seed {cfg.seed})

RAW is the shipped pi_raw; each other row is pi_raw aligned with a reward model learned from
{cfg.enq_queries} EnQ / {cfg.bl_queries} BL oracle-labelled queries (lambda {a.lam},
{a.epochs} epochs of {a.updates_per_epoch} TD3 updates on the relabelled replay buffer).
Evaluation: {ev['episodes']} scenes of seed {ev['seed']}, the same scenes for every policy.

{chr(10).join(rows)}

![trajectories of RAW and the aligned policies from three starts](trajectories.png)

![stream plots: settled driving direction over the traversal heat map](streamplots.png)
{table}
## Artefacts

- Datasets (versioned, LeRobot/Arrow): {", ".join(f"`{d}`" for d in datasets) or "none (given preferences)"}
{chr(10).join(rewards)}
{chr(10).join(aligned)}
- `evaluation.json`: the table's figures; `recording.rrd`: rollouts of every policy
  (open with `rerun {run_dir / 'recording.rrd'}`)
- `stages/`: one record per finished stage (settings, outputs, summary); a restarted run skips them
"""
    out = run_dir / "report.md"
    tmp = out.with_suffix(".tmp")
    tmp.write_text(text)
    tmp.replace(out)
    return out

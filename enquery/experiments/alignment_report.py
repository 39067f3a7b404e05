"""The card of the alignment table: the measured table beside the paper's, and the figures."""

from __future__ import annotations

from typing import Any

from enquery.experiments.alignment_table import render_markdown

# Paper Table II (de Heuvel et al. 2024): min(d_h) [m], SR, CR, TR [%], significance vs EnQ-15.
PAPER_ROWS = [("EnQ-15", 3.2, 89.8, 3.4, 6.8, "-"), ("EnQ-60", 2.1, 92.4, 3.9, 3.7, "**"),
              ("BL-15", 2.5, 93.9, 3.7, 2.4, "***"), ("BL-60", 2.7, 86.8, 3.6, 9.6, "***"),
              ("RAW", 1.2, 94.0, 6.0, 0.0, "***")]


def paper_markdown() -> str:
    lines = ["| | min(d_h) [m] | SR [%] | CR [%] | TR [%] | p |", "| --- | --- | --- | --- | --- | --- |"]
    lines += [f"| {n} | {d} | {sr} | {cr} | {tr} | {p} |" for n, d, sr, cr, tr, p in PAPER_ROWS]
    return "\n".join(lines)


def table_card(table: dict[str, Any], command: str, comparison: str) -> str:
    cfg = table["config"]
    a = cfg["align"]
    return f"""---
library_name: enquery
license: mit
tags:
  - enquery
  - robot-navigation
  - rlhf
  - experiment
---

# Table II: alignment with EnQ and BL queries (measured)

```bash
{command}
```

Each configuration is aligned {cfg['repeats']} times; repeat r draws its own N_Q pairs from the
published oracle labels (`datasets/enq_labels_oracle@v0001`, `datasets/bl_labels_oracle@v0001`,
200 pairs each), trains a reward model on them (10 epochs, lr 1e-4, best validation epoch),
relabels pi_raw's replay buffer (`datasets/pi_raw_replay_buffer@v0001`, 80k transitions) with
r* = {a['lam']} R_hat + (1 - {a['lam']}) r (R_hat normalised over the buffer) and runs
{a['epochs']} epochs of {a['updates_per_epoch']} TD3 updates from pi_raw's weights, keeping the
epoch of best success rate on {a['val_episodes']} validation scenes (seed {a['val_seed']}). Every
policy is then evaluated on the same {cfg['eval_episodes']} scenes of seed {cfg['eval_seed']}.
min(d_h) is the mean over runs of the per-episode minimum human distance (robot centre to
human centre; ± the standard deviation over runs); p is a one-sided Student's t-test of EnQ-15's
per-episode min(d_h) (all runs pooled) being higher than the row's (* p <= 0.05, ** <= 0.01,
*** <= 0.001, n.s. otherwise).

## Measured here

{render_markdown(table)}

## The paper's

{paper_markdown()}

## Comparison

{comparison}

## Figures (repeat 0 of each configuration; a fixed rule, not a pick)

![raw vs aligned trajectories](c2_trajectories.png)

![stream plots](c1_streamplots.png)

Files: `table.json` (all figures), `table.md`, `cells/` (every run: chosen epoch, validation
history, per-episode min(d_h) and outcomes).
"""

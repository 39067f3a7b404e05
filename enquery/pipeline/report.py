"""report.md of a pipeline run: the table, the figures, and where every artefact lies; every
sentence is written from the run's own config and stage summaries."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from enquery.fileio import atomic_write
from enquery.pipeline.config import PipelineConfig


def _inputs_text(cfg: PipelineConfig, names: list[str], summaries: dict[str, Any],
                 source: dict[str, str], preferences: str | None) -> str:
    a = cfg.align
    if preferences:
        prefs = (f"the preference dataset `{preferences}` (row PREF; "
                 f"{summaries.get('reward_PREF', {}).get('trained_on', {}).get('version', '?')})")
    else:
        counts = {m: summaries.get(f"{m}_labels", {}).get("count", "?") for m in ("enq", "bl")}
        how = "ensemble pairs"
        if cfg.active.enabled:
            counts["enq"] = summaries.get("enq_active", {}).get("count", "?")
            how = (f"ensemble pairs chosen actively in {cfg.active.rounds} rounds by "
                   f"`{cfg.active.select}` over a {cfg.active.reward_ensemble}-net reward "
                   f"ensemble, from every usable member pair of {cfg.active.scenes} scenes")
        prefs = (f"{cfg.enq.queries} EnQ queries ({how}, {counts['enq']} labelled) and "
                 f"{cfg.bl.queries} BL queries ({cfg.bl.segment_length}-step segments, "
                 f"{counts['bl']} labelled), labelled by the `{cfg.labels.teacher}` teacher")
    rows = ", ".join(n for n in names)
    r = cfg.reward
    budget = (f"{r.steps} AdamW steps at learning rate {r.learning_rate:g} (weight decay "
              f"{r.weight_decay:g}), {r.batch_pairs} pairs per batch" if r.steps else
              f"{r.epochs} epochs at learning rate {r.learning_rate:g}, {r.batch_pairs} pairs "
              "per batch")
    if r.inputs == "features":
        budget = ("a linear reward over the navigation features, its L2 strength chosen from "
                  f"{list(r.l2_grid)} by leave-one-out cross-validation on the labels, their "
                  "evidence"
                  + (" (the best cross-validated fit among the all-feature model, each feature "
                     "alone" + (" and the obstacle intrusion within "
                                + ", ".join(f"{x:g}" for x in r.probe_radii) + " m"
                                if r.probe_radii else "") + ")"
                     if r.single_features != "off" else "")
                  + f" tested against {r.permutations} label permutations"
                  + (f" (the learned term used only at p <= {a.evidence_gate:g}, else RAW ships)"
                     if a.evidence_gate is not None else ""))
    learned = ("R_hat" if a.step_cost_quantile is None
               else f"(R_hat - c), c its {a.step_cost_quantile:g}-quantile over the buffer")
    crash = (", each collision charged the buffer's mean learned term for every step it cut short"
             if a.failure_value == "mean" else "")
    update = f"TD3+BC (alpha {a.bc_alpha:g})" if a.bc_alpha > 0 else "TD3"
    measure = ("learned return" if a.choice_measure == "return"
               else "learned gain over RAW (on the scenes both finish)")
    rule = (f"the epoch of highest {measure} among those with validation SR >= RAW's - "
            f"{100 * a.sr_margin:g} points"
            + (f" and better than RAW with probability >= {a.improvement_level:g} under the "
               "reward model's weight posterior" if a.improvement_level is not None else "")
            + " (RAW's weights when none is)" if a.epoch_rule == "reward"
            else "the epoch of best validation SR")
    confirm = (f", the choice confirmed against RAW on {a.confirm_episodes} fresh scenes of seed "
               f"{a.confirm_seed} (RAW's weights unless its SR loss there is within "
               f"{100 * a.sr_margin:g} points at {100 * a.confirm_confidence:g} % confidence"
               + (f"; a failed choice tries up to {a.confirm_fallbacks} further eligible epochs "
                  "there before RAW"
                  if a.confirm_fallbacks else "") + ")"
               if a.confirm_episodes and a.epoch_rule == "reward" else "")
    literal = (a.lam == 0.06 and a.step_cost_quantile is None and a.bc_alpha == 0
               and a.epoch_rule == "success" and r.inputs == "state-action" and r.steps == 0
               and not r.normalise_inputs and a.failure_value == "none"
               and a.improvement_level is None)
    inputs = f"{r.inputs} inputs" + (", standardised" if r.normalise_inputs else "")
    return (f"RAW is {source['policy']}; each other row ({rows}) is RAW aligned with a reward "
            f"model learned from {prefs}: {source['buffer']} relabelled with r* = {a.lam} "
            f"{learned} + (1 - {a.lam}) r{crash}, then {a.epochs} epoch{'s' * (a.epochs != 1)} of "
            f"{a.updates_per_epoch} "
            f"{update} updates, {rule} on {a.val_episodes} validation scenes of seed "
            f"{a.val_seed}{confirm}. Reward models ({inputs}): {budget}, seed {r.seed}. Recipe: "
            + ("the paper's literal one." if literal else "enquery's defaults (`--recipe paper` "
               "runs the paper's literal recipe)."))


def write_report(run_dir: Path, cfg: PipelineConfig, names: list[str], summaries: dict[str, Any],
                 source: dict[str, str], preferences: str | None) -> Path:
    ev = json.loads((run_dir / "evaluation.json").read_text())
    judge = "the teacher" if preferences or cfg.labels.teacher == "human" else f"`{cfg.labels.teacher}`"
    rows = [f"| policy | min(d_h) [m] | SR [%] | CR [%] | TR [%] | path [m] | win vs RAW "
            f"({judge}) | P[> RAW] (R_hat) |",
            "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for name, r in ev["policies"].items():
        rates: dict[str, Any] = r.get("win_rates", {})
        first: dict[str, Any] = next(iter(rates.values()), {})
        win = first.get("rate")
        pred = r.get("predicted_win")
        rows.append(f"| {name} | {r['min_human_distance']:.2f} | {100 * r['success_rate']:.1f} | "
                    f"{100 * r['collision_rate']:.1f} | {100 * r['timeout_rate']:.1f} | "
                    f"{r['path_length']:.2f} | {'-' if win is None else f'{win:.2f}'} | "
                    f"{'-' if pred is None else f'{pred:.2f}'} |")
    rewards = []
    for n in names:
        r = summaries.get(f"reward_{n}")
        if r is None:
            continue
        acc = "n/a" if r["test_accuracy"] is None else f"{r['test_accuracy']:.2f}"
        tested = (f"test accuracy {acc} on {r['test_pairs']} pairs of the other "
                  "method's labels" if len(names) > 1 else
                  f"held-out accuracy {acc} on {r['test_pairs']} pairs")
        d = r.get("diagnostics")
        learnt = (f"; R_hat change v 0 -> max {d['speed_effect']:+.2f} std, Spearman with d_h "
                  f"{d['spearman_human_distance']:+.2f} (on {d['states']} buffer states)"
                  if d else "")
        rewards.append(f"- `models/reward_{n}`: {tested}{learnt}")
    aligned = [f"- `models/aligned_{n}`: run {summaries['align'][n].get('chosen_run', 0)}, epoch "
               f"{summaries['align'][n]['best_epoch']} chosen on validation scenes; every run in "
               "`models/align_runs`" for n in names if n in summaries.get("align", {})]
    datasets = sorted(p.relative_to(run_dir).as_posix() for p in (run_dir / "datasets").glob("*")
                      ) if (run_dir / "datasets").is_dir() else []
    table_md = run_dir / "table" / "table.md"
    table = ("\n## Table II (repeated alignment per configuration)\n\n" + table_md.read_text()
             + "\n![c2](table/c2_trajectories.png)\n\n![c1](table/c1_streamplots.png)\n"
             if cfg.table.enabled and table_md.is_file() else "")
    text = f"""# EnQuery pipeline report (preset `{cfg.name}`, seed {cfg.seed})

{_inputs_text(cfg, names, summaries, source, preferences)}
Evaluation: {ev['episodes']} scenes of seed {ev['seed']}, the same scenes for every policy.

{chr(10).join(rows)}
{_runs_text(cfg, names, summaries)}
![trajectories of RAW and the aligned policies from three starts](trajectories.png)

![stream plots: settled driving direction over the traversal heat map](streamplots.png)
{table}
## Artefacts

- `config.json`: the resolved config of this run (preset, seed and overrides applied)
- Datasets (versioned, LeRobot/Arrow): {", ".join(f"`{d}`" for d in datasets) or "none (given preferences)"}
{chr(10).join(rewards)}
{chr(10).join(aligned)}
- `evaluation.json`: the table's figures; `recording.rrd`: rollouts of every policy
  (open with `rerun recording.rrd` in this folder)
- `stages/`: one record per finished stage (key, output hashes, summary); a restarted run skips
  a stage only when its settings and inputs are unchanged and its outputs intact
"""
    return atomic_write(run_dir / "report.md", text)


def _pm(spread: dict[str, Any], scale: float = 1.0, digits: int = 2) -> str:
    if spread.get("mean") is None:
        return "-"
    return f"{scale * spread['mean']:.{digits}f} ± {scale * spread['std']:.{digits}f}"


def _runs_text(cfg: PipelineConfig, names: list[str], summaries: dict[str, Any]) -> str:
    """Mean ± std over the alignment runs of each method, and a plain notice for every method
    that shipped RAW's weights."""
    align = summaries.get("align", {})
    lines = [f"\nOver the {cfg.runs} alignment runs of each method (the table above shows the "
             "run chosen on validation scenes):\n",
             "| method | min(d_h) [m] | SR [%] | win vs RAW | runs that shipped RAW |",
             "| --- | --- | --- | --- | --- |"]
    notices = []
    for n in names:
        a = align.get(n)
        if not a or "over_runs" not in a:
            continue
        o = a["over_runs"]
        shipped = sum(1 for r in a["runs"] if r["shipped_raw"])
        lines.append(f"| {n} | {_pm(o['min_human_distance'])} | {_pm(o['success_rate'], 100, 1)} | "
                     f"{_pm(o['win_rate'])} | {shipped} of {len(a['runs'])} |")
        if a.get("shipped_raw"):
            notices.append(f"\n**{n} shipped RAW's weights**: {a['shipped_raw']}.\n")
    return "\n".join(lines) + "\n" + "".join(notices) if len(lines) > 3 else "".join(notices)

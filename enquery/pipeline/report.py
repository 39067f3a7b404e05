"""report.md of a pipeline run: the table, the figures, and where every artefact lies; every
sentence is written from the run's own config and stage summaries."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from enquery.fileio import atomic_write
from enquery.pipeline.config import POLICY_PREFIX, PipelineConfig


def _preferences_text(cfg: PipelineConfig, summaries: dict[str, Any], preferences: str | None
                      ) -> str:
    if preferences:
        version = summaries.get("reward_PREF", {}).get("trained_on", {}).get("version", "?")
        return f"the preference dataset `{preferences}` ({version}), row PREF"
    counts = {m: summaries.get(f"{m}_labels", {}).get("count", "?") for m in ("enq", "bl")}
    how = "ensemble pairs"
    if cfg.active.enabled:
        counts["enq"] = summaries.get("enq_active", {}).get("count", "?")
        how = (f"ensemble pairs chosen actively in {cfg.active.rounds} rounds by "
               f"`{cfg.active.select}` over a {cfg.active.reward_ensemble}-net reward "
               f"ensemble, from every usable member pair of {cfg.active.scenes} scenes")
    control = ("; control: the same EnQ pairs, labelled by a fair coin" if cfg.control else "")
    return (f"{cfg.enq.queries} EnQ queries ({how}, {counts['enq']} labelled) and "
            f"{cfg.bl.queries} BL queries ({cfg.bl.segment_length}-step segments, "
            f"{counts['bl']} labelled) by the `{cfg.labels.teacher}` teacher{control}")


def _reward_text(cfg: PipelineConfig) -> str:
    r, a = cfg.reward, cfg.align
    inputs = f"{r.inputs} inputs" + (", standardised" if r.normalise_inputs else "")
    if r.inputs != "features":
        budget = (f"{r.steps} AdamW steps at learning rate {r.learning_rate:g}" if r.steps else
                  f"{r.epochs} epochs at learning rate {r.learning_rate:g}")
        return f"Bradley-Terry net ({inputs}), {budget}, {r.batch_pairs} pairs per batch"
    gate = (f"; the learned term used only at permutation p <= {a.evidence_gate:g}, else RAW ships"
            if a.evidence_gate is not None else "")
    return (f"linear Bradley-Terry reward over the navigation features ({inputs}), L2 from "
            f"{list(r.l2_grid)} by leave-one-out cross-validation, evidence tested against "
            f"{r.permutations} label permutations{gate}")


def recipe_table(cfg: PipelineConfig, names: list[str], summaries: dict[str, Any],
                 source: dict[str, str], preferences: str | None) -> str:
    """The run's recipe as a short table, written from its config."""
    a = cfg.align
    learned = ("R_hat" if a.step_cost_quantile is None
               else f"(R_hat - c), c the {a.step_cost_quantile:g}-quantile of R_hat over the buffer")
    crash = ("; a collision charged the buffer's mean learned term for every step it cut short"
             if a.failure_value == "mean" else "")
    update = f"TD3+BC (alpha {a.bc_alpha:g})" if a.bc_alpha > 0 else "TD3"
    online = (f", {a.online_steps:,} env steps of new experience per epoch" if a.online_steps
              else ", offline")
    precision = summaries.get("align", {}).get("precision_used") or a.precision
    measure = ("learned return" if a.choice_measure == "return"
               else "learned gain over RAW (scenes both finish)")
    blends = (f" and blends RAW + alpha (epoch - RAW), alpha in {', '.join(f'{x:g}' for x in a.blends)}"
              if a.blends else "")
    choice = (f"highest {measure} among the epochs{blends} whose SR on {a.val_episodes} validation "
              f"scenes (seed {a.val_seed}) is >= RAW's - {100 * a.sr_margin:g} points"
              + (f" and that the reward's posterior makes better than RAW with probability >= "
                 f"{a.improvement_level:g}" if a.improvement_level is not None else "")
              + "; RAW when none is" if a.epoch_rule == "reward"
              else f"the epoch of best SR on {a.val_episodes} validation scenes")
    checked = bool(a.teacher_check and not preferences and cfg.labels.teacher != "human")
    check = (f"{a.teacher_check} pairs of the choice and RAW on fresh scenes (seed "
             f"{a.teacher_seed}) go to the teacher; it ships only if preferred at one-sided "
             f"binomial p <= {1 - a.teacher_confidence:.2g}" if checked else
             "off" if not a.teacher_check else
             "off (it needs a simulated teacher; a person's check is not built yet)")
    confirm = (f"{a.confirm_episodes} fresh scenes of seed {a.confirm_seed}, SR loss within "
               f"{100 * a.sr_margin:g} points at {100 * a.confirm_confidence:g} %"
               if a.confirm_episodes else "off (not part of the recipe)")
    methods = [n for n in names if n != "control"]
    budget = (f"{cfg.enq.queries} labels per method" + (f" + {a.teacher_check} check pairs per "
              "method that moved" if checked else "") if not preferences else "the dataset's")
    literal = (a.lam == 0.06 and a.bc_alpha == 0 and a.epoch_rule == "success"
               and cfg.reward.inputs == "state-action")
    rows = [
        ("RAW and its buffer", f"{source['policy']}; {source['buffer']}"),
        ("preferences", _preferences_text(cfg, summaries, preferences)),
        ("reward model", _reward_text(cfg)),
        ("relabelled reward", f"r* = {a.lam:g} {learned} + (1 - {a.lam:g}) r{crash}"),
        ("alignment", f"{a.epochs} epochs x {a.updates_per_epoch:,} {update} updates from pi_raw's "
                      f"weights{online}; {cfg.runs} run(s) per method ({', '.join(methods)}); "
                      f"{precision} arithmetic"),
        ("what ships", choice),
        ("the teacher's check", check),
        ("confirmation", confirm),
        ("queries asked", budget),
        ("recipe", "the paper's literal one" if literal else
         "enquery's (`--recipe paper` runs the paper's literal recipe)"),
    ]
    return "| part | setting |\n| --- | --- |\n" + "\n".join(f"| {k} | {v} |" for k, v in rows)


COLUMNS = (
    ("policy", "RAW is pi_raw; every other row is what that method ships, named \"RAW (not "
     "aligned: why)\" when it ships pi_raw's weights"),
    ("min(d_h) [m]", "the robot's closest centre distance to the human, averaged over the scenes"),
    ("SR / CR / TR [%]", "episodes that reach the goal / collide / time out"),
    ("path [m]", "mean path length"),
    ("win vs RAW", "how often the judge prefers this policy's trajectory to RAW's in the same "
     "scene, over the scenes both finish (equal verdicts count one half; 0.5 is no change)"),
    ("P[> RAW]", "the same comparison under the method's own reward model: the mean "
     "Bradley-Terry probability sigmoid(R_hat(this) - R_hat(RAW))"),
)


def _label(name: str) -> str:
    return "control (EnQ pairs, coin-flip labels)" if name == "control" else name


def _shown(name: str, summaries: dict[str, Any]) -> str:
    """A row's name: the method, or "method: RAW (not aligned: reason)"."""
    a = summaries.get("align", {}).get(name, {})
    return (f"{_label(name)}: RAW (not aligned: {_short(a['shipped_raw'])})"
            if a.get("shipped_raw") else _label(name))


# A reason's tell-tale words -> the few words a table row names it by (the full reason is
# under "Why RAW shipped").
SHORT_REASONS = (("labels show no preference", "no preference in the labels"),
                 ("the teacher preferred it to RAW in", "the teacher's check"),
                 ("but not on", "the confirmation"),
                 ("better than RAW with probability", "the improvement check"),
                 ("kept the validation SR", "no epoch kept the SR floor"))


def _short(reason: str) -> str:
    """A run's reason for shipping RAW, in a few words."""
    short = next((s for key, s in SHORT_REASONS if key in reason), None)
    if short:
        return short
    text = reason.split("run 0: ", 1)[-1].split(": RAW's weights shipped")[0]
    return text if len(text) <= 80 else text[:77] + "..."


def _win(r: dict[str, Any]) -> float | None:
    rates: dict[str, Any] = r.get("win_rates", {})
    first: dict[str, Any] = next(iter(rates.values()), {})
    return first.get("rate")


def _verdict(ev: dict[str, Any], names: list[str], summaries: dict[str, Any], judge: str) -> str:
    """Two or three lines: what moved, by how much, at what SR, beside the control."""
    pol = ev["policies"]
    raw = pol["RAW"]
    lines = []
    for n in names:
        r = pol.get(n)
        if r is None:
            continue
        win = _win(r)
        moved = (f"min(d_h) {raw['min_human_distance']:.2f} -> {r['min_human_distance']:.2f} m "
                 f"({r['min_human_distance'] - raw['min_human_distance']:+.2f}), SR "
                 f"{100 * r['success_rate']:.0f} % (RAW {100 * raw['success_rate']:.0f} %)"
                 + (f", {judge} prefers it to RAW in {100 * win:.0f} % of scenes"
                    if win is not None else ""))
        if summaries.get("align", {}).get(n, {}).get("shipped_raw"):
            lines.append(f"- **{_label(n)}: RAW shipped** (not aligned), {moved}.")
        else:
            lines.append(f"- **{_label(n)}**: {moved}.")
    return "\n".join(lines)


def write_report(run_dir: Path, cfg: PipelineConfig, names: list[str], summaries: dict[str, Any],
                 source: dict[str, str], preferences: str | None) -> Path:
    ev = json.loads((run_dir / "evaluation.json").read_text())
    judge = ("the teacher" if preferences or cfg.labels.teacher == "human"
             else f"`{cfg.labels.teacher}`")
    rows = ["| policy | min(d_h) [m] | SR [%] | CR [%] | TR [%] | path [m] | win vs RAW | "
            "P[> RAW] |", "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for name, r in ev["policies"].items():
        win, pred = _win(r), r.get("predicted_win")
        shown = "RAW" if name == "RAW" else _shown(name, summaries)
        rows.append(f"| {shown} | {r['min_human_distance']:.2f} | {100 * r['success_rate']:.1f} | "
                    f"{100 * r['collision_rate']:.1f} | {100 * r['timeout_rate']:.1f} | "
                    f"{r['path_length']:.2f} | {'-' if win is None else f'{win:.2f}'} | "
                    f"{'-' if pred is None else f'{pred:.2f}'} |")
    columns = "\n".join(f"- **{c}**: {d}." for c, d in COLUMNS)
    smoke = ("\n> Preset `tiny` is the test suite's smoke run: it shrinks the recipe's epochs, "
             "updates and scenes, so its figures mean nothing.\n" if cfg.name == "tiny" else "")
    rewards = []
    for n in names:
        r = summaries.get(f"reward_{n}")
        if r is None:
            continue
        acc = "n/a" if r["test_accuracy"] is None else f"{r['test_accuracy']:.2f}"
        tested = (f"test accuracy {acc} on {r['test_pairs']} pairs of another method's labels"
                  if len(names) > 1 else f"held-out accuracy {acc} on {r['test_pairs']} pairs")
        rewards.append(f"- `models/reward_{n}`: {tested}")
    shipped = [f"- `models/{POLICY_PREFIX}{n}`: " + (
        "RAW's weights (not aligned; its card says why)" if a.get("shipped_raw") else
        f"run {a.get('chosen_run', 0)}, epoch {a['best_epoch']}"
        + (f", blended with RAW at alpha {a['alpha']:g}" if a.get("alpha", 1.0) < 1.0 else "")
        + ", chosen on validation scenes") + "; every run in `models/align_runs`"
        for n in names if (a := summaries.get("align", {}).get(n))]
    datasets = sorted(p.relative_to(run_dir).as_posix() for p in (run_dir / "datasets").glob("*")
                      ) if (run_dir / "datasets").is_dir() else []
    table_md = run_dir / "table" / "table.md"
    table = ("\n## Table II (repeated alignment per configuration)\n\n" + table_md.read_text()
             + "\n![c2](table/c2_trajectories.png)\n\n![c1](table/c1_streamplots.png)\n"
             if cfg.table.enabled and table_md.is_file() else "")
    text = f"""# EnQuery pipeline report (preset `{cfg.name}`, seed {cfg.seed})
{smoke}
{_verdict(ev, names, summaries, judge)}

Evaluated on {ev['episodes']} scenes of seed {ev['seed']} (no choice saw them), the same scenes
for every policy; judged by {judge}.

{chr(10).join(rows)}

{columns}
{_runs_text(cfg, names, summaries)}
## Recipe

{recipe_table(cfg, names, summaries, source, preferences)}

![trajectories of RAW and the aligned policies from three starts](trajectories.png)

![stream plots: settled driving direction over the traversal heat map](streamplots.png)
{table}
## Artefacts

- `config.json`: the resolved config of this run (preset, seed and overrides applied)
- Datasets (versioned, LeRobot/Arrow): {", ".join(f"`{d}`" for d in datasets) or "none (given preferences)"}
{chr(10).join(rewards)}
{chr(10).join(shipped)}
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
    """Mean ± std over the alignment runs of each method (with more than one), and the full
    reason of every method that shipped RAW's weights."""
    align = summaries.get("align", {})
    lines = [f"\nOver the {cfg.runs} alignment runs of each method (the table above shows the "
             "run chosen on validation scenes):\n",
             "| method | min(d_h) [m] | SR [%] | win vs RAW | runs that shipped RAW |",
             "| --- | --- | --- | --- | --- |"]
    notices = []
    for n in names:
        a = align.get(n)
        if not isinstance(a, dict) or "over_runs" not in a:
            continue
        o = a["over_runs"]
        shipped = sum(1 for r in a["runs"] if r["shipped_raw"])
        lines.append(f"| {_label(n)} | {_pm(o['min_human_distance'])} | "
                     f"{_pm(o['success_rate'], 100, 1)} | {_pm(o['win_rate'])} | "
                     f"{shipped} of {len(a['runs'])} |")
        if a.get("shipped_raw"):
            notices.append(f"- {_label(n)}: {a['shipped_raw']}.")
    runs = "\n".join(lines) + "\n" if cfg.runs > 1 and len(lines) > 3 else ""
    why = "\n## Why RAW shipped\n\n" + "\n".join(notices) + "\n" if notices else ""
    return runs + why

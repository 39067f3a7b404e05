"""Active vs uniform queries: reward-model accuracy against N_Q, and aligned policies at N_Q 15.

Candidates are made once per method (EnQ: every usable member pair of ``enq_scenes`` scenes
of the shipped ensemble; BL: ``bl_pairs`` uniform segment pairs of ``bl_episodes`` pi_raw
trajectories), on scenes no published dataset or reported figure uses. For each method,
selection rule and repeat, rounds run up to each N_Q of ``counts`` with the oracle as teacher;
after every round a reward model of the default recipe (seed = repeat, the same for every rule)
is trained on the labels so far and tested on the held-out halves of both published label sets
(the split of figure b2), and diagnosed on pi_raw's buffer states. Optionally, the cells named
in ``align_cells`` are aligned at N_Q = ``align_queries`` (one policy per repeat) and
evaluated on the reported scenes, with RAW on the same scenes.
"""

from __future__ import annotations

import functools
import json
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

import numpy as np

from enquery import paths
from enquery.active.rounds import ActiveConfig, RoundState, labelled_pairs, run_rounds
from enquery.configs.experiments import ActiveExperimentConfig
from enquery.configuration import from_dict
from enquery.fileio import atomic_write
from enquery.runs.cells import CellPlan

# What a cell does not depend on: the aligned part, and which other cells the run has.
NOT_IN_CELL_KEY = ("align_cells", "align_queries", "align", "eval_seed", "eval_episodes",
                   "methods", "selections", "repeats")


def cell_settings(cfg: Any) -> dict[str, Any]:
    """The fields of the experiment's config an accuracy cell depends on."""
    return {k: v for k, v in asdict(cfg).items() if k not in NOT_IN_CELL_KEY}


def _candidates(method: str, cfg: ActiveExperimentConfig, out: Path) -> Path:
    """Write (once) the method's candidate pool and all its candidate pairs as datasets."""
    from enquery import paths
    from enquery.datasets.pool import write_pool
    from enquery.datasets.versions import version_names
    from enquery.jobs.active_queries import ActiveQueryConfig, candidates
    from enquery.queries.dataset import write_queries

    folder = out / "candidates" / method
    if (folder / "pairs").exists() and version_names(folder / "pairs"):
        return folder / "pairs"
    qcfg = ActiveQueryConfig(method=method, scenes=cfg.enq_scenes if method == "enq"
                             else cfg.bl_episodes, candidate_pairs=cfg.bl_pairs,
                             segment_length=cfg.segment_length,
                             active=ActiveConfig(queries=max(cfg.counts), rounds=1))
    source = paths.ENSEMBLE if method == "enq" else paths.RAW_POLICY
    pool, pairs, env = candidates(source, qcfg, 100 + cfg.seed)  # scenes of no other dataset
    pv = write_pool(folder / "pool", pool, command="enquery active-queries",
                    metadata={"source": paths.shown(source), "env": env.to_dict()})
    write_queries(folder / "pairs", pv, pairs, method=method, command="enquery active-queries",
                  metadata={"candidates": True})
    return folder / "pairs"


@functools.lru_cache(maxsize=2)
def _worker_state(candidate_dirs_json: str, labels_json: str, seed: int) -> dict[str, Any]:
    """A worker process's candidates, held-out test pairs and diagnostic states, read once."""
    from enquery.experiments.query_efficiency import split_labels
    from enquery.jobs.reward import diagnostic_states
    from enquery.queries.dataset import read_queries

    candidates = {m: read_queries(Path(d)) for m, d in json.loads(candidate_dirs_json).items()}
    tests = {m: test for m, (_, test) in split_labels(json.loads(labels_json), seed).items()}
    obs_dim = next(iter(candidates.values())).pool[0].observations.shape[1]
    return {"candidates": candidates, "tests": tests,
            "states": diagnostic_states(None, obs_dim, seed, [])}


def _cell(name: str, candidate_dirs_json: str, labels_json: str, method: str, rule: str,
          repeat: int, cfg_dict: dict[str, Any]) -> dict[str, Any]:
    """One method x rule x repeat: rounds to every N_Q, a reward model tested after each."""
    from enquery.reward.diagnostics import diagnose
    from enquery.reward.train import evaluate, train_reward_model
    from enquery.teachers.simulated import Oracle

    cfg = from_dict(ActiveExperimentConfig, cfg_dict)
    worker = _worker_state(candidate_dirs_json, labels_json, cfg.seed)
    qset = worker["candidates"][method]
    pairs, pool = qset.pairs, qset.pool
    oracle = Oracle()
    active = ActiveConfig(select=rule, queries=max(cfg.counts), rounds=len(cfg.counts),
                          reward_ensemble=cfg.reward_ensemble, seed=repeat, reward=cfg.reward)
    rows: list[dict[str, Any]] = []

    def label(batch: Any, _round: int) -> list[float | None]:
        return [oracle(qset.segment(p.a), qset.segment(p.b), np.random.default_rng(0))
                for p in batch]

    def measure(state: RoundState, _new: list[int]) -> None:
        chosen = labelled_pairs(pairs, pool, state)
        model = train_reward_model(chosen, replace(cfg.reward, seed=repeat))[0]
        obs, act, d_h, source = worker["states"]
        diag = diagnose(model, obs, act, d_h, source)
        rows.append({"method": method, "select": rule, "repeat": repeat,
                     "n_queries": len(state.chosen),
                     **{f"accuracy_on_{m}": evaluate(model, test)["accuracy"]
                        for m, test in worker["tests"].items()},
                     "spearman_human_distance": diag.spearman_human_distance,
                     "speed_effect": diag.speed_effect,
                     "equal_labels": sum(1 for p in chosen if p[2] == 0.5)})

    state = run_rounds(pairs, pool, label, active, on_round=measure, targets=cfg.counts)
    return {"method": method, "select": rule, "repeat": repeat, "rows": rows,
            "chosen": list(state.chosen), "labels": list(state.labels)}


def run_active_experiment(out: Path, cfg: ActiveExperimentConfig, labels: dict[str, str],
                          workers: int | None = None,
                          ray_address: str | None = None) -> dict[str, Any]:
    """``labels``: the published label dataset of every method ("enq", "bl"), whatever
    ``cfg.methods`` runs: each cell is tested on both held-out halves. One resumable cell
    (:mod:`enquery.runs.cells`) per method x rule x repeat."""
    plan = CellPlan(out, "active-queries", cfg)
    out = plan.out
    candidate_dirs = {m: str(_candidates(m, cfg, out)) for m in cfg.methods}
    dirs_json = json.dumps(candidate_dirs, sort_keys=True)
    labels_json = json.dumps({m: str(Path(v).resolve()) for m, v in labels.items()},
                             sort_keys=True)
    inputs = (*(Path(d) for d in candidate_dirs.values()), *(Path(v) for v in labels.values()))
    for m in cfg.methods:
        for s in cfg.selections:
            for r in range(cfg.repeats):
                plan.add(f"{m}-{s}-r{r}", {**cell_settings(cfg), "method": m, "select": s,
                                           "repeat": r}, inputs,
                         (dirs_json, labels_json, m, s, r, asdict(cfg)))
    cells = plan.run(_cell, workers, ray_address, desc="active cells")
    rows = [row for c in cells for row in c["rows"]]
    result: dict[str, Any] = {"config": asdict(cfg),
                              "labels": {m: paths.shown(Path(v)) for m, v in labels.items()},
                              "candidates": candidate_dirs, "rows": rows,
                              "summary": summarise(rows, cfg)}
    if cfg.align_cells:
        from enquery.experiments.active_alignment import align_cells

        result["alignment"] = align_cells(out, cfg, cells, candidate_dirs, workers, ray_address)
    atomic_write(out / "active_queries.json", json.dumps(result, indent=2) + "\n")
    atomic_write(out / "active_queries.md", render_markdown(result) + "\n")
    plot(result, out / "active_queries.png")
    return result


def render_markdown(result: dict[str, Any]) -> str:
    """Accuracy (mean +/- std over repeats) per N_Q on each held-out set, then Spearman with
    d_h; the aligned cells when there are any."""
    summary = result["summary"]
    cells = sorted({(r["method"], r["select"]) for r in summary},
                   key=lambda c: (result["config"]["methods"].index(c[0]),
                                  result["config"]["selections"].index(c[1])))
    lines = []
    for test in _tests(result["rows"]):
        lines += [f"Held-out accuracy on {test.upper()} pairs:", "",
                  "| N_Q | " + " | ".join(f"{m.upper()}-{s}" for m, s in cells) + " |",
                  "| --- |" + " --- |" * len(cells)]
        for n in result["config"]["counts"]:
            row = {(r["method"], r["select"]): r for r in summary if r["n_queries"] == n}
            lines.append(f"| {n} | " + " | ".join(
                f"{row[c][f'accuracy_on_{test}']:.3f} ± {row[c][f'accuracy_on_{test}_std']:.3f}"
                if c in row else "-" for c in cells) + " |")
        lines.append("")
    lines += ["Spearman(R_hat, d_h) on 20k pi_raw buffer states:", "",
              "| N_Q | " + " | ".join(f"{m.upper()}-{s}" for m, s in cells) + " |",
              "| --- |" + " --- |" * len(cells)]
    for n in result["config"]["counts"]:
        row = {(r["method"], r["select"]): r for r in summary if r["n_queries"] == n}
        lines.append(f"| {n} | " + " | ".join(
            f"{row[c]['spearman_human_distance']:+.2f}" if c in row else "-" for c in cells) + " |")
    aligned = result.get("alignment", {}).get("rows", [])
    if aligned:
        lines += ["", "| aligned | min(d_h) [m] | SR [%] | CR [%] | TR [%] | p (> RAW) | runs |",
                  "| --- | --- | --- | --- | --- | --- | --- |"]
        from enquery.experiments.alignment_table import markdown_row

        for r in aligned:
            lines.append(markdown_row(r, f"{r['p_above_raw']:.1e}" if "p_above_raw" in r else "-"))
    return "\n".join(lines)


def _tests(rows: list[dict[str, Any]]) -> list[str]:
    """The held-out sets the rows were tested on."""
    return [m for m in ("enq", "bl") if rows and f"accuracy_on_{m}" in rows[0]]


def summarise(rows: list[dict[str, Any]], cfg: ActiveExperimentConfig) -> list[dict[str, Any]]:
    out = []
    for m in cfg.methods:
        for s in cfg.selections:
            for n in cfg.counts:
                mine = [r for r in rows if (r["method"], r["select"], r["n_queries"]) == (m, s, n)]
                if not mine:
                    continue
                entry: dict[str, Any] = {"method": m, "select": s, "n_queries": n,
                                         "repeats": len(mine)}
                for test in _tests(rows):
                    acc = [r[f"accuracy_on_{test}"] for r in mine]
                    entry[f"accuracy_on_{test}"] = float(np.nanmean(acc))
                    entry[f"accuracy_on_{test}_std"] = float(np.nanstd(acc))
                entry["spearman_human_distance"] = float(np.nanmean(
                    [r["spearman_human_distance"] for r in mine]))
                entry["speed_effect"] = float(np.nanmean([r["speed_effect"] for r in mine]))
                out.append(entry)
    return out


def plot(result: dict[str, Any], path: Path) -> None:
    import matplotlib.pyplot as plt

    from enquery.experiments.query_efficiency import save_figure, style_accuracy_axes

    cfg = result["config"]
    tests = _tests(result["rows"])
    fig, axes = plt.subplots(1, len(tests), figsize=(6.5 * len(tests), 4.5), squeeze=False)
    colors = {"enq": "tab:blue", "bl": "tab:orange"}
    styles = {"uniform": "--", "disagreement": "-", "entropy": ":"}
    for ax, test in zip(axes[0], tests, strict=True):
        for m in cfg["methods"]:
            for s in cfg["selections"]:
                rows = [r for r in result["summary"] if r["method"] == m and r["select"] == s]
                if not rows:
                    continue
                n = np.array([r["n_queries"] for r in rows])
                mean = np.array([r[f"accuracy_on_{test}"] for r in rows])
                std = np.array([r[f"accuracy_on_{test}_std"] for r in rows])
                ax.plot(n, mean, color=colors[m], ls=styles[s], marker="o",
                        label=f"{m.upper()}-{s}")
                ax.fill_between(n, mean - std, mean + std, color=colors[m], alpha=0.08)
        ax.set_xscale("log")
        ax.minorticks_off()
        ax.set_xticks(cfg["counts"], [str(c) for c in cfg["counts"]])
        style_accuracy_axes(ax, f"test accuracy on held-out {test.upper()} pairs")
    fig.suptitle(f"active vs uniform queries: mean +/- std over {cfg['repeats']} repeats")
    save_figure(fig, path)

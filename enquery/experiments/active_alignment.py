"""The aligned part of the active-query experiment: pi_raw aligned with each repeat's reward
model at N_Q = ``align_queries`` (Table II's machinery and settings), on the reported scenes.

Each repeat's reward model is the one the accuracy curve measured at that N_Q (default recipe,
seed = repeat, trained on the first N_Q queries that repeat asked). Runs are stacked five to a
process; each task is a resumable cell (:mod:`enquery.runs.cells`), over a process pool or Ray.
"""

from __future__ import annotations

from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

import numpy as np

RUNS_PER_TASK = 5


def _task(name: str, method: str, repeats: list[int], chosen: list[list[int]],
          labels: list[list[float | None]], candidate_dir: str, cfg_dict: dict[str, Any],
          out: str) -> dict[str, Any]:
    from enquery import paths
    from enquery.active.rounds import RoundState, labelled_pairs
    from enquery.align.trainer import AlignConfig
    from enquery.configuration import from_dict
    from enquery.evaluate.config import EvaluateConfig
    from enquery.jobs.align import align_with_models
    from enquery.queries.dataset import read_queries
    from enquery.reward.train import RewardTrainConfig, train_reward_model

    reward = from_dict(RewardTrainConfig, cfg_dict["reward"])
    qset = read_queries(Path(candidate_dir))
    models = []
    for r, c, lab in zip(repeats, chosen, labels, strict=True):
        pairs = labelled_pairs(qset.pairs, qset.pool, RoundState(tuple(c), tuple(lab), 0))
        model = train_reward_model(pairs, replace(reward, seed=r))[0]
        models.append((f"{name}_r{r}", model, f"{len(c)} {name} queries, repeat {r}"))
    results = align_with_models(paths.RAW_POLICY, str(paths.RAW_BUFFER_DATASET), models,
                                [Path(out) / "policies" / m[0] for m in models],
                                from_dict(AlignConfig, cfg_dict["align"]),
                                EvaluateConfig(cfg_dict["eval_seed"], cfg_dict["eval_episodes"]),
                                command="enquery active-queries (see the card)", progress=False)
    return {"name": name, "runs": [
        {"repeat": r, "best_epoch": res.best_epoch, "evaluation": res.evaluation,
         "episode_min_human_distance": res.episode_min_human_distance}
        for r, res in zip(repeats, results, strict=True)]}


def _raw(cfg_dict: dict[str, Any]) -> dict[str, Any]:
    from enquery import paths
    from enquery.experiments.alignment_table import raw_task

    return {"name": "RAW", "runs": raw_task(str(paths.RAW_POLICY), cfg_dict)["runs"]}


def align_cells(out: Path, cfg: Any, cells: list[dict[str, Any]], candidate_dirs: dict[str, str],
                workers: int | None, ray_address: str | None = None) -> dict[str, Any]:
    """The aligned cells of ``cfg.align_cells`` at N_Q = ``cfg.align_queries``, and RAW."""
    from enquery.runs.cells import CellPlan

    n = cfg.align_queries
    plan = CellPlan(out, "active-queries")
    settings = {k: v for k, v in asdict(cfg).items() if k != "align_cells"}
    inputs = tuple(Path(d) for d in candidate_dirs.values())
    plan.add("align-RAW", settings, (), (asdict(cfg),))
    for cell in cfg.align_cells:
        method = cell.partition("-")[0]
        mine = sorted((c for c in cells if f"{c['method']}-{c['select']}" == cell),
                      key=lambda c: c["repeat"])
        for lo in range(0, len(mine), RUNS_PER_TASK):
            group = mine[lo:lo + RUNS_PER_TASK]
            plan.add(f"align-{cell}_r{group[0]['repeat']}-{group[-1]['repeat']}", settings,
                     inputs, (cell, method, [c["repeat"] for c in group],
                              [c["chosen"][:n] for c in group], [c["labels"][:n] for c in group],
                              candidate_dirs[method], asdict(cfg), str(out)))
    done = plan.run(_call, workers, ray_address, desc="aligned tasks")
    return summarise(done, [*cfg.align_cells, "RAW"], n)


def _call(task: str, *args: Any) -> dict[str, Any]:
    return _raw(*args) if task == "align-RAW" else _task(*args)


def summarise(results: list[dict[str, Any]], names: list[str], n: int) -> dict[str, Any]:
    """Mean over runs per cell; one-sided t-tests of per-episode min(d_h): each cell > RAW,
    and the first cell > each other."""
    from scipy import stats

    runs: dict[str, list[dict[str, Any]]] = {name: [] for name in names}
    for res in results:
        runs[res["name"]].extend(res["runs"])
    episodes = {k: np.concatenate([r["episode_min_human_distance"] for r in v])
                for k, v in runs.items() if v}
    rows = []
    for name in names:
        rs = runs[name]
        if not rs:
            continue
        per_run = [r["evaluation"]["min_human_distance"] for r in rs]
        row: dict[str, Any] = {
            "name": name if name == "RAW" else f"{name}-{n}", "runs": len(rs),
            "min_human_distance": float(np.mean(per_run)),
            "min_human_distance_run_std": float(np.std(per_run)),
            **{k: float(np.mean([r["evaluation"][k] for r in rs]))
               for k in ("success_rate", "collision_rate", "timeout_rate")}}
        if name != "RAW" and "RAW" in episodes:
            row["p_above_raw"] = float(stats.ttest_ind(episodes[name], episodes["RAW"],
                                                       alternative="greater").pvalue)
        if name not in (names[0], "RAW") and names[0] in episodes:
            row[f"p_{names[0]}_above"] = float(stats.ttest_ind(
                episodes[names[0]], episodes[name], alternative="greater").pvalue)
        rows.append(row)
    return {"queries": n, "rows": rows}

"""The aligned part of the active-query experiment: pi_raw aligned with each repeat's reward
model at N_Q = ``align_queries`` (Table II's machinery and settings), on the reported scenes.

Each repeat's reward model is the one the accuracy curve measured at that N_Q (default recipe,
seed = repeat, trained on the first N_Q queries that repeat asked). Runs are stacked five to a
process; each finished task is saved (keyed by its settings) so a killed run resumes.
"""

from __future__ import annotations

import json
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
    from enquery.configuration import from_dict
    from enquery.evaluate.config import EvaluateConfig
    from enquery.experiments.active_queries import ActiveExperimentConfig
    from enquery.jobs.align import align_with_models
    from enquery.queries.dataset import read_queries
    from enquery.reward.train import train_reward_model

    cfg = from_dict(ActiveExperimentConfig, cfg_dict)
    qset = read_queries(Path(candidate_dir))
    models = []
    for r, c, lab in zip(repeats, chosen, labels, strict=True):
        pairs = labelled_pairs(qset.pairs, qset.pool, RoundState(tuple(c), tuple(lab), 0))
        model = train_reward_model(pairs, replace(cfg.reward, seed=r))[0]
        models.append((f"{name}_r{r}", model, f"{len(c)} {name} queries, repeat {r}"))
    results = align_with_models(paths.RAW_POLICY, str(paths.RAW_BUFFER_DATASET), models,
                                [Path(out) / "policies" / m[0] for m in models], cfg.align,
                                EvaluateConfig(cfg.eval_seed, cfg.eval_episodes),
                                command="enquery active-queries (see the card)", progress=False)
    return {"name": name, "runs": [
        {"repeat": r, "best_epoch": res.best_epoch, "evaluation": res.evaluation,
         "episode_min_human_distance": res.episode_min_human_distance}
        for r, res in zip(repeats, results, strict=True)]}


def _raw(cfg_dict: dict[str, Any]) -> dict[str, Any]:
    from enquery import paths
    from enquery.experiments.alignment_table import _raw_task

    return {"name": "RAW", "runs": _raw_task(str(paths.RAW_POLICY), cfg_dict)["runs"]}


def align_cells(out: Path, cfg: Any, cells: list[dict[str, Any]], candidate_dirs: dict[str, str],
                workers: int | None) -> dict[str, Any]:
    from enquery.experiments.parallel import run_tasks

    n = cfg.align_queries
    folder = out / "align"
    folder.mkdir(exist_ok=True)
    key = json.dumps({k: v for k, v in asdict(cfg).items() if k != "align_cells"}, sort_keys=True)
    tasks: dict[Any, tuple[Any, ...]] = {}
    done: dict[str, dict[str, Any]] = {}

    def plan(task: str, args: tuple[Any, ...]) -> None:
        path = folder / f"{task}.json"
        if path.exists() and json.loads(path.read_text()).get("key") == key:
            done[task] = json.loads(path.read_text())
        else:
            tasks[task] = (task, *args)

    plan("RAW", (asdict(cfg),))
    for cell in cfg.align_cells:
        method = cell.partition("-")[0]
        mine = sorted((c for c in cells if f"{c['method']}-{c['select']}" == cell),
                      key=lambda c: c["repeat"])
        for lo in range(0, len(mine), RUNS_PER_TASK):
            group = mine[lo:lo + RUNS_PER_TASK]
            plan(f"{cell}_r{group[0]['repeat']}-{group[-1]['repeat']}", (
                cell, method, [c["repeat"] for c in group], [c["chosen"][:n] for c in group],
                [c["labels"][:n] for c in group], candidate_dirs[method], asdict(cfg), str(out)))

    from tqdm import tqdm

    for task, result in tqdm(run_tasks(_call, tasks, workers), total=len(tasks),
                             desc="aligned tasks", disable=not tasks):
        result["key"] = key
        tmp = folder / f"{task}.json.tmp"
        tmp.write_text(json.dumps(result) + "\n")
        tmp.replace(folder / f"{task}.json")
        done[str(task)] = result
    return summarise(list(done.values()), [*cfg.align_cells, "RAW"], n)


def _call(task: str, *args: Any) -> dict[str, Any]:
    return _raw(*args) if task == "RAW" else _task(*args)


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

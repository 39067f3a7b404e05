"""Paper Table II: EnQ-15, EnQ-60, BL-15, BL-60 and RAW on the same evaluation scenes.

Each configuration is aligned ``repeats`` times; repeat r draws its own N_Q preference pairs
from the published label dataset, trains a reward model on them, relabels pi_raw's buffer and
aligns. Runs are batched ``runs_per_task`` at a time in one process (stacked networks) and the
tasks spread over cores (or Ray); every finished task is saved at once, so a killed table
restarted with the same arguments only runs what is missing.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from enquery.align.trainer import AlignConfig

METHODS = {"EnQ": "enq_labels_oracle", "BL": "bl_labels_oracle"}


@dataclass(frozen=True)
class TableConfig:
    queries: tuple[int, ...] = (15, 60)
    repeats: int = 10
    runs_per_task: int = 5
    align: AlignConfig = field(default_factory=lambda: AlignConfig(
        epochs=4, updates_per_epoch=2_500, val_episodes=50))
    eval_seed: int = 2026
    eval_episodes: int = 100
    seed: int = 0

    def key(self) -> str:
        blob = json.dumps(asdict(self), sort_keys=True).encode()
        return hashlib.sha256(blob).hexdigest()[:10]


def configurations(cfg: TableConfig) -> list[tuple[str, int]]:
    return [(m, n) for m in METHODS for n in cfg.queries]


def sample_pairs(pairs: list[Any], n: int, seed: int, method: str, repeat: int) -> list[Any]:
    if n > len(pairs):
        raise ValueError(f"{method}: {n} queries asked, the label dataset holds {len(pairs)}")
    rng = np.random.default_rng([seed, repeat, n, sorted(METHODS).index(method)])
    return [pairs[i] for i in sorted(rng.choice(len(pairs), size=n, replace=False))]


def _task(method: str, n_queries: int, repeats: list[int], labels: str, raw_dir: str,
          buffer: str, cfg_dict: dict[str, Any], out: str) -> dict[str, Any]:
    """One process: train ``len(repeats)`` reward models, align that many runs together."""
    from enquery.agents.policy_io import load_policy
    from enquery.align.job import evaluate_and_save
    from enquery.align.relabel import load_buffer, relabel
    from enquery.align.trainer import align_policies
    from enquery.queries.dataset import read_labels
    from enquery.reward.train import RewardTrainConfig, train_reward_model

    cfg = TableConfig(**{**cfg_dict, "queries": tuple(cfg_dict["queries"]),
                         "align": AlignConfig(**cfg_dict["align"])})
    path, _, version = labels.partition("@")
    prefs = read_labels(Path(path), version or None)
    pairs = prefs.pairs()
    raw = load_policy(Path(raw_dir))
    arrays, _file, buffer_label = load_buffer(buffer)
    models = []
    for r in repeats:
        subset = sample_pairs(pairs, n_queries, cfg.seed, method, r)
        models.append(train_reward_model(subset, RewardTrainConfig(seed=cfg.seed * 1000 + r))[0])
    name = f"{method}-{n_queries}"
    buffer_k = relabel(arrays, models, cfg.align.lam, cfg.align.normalisation)
    runs, wall = align_policies(raw, buffer_k, cfg.align, progress=False, desc=name)
    rows = []
    for r, run, model in zip(repeats, runs, models, strict=True):
        meta = {"raw_policy": raw_dir, "buffer": buffer_label,
                "reward_model": f"trained on {n_queries} pairs of {prefs.version.root}@"
                                f"{prefs.version.name}, repeat {r}",
                "reward_model_meta": model.meta, "align": cfg.align.to_dict(), "wall_s": wall}
        evaluation, trajectories = evaluate_and_save(
            raw, run, Path(out) / "policies" / f"{name}_r{r}", meta, cfg.eval_seed,
            cfg.eval_episodes, command="enquery alignment-table (see the table card)")
        rows.append({"repeat": r, "best_epoch": run.best_epoch, "history": run.history,
                     "evaluation": evaluation,
                     "episode_min_human_distance": [round(t.min_human_distance, 4)
                                                    for t in trajectories],
                     "outcomes": [t.outcome for t in trajectories]})
    return {"method": method, "queries": n_queries, "labels": f"{prefs.version.root}@"
            f"{prefs.version.name}", "wall_s": wall, "runs": rows}


def _raw_task(raw_dir: str, cfg_dict: dict[str, Any]) -> dict[str, Any]:
    from enquery.agents.policy_io import load_policy
    from enquery.evaluate.runner import evaluate_policy

    raw = load_policy(Path(raw_dir))
    result, trajectories = evaluate_policy(raw.act, raw.env_config, cfg_dict["eval_seed"],
                                           cfg_dict["eval_episodes"])
    return {"method": "RAW", "queries": 0, "runs": [{
        "repeat": 0, "evaluation": {"seed": cfg_dict["eval_seed"], **result.to_dict()},
        "episode_min_human_distance": [round(t.min_human_distance, 4) for t in trajectories],
        "outcomes": [t.outcome for t in trajectories]}]}


def published_labels(datasets_root: Path) -> dict[str, str]:
    """The label dataset of each method among the published datasets."""
    return {m: str(datasets_root / name) for m, name in METHODS.items()}


def run_table(out: Path, cfg: TableConfig, raw_dir: Path, buffer: str, labels: dict[str, str],
              workers: int | None = None, ray_address: str | None = None,
              progress: bool = True, figures: bool = True) -> dict[str, Any]:
    from tqdm import tqdm

    from enquery.experiments.parallel import run_tasks

    cells = out / "cells" / cfg.key()
    cells.mkdir(parents=True, exist_ok=True)
    (cells / "config.json").write_text(json.dumps(asdict(cfg), indent=2, sort_keys=True) + "\n")
    cfg_dict = asdict(cfg)
    tasks: dict[Any, tuple[Any, ...]] = {}
    if not (cells / "RAW.json").exists():
        tasks["RAW"] = (str(raw_dir), cfg_dict)
    for method, n in configurations(cfg):
        for start in range(0, cfg.repeats, cfg.runs_per_task):
            repeats = list(range(start, min(start + cfg.runs_per_task, cfg.repeats)))
            key = f"{method}-{n}_r{repeats[0]}-{repeats[-1]}"
            if not (cells / f"{key}.json").exists():
                tasks[key] = (method, n, repeats, labels[method], str(raw_dir), buffer, cfg_dict,
                              str(out))
    bar = tqdm(total=len(tasks), desc="table tasks", disable=not progress)
    for done, result in run_tasks(_dispatch, {k: (k, *v) for k, v in tasks.items()}, workers,
                                  ray_address):
        key = str(done)
        tmp = cells / f".{key}.json.tmp"
        tmp.write_text(json.dumps(result) + "\n")
        tmp.replace(cells / f"{key}.json")
        bar.update(1)
    bar.close()
    table = summarise(cells, cfg)
    out.mkdir(parents=True, exist_ok=True)
    (out / "table.json").write_text(json.dumps(table, indent=2) + "\n")
    (out / "table.md").write_text(render_markdown(table) + "\n")
    if figures:
        from enquery.experiments.alignment_figures import write_figures

        write_figures(out, raw_dir, [f"{m}-{n}" for m, n in configurations(cfg)], cfg.eval_seed)
    return table


def _dispatch(key: str, *args: Any) -> dict[str, Any]:
    return _raw_task(*args) if key == "RAW" else _task(*args)


def _marks(p: float) -> str:
    return "***" if p <= 0.001 else "**" if p <= 0.01 else "*" if p <= 0.05 else "n.s."


def summarise(cells: Path, cfg: TableConfig) -> dict[str, Any]:
    """Means over runs of each configuration; one-sided Student's t-test of the per-episode
    min(d_h) of EnQ-15 (all runs pooled) being higher than each other configuration's."""
    from scipy import stats

    names = [f"{m}-{n}" for m, n in configurations(cfg)] + ["RAW"]
    runs: dict[str, list[dict[str, Any]]] = {n: [] for n in names}
    for file in sorted(cells.glob("*.json")):
        if file.name == "config.json":
            continue
        data = json.loads(file.read_text())
        name = "RAW" if data["method"] == "RAW" else f"{data['method']}-{data['queries']}"
        runs[name].extend(data["runs"])
    reference = f"EnQ-{min(cfg.queries)}"
    ref = np.concatenate([r["episode_min_human_distance"] for r in runs[reference]])
    rows = []
    for name in names:
        rs = sorted(runs[name], key=lambda r: r["repeat"])
        if not rs:
            continue
        dh = np.concatenate([r["episode_min_human_distance"] for r in rs])
        per_run = [r["evaluation"]["min_human_distance"] for r in rs]
        row: dict[str, Any] = {
            "name": name, "runs": len(rs),
            "min_human_distance": float(np.mean(per_run)),
            "min_human_distance_run_std": float(np.std(per_run)),
            **{k: float(np.mean([r["evaluation"][k] for r in rs]))
               for k in ("success_rate", "collision_rate", "timeout_rate", "path_length")},
            "best_epochs": [r.get("best_epoch") for r in rs],
        }
        if name != reference:
            t = stats.ttest_ind(ref, dh, alternative="greater")
            row["p_value"], row["significance"] = float(t.pvalue), _marks(float(t.pvalue))
        rows.append(row)
    return {"config": asdict(cfg), "reference": reference, "rows": rows}


def render_markdown(table: dict[str, Any]) -> str:
    lines = ["| | min(d_h) [m] | SR [%] | CR [%] | TR [%] | p | runs |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    for r in table["rows"]:
        p = f"{r['p_value']:.1e} {r['significance']}" if "p_value" in r else "-"
        lines.append(f"| {r['name']} | {r['min_human_distance']:.2f} "
                     f"(± {r['min_human_distance_run_std']:.2f}) | {100 * r['success_rate']:.1f} | "
                     f"{100 * r['collision_rate']:.1f} | {100 * r['timeout_rate']:.1f} | {p} | "
                     f"{r['runs']} |")
    return "\n".join(lines)

"""Which reward inputs learn a preference they were not told about, from 15 labels?

For each teacher, the published query pairs (``enq_queries``, ``bl_queries``) are labelled by
it; ``repeats`` draws of N_Q pairs train a reward model per recipe, scored on the remaining
pairs (held-out accuracy on strict labels). Also the share of draws whose labels pass the
alignment's evidence gate. Held-out pairs only, never the reported scenes.

    enquery reward-inputs --out runs/reward_inputs
"""

from __future__ import annotations

import json
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

import numpy as np

from enquery.configs.experiments import RewardInputsConfig
from enquery.fileio import atomic_write
from enquery.hashing import slug
from enquery.runs.cells import CellPlan


def _cell(name: str, method: str, teacher: str, cfg_dict: dict[str, Any]) -> dict[str, Any]:
    from enquery import paths
    from enquery.configuration import from_dict
    from enquery.experiments.preference_panel import QUERIES, label_pairs
    from enquery.reward.train import RewardTrainConfig, evaluate, train_reward_model

    cfg = from_dict(RewardInputsConfig, cfg_dict)
    known = {"features": RewardTrainConfig(single_features="off"),
             "features+single": RewardTrainConfig(single_features="select"),
             "human": RewardTrainConfig().human()}
    pairs = label_pairs(paths.DATASETS / QUERIES[method], teacher, 0)
    cell: dict[str, list[float]] = {r: [] for r in cfg.recipes}
    p_values: dict[str, list[float]] = {r: [] for r in cfg.recipes if r.startswith("features")}
    for r in range(cfg.repeats):
        idx = np.random.default_rng([r, 0x12]).permutation(len(pairs))
        train, test = [pairs[i] for i in idx[:cfg.queries]], [pairs[i] for i in idx[cfg.queries:]]
        for recipe in cfg.recipes:
            model = train_reward_model(train, replace(known[recipe], seed=r))[0]
            cell[recipe].append(evaluate(model, test)["accuracy"])
            if recipe in p_values:
                p_values[recipe].append(model.meta["evidence"]["p_value"])
    gate = {r: float(np.mean(np.array(v) <= cfg.gate)) for r, v in p_values.items()}
    return {"key": f"{method}/{teacher}",
            **{f"{k}_accuracy": float(np.nanmean(v)) for k, v in cell.items()},
            # "gate_pass": the first features recipe's (the key older records have).
            "gate_pass": next(iter(gate.values()), float("nan")),
            **{f"{r}_gate_pass": g for r, g in gate.items()},
            "raw": {**cell, **{f"p_value:{r}": v for r, v in p_values.items()}}}


def run(out: Path, cfg: RewardInputsConfig | None = None, workers: int | None = None,
        ray_address: str | None = None) -> dict[str, Any]:
    """One resumable cell per method x teacher; ``reward_inputs.json`` and ``.md`` in ``out``."""
    from enquery import paths
    from enquery.experiments.preference_panel import QUERIES

    cfg = cfg or RewardInputsConfig()
    plan = CellPlan(out, "reward-inputs", cfg)
    for method in QUERIES:
        for teacher in cfg.teachers:
            plan.add(f"{method}-{slug(teacher)}", {**asdict(cfg), "method": method, "teacher": teacher},
                     (paths.DATASETS / QUERIES[method],), (method, teacher, asdict(cfg)))
    results = {c.pop("key"): c for c in plan.run(_cell, workers, ray_address, desc="teachers")}
    atomic_write(plan.out / "reward_inputs.json", json.dumps(
        {"queries": cfg.queries, "repeats": cfg.repeats, "gate": cfg.gate, "results": results},
        indent=1) + "\n")
    gated = [r for r in cfg.recipes if r.startswith("features")]
    lines = ["| method / teacher | " + " | ".join(f"{r} accuracy" for r in cfg.recipes)
             + "".join(f" | {r} gate passed" for r in gated) + " |",
             "| --- |" + " --- |" * (len(cfg.recipes) + len(gated))]
    lines += [f"| {k} | " + " | ".join(f"{v[f'{r}_accuracy']:.2f}" for r in cfg.recipes)
              + "".join(f" | {v.get(f'{r}_gate_pass', v['gate_pass']):.2f}" for r in gated)
              + " |" for k, v in results.items()]
    atomic_write(plan.out / "reward_inputs.md", "\n".join(lines) + "\n")
    return results

"""Which reward inputs learn a preference they were not told about, from 15 labels?

For each teacher, the published query pairs (``enq_queries``, ``bl_queries``) are labelled by
it; ``repeats`` draws of N_Q pairs train a reward model per recipe, scored on the remaining
pairs (held-out accuracy on strict labels). Also the share of draws whose labels pass the
alignment's evidence gate. Held-out pairs only, never the reported scenes.

    python -m enquery.experiments.reward_inputs --out runs/reward_inputs
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

TEACHERS = ("oracle", "shorter-path", "smoother-path", "pass-left", "pass-right",
            "personal-space", "obstacle-clearance", "slow-near-human", "bpref-stoc", "random")


def run(out: Path, queries: int = 15, repeats: int = 6, gate: float = 0.2,
        recipes: tuple[str, ...] = ("features", "human")) -> dict[str, Any]:
    from enquery import paths
    from enquery.experiments.preference_panel import QUERIES, label_pairs
    from enquery.reward.train import RewardTrainConfig, evaluate, train_reward_model

    known = {"features": RewardTrainConfig(), "human": RewardTrainConfig().human()}
    chosen = {name: known[name] for name in recipes}
    results: dict[str, Any] = {}
    jobs = [(m, t) for m in QUERIES for t in TEACHERS]
    for method, teacher in tqdm(jobs, desc="teachers"):
        pairs = label_pairs(paths.DATASETS / QUERIES[method], teacher, 0)
        cell: dict[str, list[float]] = {name: [] for name in chosen}
        cell["p_value"] = []
        for r in range(repeats):
            rng = np.random.default_rng([r, 0x12])
            idx = rng.permutation(len(pairs))
            train, test = [pairs[i] for i in idx[:queries]], [pairs[i] for i in idx[queries:]]
            for name, cfg in chosen.items():
                model = train_reward_model(train, replace(cfg, seed=r))[0]
                cell[name].append(evaluate(model, test)["accuracy"])
                if name == "features":
                    cell["p_value"].append(model.meta["evidence"]["p_value"])
        results[f"{method}/{teacher}"] = {
            **{f"{k}_accuracy": float(np.nanmean(v)) for k, v in cell.items() if k != "p_value"},
            "gate_pass": float(np.mean(np.array(cell["p_value"]) <= gate)), "raw": cell}
    out.mkdir(parents=True, exist_ok=True)
    (out / "reward_inputs.json").write_text(json.dumps(
        {"queries": queries, "repeats": repeats, "gate": gate, "results": results}, indent=1) + "\n")
    lines = ["| method / teacher | " + " | ".join(f"{r} accuracy" for r in chosen)
             + " | gate passed |", "| --- |" + " --- |" * (len(chosen) + 1)]
    lines += [f"| {k} | " + " | ".join(f"{v[f'{r}_accuracy']:.2f}" for r in chosen)
              + f" | {v['gate_pass']:.2f} |" for k, v in results.items()]
    (out / "reward_inputs.md").write_text("\n".join(lines) + "\n")
    return results


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--queries", type=int, default=15)
    parser.add_argument("--repeats", type=int, default=6)
    parser.add_argument("--recipes", default="features,human",
                        help="comma-separated: features (the default), human (the previous one)")
    args = parser.parse_args()
    run(args.out, args.queries, args.repeats, recipes=tuple(args.recipes.split(",")))
    print((args.out / "reward_inputs.md").read_text())


if __name__ == "__main__":
    main()

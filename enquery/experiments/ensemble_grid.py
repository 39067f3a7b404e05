"""Paper figure "a1": ensemble action diversity and success rate over kappa and T.

One training run per kappa goes to the largest T and is measured at every smaller T on the way
(the members at step T of a longer run are exactly the members of a run of length T with the
same seed), so the grid costs one run per kappa. Runs go in parallel over a process pool.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import torch

from enquery.agents.ensemble.ensemble_td3 import EnsembleTD3
from enquery.agents.ensemble.gmdr import GMDRConfig
from enquery.agents.ensemble.train import EnsembleConfig, action_diversity, train_ensemble
from enquery.agents.policy_io import load_policy
from enquery.configs.experiments import GridConfig
from enquery.datasets.replay_buffer import load_transitions
from enquery.evaluate.runner import evaluate_policy
from enquery.fileio import atomic_write
from enquery.jobs.train_ensemble import diversity_states
from enquery.runs.cells import CellPlan


def _grid_cell(name: str, raw_dir: str, buffer_path: str, kappa: float, steps: list[int], seed: int,
               eval_seed: int, eval_episodes: int) -> dict[str, Any]:
    raw = load_policy(Path(raw_dir))
    buffer = load_transitions(buffer_path)
    states = diversity_states(buffer, 1000, seed)
    rows: list[dict[str, Any]] = []

    def measure(step: int, ens: EnsembleTD3) -> None:
        if step not in steps:
            return
        acts = ens.act(torch.as_tensor(states).expand(ens.members, -1, -1)).numpy()
        rates = []
        for i in range(ens.members):
            member = load_policy(Path(raw_dir))
            member.model.policy.load_state_dict(ens.member_state(i))
            result, _ = evaluate_policy(member.act, member.env_config, eval_seed, eval_episodes)
            rates.append(result.success_rate)
        rows.append({"kappa": kappa, "steps": step, "diversity": action_diversity(acts),
                     "success_rate": float(np.mean(rates)), "member_success": rates})

    train_ensemble(raw, buffer, EnsembleConfig(steps=max(steps), seed=seed),
                   GMDRConfig(kappa=kappa), progress=False, on_step=measure)
    return {"rows": rows}


def run_grid(raw_dir: Path, buffer_path: Path, out: Path, cfg: GridConfig | None = None,
             workers: int | None = None, ray_address: str | None = None) -> dict[str, Any]:
    """One resumable cell per kappa (key: settings and the content of pi_raw and its buffer),
    each member evaluated on the validation scenes of ``cfg.val_seed``."""
    cfg = cfg or GridConfig()
    kappas, steps, seed = list(cfg.kappas), sorted(cfg.steps), cfg.seed
    plan = CellPlan(out, "ensemble-grid", cfg)
    for k in kappas:
        # The cell key of earlier runs (same names), so their finished cells are reused.
        settings = {"kappa": k, "steps": steps, "seed": seed, "eval_seed": cfg.val_seed,
                    "eval_episodes": cfg.val_episodes}
        plan.add(f"kappa_{k:g}", settings, (raw_dir, buffer_path),
                 (str(raw_dir), str(buffer_path), k, steps, seed, cfg.val_seed, cfg.val_episodes))
    rows = [row for cell in plan.run(_grid_cell, workers, ray_address, desc="kappa runs")
            for row in cell["rows"]]
    result = {"kappas": kappas, "steps": steps, "seed": seed, "val_seed": cfg.val_seed,
              "val_episodes": cfg.val_episodes, "rows": rows}
    atomic_write(plan.out / "grid.json", json.dumps(result, indent=2) + "\n")
    plot_grid(result, plan.out)
    return result


def plot_grid(result: dict[str, Any], out: Path) -> None:

    import matplotlib.pyplot as plt

    kappas, steps = result["kappas"], result["steps"]
    for key, label in (("diversity", "action diversity"), ("success_rate", "mean success rate")):
        grid = np.full((len(steps), len(kappas)), np.nan)
        for row in result["rows"]:
            grid[steps.index(row["steps"]), kappas.index(row["kappa"])] = row[key]
        fig, ax = plt.subplots(figsize=(1.3 * len(kappas) + 2, 1.1 * len(steps) + 1.5))
        image = ax.imshow(grid, cmap="viridis", aspect="auto", origin="lower")
        for (r, c), v in np.ndenumerate(grid):
            ax.text(c, r, f"{v:.2f}", ha="center", va="center", color="w" if v < np.nanmean(grid) else "k")
        ax.set_xticks(range(len(kappas)), [str(k) for k in kappas])
        ax.set_yticks(range(len(steps)), [f"{s // 1000}k" for s in steps])
        ax.set_xlabel("kappa")
        ax.set_ylabel("training steps T")
        ax.set_title(label)
        fig.colorbar(image, ax=ax)
        fig.tight_layout()
        fig.savefig(out / f"grid_{key}.png", dpi=110)
        plt.close(fig)

"""Paper figure "b2": reward-model test accuracy against the number of queries, EnQ vs BL.

Each method's labelled queries are split once into a test half and a training half. For every
N_Q and repeat, N_Q queries are drawn from the training half, a reward model is trained on
them (the given recipe: the library's default, or the paper's literal one) and tested on its own
test half (native) and on the other method's (cross); its diagnostics (speed effect, Spearman
with d_h) are measured on pi_raw's replay-buffer states. Each reward model is a resumable cell
(:mod:`enquery.runs.cells`): over a process pool or Ray.
"""

from __future__ import annotations

import functools
import json
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

import numpy as np

from enquery import paths
from enquery.configs.experiments import EfficiencyConfig
from enquery.configuration import from_dict
from enquery.errors import InvalidInputError
from enquery.fileio import atomic_write
from enquery.queries.dataset import read_labels
from enquery.reward.train import LabelledPair, RewardTrainConfig, evaluate, train_reward_model
from enquery.runs.cells import CellPlan

Split = dict[str, tuple[list[LabelledPair], list[LabelledPair]]]  # method -> (train, test)


def split_labels(labels: dict[str, str], seed: int) -> Split:
    """Each method's labelled pairs split once, by ``seed``, into a training and a test half."""
    out = {}
    for method, path in labels.items():
        pairs = read_labels(Path(path)).pairs()
        order = np.random.default_rng([seed, 0xEF]).permutation(len(pairs))
        half = len(pairs) // 2
        out[method] = ([pairs[i] for i in order[half:]], [pairs[i] for i in order[:half]])
    return out


@functools.lru_cache(maxsize=2)
def _worker_data(labels_json: str, seed: int) -> tuple[Split, dict[str, Any]]:
    """A worker process's split and diagnostic states, read once per process."""
    from enquery.jobs.reward import diagnostic_states

    data = split_labels(json.loads(labels_json), seed)
    obs_dim = next(iter(data.values()))[0][0][0].observations.shape[1]
    obs, act, d_h, source = diagnostic_states(None, obs_dim, seed, [
        t for p in next(iter(data.values()))[1] for t in p[:2]])
    return data, {"obs": obs, "act": act, "d_h": d_h, "source": source}


def _cell(name: str, labels_json: str, seed: int, reward: dict[str, Any], method: str,
          n_queries: int, repeat: int) -> dict[str, Any]:
    from enquery.reward.diagnostics import diagnose

    data, states = _worker_data(labels_json, seed)
    train_pool, _ = data[method]
    rng = np.random.default_rng([seed, repeat, n_queries, 0 if method == "enq" else 1])
    chosen = [train_pool[i] for i in rng.choice(len(train_pool), n_queries, replace=False)]
    cfg = replace(from_dict(RewardTrainConfig, reward), seed=repeat)
    model, _ = train_reward_model(chosen, cfg)
    row: dict[str, Any] = {"method": method, "n_queries": n_queries, "repeat": repeat}
    for other, (_, test) in data.items():
        row[f"accuracy_on_{other}"] = evaluate(model, test)["accuracy"]
    diag = diagnose(model, states["obs"], states["act"], states["d_h"], states["source"])
    row.update(spearman_human_distance=diag.spearman_human_distance,
               speed_effect=diag.speed_effect)
    return row


def run_query_efficiency(labels: dict[str, str], out: Path, cfg: EfficiencyConfig | None = None,
                         workers: int | None = None,
                         ray_address: str | None = None) -> dict[str, Any]:
    """Each method's reward models at every N_Q of ``cfg.counts``, tested on its own held-out
    pairs and on the other method's; one resumable cell per reward model."""
    cfg = cfg or EfficiencyConfig()
    counts, repeats, seed = list(cfg.counts), cfg.repeats, cfg.seed
    data = split_labels(labels, seed)  # bad label datasets are refused before any work
    for m, (train_pool, _) in data.items():
        if max(counts) > len(train_pool):
            raise InvalidInputError(f"{labels[m]}: {len(train_pool)} training pairs, fewer than "
                                    f"N_Q = {max(counts)}")
    plan = CellPlan(out, "query-efficiency", cfg)
    reward = asdict(cfg.reward)
    labels_json = json.dumps({m: str(Path(v).resolve()) for m, v in labels.items()},
                             sort_keys=True)
    inputs = tuple(Path(v) for v in labels.values())
    for m in labels:
        for n in counts:
            for r in range(repeats):
                plan.add(f"{m}_n{n}_r{r}", {"method": m, "n_queries": n, "repeat": r,
                                            "seed": seed, "reward": reward,
                                            "methods": sorted(labels)},
                         inputs, (labels_json, seed, reward, m, n, r))
    rows = plan.run(_cell, workers, ray_address, desc="reward models")
    result = {"labels": {m: paths.shown(Path(v)) for m, v in labels.items()}, "counts": counts,
              "repeats": repeats, "seed": seed, "reward": reward,
              "test_sizes": {m: len(t) for m, (_, t) in data.items()},
              "train_pool_sizes": {m: len(p) for m, (p, _) in data.items()}, "rows": rows,
              "summary": summarise(rows, list(labels), counts)}
    atomic_write(plan.out / "query_efficiency.json", json.dumps(result, indent=2) + "\n")
    plot(result, plan.out / "query_efficiency.png")
    return result


def summarise(rows: list[dict[str, Any]], methods: list[str], counts: list[int]) -> list[dict]:
    out = []
    for m in methods:
        for test in methods:
            for n in counts:
                acc = [r[f"accuracy_on_{test}"] for r in rows
                       if r["method"] == m and r["n_queries"] == n]
                mine = [r for r in rows if r["method"] == m and r["n_queries"] == n]
                out.append({"method": m, "test": test, "n_queries": n,
                            "mean": float(np.nanmean(acc)), "std": float(np.nanstd(acc)),
                            "spearman_human_distance": float(np.mean(
                                [r.get("spearman_human_distance", np.nan) for r in mine])),
                            "speed_effect": float(np.mean(
                                [r.get("speed_effect", np.nan) for r in mine]))})
    return out


def plot(result: dict[str, Any], path: Path) -> None:

    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.5))
    styles = {("enq", "enq"): ("tab:blue", "-"), ("enq", "bl"): ("tab:blue", "--"),
              ("bl", "bl"): ("tab:orange", "-"), ("bl", "enq"): ("tab:orange", "--")}
    for (m, t), (color, ls) in styles.items():
        rows = [r for r in result["summary"] if r["method"] == m and r["test"] == t]
        if not rows:
            continue
        n = np.array([r["n_queries"] for r in rows])
        mean = np.array([r["mean"] for r in rows])
        std = np.array([r["std"] for r in rows])
        name = f"{m.upper()} on D_{'ens' if t == 'enq' else 'seg'}"
        ax.plot(n, mean, color=color, ls=ls, marker="o", label=name)
        ax.fill_between(n, mean - std, mean + std, color=color, alpha=0.12)
    style_accuracy_axes(ax, "reward-model test accuracy")
    ax.set_title(f"mean +/- std over {result['repeats']} query samples")
    save_figure(fig, path)


def style_accuracy_axes(ax: Any, ylabel: str) -> None:
    """Accuracy-vs-N_Q axes: labels, the chance line, grid and legend."""
    ax.set_xlabel("number of queries N_Q")
    ax.set_ylabel(ylabel)
    ax.axhline(0.5, color="0.6", lw=0.8)
    ax.grid(alpha=0.3)
    ax.legend()


def save_figure(fig: Any, path: Path) -> None:
    import matplotlib.pyplot as plt

    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)

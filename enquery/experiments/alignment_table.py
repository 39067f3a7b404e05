"""Paper Table II: EnQ-15, EnQ-60, BL-15, BL-60 and RAW on the same evaluation scenes.

Each configuration is aligned ``repeats`` times; repeat r draws its own N_Q preference pairs
from the published label dataset, trains a reward model on them, relabels pi_raw's buffer and
aligns. Runs are batched ``runs_per_task`` at a time in one process (stacked networks) and the
tasks spread over cores (or Ray); every finished task is recorded at once (as a resumable
stage: its key covers the table config and the content of the policy, buffer and labels it
reads), so a killed table restarted with the same inputs only runs what is missing, and a
change of any input reruns exactly the cells it touches.
"""

from __future__ import annotations

import json
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

import numpy as np

from enquery import paths
from enquery.configs.experiments import TableConfig
from enquery.configuration import from_dict, key_settings
from enquery.errors import InvalidInputError

METHODS = {"EnQ": "enq_labels_oracle", "BL": "bl_labels_oracle"}


def configurations(cfg: TableConfig) -> list[tuple[str, int]]:
    return [(m, n) for m in cfg.methods for n in cfg.queries]


def row_name(method: str, n: int, control: bool = False) -> str:
    return f"{method}-{n}" + (" random labels" if control else "")


def coin_flips(pairs: list[Any], seed: int, method: str, repeat: int) -> list[Any]:
    """The same pairs with labels from a fair coin (the control)."""
    rng = np.random.default_rng([seed, repeat, 0xC01, sorted(METHODS).index(method)])
    return [(a, b, float(rng.random() < 0.5)) for a, b, _ in pairs]


def sample_pairs(pairs: list[Any], n: int, seed: int, method: str, repeat: int) -> list[Any]:
    if n > len(pairs):
        raise InvalidInputError(f"{method}: {n} queries asked, the label dataset holds {len(pairs)}")
    rng = np.random.default_rng([seed, repeat, n, sorted(METHODS).index(method)])
    return [pairs[i] for i in sorted(rng.choice(len(pairs), size=n, replace=False))]


def _task(method: str, n_queries: int, repeats: list[int], labels: str, raw_dir: str,
          buffer: str, cfg_dict: dict[str, Any], out: str, control: bool = False,
          command: str = "") -> dict[str, Any]:
    """One process: train ``len(repeats)`` reward models, align that many runs together."""
    from enquery.datasets.versions import parse_ref
    from enquery.evaluate.config import EvaluateConfig
    from enquery.jobs.align import align_with_models
    from enquery.queries.dataset import read_labels
    from enquery.reward.train import train_reward_model

    cfg = from_dict(TableConfig, cfg_dict)
    prefs = read_labels(*parse_ref(labels))
    pairs = prefs.pairs()
    label_ref = f"{paths.shown(prefs.version.root)}@{prefs.version.name}"
    name = f"{method}-{n_queries}" + ("-random" if control else "")
    models = []
    for r in repeats:
        subset = sample_pairs(pairs, n_queries, cfg.seed, method, r)
        if control:
            subset = coin_flips(subset, cfg.seed, method, r)
        trained_on = {"dataset": paths.shown(prefs.version.root), "version": prefs.version.name,
                      "content_hash": prefs.version.content_hash,
                      "subset": f"{n_queries} pairs, repeat {r}" + (", coin-flip labels"
                                                                    if control else "")}
        model = train_reward_model(subset, replace(cfg.reward, seed=cfg.seed * 1000 + r),
                                   meta={"trained_on": trained_on})[0]
        models.append((f"{name}_r{r}", model,
                       f"a reward model trained on {n_queries} pairs of {label_ref}, repeat {r}"))
    from enquery.teachers.simulated import make_teacher

    results = align_with_models(Path(raw_dir), buffer, models,
                                [Path(out) / "policies" / m[0] for m in models], cfg.align,
                                EvaluateConfig(cfg.eval_seed, cfg.eval_episodes),
                                command=(f"{command}   # this policy: {name}_r<repeat>" if command
                                         else "enquery alignment-table (see the table card)"),
                                progress=False, judges={"oracle": make_teacher("oracle")})
    rows = [{"repeat": r, "best_epoch": res.best_epoch, "alpha": res.alpha, "history": res.history,
             **({"lam": res.lam} if res.lam is not None else {}),
             "evaluation": res.evaluation, "shipped_raw": res.shipped_raw,
             "win_rate": res.win_rates["oracle"]["rate"],
             "episode_min_human_distance": res.episode_min_human_distance,
             "outcomes": res.outcomes} for r, res in zip(repeats, results, strict=True)]
    from enquery.agents.ensemble.ensemble_td3 import resolve_precision

    # The arithmetic the runs trained in ("auto" follows the CPU): cells from machines with
    # and without bf16 hardware differ by it, so it is recorded beside the figures.
    return {"method": method, "queries": n_queries, "labels": label_ref, "control": control,
            "wall_s": results[0].wall_s, "precision_used": resolve_precision(cfg.align.precision),
            "runs": rows}


def raw_task(raw_dir: str, cfg_dict: dict[str, Any]) -> dict[str, Any]:
    """RAW on the reported scenes of ``cfg_dict`` (its ``eval_seed``, ``eval_episodes``): the
    row every aligned row is compared with."""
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


def _label_inputs(spec: str, most: int) -> tuple[Path, ...]:
    """The folders a method's cells depend on; its labels must hold ``most`` pairs."""
    from enquery.datasets.versions import parse_ref
    from enquery.queries.dataset import read_labels

    prefs = read_labels(*parse_ref(spec))
    if len(prefs.preferences) < most:
        raise InvalidInputError(f"{prefs.version.path}: {len(prefs.preferences)} labels, the "
                                f"table asks for N_Q = {most}")
    return (prefs.version.path, prefs.queries.version.path, prefs.queries.pool_version.path)


def run_table(out: Path, cfg: TableConfig, raw_dir: Path, buffer: str, labels: dict[str, str],
              workers: int | None = None, ray_address: str | None = None,
              progress: bool = True, figures: bool = True, command: str = "") -> dict[str, Any]:
    from enquery.datasets.replay_buffer import resolve_buffer
    from enquery.runs.cells import CellPlan

    unknown = sorted(set(cfg.methods) - set(METHODS))
    if unknown:
        raise InvalidInputError(f"table methods {unknown} unknown; choose from {sorted(METHODS)}")
    label_inputs = {m: _label_inputs(labels[m], max((*cfg.queries, *cfg.controls)))
                    for m in cfg.methods}
    buffer_file = resolve_buffer(buffer)[0]
    plan = CellPlan(out, "alignment-table", cfg)
    out = plan.out
    cfg_dict = asdict(cfg)
    plan.add("RAW", {"eval_seed": cfg.eval_seed, "eval_episodes": cfg.eval_episodes}, (raw_dir,),
             (str(raw_dir), cfg_dict))
    # Which other rows the table has does not change a cell (``dropped``: cells recorded while
    # the method and N_Q lists were part of the key count too).
    settings = {k: v for k, v in key_settings(cfg).items()
                if k not in ("runs_per_task", "repeats", "controls", "methods", "queries")}
    cells = [(m, n, False) for m, n in configurations(cfg)]
    cells += [(m, n, True) for m in cfg.methods for n in cfg.controls]
    for method, n, control in cells:
        for start in range(0, cfg.repeats, cfg.runs_per_task):
            repeats = list(range(start, min(start + cfg.runs_per_task, cfg.repeats)))
            name = f"{method}-{n}{'-random' if control else ''}_r{repeats[0]}-{repeats[-1]}"
            plan.add(name, {**settings, "method": method, "n": n, "repeats": repeats,
                            **({"control": True} if control else {})},
                     (raw_dir, buffer_file, *label_inputs[method]),
                     (method, n, repeats, labels[method], str(raw_dir), buffer, cfg_dict,
                      str(out), control, command), dropped=("methods", "queries"))
    finished = plan.run(_dispatch, workers, ray_address, progress, desc="table tasks")
    table = summarise(finished, cfg)
    (out / "table.json").write_text(json.dumps(table, indent=2) + "\n")
    (out / "table.md").write_text(render_markdown(table) + "\n")
    if figures:
        from enquery.experiments.alignment_figures import write_figures

        write_figures(out, raw_dir, [f"{m}-{n}" for m, n in configurations(cfg)], cfg.eval_seed)
    return table


def _dispatch(key: str, *args: Any) -> dict[str, Any]:
    return raw_task(*args) if key == "RAW" else _task(*args)


def _marks(p: float) -> str:
    return "***" if p <= 0.001 else "**" if p <= 0.01 else "*" if p <= 0.05 else "n.s."


def summarise(cells: list[dict[str, Any]], cfg: TableConfig) -> dict[str, Any]:
    """Means over runs of each configuration; one-sided Student's t-test of the per-episode
    min(d_h) of EnQ-15 (all runs pooled) being higher than each other configuration's."""
    from scipy import stats

    names = ([row_name(m, n) for m, n in configurations(cfg)]
             + [row_name(m, n, True) for m in cfg.methods for n in cfg.controls] + ["RAW"])
    runs: dict[str, list[dict[str, Any]]] = {n: [] for n in names}
    for data in cells:
        name = ("RAW" if data["method"] == "RAW"
                else row_name(data["method"], data["queries"], data.get("control", False)))
        runs.setdefault(name, []).extend(data["runs"])
    reference = f"{cfg.methods[0]}-{min(cfg.queries)}"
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
            "shipped_raw": sum(1 for r in rs if r.get("shipped_raw")),
        }
        wins = [r["win_rate"] for r in rs if r.get("win_rate") is not None]
        if wins:  # the oracle's verdict against RAW on the same scenes
            row["win_rate"] = float(np.mean(wins))
        if name != reference:
            t = stats.ttest_ind(ref, dh, alternative="greater")
            row["p_value"], row["significance"] = float(t.pvalue), _marks(float(t.pvalue))
        rows.append(row)
    return {"config": asdict(cfg), "reference": reference, "rows": rows}


def render_markdown(table: dict[str, Any]) -> str:
    lines = ["| | min(d_h) [m] | SR [%] | CR [%] | TR [%] | p | runs | oracle's win vs RAW |",
             "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in table["rows"]:
        p = f"{r['p_value']:.1e} {r['significance']}" if "p_value" in r else "-"
        win = f"{r['win_rate']:.2f}" if "win_rate" in r else "-"
        lines.append(markdown_row(r, p) + f" {win} |")
    return "\n".join(lines)


def markdown_row(r: dict[str, Any], p: str) -> str:
    """One aligned configuration: min(d_h) (± over runs), SR, CR, TR, a p-value text, runs."""
    return (f"| {r['name']} | {r['min_human_distance']:.2f} "
            f"(± {r['min_human_distance_run_std']:.2f}) | {100 * r['success_rate']:.1f} | "
            f"{100 * r['collision_rate']:.1f} | {100 * r['timeout_rate']:.1f} | {p} | "
            f"{r['runs']} |")

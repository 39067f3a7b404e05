"""A yardstick of many preferences: align EnQ-N and BL-N to every teacher of a panel, beside a
control whose labels carry no preference, and judge every aligned policy by every teacher.

For each teacher the published query datasets (``enq_queries``, ``bl_queries``) are labelled
anew by that teacher (in memory); repeat r draws its own N_Q labelled pairs, trains a reward
model with the default recipe and aligns pi_raw with it (``runs_per_task`` stacked runs in one
process, tasks over cores or Ray). Every aligned policy is evaluated on the same reported
scenes as RAW and its win rate against RAW is measured under every panel teacher, so the
control's row gives, teacher by teacher, what the recipe does with no preference at all.
Cells are recorded as resumable stages like Table II's.
"""

from __future__ import annotations

import json
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

import numpy as np

from enquery.configuration import from_dict, key_settings
from enquery.errors import InvalidInputError
from enquery.experiments.panel_config import CONTROL, PANEL, QUERIES, PanelConfig
from enquery.hashing import slug

__all__ = ["CONTROL", "PANEL", "QUERIES", "PanelConfig", "label_pairs", "run_panel"]

def label_pairs(queries_dir: Path, teacher: str, seed: int) -> list[Any]:
    """Every pair of the query dataset, labelled by ``teacher`` (skipped pairs dropped)."""
    from enquery.queries.dataset import read_queries
    from enquery.teachers.simulated import make_teacher

    queries = read_queries(queries_dir)
    judge = make_teacher(teacher)
    rng = np.random.default_rng([seed, 0x1A, sum(map(ord, teacher))])
    out = []
    for p in queries.pairs:
        a, b = queries.segment(p.a), queries.segment(p.b)
        label = judge(a, b, rng)
        if label is not None:
            out.append((a, b, label))
    return out


def draw(pairs: list[Any], cfg: PanelConfig, rng: np.random.Generator) -> list[int]:
    """The indices of the N_Q labelled pairs a repeat learns from, by ``cfg.design``."""
    if cfg.design == "uniform":
        return sorted(int(i) for i in rng.choice(len(pairs), cfg.queries, replace=False))
    from enquery.active.design import d_optimal
    from enquery.reward.model import RewardNet, RewardNetConfig

    candidates = rng.choice(len(pairs), min(cfg.design_candidates, len(pairs)), replace=False)
    net = RewardNet(RewardNetConfig(obs_dim=pairs[0][0].observations.shape[1], inputs="features",
                                    path_feature=cfg.reward.path_feature,
                                    clearance_radius=cfg.reward.clearance_radius))
    differences = np.stack([net.feature_sum(pairs[i][0]) - net.feature_sum(pairs[i][1])
                            for i in candidates])
    return sorted(int(candidates[k]) for k in d_optimal(differences, cfg.queries))


def _task(teacher: str, method: str, repeats: list[int], queries_dir: str, raw_dir: str,
          buffer: str, cfg_dict: dict[str, Any], out: str) -> dict[str, Any]:
    from enquery.evaluate.config import EvaluateConfig
    from enquery.jobs.align import align_with_models
    from enquery.reward.train import train_reward_model
    from enquery.teachers.simulated import make_teacher

    cfg = from_dict(PanelConfig, cfg_dict)
    pairs = label_pairs(Path(queries_dir), teacher, cfg.seed)
    if len(pairs) < cfg.queries:
        raise InvalidInputError(f"{teacher} labelled {len(pairs)} pairs of {queries_dir}; "
                                f"N_Q = {cfg.queries} asked")
    models = []
    for r in repeats:
        rng = np.random.default_rng([cfg.seed, r, cfg.queries, sorted(QUERIES).index(method)])
        subset = [pairs[i] for i in draw(pairs, cfg, rng)]
        model = train_reward_model(subset, replace(cfg.reward, seed=cfg.seed * 1000 + r))[0]
        models.append((f"{slug(teacher)}_{method}_r{r}", model,
                       f"{cfg.queries} pairs of {queries_dir} labelled by {teacher}, repeat {r}"))
    judges = {t: make_teacher(t) for t in cfg.judging()}
    results = align_with_models(Path(raw_dir), buffer, models,
                                [Path(out) / "policies" / m[0] for m in models], cfg.align,
                                EvaluateConfig(cfg.eval_seed, cfg.eval_episodes),
                                command="enquery preference-panel (see the card)",
                                progress=False, judges=judges)
    rows = [{"repeat": r, "best_epoch": res.best_epoch, "alpha": res.alpha,
             "shipped_raw": res.shipped_raw, **({"lam": res.lam} if res.lam is not None else {}),
             "evidence": m[1].meta.get("evidence"), "evaluation": res.evaluation,
             "win_rates": {k: v["rate"] for k, v in res.win_rates.items()},
             "predicted_win": res.predicted_win}
            for r, res, m in zip(repeats, results, models, strict=True)]
    from enquery.agents.ensemble.ensemble_td3 import resolve_precision

    # The arithmetic the runs trained in ("auto" follows the CPU), beside the figures.
    return {"teacher": teacher, "method": method, "wall_s": results[0].wall_s,
            "precision_used": resolve_precision(cfg.align.precision), "runs": rows}


def _raw_task(raw_dir: str, cfg_dict: dict[str, Any]) -> dict[str, Any]:
    from enquery.agents.policy_io import load_policy
    from enquery.evaluate.runner import evaluate_policy

    raw = load_policy(Path(raw_dir))
    result, _ = evaluate_policy(raw.act, raw.env_config, cfg_dict["eval_seed"],
                                cfg_dict["eval_episodes"])
    return {"teacher": "RAW", "evaluation": result.to_dict()}


def _dispatch(key: str, *args: Any) -> dict[str, Any]:
    return _raw_task(*args) if key == "RAW" else _task(*args)


def run_panel(out: Path, cfg: PanelConfig, raw_dir: Path, buffer: str, datasets_root: Path,
              workers: int | None = None, ray_address: str | None = None,
              progress: bool = True, summary_only: bool = False) -> dict[str, Any]:
    """Run the panel's missing cells and write panel.json / panel.md; ``summary_only``
    summarises the cells finished so far without running any."""
    from enquery.datasets.replay_buffer import resolve_buffer
    from enquery.datasets.versions import open_version
    from enquery.experiments.preference_summary import render_markdown, summarise
    from enquery.runs.cells import CellPlan

    queries = {m: datasets_root / QUERIES[m] for m in cfg.methods}
    inputs = {m: open_version(q).path for m, q in queries.items()}
    buffer_file = resolve_buffer(buffer)[0]
    plan = CellPlan(out, "preference-panel", cfg)
    cfg_dict = asdict(cfg)
    plan.add("RAW", {"eval_seed": cfg.eval_seed, "eval_episodes": cfg.eval_episodes}, (raw_dir,),
             (str(raw_dir), cfg_dict))
    # A cell's result does not depend on which other teachers and methods the panel runs, so a
    # sitting of some of them finds the cells of another; cells recorded while the method list
    # was part of the key count too (``dropped``).
    settings = {k: v for k, v in key_settings(cfg).items() if k not in ("runs_per_task", "repeats",
                                                                "teachers", "control", "methods")}
    for teacher in cfg.labelled():
        for method in cfg.methods:
            for start in range(0, cfg.repeats, cfg.runs_per_task):
                repeats = list(range(start, min(start + cfg.runs_per_task, cfg.repeats)))
                plan.add(f"{slug(teacher)}_{method}_r{repeats[0]}-{repeats[-1]}",
                         {**settings, "judges": list(cfg.judging()), "teacher": teacher,
                          "method": method, "repeats": repeats},
                         (raw_dir, buffer_file, inputs[method]),
                         (teacher, method, repeats, str(queries[method]), str(raw_dir), buffer,
                          cfg_dict, str(plan.out)), dropped=("methods",))
    cells = (plan.finished() if summary_only
             else plan.run(_dispatch, workers, ray_address, progress, desc="panel tasks"))
    out = plan.out
    if not any(c["teacher"] == "RAW" for c in cells):
        raise InvalidInputError(f"{out / 'cells'}: no finished RAW cell for this config, so "
                                "there is nothing to summarise; run the panel without "
                                "--summary-only first (or copy its cells there)")
    missing = plan.missing() if summary_only else []
    if missing:
        # A cell is found only under the settings that made it, the judges among them (an
        # empty --judges means the labelling teachers, so another --teachers list changes it).
        from enquery.jobs.align import warn

        warn(f"warning: {len(missing)} of {len(plan.stages)} cells of this config are not in "
             f"{out / 'cells'} and left out of the summary: {', '.join(missing[:6])}"
             f"{' ...' if len(missing) > 6 else ''}; cells recorded under other settings "
             "(--judges included) are not found")
    summary = summarise(cells, cfg)
    (out / "panel.json").write_text(json.dumps(summary, indent=2) + "\n")
    (out / "panel.md").write_text(render_markdown(summary) + "\n")
    return summary

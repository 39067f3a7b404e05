"""The pipeline's stage bodies: each calls one job and returns a JSON summary."""

from __future__ import annotations

import json
import shutil
import sys
from collections.abc import Callable, Hashable
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

import numpy as np

from enquery.datasets.versions import parse_ref
from enquery.errors import InvalidInputError
from enquery.fileio import atomic_write
from enquery.pipeline.config import POLICY_PREFIX, PipelineConfig

COMMAND = "enquery pipeline"


def label_inputs(run_dir: Path, spec: str) -> Callable[[], tuple[Path, ...]]:
    """What a label dataset's reader reads: its version and the query and pool versions it
    refers to (resolved when called: the datasets may not exist yet)."""

    def inputs() -> tuple[Path, ...]:
        from enquery.queries.dataset import read_labels

        path, version = parse_ref(spec)
        if not path.exists():
            return (path,)
        prefs = read_labels(path, version)
        return (prefs.version.path, prefs.queries.version.path, prefs.queries.pool_version.path)

    return inputs


def train_raw(out: Path, cfg: PipelineConfig) -> dict[str, Any]:
    from enquery.jobs.train_raw import train_raw as job

    job(out, cfg.raw, resume=True, command=f"{COMMAND} --from-scratch")
    return {"policy": "models/pi_raw/policy"}


def train_ensemble(raw_dir: Path, buffer: Path, out: Path, cfg: PipelineConfig) -> dict[str, Any]:
    from enquery.jobs.train_ensemble import run_train_ensemble

    ev = run_train_ensemble(raw_dir, buffer, out, cfg.ensemble, cfg.gmdr,
                            eval_seed=cfg.evaluation.seed, eval_episodes=cfg.evaluation.episodes,
                            command=f"{COMMAND} --from-scratch", overwrite=True)
    return {"diversity": ev["diversity"], **ev["mean"]}


def enq_queries(run_dir: Path, ensemble_dir: Path, cfg: PipelineConfig) -> dict[str, Any]:
    from enquery.jobs.queries import make_ensemble_queries

    pv, qv = make_ensemble_queries(ensemble_dir, cfg.enq, run_dir / "datasets/enq_queries",
                                   run_dir / "datasets/enq_pool", command=COMMAND)
    return {"pool": f"datasets/enq_pool@{pv.name}", "queries": f"datasets/enq_queries@{qv.name}"}


def enq_active(run_dir: Path, ensemble_dir: Path, cfg: PipelineConfig) -> dict[str, Any]:
    from enquery.active.rounds import ActiveConfig
    from enquery.jobs.active_queries import ActiveQueryConfig, make_active_queries

    a = cfg.active
    active = ActiveQueryConfig(method="enq", scenes=a.scenes, active=ActiveConfig(
        select=a.select, queries=cfg.enq.queries, rounds=a.rounds,
        reward_ensemble=a.reward_ensemble, seed=cfg.enq.seed, reward=cfg.reward))
    d = run_dir / "datasets"
    pv, qv, lv = make_active_queries(ensemble_dir, active, d / "enq_queries", d / "enq_pool",
                                     d / "enq_labels", cfg.labels, command=COMMAND)
    return {"pool": f"datasets/enq_pool@{pv.name}", "queries": f"datasets/enq_queries@{qv.name}",
            "labels": f"datasets/enq_labels@{lv.name}", "count": lv.manifest["labels"],
            "rounds": qv.manifest["round"], "select": a.select, "teacher": cfg.labels.teacher}


def bl_queries(run_dir: Path, raw_dir: Path, cfg: PipelineConfig) -> dict[str, Any]:
    from enquery.jobs.queries import make_segment_queries

    pv, qv = make_segment_queries(raw_dir, cfg.bl, run_dir / "datasets/bl_queries",
                                  run_dir / "datasets/bl_pool", command=COMMAND)
    return {"pool": f"datasets/bl_pool@{pv.name}", "queries": f"datasets/bl_queries@{qv.name}"}


def labels(run_dir: Path, method: str, cfg: PipelineConfig) -> dict[str, Any]:
    from enquery.jobs.queries import label_queries

    def ready(url: str) -> None:  # with --labels.teacher human: where the person labels
        sys.stderr.write(f"\nlabel the {method.upper()} queries at {url} (Ctrl-C stops; "
                         "answers are kept)\n")

    v = label_queries(run_dir / f"datasets/{method}_queries", cfg.labels,
                      run_dir / f"datasets/{method}_labels", command=COMMAND, on_ready=ready)
    if v is None:
        raise InvalidInputError(f"no {method.upper()} query was answered; rerun to continue")
    return {"labels": f"datasets/{method}_labels@{v.name}", "count": v.manifest["labels"],
            "teacher": cfg.labels.teacher}


def control_labels(run_dir: Path, cfg: PipelineConfig) -> dict[str, Any]:
    """The EnQ queries labelled by a fair coin (the ``random`` teacher): the control row."""
    from enquery.jobs.queries import LabelConfig, label_queries

    v = label_queries(run_dir / "datasets/enq_queries", LabelConfig("random", cfg.labels.seed),
                      run_dir / "datasets/control_labels", command=COMMAND)
    assert v is not None  # a simulated teacher answers every query
    return {"labels": f"datasets/control_labels@{v.name}", "count": v.manifest["labels"],
            "teacher": "random"}


def reward(run_dir: Path, name: str, labels: str, others: list[str],
           cfg: PipelineConfig) -> dict[str, Any]:
    from enquery.jobs.reward import run_train_reward

    result = run_train_reward(labels, run_dir / f"models/reward_{name}", cfg.reward,
                              test_preferences=others[0] if others else None, command=COMMAND,
                              overwrite=True)
    return {"test_accuracy": result.test_accuracy, "test_pairs": result.test_pairs,
            "best_epoch": result.best_epoch, "trained_on": result.trained_on,
            "diagnostics": result.diagnostics}


def judges(cfg: PipelineConfig, preferences: str | None) -> dict[str, Any]:
    """The teacher that labelled the run, as a judge of the aligned policies (none for a
    person or for given preferences: their reward model's predicted win stands in)."""
    from enquery.teachers.simulated import make_teacher

    if preferences or cfg.labels.teacher == "human":
        return {}
    return {cfg.labels.teacher: make_teacher(cfg.labels.teacher)}


def _spread(values: list[float | None]) -> dict[str, float | None]:
    kept = [v for v in values if v is not None]
    return {"mean": float(np.mean(kept)) if kept else None,
            "std": float(np.std(kept)) if kept else None}


def teacher_name(cfg: PipelineConfig, preferences: str | None) -> str | None:
    """The teacher that gave the labels, for the teacher check (None: a person, or given
    preferences, whose check on the labelling page is not built yet)."""
    return None if preferences or cfg.labels.teacher == "human" else cfg.labels.teacher


def align_method(run_dir: str, raw_dir: str, buffer: str, name: str, runs: int,
                 sections: dict[str, Any], teacher: str | None, labeller: str | None,
                 command: str, position: int) -> list[dict[str, Any]]:
    """One method's ``runs`` stacked alignment runs (a task of the align stage's pool, so
    every argument is plain data): each run's result as a dict. ``teacher`` judges the runs on
    the reported scenes; with ``align.teacher_check`` the ``labeller`` (who gave this method's
    labels: the teacher, or the coin of the control) has the last word."""
    from enquery.align.trainer import AlignConfig
    from enquery.configuration import from_dict
    from enquery.evaluate.config import EvaluateConfig
    from enquery.jobs.align import align_with_models
    from enquery.reward.model import RewardModel
    from enquery.teachers.simulated import make_teacher

    align = from_dict(AlignConfig, sections["align"])
    if labeller is None:
        align = replace(align, teacher_check=0)
    root = Path(run_dir)
    models = [(f"{name}_r{k}", RewardModel.load(root / f"models/reward_{name}"),
               f"models/reward_{name}") for k in range(runs)]
    outs = [root / "models/align_runs" / m[0] for m in models]
    judges = {teacher: make_teacher(teacher)} if teacher else {}
    results = align_with_models(Path(raw_dir), buffer, models, outs, align,
                                from_dict(EvaluateConfig, sections["evaluation"]),
                                command=command, judges=judges, position=position,
                                teacher=make_teacher(labeller) if labeller and align.teacher_check
                                else None)
    return [r.to_dict() for r in results]


def align(run_dir: Path, raw_dir: Path, buffer: Path, names: list[str],
          cfg: PipelineConfig, preferences: str | None = None, workers: int = 1) -> dict[str, Any]:
    """``cfg.runs`` stacked alignment runs per reward model, one method per process of a pool
    of ``workers``; each method ships the run whose choice ranks highest
    (``AlignConfig.choice_measure``) among those that kept the SR floor (RAW when none did);
    the summary holds every run's reported figures, their mean and spread."""
    from enquery.checkpoints.folder import atomic_folder
    from enquery.jobs.align import AlignResult
    from enquery.runs.tasks import run_tasks

    sections = {"align": asdict(cfg.align), "evaluation": asdict(cfg.evaluation)}
    workers = min(workers, len(names))
    teacher = teacher_name(cfg, preferences)
    tasks: dict[Hashable, tuple[Any, ...]] = {
        n: (str(run_dir), str(raw_dir), str(buffer), n, cfg.runs, sections, teacher,
            "random" if n == "control" and teacher else teacher,
            f"{COMMAND} --preset {cfg.name}", 0 if workers == 1 else 1 + k)
        for k, n in enumerate(names)}
    done = dict(run_tasks(align_method, tasks, workers=workers))
    by_name = {n: [AlignResult(**r) for r in done[n]] for n in names}
    from enquery.agents.ensemble.ensemble_td3 import resolve_precision

    summary: dict[str, Any] = {"precision_used": resolve_precision(cfg.align.precision)}
    for n in names:
        runs = list(enumerate(by_name[n]))
        aligned = [(k, r) for k, r in runs if r.shipped_raw is None]
        k, chosen = (max(aligned, key=lambda kr: (kr[1].chosen_score or 0.0, -kr[0]))
                     if aligned else runs[0])
        with atomic_folder(run_dir / f"models/{POLICY_PREFIX}{n}") as tmp:
            shutil.copytree(run_dir / "models/align_runs" / f"{n}_r{k}", tmp, dirs_exist_ok=True)
        empty: dict[str, Any] = {}
        wins = [next(iter(r.win_rates.values()), empty).get("rate") for _, r in runs]
        summary[n] = {
            "chosen_run": k, "best_epoch": chosen.best_epoch, "alpha": chosen.alpha,
            "teacher_check": chosen.teacher_check,
            "shipped_raw": (None if aligned else str(runs[0][1].shipped_raw) if len(runs) == 1
                            else f"every one of the {cfg.runs} runs shipped RAW's weights: "
                            + "; ".join(f"run {j}: {r.shipped_raw}" for j, r in runs)),
            "success_rate": chosen.evaluation["success_rate"],
            "min_human_distance": chosen.evaluation["min_human_distance"],
            "runs": [{"run": j, "best_epoch": r.best_epoch, "shipped_raw": r.shipped_raw,
                      "lam": r.lam, "alpha": r.alpha, "teacher_check": r.teacher_check,
                      "success_rate": r.evaluation["success_rate"],
                      "min_human_distance": r.evaluation["min_human_distance"],
                      "win_rate": w, "predicted_win": r.predicted_win}
                     for (j, r), w in zip(runs, wins, strict=True)],
            "over_runs": {"success_rate": _spread([r.evaluation["success_rate"] for _, r in runs]),
                          "min_human_distance": _spread([r.evaluation["min_human_distance"]
                                                         for _, r in runs]),
                          "win_rate": _spread(wins)}}
    return summary


def table(run_dir: Path, raw_dir: Path, buffer: Path, labels: dict[str, str],
          cfg: PipelineConfig) -> dict[str, Any]:
    from enquery.experiments.alignment_table import TableConfig, run_table

    table_cfg = TableConfig(queries=cfg.table.queries, repeats=cfg.table.repeats, seed=cfg.seed,
                            controls=(min(cfg.table.queries),),
                            eval_seed=cfg.evaluation.seed, eval_episodes=cfg.evaluation.episodes,
                            # Table II compares fixed N_Q: no teacher's check there.
                            align=replace(cfg.align, teacher_check=0), reward=cfg.reward)
    result = run_table(run_dir / "table", table_cfg, raw_dir, str(buffer), labels)
    return {r["name"]: {k: r[k] for k in ("min_human_distance", "success_rate")}
            for r in result["rows"]}


def _policies(run_dir: Path, raw_dir: Path, names: list[str]) -> dict[str, Path]:
    return {"RAW": raw_dir, **{n: run_dir / f"models/{POLICY_PREFIX}{n}" for n in names}}


def evaluate(run_dir: Path, raw_dir: Path, names: list[str], cfg: PipelineConfig,
             preferences: str | None = None) -> dict[str, Any]:
    from enquery.agents.policy_io import load_policy
    from enquery.envs.scene import evaluation_scenes
    from enquery.evaluate.runner import evaluate_policy
    from enquery.jobs.align import verdicts
    from enquery.reward.model import RewardModel
    from enquery.viz.ensemble_plot import plot_ensemble_trajectories, three_starts
    from enquery.viz.trajectory_plot import save_grid

    policies = {n: load_policy(p) for n, p in _policies(run_dir, raw_dir, names).items()}
    ev = cfg.evaluation
    results: dict[str, dict[str, Any]] = {}
    trajectories = {}
    for name, p in policies.items():
        result, trajectories[name] = evaluate_policy(p.act, p.env_config, ev.seed, ev.episodes)
        results[name] = result.to_dict()
        if name != "RAW":  # the teacher's verdict against RAW, and the reward model's
            model = RewardModel.load(run_dir / f"models/reward_{name}")
            results[name].update(verdicts(judges(cfg, preferences), model, trajectories[name],
                                          trajectories["RAW"]))
    atomic_write(run_dir / "evaluation.json", json.dumps(
        {"seed": ev.seed, "episodes": ev.episodes, "policies": results}, indent=2) + "\n")
    config = policies["RAW"].env_config
    room = evaluation_scenes(ev.seed, 1, config)[0]
    starts = three_starts(room, np.random.default_rng(ev.seed), config)
    axes = plot_ensemble_trajectories([p.act for p in policies.values()], starts, config,
                                      title="policies " + ", ".join(f"pi_{i} = {n}" for i, n in
                                                                   enumerate(policies)))
    save_grid(axes, run_dir / "trajectories.png")
    return {n: {k: r[k] for k in ("success_rate", "collision_rate", "timeout_rate",
                                  "min_human_distance", "win_rates", "predicted_win") if k in r}
            for n, r in results.items()}


def streamplots(run_dir: Path, raw_dir: Path, names: list[str], cfg: PipelineConfig) -> dict[str, Any]:
    from enquery.jobs.streamplot import run_streamplot

    result = run_streamplot(_policies(run_dir, raw_dir, names), None, cfg.streamplot,
                            run_dir / "streamplots.png", scene_seed=cfg.evaluation.seed,
                            owned=True)
    return {"wall_s": result.wall_s, "cells": result.cells}


def recording(run_dir: Path, raw_dir: Path, names: list[str], cfg: PipelineConfig) -> dict[str, Any]:
    from enquery.agents.policy_io import load_policy
    from enquery.envs.scene import evaluation_scenes
    from enquery.hashing import tree_hash
    from enquery.rollouts.rollout import rollout
    from enquery.viz.recording import log_policies_by_scene, recording, send_layout, send_source

    folders = _policies(run_dir, raw_dir, names)
    policies = {n: load_policy(p) for n, p in folders.items()}
    config = policies["RAW"].env_config
    scenes = evaluation_scenes(cfg.evaluation.seed, cfg.record_episodes, config)
    with recording(run_dir / "recording.rrd", name="enquery pipeline") as rec:
        roots = log_policies_by_scene(
            rec, {name: rollout(p.act, scenes, config) for name, p in policies.items()}, config)
        send_layout(rec, roots, series=[f"{r}/{n}" for r in roots for n in policies])
        send_source(rec, "pipeline-policies", seed=cfg.evaluation.seed,
                    **{n: tree_hash(p) for n, p in folders.items()})
        # one view per scene, RAW / EnQ / BL in their own colours
    return {"file": "recording.rrd"}


def report(run_dir: Path, cfg: PipelineConfig, names: list[str], summaries: dict[str, Any],
           source: dict[str, str], preferences: str | None) -> dict[str, Any]:
    from enquery.pipeline.report import write_report

    write_report(run_dir, cfg, names, summaries, source, preferences)
    return {"report": "report.md"}

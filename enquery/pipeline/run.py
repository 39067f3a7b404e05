"""The pipeline's stages, wired from the shipped defaults (or from scratch)."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from enquery import paths
from enquery.pipeline.config import PipelineConfig
from enquery.pipeline.stages import Stage, StageRunner


class Interrupted(KeyboardInterrupt):
    """Raised by ``stop_after`` (tests of kill-and-resume)."""


def run_pipeline(run_dir: Path, cfg: PipelineConfig, preferences: str | None = None,
                 from_scratch: bool = False, stop_after: str | None = None,
                 progress: bool = True) -> dict[str, Any]:
    import torch

    # One thread everywhere: float results depend on the thread count, and a resumed run must
    # reproduce an uninterrupted one bit for bit.
    torch.set_num_threads(1)
    run_dir = Path(run_dir)
    runner = StageRunner(run_dir)
    (run_dir / "pipeline.json").write_text(json.dumps(
        {"config": cfg.to_dict(), "preferences": preferences, "from_scratch": from_scratch},
        indent=2, sort_keys=True) + "\n")
    t0 = time.perf_counter()
    stages = _stages(run_dir, cfg, preferences, from_scratch)
    bar = tqdm(total=len(stages), desc="pipeline", disable=not progress, position=0)
    summaries: dict[str, Any] = {}
    for stage in stages:
        bar.set_postfix_str(stage.name)
        summaries[stage.name] = runner.run(stage)
        bar.update(1)
        if stop_after == stage.name:
            bar.close()
            raise Interrupted(f"stopped after stage {stage.name}")
    bar.close()
    return {"run_dir": str(run_dir), "wall_s": round(time.perf_counter() - t0, 1),
            "ran": runner.ran, "skipped": runner.skipped, "stages": summaries}


def _stages(run_dir: Path, cfg: PipelineConfig, preferences: str | None,
            from_scratch: bool) -> list[Stage]:
    c = cfg.to_dict()
    raw_dir, ensemble_dir = paths.RAW_POLICY, paths.ENSEMBLE
    buffer = str(paths.DATASETS / "pi_raw_replay_buffer")
    stages: list[Stage] = []
    if from_scratch:
        raw_dir = run_dir / "models/pi_raw/policy"
        buffer = str(run_dir / "models/pi_raw/replay_buffer.parquet")
        ensemble_dir = run_dir / "models/ensemble"
        stages += [
            Stage("train_raw", {"steps": cfg.raw_steps, "seed": cfg.seed}, ("models/pi_raw",),
                  lambda: _train_raw(run_dir / "models/pi_raw", cfg), clean=False),
            Stage("train_ensemble", {"steps": cfg.ensemble_steps, "seed": cfg.seed},
                  ("models/ensemble",), lambda: _train_ensemble(raw_dir, buffer, ensemble_dir, cfg)),
        ]
    d = "datasets"
    labels: dict[str, str] = {}
    if preferences:
        labels["PREF"] = preferences
    else:
        stages += [
            Stage("enq_queries", {k: c[k] for k in ("seed", "enq_queries")} | {"ensemble": str(ensemble_dir)},
                  (f"{d}/enq_pool", f"{d}/enq_queries"), lambda: _enq_queries(run_dir, ensemble_dir, cfg)),
            Stage("bl_queries", {k: c[k] for k in ("seed", "bl_queries", "bl_episodes", "segment_length")}
                  | {"policy": str(raw_dir)}, (f"{d}/bl_pool", f"{d}/bl_queries"),
                  lambda: _bl_queries(run_dir, raw_dir, cfg)),
        ]
        for m in ("enq", "bl"):
            stages.append(Stage(
                f"{m}_labels", {"teacher": cfg.teacher, "seed": cfg.seed}, (f"{d}/{m}_labels",),
                lambda m=m: _labels(run_dir, m, cfg)))  # type: ignore[misc]
        labels = {"EnQ": str(run_dir / d / "enq_labels"), "BL": str(run_dir / d / "bl_labels")}
    for name, spec in labels.items():
        others = [s for n, s in labels.items() if n != name]
        stages.append(Stage(
            f"reward_{name}", {"labels": spec, "seed": cfg.seed, "test": others},
            (f"models/reward_{name}",),
            lambda name=name, spec=spec, others=others: _reward(run_dir, name, spec, others, cfg)))  # type: ignore[misc]
    if cfg.table and not preferences:
        stages.append(Stage(
            "table", {"queries": list(cfg.table_queries), "repeats": cfg.table_repeats,
                      "align": c["align"], "seed": cfg.seed}, ("table",),
            lambda: _table(run_dir, raw_dir, buffer, labels, cfg)))
    stages += [
        Stage("align", {"align": c["align"], "rewards": sorted(labels), "policy": str(raw_dir),
                        "buffer": buffer, "eval": [cfg.eval_seed, cfg.eval_episodes]},
              tuple(f"models/aligned_{n}" for n in labels),
              lambda: _align(run_dir, raw_dir, buffer, sorted(labels), cfg)),
        Stage("evaluate", {"eval": [cfg.eval_seed, cfg.eval_episodes], "policies": sorted(labels)},
              ("evaluation.json", "trajectories.png"),
              lambda: _evaluate(run_dir, raw_dir, sorted(labels), cfg)),
        Stage("streamplots", {k: c[k] for k in ("stream_resolution", "stream_size", "stream_max_steps",
                                                 "eval_seed")} | {"policies": sorted(labels)},
              ("streamplots.png",), lambda: _streamplots(run_dir, raw_dir, sorted(labels), cfg)),
        Stage("recording", {"episodes": cfg.record_episodes, "eval_seed": cfg.eval_seed,
                            "policies": sorted(labels)}, ("recording.rrd",),
              lambda: _recording(run_dir, raw_dir, sorted(labels), cfg)),
        Stage("report", {"config": c, "policies": sorted(labels)}, ("report.md",),
              lambda: _report(run_dir, cfg, sorted(labels))),
    ]
    return stages


# -- stage bodies --------------------------------------------------------------------------------
def _train_raw(out: Path, cfg: PipelineConfig) -> dict[str, Any]:
    from enquery.agents.td3 import TD3Config
    from enquery.agents.train_raw import TrainRawConfig, train_raw
    from enquery.envs.config import EnvConfig, RewardConfig

    env = EnvConfig(rewards=RewardConfig(progress_shaping=1.0))
    train_raw(out, TrainRawConfig(steps=cfg.raw_steps, seed=cfg.seed), env, TD3Config(),
              resume=True, command="enquery pipeline --from-scratch")
    return {"policy": str(out / "policy")}


def _train_ensemble(raw_dir: Path, buffer: str, out: Path, cfg: PipelineConfig) -> dict[str, Any]:
    from enquery.agents.ensemble.gmdr import GMDRConfig
    from enquery.agents.ensemble.run import run_train_ensemble
    from enquery.agents.ensemble.train import EnsembleConfig

    ev = run_train_ensemble(raw_dir, Path(buffer), out, EnsembleConfig(steps=cfg.ensemble_steps,
                            seed=cfg.seed), GMDRConfig(), eval_episodes=cfg.eval_episodes)
    return {"diversity": ev["diversity"], **ev["mean"]}


def _enq_queries(run_dir: Path, ensemble_dir: Path, cfg: PipelineConfig) -> dict[str, Any]:
    from enquery.queries.jobs import make_ensemble_queries

    pv, qv = make_ensemble_queries(ensemble_dir, cfg.enq_queries, cfg.seed,
                                   run_dir / "datasets/enq_queries", run_dir / "datasets/enq_pool",
                                   command="enquery pipeline")
    return {"pool": f"{pv.root}@{pv.name}", "queries": f"{qv.root}@{qv.name}"}


def _bl_queries(run_dir: Path, raw_dir: Path, cfg: PipelineConfig) -> dict[str, Any]:
    from enquery.queries.jobs import make_segment_queries

    pv, qv = make_segment_queries(raw_dir, cfg.bl_queries, cfg.segment_length, cfg.bl_episodes,
                                  cfg.seed, run_dir / "datasets/bl_queries",
                                  run_dir / "datasets/bl_pool", command="enquery pipeline")
    return {"pool": f"{pv.root}@{pv.name}", "queries": f"{qv.root}@{qv.name}"}


def _labels(run_dir: Path, method: str, cfg: PipelineConfig) -> dict[str, Any]:
    from enquery.queries.jobs import label_queries

    v = label_queries(run_dir / f"datasets/{method}_queries", cfg.teacher, cfg.seed,
                      run_dir / f"datasets/{method}_labels", command="enquery pipeline")
    return {"labels": f"{v.root}@{v.name}"}


def _reward(run_dir: Path, name: str, labels: str, others: list[str],
            cfg: PipelineConfig) -> dict[str, Any]:
    from enquery.reward.jobs import run_train_reward

    result = run_train_reward(labels, run_dir / f"models/reward_{name}", cfg.seed,
                              test_preferences=others[0] if others else None,
                              command="enquery pipeline")
    return {"test_accuracy": result["test_accuracy"], "test_pairs": result["test_pairs"],
            "best_epoch": result["best_epoch"]}


def _align(run_dir: Path, raw_dir: Path, buffer: str, names: list[str],
           cfg: PipelineConfig) -> dict[str, Any]:
    from enquery.agents.policy_io import load_policy
    from enquery.align.job import evaluate_and_save
    from enquery.align.relabel import check_compatible, load_buffer, relabel
    from enquery.align.trainer import align_policies
    from enquery.reward.model import RewardModel

    raw = load_policy(raw_dir)
    arrays, file, label = load_buffer(buffer)
    models = []
    for name in names:
        model_dir = run_dir / f"models/reward_{name}"
        model = RewardModel.load(model_dir)
        check_compatible(file, arrays["observation"].shape[1], model, model_dir)
        models.append(model)
    buffer_k = relabel(arrays, models, cfg.align.lam, cfg.align.normalisation)
    runs, wall = align_policies(raw, buffer_k, cfg.align, desc="align " + "+".join(names))
    out = {}
    for name, run, model in zip(names, runs, models, strict=True):
        meta = {"raw_policy": str(raw_dir), "buffer": label,
                "reward_model": str(run_dir / f"models/reward_{name}"),
                "reward_model_meta": model.meta, "align": cfg.align.to_dict(), "wall_s": wall}
        evaluation, _ = evaluate_and_save(raw, run, run_dir / f"models/aligned_{name}", meta,
                                          cfg.eval_seed, cfg.eval_episodes,
                                          command=f"enquery pipeline --preset {cfg.name}")
        out[name] = {"best_epoch": run.best_epoch, "success_rate": evaluation["success_rate"],
                     "min_human_distance": evaluation["min_human_distance"]}
    return out


def _table(run_dir: Path, raw_dir: Path, buffer: str, labels: dict[str, str],
           cfg: PipelineConfig) -> dict[str, Any]:
    from enquery.experiments.alignment_table import TableConfig, run_table

    table_cfg = TableConfig(queries=cfg.table_queries, repeats=cfg.table_repeats, seed=cfg.seed,
                            eval_seed=cfg.eval_seed, eval_episodes=cfg.eval_episodes,
                            align=cfg.align)
    table = run_table(run_dir / "table", table_cfg, raw_dir, buffer, labels)
    return {r["name"]: {k: r[k] for k in ("min_human_distance", "success_rate")}
            for r in table["rows"]}


def _policies(run_dir: Path, raw_dir: Path, names: list[str]) -> dict[str, Any]:
    from enquery.agents.policy_io import load_policy

    return {"RAW": load_policy(raw_dir),
            **{n: load_policy(run_dir / f"models/aligned_{n}") for n in names}}


def _evaluate(run_dir: Path, raw_dir: Path, names: list[str], cfg: PipelineConfig) -> dict[str, Any]:
    from enquery.envs.scene import evaluation_scenes
    from enquery.evaluate.runner import evaluate_policy
    from enquery.viz.ensemble_plot import plot_ensemble_trajectories, three_starts
    from enquery.viz.trajectory_plot import save_grid

    policies = _policies(run_dir, raw_dir, names)
    results = {}
    for name, p in policies.items():
        result, _ = evaluate_policy(p.act, p.env_config, cfg.eval_seed, cfg.eval_episodes)
        results[name] = result.to_dict()
    (run_dir / "evaluation.json").write_text(json.dumps(
        {"seed": cfg.eval_seed, "episodes": cfg.eval_episodes, "policies": results}, indent=2) + "\n")
    config = policies["RAW"].env_config
    room = evaluation_scenes(cfg.eval_seed, 1, config)[0]
    starts = three_starts(room, np.random.default_rng(cfg.eval_seed), config)
    axes = plot_ensemble_trajectories([p.act for p in policies.values()], starts, config,
                                      title="policies " + ", ".join(f"pi_{i} = {n}" for i, n in
                                                                   enumerate(policies)))
    save_grid(axes, run_dir / "trajectories.png")
    return {n: {k: r[k] for k in ("success_rate", "collision_rate", "timeout_rate",
                                  "min_human_distance")} for n, r in results.items()}


def _streamplots(run_dir: Path, raw_dir: Path, names: list[str], cfg: PipelineConfig) -> dict[str, Any]:
    from enquery.envs.scene import evaluation_scenes
    from enquery.explain.flow_field import GridSpec, flow_field
    from enquery.explain.stream_plot import plot_stream_plots

    policies = _policies(run_dir, raw_dir, names)
    config = policies["RAW"].env_config
    scene = evaluation_scenes(cfg.eval_seed, 1, config)[0]
    spec = GridSpec(resolution=cfg.stream_resolution, size=cfg.stream_size,
                    max_steps=cfg.stream_max_steps)
    t0 = time.perf_counter()
    fields = {n: flow_field(p.act, scene, config, spec) for n, p in policies.items()}
    plot_stream_plots(fields, scene, config, run_dir / "streamplots.png")
    return {"wall_s": round(time.perf_counter() - t0, 1), "cells": int(next(iter(
        fields.values())).traversable.sum())}


def _recording(run_dir: Path, raw_dir: Path, names: list[str], cfg: PipelineConfig) -> dict[str, Any]:
    from enquery.envs.scene import evaluation_scenes
    from enquery.rollouts.rollout import rollout
    from enquery.viz.recording import log_rollouts, recording

    policies = _policies(run_dir, raw_dir, names)
    config = policies["RAW"].env_config
    scenes = evaluation_scenes(cfg.eval_seed, cfg.record_episodes, config)
    with recording(run_dir / "recording.rrd", name="enquery pipeline") as rec:
        for name, p in policies.items():
            log_rollouts(rec, rollout(p.act, scenes, config), config, root=name)
    return {"file": str(run_dir / "recording.rrd")}


def _report(run_dir: Path, cfg: PipelineConfig, names: list[str]) -> dict[str, Any]:
    from enquery.pipeline.report import write_report

    return {"report": str(write_report(run_dir, cfg, names))}

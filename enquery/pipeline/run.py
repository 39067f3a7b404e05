"""The pipeline: the jobs wired from the shipped defaults (or from scratch), resumable.

Every stage calls one job of :mod:`enquery.jobs`; its key covers its config section and the
content of everything it reads (see :mod:`enquery.runs.stages`), so resuming a run folder after
any change gives what a fresh run with the new settings gives.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

from enquery import paths
from enquery.agents.threads import torch_threads
from enquery.checkpoints.folder import RUN_MARKER, claim_run_folder
from enquery.configuration import to_json
from enquery.datasets.versions import parse_ref
from enquery.fileio import atomic_write
from enquery.pipeline import eta
from enquery.pipeline import stages as s
from enquery.pipeline.config import PipelineConfig
from enquery.runs.stages import Stage, StageRunner, declared_stage

PIPELINE_KIND = "pipeline-run"
CONTROL = "control"  # the row of the EnQ pairs with coin-flip labels


class Interrupted(KeyboardInterrupt):
    """Raised by ``stop_after`` (tests of kill-and-resume)."""


def _claim(run_dir: Path, settings: dict[str, Any], overwrite: bool) -> None:
    # Run folders written before the marker existed hold pipeline.json.
    if (run_dir / "pipeline.json").is_file() and not (run_dir / RUN_MARKER).exists():
        (run_dir / RUN_MARKER).write_text(json.dumps({"kind": PIPELINE_KIND}) + "\n")
    claim_run_folder(run_dir, PIPELINE_KIND, settings, overwrite)


def run_pipeline(run_dir: Path, cfg: PipelineConfig, preferences: str | None = None,
                 from_scratch: bool = False, stop_after: str | None = None,
                 progress: bool = True, overwrite: bool = False) -> dict[str, Any]:
    """Run (or resume) the pipeline in ``run_dir``. The same command resumes; other settings
    in a folder that holds a run are refused unless ``overwrite``."""
    run_dir = Path(run_dir)
    if preferences:  # a bad label dataset is refused before the run folder is made
        from enquery.datasets.versions import parse_ref
        from enquery.queries.dataset import read_labels

        read_labels(*parse_ref(preferences))
    _claim(run_dir, {"config": json.loads(to_json(cfg)), "preferences": preferences,
                     "from_scratch": from_scratch}, overwrite)
    atomic_write(run_dir / "config.json", to_json(cfg))
    atomic_write(run_dir / "pipeline.json", json.dumps(
        {"preset": cfg.name, "preferences": preferences, "from_scratch": from_scratch},
        indent=2, sort_keys=True) + "\n")
    runner = StageRunner(run_dir)
    t0 = time.perf_counter()
    stages = _stages(run_dir, cfg, preferences, from_scratch)
    costs = eta.load_costs()
    bar = eta.WholeRunBar([(name, eta.expected_s(name, cfg, costs)) for name, _ in stages],
                          enabled=progress)
    summaries: dict[str, Any] = {}
    # One thread: float results depend on the thread count, and a resumed run must reproduce an
    # uninterrupted one bit for bit.
    try:
        with torch_threads(1):
            for name, make in stages:
                stage = make(summaries)
                assert stage.name == name, (stage.name, name)  # the plan weighs what runs
                bar.start(name)
                summaries[stage.name] = runner.run(stage)
                bar.finish(skipped=stage.name in runner.skipped)
                if stop_after == stage.name:
                    raise Interrupted(f"stopped after stage {stage.name}")
    finally:
        bar.close()
    # How good the ETA was (cards/benchmarks.md): what it said along the way, and each stage's
    # wall time (also in stages/*.json, where `python -m enquery.pipeline.eta` reads it).
    atomic_write(run_dir / "eta.json", json.dumps(
        {"wall_s": round(time.perf_counter() - t0, 1), "stage_wall_s": bar.walls,
         "trace": bar.trace}, indent=1) + "\n")
    return {"run_dir": str(run_dir), "wall_s": round(time.perf_counter() - t0, 1),
            "ran": runner.ran, "skipped": runner.skipped, "stages": summaries,
            "stage_wall_s": bar.walls}


# (name, factory): the factory builds the stage once the earlier ones ran (it reads their
# summaries); the name is known up front, for the whole-run bar's plan.
StageFactory = tuple[str, Any]


@dataclass(frozen=True)
class _Plan:
    """Where the pipeline's stages read and write."""

    run_dir: Path
    cfg: PipelineConfig
    preferences: str | None
    raw_dir: Path
    ensemble_dir: Path
    buffer: Path
    source: dict[str, str]

    def stage(self, name: str, reads: tuple[str, ...], outputs: tuple[str, ...],
              body: Any, inputs: tuple[Path, ...] = (), extra: dict[str, Any] | None = None,
              clean: bool = True) -> Stage:
        """A stage whose key holds the config fields it ``reads`` (``body`` gets only those)."""
        return declared_stage(name, self.cfg, reads, outputs, body, inputs, extra, clean)


def _stages(run_dir: Path, cfg: PipelineConfig, preferences: str | None,
            from_scratch: bool) -> list[StageFactory]:
    if from_scratch:
        plan = _Plan(run_dir, cfg, preferences, run_dir / "models/pi_raw/policy",
                     run_dir / "models/ensemble", run_dir / "models/pi_raw/replay_buffer.parquet",
                     {"policy": "pi_raw trained in this run (" + (
                         f"stopped at the bar, at most {cfg.raw.steps} steps" if
                         cfg.raw.stop_at_success else f"{cfg.raw.steps} steps")
                      + "; models/pi_raw)", "buffer": "its replay buffer"})
    else:
        plan = _Plan(run_dir, cfg, preferences, paths.RAW_POLICY, paths.ENSEMBLE,
                     paths.RAW_BUFFER_DATASET, {"policy": "the shipped pi_raw (cards/pi_raw)",
                                                "buffer": "pi_raw's shipped replay buffer"})
    out = _training_stages(plan) if from_scratch else []
    labels, query_stages = _query_stages(plan)
    return [*out, *query_stages, *_reward_stages(plan, labels), *_final_stages(plan, labels)]


def _training_stages(p: _Plan) -> list[StageFactory]:
    run_dir = p.run_dir
    return [
        ("train_raw", lambda _: p.stage("train_raw", ("raw",), ("models/pi_raw",),
                          lambda c: s.train_raw(run_dir / "models/pi_raw", c), clean=False)),
        ("train_ensemble", lambda _: p.stage("train_ensemble", ("ensemble", "gmdr", "evaluation"),
                          ("models/ensemble",),
                          lambda c: s.train_ensemble(p.raw_dir, p.buffer, p.ensemble_dir, c),
                          inputs=(p.raw_dir, p.buffer))),
    ]


def _query_stages(p: _Plan) -> tuple[dict[str, str], list[StageFactory]]:
    """The label datasets (name -> spec) and the stages that make them."""
    if p.preferences:
        return {"PREF": p.preferences}, []
    run_dir, cfg, d = p.run_dir, p.cfg, p.run_dir / "datasets"
    out: list[StageFactory] = []
    if cfg.active.enabled:  # queries and labels come together, round by round
        out.append(("enq_active", lambda _: p.stage(
            "enq_active", ("enq", "active", "labels", "reward"),
            ("datasets/enq_pool", "datasets/enq_queries", "datasets/enq_labels"),
            lambda c: s.enq_active(run_dir, p.ensemble_dir, c), inputs=(p.ensemble_dir,))))
    else:
        out.append(("enq_queries", lambda _: p.stage(
            "enq_queries", ("enq",), ("datasets/enq_pool", "datasets/enq_queries"),
            lambda c: s.enq_queries(run_dir, p.ensemble_dir, c), inputs=(p.ensemble_dir,))))
    out.append(("bl_queries", lambda _: p.stage(
        "bl_queries", ("bl",), ("datasets/bl_pool", "datasets/bl_queries"),
        lambda c: s.bl_queries(run_dir, p.raw_dir, c), inputs=(p.raw_dir,))))
    for m in ("bl",) if cfg.active.enabled else ("enq", "bl"):
        out.append((f"{m}_labels", lambda _, m=m: p.stage(
            f"{m}_labels", ("labels",), (f"datasets/{m}_labels",),
            lambda c: s.labels(run_dir, m, c), inputs=(d / f"{m}_queries", d / f"{m}_pool"))))
    labels = {"EnQ": str(d / "enq_labels"), "BL": str(d / "bl_labels")}
    if cfg.control:  # the EnQ pairs again, with coin-flip labels
        out.append(("control_labels", lambda _: p.stage(
            "control_labels", ("labels", "control"), ("datasets/control_labels",),
            lambda c: s.control_labels(run_dir, c),
            inputs=(d / "enq_queries", d / "enq_pool"))))
        labels[CONTROL] = str(d / "control_labels")
    return labels, out


def _label_files(p: _Plan, labels: dict[str, str]) -> dict[str, Any]:
    return {n: s.label_inputs(p.run_dir, spec) for n, spec in labels.items()}


def _reward_stages(p: _Plan, labels: dict[str, str]) -> list[StageFactory]:
    files = _label_files(p, labels)
    out: list[StageFactory] = []
    for name, spec in labels.items():
        others = [o for n, o in labels.items() if n != name]
        out.append((f"reward_{name}", lambda _, name=name, spec=spec, others=others: p.stage(
            f"reward_{name}", ("reward",), (f"models/reward_{name}",),
            lambda c: s.reward(p.run_dir, name, spec, others, c),
            inputs=tuple(f for n in (name, *(o for o in labels if o != name)) for f in files[n]()),
            extra={"version": parse_ref(spec)[1], "tests": len(others)})))
    return out


def _final_stages(p: _Plan, labels: dict[str, str]) -> list[StageFactory]:
    """Table II (optional), alignment, evaluation, figures, recording, report."""
    run_dir, cfg, files = p.run_dir, p.cfg, _label_files(p, labels)
    names = sorted(labels)
    rewards = tuple(run_dir / f"models/reward_{n}" for n in names)
    policies = (p.raw_dir, *(run_dir / f"models/{s.POLICY_PREFIX}{n}" for n in names))
    judged = {"rewards": names, "judges": sorted(s.judges(cfg, p.preferences))}
    plotted = [n for n in names if n != CONTROL]  # the control's stream plot is RAW's, mostly
    out: list[StageFactory] = []
    if cfg.table.enabled and not p.preferences:
        methods = {n: v for n, v in labels.items() if n != CONTROL}
        out.append(("table", lambda _: p.stage(
            "table", ("table", "align", "reward", "evaluation", "seed"), ("table",),
            lambda c: s.table(run_dir, p.raw_dir, p.buffer, methods, c),
            inputs=(p.raw_dir, p.buffer, *(f for n in methods for f in files[n]())))))
    return [*out,
        ("align", lambda _: p.stage("align", ("align", "evaluation", "runs", "labels", "name"),
                          (*(f"models/{s.POLICY_PREFIX}{n}" for n in names), "models/align_runs"),
                          lambda c: s.align(run_dir, p.raw_dir, p.buffer, names, c, p.preferences,
                                            cfg.workers),
                          inputs=(p.raw_dir, p.buffer, *rewards), extra=judged)),
        ("evaluate", lambda _: p.stage("evaluate", ("evaluation", "labels"), ("evaluation.json",
                                                                 "trajectories.png"),
                          lambda c: s.evaluate(run_dir, p.raw_dir, names, c, p.preferences),
                          inputs=(*policies, *rewards), extra=judged)),
        ("streamplots", lambda _: p.stage("streamplots", ("streamplot", "evaluation"), ("streamplots.png",),
                          lambda c: s.streamplots(run_dir, p.raw_dir, plotted, c),
                          inputs=policies, extra={"policies": plotted})),
        ("recording", lambda _: p.stage("recording", ("record_episodes", "evaluation"), ("recording.rrd",),
                          lambda c: s.recording(run_dir, p.raw_dir, names, c),
                          inputs=policies, extra={"policies": names})),
        ("report", lambda done: p.stage(
            "report", tuple(f.name for f in fields(cfg)), ("report.md",),
            lambda c: s.report(run_dir, cfg, names, done, p.source, p.preferences),
            inputs=(run_dir / "evaluation.json",
                    *((run_dir / "table/table.md",) if cfg.table.enabled else ())),
            extra={"source": p.source, "preferences": p.preferences,
                   "summaries": {k: v for k, v in done.items()
                                 if k.startswith(("reward_", "align", "table"))}})),
    ]

"""The pipeline: the jobs wired from the shipped defaults (or from scratch), resumable.

Every stage calls one job of :mod:`enquery.jobs`; its key covers its config section and the
content of everything it reads (see :mod:`enquery.jobs.resume`), so resuming a run folder after
any change gives what a fresh run with the new settings gives.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

from tqdm import tqdm

from enquery import paths
from enquery.agents.threads import torch_threads
from enquery.checkpoints.folder import RUN_MARKER, claim_run_folder
from enquery.configuration import to_json
from enquery.datasets.versions import parse_ref
from enquery.fileio import atomic_write
from enquery.jobs.resume import Stage, StageRunner
from enquery.pipeline import stages as s
from enquery.pipeline.config import PipelineConfig

PIPELINE_KIND = "pipeline-run"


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
    bar = tqdm(total=len(stages), desc="pipeline", disable=not progress, position=0)
    summaries: dict[str, Any] = {}
    # One thread: float results depend on the thread count, and a resumed run must reproduce an
    # uninterrupted one bit for bit.
    with torch_threads(1):
        for make in stages:
            stage = make(summaries)
            bar.set_postfix_str(stage.name)
            summaries[stage.name] = runner.run(stage)
            bar.update(1)
            if stop_after == stage.name:
                bar.close()
                raise Interrupted(f"stopped after stage {stage.name}")
    bar.close()
    return {"run_dir": str(run_dir), "wall_s": round(time.perf_counter() - t0, 1),
            "ran": runner.ran, "skipped": runner.skipped, "stages": summaries}


StageFactory = Any  # Callable[[dict[str, Any]], Stage]: a stage built once earlier ones ran


def _stages(run_dir: Path, cfg: PipelineConfig, preferences: str | None,
            from_scratch: bool) -> list[StageFactory]:
    raw_dir, ensemble_dir = paths.RAW_POLICY, paths.ENSEMBLE
    buffer = paths.RAW_BUFFER_DATASET
    source = {"policy": "the shipped pi_raw (cards/pi_raw)",
              "buffer": "pi_raw's shipped replay buffer"}
    out: list[StageFactory] = []
    if from_scratch:
        raw_dir = run_dir / "models/pi_raw/policy"
        buffer = run_dir / "models/pi_raw/replay_buffer.parquet"
        ensemble_dir = run_dir / "models/ensemble"
        source = {"policy": f"pi_raw trained in this run ({cfg.raw.steps} steps, models/pi_raw)",
                  "buffer": "its replay buffer"}
        out += [
            lambda _: Stage("train_raw", {"raw": asdict(cfg.raw)}, ("models/pi_raw",),
                            lambda: s.train_raw(run_dir / "models/pi_raw", cfg), clean=False),
            lambda _: Stage("train_ensemble", {"ensemble": asdict(cfg.ensemble),
                                               "eval": asdict(cfg.evaluation)},
                            ("models/ensemble",),
                            lambda: s.train_ensemble(raw_dir, buffer, ensemble_dir, cfg),
                            inputs=(raw_dir, buffer)),
        ]
    d = run_dir / "datasets"
    labels: dict[str, str] = {}
    if preferences:
        labels["PREF"] = preferences
    else:
        if cfg.active.enabled:  # queries and labels come together, round by round
            out.append(lambda _: Stage(
                "enq_active", {"enq": asdict(cfg.enq), "active": asdict(cfg.active),
                               "labels": asdict(cfg.labels), "reward": asdict(cfg.reward)},
                ("datasets/enq_pool", "datasets/enq_queries", "datasets/enq_labels"),
                lambda: s.enq_active(run_dir, ensemble_dir, cfg), inputs=(ensemble_dir,)))
        else:
            out.append(lambda _: Stage(
                "enq_queries", {"enq": asdict(cfg.enq)}, ("datasets/enq_pool", "datasets/enq_queries"),
                lambda: s.enq_queries(run_dir, ensemble_dir, cfg), inputs=(ensemble_dir,)))
        out.append(lambda _: Stage(
            "bl_queries", {"bl": asdict(cfg.bl)}, ("datasets/bl_pool", "datasets/bl_queries"),
            lambda: s.bl_queries(run_dir, raw_dir, cfg), inputs=(raw_dir,)))
        for m in ("bl",) if cfg.active.enabled else ("enq", "bl"):
            out.append(lambda _, m=m: Stage(
                f"{m}_labels", {"labels": asdict(cfg.labels)}, (f"datasets/{m}_labels",),
                lambda: s.labels(run_dir, m, cfg), inputs=(d / f"{m}_queries", d / f"{m}_pool")))
        labels = {"EnQ": str(d / "enq_labels"), "BL": str(d / "bl_labels")}
    label_inputs = {n: s.label_inputs(run_dir, spec) for n, spec in labels.items()}
    for name, spec in labels.items():
        others = [o for n, o in labels.items() if n != name]
        out.append(lambda _, name=name, spec=spec, others=others: Stage(
            f"reward_{name}", {"reward": asdict(cfg.reward),
                               "version": parse_ref(spec)[1], "tests": len(others)},
            (f"models/reward_{name}",),
            lambda: s.reward(run_dir, name, spec, others, cfg),
            inputs=tuple(p for n in (name, *(o for o in labels if o != name))
                         for p in label_inputs[n]())))
    names = sorted(labels)
    rewards = tuple(run_dir / f"models/reward_{n}" for n in names)
    if cfg.table.enabled and not preferences:
        out.append(lambda _: Stage(
            "table", {"table": asdict(cfg.table), "align": asdict(cfg.align),
                      "reward": asdict(cfg.reward), "eval": asdict(cfg.evaluation)}, ("table",),
            lambda: s.table(run_dir, raw_dir, buffer, labels, cfg),
            inputs=(raw_dir, buffer, *(p for n in names for p in label_inputs[n]()))))
    aligned = tuple(run_dir / f"models/aligned_{n}" for n in names)
    policies = (raw_dir, *aligned)
    judged = sorted(s.judges(cfg, preferences))
    out += [
        lambda _: Stage("align", {"align": asdict(cfg.align), "eval": asdict(cfg.evaluation),
                                  "rewards": names, "runs": cfg.runs, "judges": judged},
                        (*(f"models/aligned_{n}" for n in names), "models/align_runs"),
                        lambda: s.align(run_dir, raw_dir, buffer, names, cfg, preferences),
                        inputs=(raw_dir, buffer, *rewards)),
        lambda _: Stage("evaluate", {"eval": asdict(cfg.evaluation), "policies": names,
                                     "judges": judged},
                        ("evaluation.json", "trajectories.png"),
                        lambda: s.evaluate(run_dir, raw_dir, names, cfg, preferences),
                        inputs=(*policies, *rewards)),
        lambda _: Stage("streamplots", {"streamplot": asdict(cfg.streamplot),
                                        "scene_seed": cfg.evaluation.seed, "policies": names},
                        ("streamplots.png",), lambda: s.streamplots(run_dir, raw_dir, names, cfg),
                        inputs=policies),
        lambda _: Stage("recording", {"episodes": cfg.record_episodes,
                                      "scene_seed": cfg.evaluation.seed, "policies": names},
                        ("recording.rrd",), lambda: s.recording(run_dir, raw_dir, names, cfg),
                        inputs=policies),
        lambda done: Stage("report", {"config": cfg.to_dict(), "source": source,
                                      "preferences": preferences,
                                      "summaries": {k: v for k, v in done.items()
                                                    if k.startswith(("reward_", "align", "table"))}},
                           ("report.md",),
                           lambda: s.report(run_dir, cfg, names, done, source, preferences),
                           inputs=(run_dir / "evaluation.json",
                                   *((run_dir / "table/table.md",) if cfg.table.enabled else ()))),
    ]
    return out

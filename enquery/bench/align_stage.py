"""Where the main job's align stage spends its time: one method's alignment, phase by phase.

    python -m enquery.bench.align_stage [--labels enq_labels_oracle] [--threads 1] [--out runs/align_stage]

Runs what one worker of ``enquery pipeline --preset quick``'s align stage runs for one method
(the quick preset's align and evaluation sections, the teacher check with the oracle) on the
shipped pi_raw, its buffer and the shipped reward model, and splits its wall time into the
TD3+BC updates, the new-experience env steps, the validation rollouts (epochs and blends, on
the planar lidar) and the rest (relabelling, the reported evaluation on pybullet, the teacher
check, saving). Each phase is timed by wrapping the function that does it, so the figures add
up to the wall time less the rest. Prints a table and writes ``phases.json``.
"""

from __future__ import annotations

import argparse
import functools
import json
import platform
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

PHASES = ("updates", "online steps", "validation rollouts")


def _timed(owner: Any, name: str, phase: str, spent: dict[str, float]) -> None:
    """Wrap ``owner.name`` so that its calls add their seconds to ``spent[phase]``."""
    inner: Callable[..., Any] = getattr(owner, name)

    @functools.wraps(inner)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        t0 = time.perf_counter()
        try:
            return inner(*args, **kwargs)
        finally:
            spent[phase] += time.perf_counter() - t0

    setattr(owner, name, wrapper)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--labels", default="reward_enq_oracle", help="a shipped reward model")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--out", default="runs/align_stage")
    args = parser.parse_args()

    import torch

    import enquery.align.trainer as trainer
    from enquery import paths
    from enquery.agents.ensemble.ensemble_td3 import EnsembleTD3, resolve_precision
    from enquery.align.online import Collector
    from enquery.jobs.align import align_with_models
    from enquery.pipeline.config import preset
    from enquery.reward.model import RewardModel
    from enquery.teachers.simulated import make_teacher

    torch.set_num_threads(args.threads)
    cfg = preset("quick")
    align = cfg.align
    spent = dict.fromkeys(PHASES, 0.0)
    _timed(EnsembleTD3, "update", "updates", spent)
    _timed(Collector, "step", "online steps", spent)
    _timed(trainer, "evaluate_stacked", "validation rollouts", spent)
    _timed(trainer, "evaluate_policy", "validation rollouts", spent)  # RAW's, once
    model_dir = paths.CARDS / args.labels
    out = Path(args.out)
    t0 = time.perf_counter()
    results = align_with_models(paths.RAW_POLICY, paths.DATASETS / "pi_raw_replay_buffer",
                                [("m", RewardModel.load(model_dir), str(model_dir))],
                                [out / "aligned"], align, cfg.evaluation, progress=True,
                                teacher=make_teacher(cfg.labels.teacher))
    wall = time.perf_counter() - t0
    spent["rest (relabel, reported evaluation, teacher check, saving)"] = wall - sum(spent.values())
    updates = align.epochs * align.updates_per_epoch
    record = {"machine": f"{platform.processor() or platform.machine()}",
              "precision_used": resolve_precision(align.precision), "threads": args.threads,
              "updates": updates, "wall_s": round(wall, 1),
              "phases_s": {k: round(v, 1) for k, v in spent.items()},
              "ms_per_update": round(1e3 * spent["updates"] / updates, 2),
              "shipped": "RAW" if results[0].shipped_raw else f"epoch {results[0].best_epoch}"}
    print(f"align stage, one method ({args.labels}), {record['precision_used']}, "
          f"{args.threads} thread(s): {wall:.0f} s")
    for phase, seconds in spent.items():
        print(f"  {phase:<60} {seconds:7.1f} s  {100 * seconds / wall:5.1f} %")
    print(f"  {record['ms_per_update']} ms per update")
    out.mkdir(parents=True, exist_ok=True)
    (out / "phases.json").write_text(json.dumps(record, indent=1))


if __name__ == "__main__":
    main()

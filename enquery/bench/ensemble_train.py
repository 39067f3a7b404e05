"""`enquery train-ensemble` end to end: env steps with collection, GMDR updates and the
per-member model selection, against the shipped ensemble's own wall time, in one run.

    python -m enquery.bench.ensemble_train [--steps 400] [--threads 1,2] [--repeats 2]

Runs :func:`enquery.agents.ensemble.train.train_ensemble` from the shipped pi_raw and its
buffer (the job's path: four members, each stepping its own pybullet env, one batched update per
env step) for ``--steps`` env steps with SB3's looped Adam and with the fused Adam, at each
thread count, and times one selection round (4 members x 50 validation scenes, done every
2,500 steps). The projected 25,000-step wall time is steps x (ms per step) + 10 selection rounds;
"x shipped" divides the shipped card's recorded wall time (``cards/enquery_ensemble``) by it.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

from enquery import paths
from enquery.agents.ensemble.gmdr import GMDRConfig
from enquery.agents.ensemble.selection import BestMembers, SelectionConfig
from enquery.agents.ensemble.train import EnsembleConfig, train_ensemble
from enquery.agents.policy_io import load_policy
from enquery.agents.threads import torch_threads
from enquery.datasets.replay_buffer import load_transitions


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=400)
    parser.add_argument("--threads", default="1,2")
    parser.add_argument("--repeats", type=int, default=2)
    args = parser.parse_args()
    raw = load_policy(paths.RAW_POLICY)
    buffer = load_transitions(paths.RAW_BUFFER_DATASET)
    shipped = json.loads((paths.ENSEMBLE / "config.json").read_text())
    shipped_cfg = shipped["ensemble"]
    shipped_wall = float(shipped["training"]["wall_s"])
    print(f"shipped ensemble: {shipped_cfg['members']} members x {shipped_cfg['steps']} steps, "
          f"{shipped_wall:.0f} s on {shipped_cfg.get('threads', '?')} thread(s)")
    target_steps = int(shipped_cfg["steps"])
    rounds = target_steps // SelectionConfig().every
    print("| optimizer | threads | ms per env step (median) | selection round [s] | "
          "projected 25k-step wall [min] | x shipped |")
    print("| --- | ---: | ---: | ---: | ---: | ---: |")
    for threads in (int(t) for t in args.threads.split(",")):
        for optimizer in ("adam", "fused-adam"):
            cfg = EnsembleConfig(steps=args.steps, threads=threads, optimizer=optimizer)
            per_step = []
            for _ in range(args.repeats):
                ens, info = train_ensemble(raw, buffer, cfg, GMDRConfig(), progress=False)
                per_step.append(1000 * info["wall_s"] / args.steps)
            with torch_threads(threads):
                selection = BestMembers(SelectionConfig(), raw.env_config)
                t0 = time.perf_counter()
                selection(SelectionConfig().every, ens)
                round_s = time.perf_counter() - t0
            ms = statistics.median(per_step)
            wall = target_steps * ms / 1000 + rounds * round_s
            print(f"| {optimizer} | {threads} | {ms:.1f} ({min(per_step):.1f}-{max(per_step):.1f}) "
                  f"| {round_s:.1f} | {wall / 60:.1f} | {shipped_wall / wall:.2f} |", flush=True)


if __name__ == "__main__":
    main()

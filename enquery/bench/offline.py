"""One alignment run's updates against what a user would pick instead, side by side: SB3's
``TD3.train`` and d3rlpy's ``TD3PlusBC`` on pi_raw's replay buffer with the same networks.

    python -m enquery.bench.offline --d3rlpy-python /tmp/d3venv/bin/python \
        [--updates 300] [--threads 1,2] [--repeats 3]

d3rlpy does not fit the project's environment (it pins the old ``gym``), so it runs in a venv
of its own (``python -m venv V && V/bin/pip install torch==2.13.0 d3rlpy``) as a child process
(:mod:`enquery.bench.d3rlpy_child`) on the same buffer, written to a temporary ``.npz``. Per
thread count and repeat, the three are timed one after another (sampling included in every
one), and the figures are the medians over repeats; the ratios are to SB3 in the same run.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import tempfile
from pathlib import Path

import numpy as np
import torch

from enquery import paths
from enquery.bench.align import ours, sb3_updates_per_s
from enquery.datasets.replay_buffer import load_transitions

CHILD = Path(__file__).with_name("d3rlpy_child.py")


def d3rlpy_updates_per_s(python: str, npz: Path, updates: int, threads: int) -> dict[str, object]:
    """d3rlpy's TD3+BC in its own interpreter: its JSON line."""
    out = subprocess.run([python, str(CHILD), str(npz), str(updates), str(threads)],
                         check=True, capture_output=True, text=True,
                         env={**os.environ, "OMP_NUM_THREADS": str(threads)})
    return dict(json.loads(out.stdout.strip().splitlines()[-1]))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--d3rlpy-python", default=None,
                        help="a Python with d3rlpy installed (omitted: SB3 and ours only)")
    parser.add_argument("--updates", type=int, default=300)
    parser.add_argument("--threads", default="1,2")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    arrays = load_transitions(paths.DATASETS / "pi_raw_replay_buffer")
    rewards = arrays.reward.astype(np.float32)
    print(f"buffer {arrays.label}, {len(rewards)} transitions, batch 128, TD3+BC (alpha 20), "
          f"one run; medians of {args.repeats} repeats")
    with tempfile.TemporaryDirectory() as tmp:
        npz = Path(tmp) / "buffer.npz"
        np.savez(npz, observation=arrays.observation, action=arrays.action, reward=rewards,
                 done=arrays.done, timeout=arrays.timeout)
        version = ""
        for threads in (int(t) for t in args.threads.split(",")):
            torch.set_num_threads(threads)
            rates: dict[str, list[float]] = {"SB3 TD3.train": [], "d3rlpy TD3PlusBC": [],
                                             "ours fp32 fused-adam": [],
                                             "ours fp32 looped adam": []}
            for _ in range(args.repeats):
                rates["SB3 TD3.train"].append(sb3_updates_per_s(arrays, rewards, args.updates))
                rates["ours fp32 fused-adam"].append(
                    ours(arrays, rewards, 1, args.updates, "fp32", "fused-adam")[0])
                rates["ours fp32 looped adam"].append(
                    ours(arrays, rewards, 1, args.updates, "fp32", "adam")[0])
                if args.d3rlpy_python:
                    line = d3rlpy_updates_per_s(args.d3rlpy_python, npz, args.updates, threads)
                    version = f"d3rlpy {line['d3rlpy']}, torch {line['torch']}"
                    rates["d3rlpy TD3PlusBC"].append(float(line["updates_per_s"]))  # type: ignore[arg-type]
            sb3 = float(np.median(rates["SB3 TD3.train"]))
            print(f"\n{threads} thread(s)" + (f" ({version})" if version else ""))
            for name, values in rates.items():
                if values:
                    rate = float(np.median(values))
                    print(f"  {name:<24} {rate:7.1f} updates/s  {rate / sb3:5.2f}x SB3  "
                          f"(range {min(values):.1f}-{max(values):.1f})")


if __name__ == "__main__":
    main()

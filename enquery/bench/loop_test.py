"""The loop test's cost in a validation rollout, vectorised numpy against the compiled kernel.

    python -m enquery.bench.loop_test [--robots 200]

Rolls ``--robots`` robots that circle slowly (every one times out after 500 steps, as a
lingering alignment epoch does) through NavBatch with the planar lidar, once with each loop
test, and prints both wall times, their ratio and whether the trajectories are the same.
"""

from __future__ import annotations

import argparse
import time
from contextlib import closing
from unittest import mock

import numpy as np

from enquery.envs import batch as batch_module
from enquery.envs.batch import NavBatch
from enquery.envs.config import EnvConfig
from enquery.envs.geometry import path_touches_itself, path_touches_itself_numpy
from enquery.evaluate.runner import evaluate_policy


def lingering(obs: np.ndarray) -> np.ndarray:
    """Slow circles: v = 0.05 m/s, omega = 0.94 rad/s."""
    return np.tile([-0.8, 0.3], (len(obs), 1))


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robots", type=int, default=200)
    args = parser.parse_args(argv)
    cfg = EnvConfig()
    path_touches_itself(np.zeros((1, 8, 2)), np.array([8]), 4, 0.01, 0.1)  # compile first
    out = {}
    for name, fn in (("numpy", path_touches_itself_numpy), ("kernel", path_touches_itself)):
        with closing(NavBatch(cfg, lidar="planar")) as nav, \
                mock.patch.object(batch_module, "path_touches_itself", fn):
            t0 = time.perf_counter()
            result, trajectories = evaluate_policy(lingering, cfg, 1000, args.robots, batch=nav)
            out[name] = (time.perf_counter() - t0, trajectories)
        print(f"{name:>6}: {out[name][0]:.2f} s for {args.robots} robots x 500 steps "
              f"(TR {result.timeout_rate:.2f})")
    same = all(np.array_equal(a.poses, b.poses) and np.array_equal(a.loops, b.loops)
               for a, b in zip(out["numpy"][1], out["kernel"][1], strict=True))
    print(f"kernel {out['numpy'][0] / out['kernel'][0]:.1f}x the numpy loop test; same "
          f"trajectories and loop flags: {same}")


if __name__ == "__main__":
    main()

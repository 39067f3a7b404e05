"""Stream-plot wall time: one full scene batched, against a per-cell loop, in one run.

    python -m enquery.bench.streamplot [--loop-cells 16]

Prints the wall time of the full flow field (12 m x 12 m at 0.25 m, rollouts up to 500 steps)
with the planar lidar and with pybullet's, and the per-cell cost of a Python loop that handles
one cell at a time (planar lidar) on a small grid, extrapolated to the full grid as a ratio.
"""

from __future__ import annotations

import argparse
import time

import torch

from enquery import paths
from enquery.agents.policy_io import load_policy
from enquery.envs.scene import evaluation_scenes
from enquery.explain.flow_field import GridSpec, cell_scenes, flow_field, make_grid


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--loop-cells", type=int, default=16)
    parser.add_argument("--seed", type=int, default=2026)
    parser.add_argument("--skip-pybullet", action="store_true")
    args = parser.parse_args()
    torch.set_num_threads(1)
    raw = load_policy(paths.RAW_POLICY)
    cfg = raw.env_config
    scene = evaluation_scenes(args.seed, 1, cfg)[0]
    spec = GridSpec()
    grid = make_grid(scene, spec)
    cells = len(cell_scenes(scene, grid, cfg)[0])

    t0 = time.perf_counter()
    field = flow_field(raw.act, scene, cfg, spec)
    batched = time.perf_counter() - t0
    steps = sum(len(t) for t in field.trajectories)
    print(f"full grid {grid.nx} x {grid.ny} ({cells} traversable cells, {steps} rollout steps), "
          f"planar lidar: {batched:.1f} s (target <= 30 s)")
    if not args.skip_pybullet:
        t0 = time.perf_counter()
        flow_field(raw.act, scene, cfg, GridSpec(lidar="pybullet"))
        print(f"full grid, pybullet lidar: {time.perf_counter() - t0:.1f} s")

    # Per-cell loop: the same computation one cell at a time (a 1 x 1 grid per cell centre).
    xs, ys = grid.centres
    picked = [(x, y) for y in ys[::6] for x in xs[::6]][: args.loop_cells]
    t0 = time.perf_counter()
    done = 0
    for x, y in picked:
        one = GridSpec(resolution=spec.resolution, size=spec.resolution, centre=(x, y))
        try:
            flow_field(raw.act, scene, cfg, one)
            done += 1
        except ValueError:  # the cell is not traversable
            pass
    per_cell = (time.perf_counter() - t0) / max(done, 1)
    print(f"per-cell loop: {per_cell:.2f} s per cell over {done} cells -> {per_cell * cells:.0f} s "
          f"for the full grid; batched is {per_cell * cells / batched:.1f}x faster")


if __name__ == "__main__":
    main()

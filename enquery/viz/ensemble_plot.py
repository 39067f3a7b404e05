"""Paper figure "a3": the trajectories of all ensemble members for one room, several starts."""

from __future__ import annotations

from collections.abc import Sequence

import matplotlib.pyplot as plt
import numpy as np

from enquery.envs.config import EnvConfig
from enquery.envs.scene import Scene
from enquery.rollouts.rollout import PolicyFn, rollout
from enquery.rollouts.trajectory import Trajectory
from enquery.viz.trajectory_plot import plot_trajectories


def member_trajectories(policies: Sequence[PolicyFn], scenes: Sequence[Scene],
                        config: EnvConfig) -> list[list[Trajectory]]:
    """[start][member] trajectories: each member rolled out from every start."""
    per_member = [rollout(p, scenes, config, policy_id=f"member_{i}")
                  for i, p in enumerate(policies)]
    return [[per_member[m][s] for m in range(len(policies))] for s in range(len(scenes))]


def plot_ensemble_trajectories(policies: Sequence[PolicyFn], scenes: Sequence[Scene],
                               config: EnvConfig, title: str = "") -> np.ndarray:
    """One panel per start (same room), one line per member."""
    runs = member_trajectories(policies, scenes, config)
    fig, axes = plt.subplots(1, len(scenes), figsize=(5.5 * len(scenes), 5.5), squeeze=False)
    for ax, scene, trajs in zip(axes[0], scenes, runs, strict=True):
        labels = [f"pi_{i}: {t.outcome}, min d_h {t.min_human_distance:.2f} m"
                  for i, t in enumerate(trajs)]
        plot_trajectories(scene, trajs, config, labels=labels, ax=ax)
        sx, sy, th = scene.start
        ax.plot(sx, sy, "ko", ms=6)
        ax.arrow(sx, sy, 0.4 * np.cos(th), 0.4 * np.sin(th), width=0.03, color="k", zorder=5)
    if title:
        fig.suptitle(title)
    return axes


def three_starts(scene: Scene, rng: np.random.Generator, config: EnvConfig,
                 radius: float = 1.5) -> list[Scene]:
    """The scene from its own start and two starts moved up to ``radius`` metres (valid ones)."""
    from enquery.envs.scene import scene_problems

    out = [scene]
    while len(out) < 3:
        x = scene.start[0] + rng.uniform(-radius, radius)
        y = scene.start[1] + rng.uniform(-radius, radius)
        gx, gy = scene.goal
        heading = float(np.arctan2(gy - y, gx - x) + rng.uniform(-0.5, 0.5))
        candidate = scene.with_start(float(x), float(y), heading)
        if not scene_problems(candidate, config):
            out.append(candidate)
    return out

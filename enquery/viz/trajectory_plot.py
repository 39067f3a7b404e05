"""Top-down matplotlib view of a scene with trajectories, the human, obstacles and the goal."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Polygon

from enquery.envs.config import EnvConfig
from enquery.envs.scene import Scene
from enquery.fileio import atomic_path
from enquery.rollouts.trajectory import Trajectory

OUTCOME_MARKERS = {"success": "*", "collision": "x", "timeout": "s", "unfinished": "o"}


def cube_corners(x: float, y: float, size: float, yaw: float) -> np.ndarray:
    """The four corners (4, 2) of a rotated square."""
    h = size / 2
    local = np.array([[-h, -h], [h, -h], [h, h], [-h, h]])
    rot = np.array([[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]])
    return local @ rot.T + np.array([x, y])


def draw_scene(ax: Axes, scene: Scene, config: EnvConfig, show_start: bool = True) -> None:
    """Obstacles (grey), human (red), goal (blue star with its tolerance), start (black)."""
    for o in scene.obstacles:
        ax.add_patch(Polygon(cube_corners(o.x, o.y, o.size, o.yaw), closed=True,
                             facecolor="0.55", edgecolor="0.2", zorder=3))
    ax.add_patch(Circle(scene.human, config.human_radius, color="tab:red", zorder=4,
                        label="human"))
    ax.add_patch(Circle(scene.goal, config.goal_tolerance, fill=False, ls="--",
                        edgecolor="tab:blue", zorder=4))
    ax.plot(*scene.goal, marker="*", color="tab:blue", ms=14, zorder=5, ls="none", label="goal")
    if show_start:
        sx, sy, th = scene.start
        ax.add_patch(Circle((sx, sy), config.robot_radius, fill=False, edgecolor="k", zorder=5))
        ax.arrow(sx, sy, 0.4 * np.cos(th), 0.4 * np.sin(th), width=0.03, color="k", zorder=5)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")


def scene_extent(scene: Scene, trajectories: Sequence[Trajectory], margin: float = 1.5) -> tuple:
    """Axis limits that show the scene and the paths with a margin."""
    pts = [scene.start[:2], scene.goal, scene.human] + [(o.x, o.y) for o in scene.obstacles]
    xy = np.array(pts, dtype=float)
    for t in trajectories:
        xy = np.vstack([xy, t.poses[:, :2]])
    lo, hi = xy.min(axis=0) - margin, xy.max(axis=0) + margin
    return lo[0], hi[0], lo[1], hi[1]


def plot_trajectories(
    scene: Scene,
    trajectories: Sequence[Trajectory],
    config: EnvConfig | None = None,
    labels: Sequence[str] | None = None,
    title: str = "",
    ax: Axes | None = None,
) -> Axes:
    """Draw ``trajectories`` (all in ``scene``'s room) on ``ax`` (a new figure when None)."""
    cfg = config or EnvConfig()
    if ax is None:
        _, ax = plt.subplots(figsize=(6, 6))
    draw_scene(ax, scene, cfg, show_start=len({t.scene.start for t in trajectories}) <= 1)
    colors = plt.get_cmap("tab10")
    for i, traj in enumerate(trajectories):
        label = labels[i] if labels else f"{traj.outcome} ({len(traj)} steps)"
        xy = traj.poses[:, :2]
        ax.plot(xy[:, 0], xy[:, 1], color=colors(i % 10), lw=1.8, label=label, zorder=6)
        ax.plot(*xy[-1], marker=OUTCOME_MARKERS[traj.outcome], color=colors(i % 10), ms=9,
                zorder=7)
    x0, x1, y0, y1 = scene_extent(scene, trajectories)
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    if title:
        ax.set_title(title)
    return ax


def save_figure(ax: Axes, path: Path) -> Path:
    """Write the figure of ``ax`` atomically (temp file, then rename)."""
    path = Path(path)
    fig = ax.get_figure(root=True)
    if not isinstance(fig, Figure):
        raise TypeError("axes without a figure")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=120, format=path.suffix.lstrip(".") or "png")
    plt.close(fig)
    return path


def plot_grid(trajectories: Sequence[Trajectory], config: EnvConfig | None = None,
              title: str = "", columns: int = 2) -> np.ndarray:
    """One panel per trajectory, each in its own scene; returns the axes array."""
    n = len(trajectories)
    cols = min(columns, n)
    rows = (n + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(5 * cols, 5 * rows), squeeze=False)
    for ax, traj in zip(axes.flat, trajectories, strict=False):
        plot_trajectories(traj.scene, [traj], config, ax=ax,
                          title=f"{traj.outcome}, min d_h {traj.min_human_distance:.2f} m")
    for ax in list(axes.flat)[n:]:
        ax.set_visible(False)
    if title:
        fig.suptitle(title)
    return axes


def save_grid(axes: np.ndarray, path: Path) -> Path:
    """Save a figure atomically (PNG by the suffix) and close it."""
    return save_figure(axes.flat[0], path)

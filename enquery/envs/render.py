"""A top-down picture of a scene in numpy (``render_mode="rgb_array"``): no display, no GL.

The view is a square of ``extent`` metres centred between the start and the goal; cubes are
grey, the human red with its 1 m personal-space ring, the goal green with its tolerance, the
path so far blue and the robot a dark-blue disc with a white heading tick.
"""

from __future__ import annotations

import itertools
import math

import numpy as np

from enquery.envs.config import EnvConfig
from enquery.envs.scene import Scene

BACKGROUND = (245, 245, 240)
OBSTACLE = (120, 120, 120)
HUMAN = (210, 60, 50)
GOAL = (60, 170, 80)
PATH = (70, 120, 220)
ROBOT = (20, 40, 120)


def _grid(size: int, centre: tuple[float, float], extent: float) -> tuple[np.ndarray, np.ndarray]:
    """World coordinates (x, y) of every pixel centre; row 0 is the top (largest y)."""
    step = extent / size
    xs = centre[0] - extent / 2 + step * (np.arange(size) + 0.5)
    ys = centre[1] + extent / 2 - step * (np.arange(size) + 0.5)
    return np.meshgrid(xs, ys)


def render_scene(scene: Scene, config: EnvConfig, pose: tuple[float, float, float],
                 path: np.ndarray | None = None, size: int = 400,
                 extent: float | None = None) -> np.ndarray:
    """An RGB image (size, size, 3) uint8 of ``scene`` with the robot at ``pose`` and the
    ``path`` (K, 2) it drove so far."""
    sx, sy, _ = scene.start
    centre = ((sx + scene.goal[0]) / 2, (sy + scene.goal[1]) / 2)
    extent = extent or max(6.0, math.dist((sx, sy), scene.goal) + 4.0)
    x, y = _grid(size, centre, extent)
    image = np.empty((size, size, 3), dtype=np.uint8)
    image[:] = BACKGROUND
    for ob in scene.obstacles:  # rotated squares
        c, s = math.cos(ob.yaw), math.sin(ob.yaw)
        u, v = c * (x - ob.x) + s * (y - ob.y), -s * (x - ob.x) + c * (y - ob.y)
        image[(np.abs(u) <= ob.half_size) & (np.abs(v) <= ob.half_size)] = OBSTACLE
    hx, hy = scene.human
    d_human = np.hypot(x - hx, y - hy)
    image[np.abs(d_human - 1.0) <= extent / size] = HUMAN  # personal-space ring
    image[d_human <= config.human_radius] = HUMAN
    d_goal = np.hypot(x - scene.goal[0], y - scene.goal[1])
    image[np.abs(d_goal - config.goal_tolerance) <= extent / size] = GOAL
    image[d_goal <= 0.1] = GOAL
    if path is not None and len(path) > 1:  # points every half pixel, stamped 3 px wide
        step = extent / size
        points = [np.linspace(a, b, max(2, int(math.dist(a, b) / (step / 2)) + 1))
                  for a, b in itertools.pairwise(path)]
        pts = np.concatenate(points)
        cols = ((pts[:, 0] - (centre[0] - extent / 2)) / step).astype(int)
        rows = (((centre[1] + extent / 2) - pts[:, 1]) / step).astype(int)
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                rr, cc = rows + dr, cols + dc
                inside = (rr >= 0) & (rr < size) & (cc >= 0) & (cc < size)
                image[rr[inside], cc[inside]] = PATH
    rx, ry, heading = pose
    image[np.hypot(x - rx, y - ry) <= config.robot_radius] = ROBOT
    for k in np.linspace(0.0, config.robot_radius, 12):
        px, py = rx + float(k) * math.cos(heading), ry + float(k) * math.sin(heading)
        image[np.hypot(x - px, y - py) <= 0.03] = (255, 255, 255)
    return image

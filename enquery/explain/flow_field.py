"""Flow field and traversal counts of a policy over a scene grid (paper: "Explainability
Navigation Plot").

Every traversable cell centre gets a robot facing the goal. With the forward velocity held at
zero only the angular command acts, and the heading settles like a compass needle; where it
keeps oscillating, the direction is the middle of the oscillation range. The policy's forward
velocity at the settled heading is the arrow's magnitude. Then the full policy drives from every
cell and each cell counts the rollouts that pass through it. All cells run as one batch.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from enquery.envs.batch import NavBatch
from enquery.envs.config import EnvConfig
from enquery.envs.geometry import disc_box_distance
from enquery.envs.scene import Scene, validate_scene
from enquery.errors import InvalidInputError
from enquery.rollouts.rollout import PolicyFn, rollout
from enquery.rollouts.trajectory import Trajectory


@dataclass(frozen=True)
class GridSpec:
    """A square grid of ``size`` metres at ``resolution``, centred on the scene."""

    resolution: float = 0.25
    size: float = 12.0
    settle_steps: int = 40  # angular-only steps before the direction is read
    settle_window: int = 12  # the last steps whose heading range is the oscillation
    max_steps: int = 500
    lidar: str = "planar"  # "pybullet" for the reference sensor (slower)
    centre: tuple[float, float] | None = None  # default: the middle of the scene's objects

    def __post_init__(self) -> None:
        if self.resolution <= 0 or self.size <= 0:
            raise InvalidInputError(f"grid resolution and size must be positive: {self}")
        if not 1 <= self.settle_window <= self.settle_steps:
            raise InvalidInputError(f"need 1 <= settle_window <= settle_steps: {self}")


@dataclass(frozen=True)
class Grid:
    """The stream plot's grid of cells over a scene."""
    x0: float
    y0: float
    resolution: float
    nx: int
    ny: int

    @property
    def centres(self) -> tuple[np.ndarray, np.ndarray]:
        """Cell centre coordinates, 1D each (x: nx, y: ny)."""
        return (self.x0 + (np.arange(self.nx) + 0.5) * self.resolution,
                self.y0 + (np.arange(self.ny) + 0.5) * self.resolution)

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """(xmin, xmax, ymin, ymax) of the grid [m]."""
        return (self.x0, self.x0 + self.nx * self.resolution,
                self.y0, self.y0 + self.ny * self.resolution)

    def cell_index(self, xy: np.ndarray) -> np.ndarray:
        """Flat cell index of points (N, 2); -1 outside the grid."""
        ix = np.floor((xy[:, 0] - self.x0) / self.resolution).astype(np.int64)
        iy = np.floor((xy[:, 1] - self.y0) / self.resolution).astype(np.int64)
        inside = (ix >= 0) & (ix < self.nx) & (iy >= 0) & (iy < self.ny)
        return np.where(inside, iy * self.nx + ix, -1)


@dataclass(frozen=True)
class FlowField:
    """A stream plot's data: per cell the settled direction and speed, and how often rollouts
    passed through it."""
    grid: Grid
    traversable: np.ndarray  # (ny, nx) bool
    direction: np.ndarray  # (ny, nx) settled heading [rad]; NaN where none
    speed: np.ndarray  # (ny, nx) commanded forward velocity [m/s] at the settled heading
    counts: np.ndarray  # (ny, nx) rollouts passing through each cell
    trajectories: tuple[Trajectory, ...]


def make_grid(scene: Scene, spec: GridSpec) -> Grid:
    """The grid of a ``GridSpec`` centred on ``scene``."""
    pts = np.array([scene.start[:2], scene.goal, scene.human]
                   + [(o.x, o.y) for o in scene.obstacles], dtype=float)
    centre = (pts.min(axis=0) + pts.max(axis=0)) / 2 if spec.centre is None else np.array(spec.centre)
    n = max(1, round(spec.size / spec.resolution))
    half = n * spec.resolution / 2
    return Grid(float(centre[0] - half), float(centre[1] - half), spec.resolution, n, n)


def traversable(scene: Scene, grid: Grid, config: EnvConfig) -> np.ndarray:
    """(ny, nx): cells whose centre is a valid robot start in ``scene`` (the start checks of
    :func:`scene_problems`, for all cells at once; the scene itself must be valid)."""
    validate_scene(scene, config)
    xs, ys = grid.centres
    gx, gy = np.meshgrid(xs, ys)
    r = config.robot_radius
    ok = np.hypot(gx - scene.human[0], gy - scene.human[1]) > r + config.human_radius
    ok &= np.hypot(gx - scene.goal[0], gy - scene.goal[1]) > config.goal_tolerance
    for o in scene.obstacles:
        ok &= disc_box_distance(gx, gy, *np.array([o.x, o.y, o.half_size, o.yaw])) > r
    return ok


def cell_scenes(scene: Scene, grid: Grid, config: EnvConfig) -> tuple[list[Scene], np.ndarray]:
    """A scene per traversable cell (robot at the centre, facing the goal) and the mask."""
    mask = traversable(scene, grid, config)
    xs, ys = grid.centres
    iy, ix = np.nonzero(mask)
    x, y = xs[ix], ys[iy]
    headings = np.arctan2(scene.goal[1] - y, scene.goal[0] - x)
    scenes = [replace(scene, start=(float(a), float(b), float(h)))
              for a, b, h in zip(x, y, headings, strict=True)]
    return scenes, mask


def settle(policy: PolicyFn, scenes: list[Scene], config: EnvConfig,
           spec: GridSpec) -> tuple[np.ndarray, np.ndarray]:
    """Settled headings (NaN where the robot keeps spinning) and forward velocities."""
    nav = NavBatch(config, lidar=spec.lidar)
    obs = nav.reset(scenes)
    headings = np.empty((spec.settle_steps + 1, len(scenes)))
    headings[0] = nav.heading
    for t in range(spec.settle_steps):
        action = np.asarray(policy(obs), dtype=float).reshape(-1, 2).copy()
        action[:, 0] = -1.0  # forward velocity zero: only the angular command acts
        obs, *_ = nav.step(action)
        headings[t + 1] = nav.heading
    window = np.unwrap(headings, axis=0)[-spec.settle_window:]
    lo, hi = window.min(axis=0), window.max(axis=0)
    direction = np.where(hi - lo < math.pi, (lo + hi) / 2, np.nan)
    # The forward velocity the policy commands once it faces its settled direction.
    facing = np.where(np.isnan(direction), nav.heading, direction)
    settled = [replace(s, start=(s.start[0], s.start[1], float(h)))
               for s, h in zip(scenes, facing, strict=True)]
    final = np.asarray(policy(nav.reset(settled)), dtype=float).reshape(-1, 2)
    speed = nav.action_to_velocity(final)[0]
    nav.close()
    return direction, np.where(np.isnan(direction), 0.0, speed)


def traversal_counts(trajectories: list[Trajectory], grid: Grid) -> np.ndarray:
    """(ny, nx): for each cell, the number of trajectories whose poses enter it."""
    if not trajectories:
        return np.zeros((grid.ny, grid.nx), dtype=np.int64)
    ids = np.concatenate([np.full(len(t.poses), i) for i, t in enumerate(trajectories)])
    cells = grid.cell_index(np.concatenate([t.poses[:, :2] for t in trajectories]))
    keep = cells >= 0
    pairs = np.unique(ids[keep] * (grid.nx * grid.ny) + cells[keep])  # one count per rollout
    counts = np.bincount(pairs % (grid.nx * grid.ny), minlength=grid.nx * grid.ny)
    return counts.reshape(grid.ny, grid.nx)


def flow_field(policy: PolicyFn, scene: Scene, config: EnvConfig,
               spec: GridSpec | None = None) -> FlowField:
    """The flow field of ``policy`` on ``scene``, one batch of rollouts from every free cell:
    per cell the settled driving direction and commanded speed, and how many rollouts passed
    through it (the heat map)."""
    spec = spec or GridSpec()
    grid = make_grid(scene, spec)
    scenes, mask = cell_scenes(scene, grid, config)
    if not scenes:
        raise InvalidInputError("no traversable cell in the grid")
    direction, speed = settle(policy, scenes, config, spec)
    nav = NavBatch(config, lidar=spec.lidar)
    trajectories = rollout(policy, scenes, config, max_steps=spec.max_steps, batch=nav)
    nav.close()
    d_grid = np.full((grid.ny, grid.nx), np.nan)
    s_grid = np.zeros((grid.ny, grid.nx))
    d_grid[mask], s_grid[mask] = direction, speed
    return FlowField(grid, mask, d_grid, s_grid, traversal_counts(trajectories, grid),
                     tuple(trajectories))

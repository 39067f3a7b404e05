"""The explainability plot: planar lidar vs pybullet, settled directions, heat-map counts."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from enquery.envs import EnvConfig, Scene
from enquery.envs.batch import NavBatch
from enquery.envs.geometry import disc_box_distance
from enquery.envs.lidar import planar_lidar
from enquery.envs.scene import evaluation_scenes
from enquery.envs.world import WorldPool
from enquery.explain.flow_field import GridSpec, flow_field, make_grid
from enquery.rollouts.scripted import GoToGoalController
from enquery.viz.stream_plot import plot_stream_plots


def test_planar_lidar_agrees_with_pybullet(config: EnvConfig) -> None:
    rng = np.random.default_rng(3)
    pool = WorldPool(config)
    diffs = []
    for scene in evaluation_scenes(11, 6, config):
        n = 300
        x = scene.human[0] + rng.uniform(-4, 4, n)
        y = scene.human[1] + rng.uniform(-4, 4, n)
        h = rng.uniform(-math.pi, math.pi, n)
        free = np.hypot(x - scene.human[0], y - scene.human[1]) > config.robot_radius + config.human_radius
        for o in scene.obstacles:
            free &= disc_box_distance(x, y, o.x, o.y, o.half_size, o.yaw) > config.robot_radius
        x, y, h = x[free], y[free], h[free]
        diffs.append(np.abs(pool.room(scene).raw_lidar(x, y, h) - planar_lidar(scene, config, x, y, h)))
    pool.close()
    d = np.concatenate([a.ravel() for a in diffs])
    # Exact except where a ray grazes a cube corner (Bullet's convex cast reports a hit there).
    assert np.median(d) < 1e-5
    assert (d > 0.01).mean() < 0.005


def test_planar_batch_matches_pybullet_batch(config: EnvConfig, wall_scene: Scene) -> None:
    policy = GoToGoalController(config)
    out = []
    for lidar in ("pybullet", "planar"):
        nav = NavBatch(config, lidar=lidar)
        obs = nav.reset([wall_scene] * 3)
        for _ in range(20):
            obs, *_ = nav.step(policy(obs))
        out.append(obs)
        nav.close()
    assert np.abs(out[0] - out[1]).max() < 1e-3


def goal_ahead_scene() -> Scene:
    # The goal 5 m straight ahead, no obstacle, the human far off to the side.
    return Scene(start=(0.0, 0.0, 0.0), goal=(5.0, 0.0), human=(2.5, 5.5), obstacles=())


def test_settled_directions_point_to_the_goal(config: EnvConfig) -> None:
    scene = goal_ahead_scene()
    spec = GridSpec(resolution=0.5, size=3.0, centre=(1.5, 0.0), max_steps=40)
    field = flow_field(GoToGoalController(config), scene, config, spec)
    xs, ys = field.grid.centres
    gx, gy = np.meshgrid(xs, ys)
    bearing = np.arctan2(scene.goal[1] - gy, scene.goal[0] - gx)
    ok = field.traversable
    err = np.abs((field.direction - bearing + math.pi) % (2 * math.pi) - math.pi)
    assert ok.sum() == 36 and not np.isnan(field.direction[ok]).any()
    assert err[ok].max() < math.radians(5)
    assert (field.speed[ok] > 0.1).all()  # once facing the goal it drives


def test_shipped_policy_settles_towards_the_goal(config: EnvConfig) -> None:
    from enquery import paths
    from enquery.agents.policy_io import load_policy

    raw = load_policy(paths.RAW_POLICY)
    scene = goal_ahead_scene()
    spec = GridSpec(resolution=0.5, size=2.0, centre=(1.0, 0.0), max_steps=30)
    field = flow_field(raw.act, scene, raw.env_config, spec)
    xs, ys = field.grid.centres
    gx, gy = np.meshgrid(xs, ys)
    bearing = np.arctan2(scene.goal[1] - gy, scene.goal[0] - gx)
    err = np.abs((field.direction - bearing + math.pi) % (2 * math.pi) - math.pi)
    assert np.nanmedian(err) < math.radians(20)


def test_heat_map_counts_equal_traversals(config: EnvConfig, wall_scene: Scene, tmp_path: Path) -> None:
    spec = GridSpec(resolution=0.5, size=6.0, max_steps=60)
    field = flow_field(GoToGoalController(config), wall_scene, config, spec)
    grid = field.grid
    expected = np.zeros((grid.ny, grid.nx), dtype=int)
    for t in field.trajectories:
        seen = set()
        for x, y in t.poses[:, :2]:
            ix, iy = math.floor((x - grid.x0) / grid.resolution), math.floor((y - grid.y0) / grid.resolution)
            if 0 <= ix < grid.nx and 0 <= iy < grid.ny:
                seen.add((iy, ix))
        for cell in seen:
            expected[cell] += 1
    assert len(field.trajectories) == field.traversable.sum()
    assert np.array_equal(field.counts, expected)
    # Every rollout starts in its own cell, so each traversable cell counts itself at least.
    assert (field.counts[field.traversable] >= 1).all()
    assert not field.traversable[grid.cell_index(np.array([[1.5, 0.0]]))[0] // grid.nx,
                                 grid.cell_index(np.array([[1.5, 0.0]]))[0] % grid.nx]
    out = plot_stream_plots({"a": field, "b": field}, wall_scene, config, tmp_path / "sp.png")
    assert out.stat().st_size > 10_000


def test_traversable_cells_are_exactly_the_valid_starts(config: EnvConfig) -> None:
    from dataclasses import replace

    from enquery.envs.scene import scene_problems
    from enquery.explain.flow_field import traversable

    scene = evaluation_scenes(2026, 1, config)[0]
    grid = make_grid(scene, GridSpec(resolution=0.25, size=12.0))
    mask = traversable(scene, grid, config)
    xs, ys = grid.centres
    expected = np.array([[not scene_problems(replace(scene, start=(float(x), float(y), 0.0)), config)
                          for x in xs] for y in ys])
    assert np.array_equal(mask, expected) and 0 < mask.sum() < mask.size


def test_grid_is_centred_on_the_scene(wall_scene: Scene) -> None:
    grid = make_grid(wall_scene, GridSpec(resolution=0.25, size=12.0))
    assert (grid.nx, grid.ny) == (48, 48)
    x0, x1, y0, y1 = grid.extent
    assert x0 < wall_scene.start[0] < x1 and y0 < wall_scene.human[1] < y1


def test_streamplot_command(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from enquery import paths
    from enquery.cli import app

    out = tmp_path / "sp.png"
    result = CliRunner().invoke(app, ["streamplot", f"RAW={paths.RAW_POLICY}", "--scene", "2026:0",
                                      "--streamplot.resolution", "1.0", "--streamplot.size", "4",
                                      "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert out.stat().st_size > 10_000
    bad = CliRunner().invoke(app, ["streamplot", "--scene", "nonsense", "--out", str(out)])
    assert bad.exit_code != 0 and "neither a scene file nor SEED:INDEX" in bad.output

"""rerun recordings (.rrd) of rollouts, query pairs and stream plots.

Layout (2D, metres; timeline ``step``):

- ``{root}/scene/{obstacles,human,goal}`` static; ``{root}/robot`` and ``{root}/lidar`` per
  step; ``{root}/path`` the whole path (static), ``{root}/reward`` and ``{root}/reward_model``
  scalars per step;
- a query pair puts its two sides next to each other (``query_{id}/a``, ``query_{id}/b``, the
  second shifted in x);
- a stream plot is ``{root}/heat`` (cells coloured by traversal count) and ``{root}/flow``
  (arrows of the settled direction scaled by the commanded speed).

Files are written to a temporary name and renamed when complete.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path

import numpy as np

from enquery.envs.config import EnvConfig
from enquery.envs.lidar import ray_offsets
from enquery.envs.scene import Scene
from enquery.explain.flow_field import FlowField
from enquery.rollouts.trajectory import Trajectory
from enquery.viz.trajectory_plot import cube_corners

ScoreFn = Callable[[Trajectory], np.ndarray]
"""Per-step reward-model scores of a trajectory (T,), e.g. ``RewardModel.score``."""


@contextlib.contextmanager
def recording(out: Path, name: str = "enquery", spawn: bool = False) -> Iterator[object]:
    import rerun as rr

    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.tmp")
    rec = rr.RecordingStream(name)
    rec.save(str(tmp))
    try:
        yield rec
        rec.flush()
        rec.disconnect()
        tmp.replace(out)
    finally:
        tmp.unlink(missing_ok=True)
    if spawn:
        import subprocess

        subprocess.Popen(["rerun", str(out)])


def send_layout(rec: object, time_series: bool = True) -> None:
    """A default viewer layout: the 2D scene big, the per-step scalars below it."""
    import rerun as rr
    import rerun.blueprint as rrb

    assert isinstance(rec, rr.RecordingStream)
    views: list[rrb.View] = [rrb.Spatial2DView(origin="/", name="scene")]
    if time_series:
        views.append(rrb.TimeSeriesView(origin="/", name="reward and R_hat per step"))
    rec.send_blueprint(rrb.Blueprint(rrb.Vertical(*views, row_shares=[3, 1][: len(views)]),
                                     collapse_panels=True))


def log_scene(rec: object, root: str, scene: Scene, config: EnvConfig,
              offset: tuple[float, float] = (0.0, 0.0)) -> None:
    import rerun as rr

    assert isinstance(rec, rr.RecordingStream)
    shift = np.asarray(offset)
    strips = [np.vstack([c, c[:1]]) + shift
              for c in (cube_corners(o.x, o.y, o.size, o.yaw) for o in scene.obstacles)]
    if strips:
        rec.log(f"{root}/scene/obstacles", rr.LineStrips2D(strips, colors=[90, 90, 90]), static=True)
    rec.log(f"{root}/scene/human", rr.Points2D([np.asarray(scene.human) + shift],
                                               radii=config.human_radius, colors=[220, 40, 40]),
            static=True)
    rec.log(f"{root}/scene/goal", rr.Points2D([np.asarray(scene.goal) + shift],
                                              radii=config.goal_tolerance, colors=[40, 90, 220]),
            static=True)


def log_trajectory(rec: object, root: str, trajectory: Trajectory, config: EnvConfig,
                   score: ScoreFn | None = None, offset: tuple[float, float] = (0.0, 0.0)) -> None:
    """One episode under ``root``: scene, path, and per step robot, lidar rays and scalars."""
    import rerun as rr

    assert isinstance(rec, rr.RecordingStream)
    shift = np.asarray(offset)
    log_scene(rec, root, trajectory.scene, config, offset)
    xy = trajectory.poses[:, :2] + shift
    rec.log(f"{root}/path", rr.LineStrips2D([xy], colors=[30, 30, 30]), static=True)
    pooled = config.lidar_raw_rays // config.lidar_rays
    # One ray per pooled sector, drawn at the sector's middle angle with the sector's minimum.
    angles = ray_offsets(config).reshape(config.lidar_rays, pooled).mean(axis=1)
    lidar = trajectory.observations[:, config.polar_dim:] * config.lidar_range
    for t in range(len(trajectory) + 1):
        rec.set_time("step", sequence=t)
        x, y = xy[t]
        heading = trajectory.poses[t, 2]
        rec.log(f"{root}/robot", rr.Points2D([[x, y]], radii=config.robot_radius,
                                             colors=[20, 160, 80]))
        ends = np.stack([x + lidar[t] * np.cos(heading + angles),
                         y + lidar[t] * np.sin(heading + angles)], axis=1)
        rays = np.stack([np.tile([x, y], (len(ends), 1)), ends], axis=1)
        rec.log(f"{root}/lidar", rr.LineStrips2D(rays, colors=[250, 180, 0], radii=0.01))
    steps = np.arange(1, len(trajectory) + 1)
    if len(trajectory):
        rec.send_columns(f"{root}/reward", indexes=[rr.TimeColumn("step", sequence=steps)],
                         columns=rr.Scalars.columns(scalars=trajectory.rewards))
        if score is not None:
            rec.send_columns(f"{root}/reward_model",
                             indexes=[rr.TimeColumn("step", sequence=steps)],
                             columns=rr.Scalars.columns(scalars=score(trajectory)))


def log_rollouts(rec: object, trajectories: Sequence[Trajectory], config: EnvConfig,
                 score: ScoreFn | None = None, root: str = "episodes") -> list[str]:
    paths = []
    for i, t in enumerate(trajectories):
        path = f"{root}/{i:04d}"
        log_trajectory(rec, path, t, config, score)
        paths.append(path)
    return paths


def log_query_pair(rec: object, query_id: int, a: Trajectory, b: Trajectory, config: EnvConfig,
                   score: ScoreFn | None = None, gap: float = 2.0) -> None:
    """Both sides of a query in one view: side b shifted right of side a's scene."""
    xs = np.concatenate([a.poses[:, 0], [a.scene.goal[0], a.scene.human[0]]])
    xb = np.concatenate([b.poses[:, 0], [b.scene.goal[0], b.scene.human[0]]])
    shift = float(xs.max() - xb.min() + gap)
    log_trajectory(rec, f"query_{query_id}/a", a, config, score)
    log_trajectory(rec, f"query_{query_id}/b", b, config, score, offset=(shift, 0.0))


def log_flow_field(rec: object, root: str, field: FlowField, scene: Scene, config: EnvConfig) -> None:
    import matplotlib
    import rerun as rr

    assert isinstance(rec, rr.RecordingStream)
    log_scene(rec, root, scene, config)
    xs, ys = field.grid.centres
    gx, gy = np.meshgrid(xs, ys)
    seen = field.counts > 0
    level = np.log1p(field.counts[seen]) / max(np.log1p(field.counts.max()), 1e-9)
    colors = (matplotlib.colormaps["magma_r"](level)[:, :3] * 255).astype(np.uint8)
    rec.log(f"{root}/heat", rr.Points2D(np.stack([gx[seen], gy[seen]], 1),
                                        radii=field.grid.resolution / 2, colors=colors), static=True)
    ok = ~np.isnan(field.direction)
    vectors = np.stack([np.cos(field.direction[ok]), np.sin(field.direction[ok])], 1)
    vectors *= (field.speed[ok] / config.max_linear_velocity)[:, None] * field.grid.resolution
    rec.log(f"{root}/flow", rr.Arrows2D(origins=np.stack([gx[ok], gy[ok]], 1), vectors=vectors,
                                        colors=[0, 170, 200]), static=True)

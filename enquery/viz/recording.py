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
from typing import Any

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
    """A rerun recording stream writing to a temporary file beside ``out``, renamed into place when
    the block ends normally (optionally opened in the viewer)."""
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


# Distinct, bright colours (the viewer's background is near-black): one per policy or side.
PALETTE = ((80, 160, 255), (255, 150, 40), (90, 220, 120), (230, 90, 200), (250, 230, 80),
           (120, 230, 230))
PREFERRED = (255, 215, 0)


def send_layout(rec: object, roots: Sequence[str] = (), time_series: bool = True,
                max_views: int = 24, series: Sequence[str] | None = None,
                scored: bool = False) -> dict[str, list[str]]:
    """One 2D view per entry of ``roots`` (an episode, a query pair, a scene), in a grid,
    above the env's reward of every trajectory root in ``series`` (default ``roots``) and,
    when R_hat was logged (``scored``), R_hat on its own axis (the +20 goal reward would
    flatten it). Returns each view's name and the entity roots or paths it shows, so that a
    test can check that every view holds data."""
    import rerun as rr
    import rerun.blueprint as rrb

    assert isinstance(rec, rr.RecordingStream)
    shown = list(roots)[:max_views] or ["/"]
    spatial = [rrb.Spatial2DView(origin=f"/{r.strip('/')}", name=r.strip("/") or "scene")
               for r in shown]
    contents: dict[str, list[str]] = {r.strip("/") or "scene": [f"/{r.strip('/')}"] for r in shown}
    views: list[rrb.Container | rrb.View] = [rrb.Grid(*spatial) if len(spatial) > 1
                                            else spatial[0]]
    lines = [s.strip("/") for s in (roots if series is None else series)]
    if time_series and lines:
        plots = {"reward per step": [f"/{s}/reward" for s in lines]}
        if scored:
            plots["R_hat per step"] = [f"/{s}/reward_model" for s in lines]
        contents.update(plots)
        views.append(rrb.Horizontal(*(
            rrb.TimeSeriesView(origin="/", contents=[f"+ {e}" for e in entities], name=name)
            for name, entities in plots.items())))
    rec.send_blueprint(rrb.Blueprint(rrb.Vertical(*views, row_shares=[3, 1][: len(views)]),
                                     collapse_panels=True))
    return contents


def send_source(rec: object, kind: str, **values: Any) -> None:
    """What the recording shows, as a recording property (``/__properties/source`` for rerun's
    readers): the artefact's kind, name, version and content hash."""
    import rerun as rr

    assert isinstance(rec, rr.RecordingStream)
    rec.send_property("source", rr.AnyValues(kind=kind, **values))


def log_scene(rec: object, root: str, scene: Scene, config: EnvConfig,
              offset: tuple[float, float] = (0.0, 0.0)) -> None:
    """The scene's cubes, human and goal under ``ROOT/scene`` (static)."""
    import rerun as rr

    assert isinstance(rec, rr.RecordingStream)
    shift = np.asarray(offset)
    strips = [np.vstack([c, c[:1]]) + shift
              for c in (cube_corners(o.x, o.y, o.size, o.yaw) for o in scene.obstacles)]
    if strips:
        rec.log(f"{root}/scene/obstacles", rr.LineStrips2D(strips, colors=[170, 170, 170],
                                                           radii=0.02), static=True)
    rec.log(f"{root}/scene/human", rr.Points2D([np.asarray(scene.human) + shift],
                                               radii=config.human_radius, colors=[230, 60, 60],
                                               labels=["human"]), static=True)
    rec.log(f"{root}/scene/goal", rr.Points2D([np.asarray(scene.goal) + shift],
                                              radii=config.goal_tolerance, colors=[60, 200, 90],
                                              labels=["goal"]), static=True)


def _set_time(rec: Any, step: int, config: EnvConfig) -> None:
    rec.set_time("step", sequence=step)
    rec.set_time("time", duration=step * config.dt)  # seconds of simulated time


def log_trajectory(rec: object, root: str, trajectory: Trajectory, config: EnvConfig,
                   score: ScoreFn | None = None, offset: tuple[float, float] = (0.0, 0.0),
                   colour: tuple[int, int, int] = PALETTE[0], label: str = "") -> None:
    """One episode under ``root``: scene, path (in ``colour``), and per step the robot with
    its heading, the lidar rays and the scalars, on a ``step`` and a seconds ``time`` line."""
    import rerun as rr

    assert isinstance(rec, rr.RecordingStream)
    shift = np.asarray(offset)
    log_scene(rec, root, trajectory.scene, config, offset)
    xy = trajectory.poses[:, :2] + shift
    rec.log(f"{root}/path", rr.LineStrips2D([xy], colors=[colour], radii=0.04,
                                            labels=[label] if label else None), static=True)
    pooled = config.lidar_raw_rays // config.lidar_rays
    # One ray per pooled sector, drawn at the sector's middle angle with the sector's minimum.
    angles = ray_offsets(config).reshape(config.lidar_rays, pooled).mean(axis=1)
    lidar = trajectory.observations[:, config.polar_dim:] * config.lidar_range
    for t in range(len(trajectory) + 1):
        _set_time(rec, t, config)
        x, y = xy[t]
        heading = trajectory.poses[t, 2]
        rec.log(f"{root}/robot", rr.Points2D([[x, y]], radii=config.robot_radius,
                                             colors=[colour]))
        rec.log(f"{root}/heading", rr.Arrows2D(
            origins=[[x, y]], vectors=[[0.5 * np.cos(heading), 0.5 * np.sin(heading)]],
            colors=[255, 255, 255], radii=0.03))
        ends = np.stack([x + lidar[t] * np.cos(heading + angles),
                         y + lidar[t] * np.sin(heading + angles)], axis=1)
        rays = np.stack([np.tile([x, y], (len(ends), 1)), ends], axis=1)
        rec.log(f"{root}/lidar", rr.LineStrips2D(rays, colors=[250, 180, 0, 50], radii=0.004))
    steps = np.arange(1, len(trajectory) + 1)
    if len(trajectory):
        index = [rr.TimeColumn("step", sequence=steps),
                 rr.TimeColumn("time", duration=steps * config.dt)]
        rec.send_columns(f"{root}/reward", indexes=index,
                         columns=rr.Scalars.columns(scalars=trajectory.rewards))
        if score is not None:
            rec.send_columns(f"{root}/reward_model", indexes=index,
                             columns=rr.Scalars.columns(scalars=score(trajectory)))


def log_rollouts(rec: object, trajectories: Sequence[Trajectory], config: EnvConfig,
                 score: ScoreFn | None = None, root: str = "episodes",
                 colour: tuple[int, int, int] = PALETTE[0]) -> list[str]:
    """Each trajectory under ``root/NNNN``; returns those roots (one view each)."""
    paths = []
    for i, t in enumerate(trajectories):
        path = f"{root}/{i:04d}"
        log_trajectory(rec, path, t, config, score, colour=colour, label=t.policy_id)
        paths.append(path)
    return paths


def log_policies_by_scene(rec: object, rollouts: dict[str, Sequence[Trajectory]],
                          config: EnvConfig) -> list[str]:
    """Several policies on the same scenes: scene i under ``scene_NNNN`` with one path per
    policy (``scene_NNNN/POLICY``), each policy in its own colour; returns the scene roots."""
    roots: list[str] = []
    for k, (name, trajectories) in enumerate(rollouts.items()):
        for i, t in enumerate(trajectories):
            root = f"scene_{i:04d}"
            log_trajectory(rec, f"{root}/{name}", t, config,
                           colour=PALETTE[k % len(PALETTE)], label=name)
            if root not in roots:
                roots.append(root)
    return roots


def log_query_pair(rec: object, query_id: int, a: Trajectory, b: Trajectory, config: EnvConfig,
                   score: ScoreFn | None = None, gap: float = 2.0,
                   preference: float | None = None, teacher: str = "") -> str:
    """Both sides of a query in one view, side b shifted right of side a's scene, in two
    colours, each framed and named; with ``preference`` (1 = a, 0 = b, 0.5 = equal) the
    preferred side's frame is gold and says so. Returns the pair's root."""
    import rerun as rr

    assert isinstance(rec, rr.RecordingStream)
    root = f"query_{query_id}"
    xs = np.concatenate([a.poses[:, 0], [a.scene.goal[0], a.scene.human[0]]])
    xb = np.concatenate([b.poses[:, 0], [b.scene.goal[0], b.scene.human[0]]])
    shift = float(xs.max() - xb.min() + gap)
    by = f" by {teacher}" if teacher else ""
    for side, t, offset, colour, wins in (("a", a, 0.0, PALETTE[0], preference == 1.0),
                                           ("b", b, shift, PALETTE[1], preference == 0.0)):
        log_trajectory(rec, f"{root}/{side}", t, config, score, offset=(offset, 0.0),
                       colour=colour, label=side.upper())
        pts = np.vstack([t.poses[:, :2], [t.scene.goal, t.scene.human]]) + np.array([offset, 0.0])
        low, high = pts.min(axis=0) - 0.8, pts.max(axis=0) + 0.8
        text = (f"{side.upper()}: preferred{by}" if wins else
                f"{side.upper()}: equal{by}" if preference == 0.5 else side.upper())
        rec.log(f"{root}/{side}/frame", rr.Boxes2D(
            mins=[low], sizes=[high - low], labels=[text], radii=0.05 if wins else 0.02,
            colors=[PREFERRED if wins else colour]), static=True)
    if preference is not None:  # queryable, not only frame text: 1 = a, 0 = b, 0.5 = equal
        rec.log(f"{root}/label", rr.AnyValues(query_id=query_id, preference=float(preference),
                                              teacher=teacher), static=True)
    return root


def log_flow_field(rec: object, root: str, field: FlowField, scene: Scene, config: EnvConfig) -> None:
    """A stream plot under ``root``: the traversal heat map as coloured cells and the settled
    directions as arrows."""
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

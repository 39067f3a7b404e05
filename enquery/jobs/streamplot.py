"""The stream-plot job: flow fields of named policies on one scene, drawn side by side."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

from enquery.agents.policy_io import load_policy
from enquery.configs.jobs import StreamPlotConfig, StreamPlotJob  # noqa: F401
from enquery.envs.config import EnvConfig
from enquery.envs.scene import Scene, evaluation_scenes
from enquery.explain.flow_field import GridSpec, flow_field
from enquery.fileio import check_output_file


def grid_spec(cfg: StreamPlotConfig) -> GridSpec:
    """The stream plot's grid as the flow field takes it."""
    return GridSpec(resolution=cfg.resolution, size=cfg.size, max_steps=cfg.max_steps,
                    lidar=cfg.lidar)


@dataclass(frozen=True)
class StreamPlotResult:
    """What a stream plot job wrote and how long it took."""
    out: Path
    panels: int
    cells: int
    wall_s: float


def run_streamplot(policies: dict[str, Path], scene: Scene | None, cfg: StreamPlotConfig,
                   out: Path, scene_seed: int = 2026, overwrite: bool = False,
                   owned: bool = False) -> StreamPlotResult:
    """One panel per ``policies`` entry (name -> folder) on ``scene`` (default: the first
    evaluation scene of ``scene_seed``). ``owned``: ``out`` lies in the caller's own run
    folder (the pipeline's), so the output-file rule is the run folder's."""
    from enquery.viz.stream_plot import plot_stream_plots

    if not owned:
        check_output_file(out, "stream-plot", overwrite, tuple(policies.values()))
    loaded = {name: load_policy(folder) for name, folder in policies.items()}
    config: EnvConfig = next(iter(loaded.values())).env_config
    room = scene if scene is not None else evaluation_scenes(scene_seed, 1, config)[0]
    t0 = time.perf_counter()
    fields = {n: flow_field(p.act, room, config, grid_spec(cfg)) for n, p in loaded.items()}
    plot_stream_plots(fields, room, config, out)
    cells = int(next(iter(fields.values())).traversable.sum())
    return StreamPlotResult(Path(out), len(fields), cells, round(time.perf_counter() - t0, 1))

"""The stream-plot job: flow fields of named policies on one scene, drawn side by side."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

from enquery.agents.policy_io import load_policy
from enquery.envs.config import EnvConfig
from enquery.envs.scene import Scene, evaluation_scenes
from enquery.errors import InvalidInputError
from enquery.explain.flow_field import GridSpec, flow_field
from enquery.fileio import check_output_file
from enquery.limits import check_limits, limit
from enquery.recipes import section


@dataclass(frozen=True)
class StreamPlotConfig:
    """The stream plot's grid: cell size, extent, rollout steps per cell, lidar backend."""
    resolution: float = 0.25  # grid cell edge [m]
    size: float = 12.0  # grid edge [m], centred on the scene
    max_steps: int = 500  # rollout steps per cell for the traversal heat map
    lidar: str = "planar"  # "planar" (exact 2D, numpy) or "pybullet"

    def __post_init__(self) -> None:
        check_limits(self)
        if not (0.05 <= self.resolution <= self.size <= 100.0) or self.max_steps < 1:
            raise InvalidInputError(f"0.05 <= resolution <= size <= 100 m and max_steps >= 1 "
                                    f"needed: {self}")
        if self.lidar not in ("planar", "pybullet"):
            raise InvalidInputError(f"lidar must be 'planar' or 'pybullet', got {self.lidar!r}")
        # One rollout per cell: the grid's cell count is the work (12 m at 0.25 m: 2,304).
        cells, bound = round(self.size / self.resolution) ** 2, limit("streamplot_cells")
        if bound is not None and cells > bound:
            raise InvalidInputError(
                f"streamplot.size / streamplot.resolution = {cells:,} grid cells (one rollout "
                f"each), above the bound {bound:,}; coarsen the grid or set "
                "ENQUERY_LIMIT_STREAMPLOT_CELLS to allow more")

    def grid(self) -> GridSpec:
        """The grid as the flow field takes it."""
        return GridSpec(resolution=self.resolution, size=self.size, max_steps=self.max_steps,
                        lidar=self.lidar)


@dataclass(frozen=True)
class StreamPlotResult:
    """What a stream plot job wrote and how long it took."""
    out: Path
    panels: int
    cells: int
    wall_s: float




@dataclass(frozen=True)
class StreamPlotJob:
    """The config of ``enquery streamplot``."""

    streamplot: StreamPlotConfig = section(StreamPlotConfig)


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
    fields = {n: flow_field(p.act, room, config, cfg.grid()) for n, p in loaded.items()}
    plot_stream_plots(fields, room, config, out)
    cells = int(next(iter(fields.values())).traversable.sum())
    return StreamPlotResult(Path(out), len(fields), cells, round(time.perf_counter() - t0, 1))

"""Drawing the explainability plot: traversal heat map, streamlines, scene on top."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes
from matplotlib.colors import LogNorm, Normalize

from enquery.envs.config import EnvConfig
from enquery.envs.scene import Scene
from enquery.errors import InvalidInputError
from enquery.explain.flow_field import FlowField
from enquery.fileio import atomic_path, png_software
from enquery.viz.trajectory_plot import draw_scene


def draw_flow_field(ax: Axes, field: FlowField, scene: Scene, config: EnvConfig,
                    norm: Normalize, title: str = "") -> object:
    """One stream plot panel: heat map, flow arrows and the scene."""
    g = field.grid
    heat = np.ma.masked_where(field.counts == 0, field.counts)
    image = ax.imshow(heat, origin="lower", extent=g.extent, cmap="magma_r", norm=norm,
                      interpolation="nearest", zorder=1)
    xs, ys = g.centres
    u = np.nan_to_num(field.speed * np.cos(field.direction))
    v = np.nan_to_num(field.speed * np.sin(field.direction))
    if np.any(u) or np.any(v):
        ax.streamplot(xs, ys, u, v, color="tab:cyan", density=1.6, linewidth=0.8,
                      arrowsize=0.8, zorder=2)
    draw_scene(ax, scene, config, show_start=False)
    ax.set_xlim(g.extent[0], g.extent[1])
    ax.set_ylim(g.extent[2], g.extent[3])
    if title:
        ax.set_title(title)
    return image


def plot_stream_plots(fields: Mapping[str, FlowField], scene: Scene, config: EnvConfig,
                      out: Path) -> Path:
    """One panel per policy, side by side, with one colour scale for all heat maps."""
    if not fields:
        raise InvalidInputError("no flow fields to plot")
    vmax = max(int(f.counts.max()) for f in fields.values()) or 1
    norm = LogNorm(vmin=1, vmax=max(vmax, 2))
    n = len(fields)
    fig, axes = plt.subplots(1, n, figsize=(5.2 * n + 0.8, 5.2), squeeze=False)
    image = None
    for ax, (name, field) in zip(axes[0], fields.items(), strict=True):
        image = draw_flow_field(ax, field, scene, config, norm, title=name)
    fig.colorbar(image, ax=axes[0].tolist(), shrink=0.85, label="rollouts through cell")  # type: ignore[arg-type]
    with atomic_path(Path(out)) as tmp:
        fig.savefig(tmp, dpi=110, bbox_inches="tight", metadata=png_software("stream-plot"))
    plt.close(fig)
    return Path(out)

"""Figures of the alignment table: paper "c2" (raw vs aligned trajectories from several starts)
and "c1"/"c1_bl" (stream plots of RAW, EnQ and BL side by side, one colour scale).

The aligned policy of each configuration shown is repeat 0: a fixed rule, not a pick of the
best-looking run.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from enquery.agents.policy_io import LoadedPolicy, load_policy
from enquery.envs.scene import evaluation_scenes
from enquery.explain.flow_field import GridSpec, flow_field
from enquery.viz.ensemble_plot import plot_ensemble_trajectories, three_starts
from enquery.viz.stream_plot import plot_stream_plots
from enquery.viz.trajectory_plot import save_grid


def table_policies(out: Path, raw_dir: Path, names: list[str]) -> dict[str, LoadedPolicy]:
    policies = {"RAW": load_policy(raw_dir)}
    for name in names:
        folder = out / "policies" / f"{name}_r0"
        if folder.is_dir():
            policies[name] = load_policy(folder)
    return policies


def c2_figure(policies: dict[str, LoadedPolicy], seed: int, path: Path, pair: tuple[str, str]) -> Path:
    chosen = [policies[n] for n in pair]
    config = chosen[0].env_config
    room = evaluation_scenes(seed, 1, config)[0]
    starts = three_starts(room, np.random.default_rng(seed), config)
    axes = plot_ensemble_trajectories([p.act for p in chosen], starts, config,
                                      title=f"pi_0 = {pair[0]}, pi_1 = {pair[1]} (repeat 0)")
    return save_grid(axes, path)


def stream_figure(policies: dict[str, LoadedPolicy], seed: int, path: Path,
                  spec: GridSpec | None = None) -> Path:
    config = policies["RAW"].env_config
    scene = evaluation_scenes(seed, 1, config)[0]
    fields = {n: flow_field(p.act, scene, config, spec) for n, p in policies.items()}
    return plot_stream_plots(fields, scene, config, path)


def write_figures(out: Path, raw_dir: Path, names: list[str], seed: int) -> list[Path]:
    policies = table_policies(out, raw_dir, names)
    written = []
    reference = next((n for n in names if n in policies), None)
    if reference is not None:
        written.append(c2_figure(policies, seed, out / "c2_trajectories.png", ("RAW", reference)))
    written.append(stream_figure(policies, seed, out / "c1_streamplots.png"))
    return written

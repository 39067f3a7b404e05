"""The demo job: pi_raw (or another policy) on a few seeded scenes, as a trajectory plot."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from enquery.configs.jobs import DemoConfig, DemoJob  # noqa: F401


def run_demo(policy: Path, out: Path, cfg: DemoConfig) -> dict[str, Any]:
    """Roll ``policy`` out on the demo scenes; write ``out/trajectories.png`` and
    ``out/metrics.json`` and return the metrics."""
    from enquery.agents.policy_io import load_policy
    from enquery.checkpoints.folder import claim_run_folder
    from enquery.envs import evaluation_scenes
    from enquery.evaluate import summarize
    from enquery.rollouts import rollout
    from enquery.viz.trajectory_plot import plot_grid, save_grid

    loaded = load_policy(policy)
    config = loaded.env_config
    trajectories = rollout(loaded.act, evaluation_scenes(cfg.seed, cfg.scenes, config), config,
                           policy_id="pi_raw")
    result = summarize(trajectories).to_dict()
    claim_run_folder(out, "demo")
    save_grid(plot_grid(trajectories, config, title="pi_raw on seeded scenes"),
              out / "trajectories.png")
    (out / "metrics.json").write_text(json.dumps(result, indent=2) + "\n")
    return result

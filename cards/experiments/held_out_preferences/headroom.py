"""How much room pi_raw leaves a preference for arriving sooner or driving at an even speed, on
validation scenes (seed 1001, never the reported ones):

    python cards/experiments/held_out_preferences/headroom.py   # ~30 s; headroom.txt
"""
import numpy as np

from enquery import paths
from enquery.agents.policy_io import load_policy
from enquery.evaluate.runner import evaluate_policy

raw = load_policy(paths.RAW_POLICY)
result, trajectories = evaluate_policy(raw.act, raw.env_config, 1001, 100)
arrived = [t for t in trajectories if t.outcome == "success"]
dt, top = raw.env_config.dt, raw.env_config.max_linear_velocity
steps = np.array([len(t) for t in arrived])
along_path = np.array([t.path_length / (top * dt) for t in arrived])
straight = np.array([np.linalg.norm(np.subtract(t.scene.goal, t.scene.start[:2])) / (top * dt)
                     for t in arrived])
speeds = [np.linalg.norm(np.diff(t.poses[:, :2], axis=0), axis=1) / dt for t in arrived]
changes = np.array([np.abs(np.diff(v)).sum() for v in speeds])
print(f"pi_raw on 100 validation scenes (seed 1001): SR {result.success_rate:.2f}")
print(f"steps to the goal: {steps.mean():.1f}; at top speed along its own path {along_path.mean():.1f}; "
      f"along the straight line {straight.mean():.1f}")
print(f"steps at >= 90 % of top speed: {np.mean(np.concatenate(speeds) >= 0.9 * top):.1%}; "
      f"total speed change per episode: median {np.median(changes):.2f} m/s, mean {changes.mean():.2f}")

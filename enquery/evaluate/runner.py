"""Run a deterministic policy on the fixed evaluation scenes of a seed."""

from __future__ import annotations

from enquery.envs.batch import NavBatch
from enquery.envs.config import EnvConfig
from enquery.envs.scene import evaluation_scenes
from enquery.evaluate.metrics import EvaluationResult, summarize
from enquery.rollouts.rollout import PolicyFn, rollout
from enquery.rollouts.trajectory import Trajectory


def evaluate_policy(policy: PolicyFn, config: EnvConfig, seed: int, episodes: int = 100,
                    batch: NavBatch | None = None,
                    policy_id: str = "") -> tuple[EvaluationResult, list[Trajectory]]:
    """All ``episodes`` scenes of ``seed`` in one batch; the same scenes for every policy."""
    scenes = evaluation_scenes(seed, episodes, config)
    trajectories = rollout(policy, scenes, config, batch=batch, policy_id=policy_id)
    return summarize(trajectories), trajectories

"""Run a deterministic policy on the fixed evaluation scenes of a seed."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from enquery.envs.batch import NavBatch
from enquery.envs.config import EnvConfig
from enquery.envs.scene import evaluation_scenes
from enquery.evaluate.metrics import EvaluationResult, summarize
from enquery.rollouts.rollout import PolicyFn, rollout
from enquery.rollouts.trajectory import Trajectory


def evaluate_policy(policy: PolicyFn, config: EnvConfig, seed: int, episodes: int = 100,
                    batch: NavBatch | None = None, policy_id: str = "",
                    lidar: str = "pybullet") -> tuple[EvaluationResult, list[Trajectory]]:
    """All ``episodes`` scenes of ``seed`` in one batch; the same scenes for every policy.
    Without ``batch``, one with the ``lidar`` backend is made (and closed) for the call."""
    scenes = evaluation_scenes(seed, episodes, config)
    nav = batch or NavBatch(config, lidar=lidar)
    try:
        trajectories = rollout(policy, scenes, config, batch=nav, policy_id=policy_id)
    finally:
        if batch is None:
            nav.close()
    return summarize(trajectories), trajectories


StackedPolicyFn = Callable[[np.ndarray], np.ndarray]  # (members, episodes, obs) -> (..., 2)


def evaluate_stacked(act: StackedPolicyFn, members: int, config: EnvConfig, seed: int,
                     episodes: int = 100, batch: NavBatch | None = None
                     ) -> list[tuple[EvaluationResult, list[Trajectory]]]:
    """``members`` stacked policies (an ensemble, or stacked alignment runs) on the same
    ``episodes`` scenes of ``seed``, all robots of all members in one batch: one actor pass
    and one ray batch per step for everyone. Per member, as :func:`evaluate_policy` gives it.
    ``batch`` (its lidar backend) is reused; without one, a planar batch is made and closed."""
    scenes = evaluation_scenes(seed, episodes, config)
    nav = batch or NavBatch(config, lidar="planar")
    full = np.zeros((members * episodes, config.obs_dim), dtype=np.float32)

    def policy(obs: np.ndarray) -> np.ndarray:
        # rollout hands over the robots still running; finished ones keep their last
        # observation here, and their actions are dropped.
        rows = np.flatnonzero(nav.active)
        full[rows] = obs
        out = np.asarray(act(full.reshape(members, episodes, -1))).reshape(members * episodes, 2)
        return out[rows]

    try:
        trajectories = rollout(policy, list(scenes) * members, config, batch=nav)
    finally:
        if batch is None:
            nav.close()
    per_member = [trajectories[m * episodes:(m + 1) * episodes] for m in range(members)]
    return [(summarize(t), t) for t in per_member]

"""Batched rollouts: step a policy on many robots at once and collect :class:`Trajectory` values."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from enquery.envs.batch import NavBatch
from enquery.envs.config import EnvConfig
from enquery.envs.scene import Scene
from enquery.rollouts.trajectory import Trajectory

PolicyFn = Callable[[np.ndarray], np.ndarray]
"""Maps a batch of observations (B, obs_dim) float32 to normalised actions (B, 2)."""


def rollout(
    policy: PolicyFn,
    scenes: Sequence[Scene],
    config: EnvConfig | None = None,
    *,
    max_steps: int | None = None,
    policy_id: str = "",
    batch: NavBatch | None = None,
) -> list[Trajectory]:
    """Run ``policy`` from the start of every scene until each episode ends; one trajectory each.

    All robots step together: one policy call and one ray batch per scene per step. ``max_steps``
    cuts episodes short (outcome "unfinished") without the timeout penalty.
    """
    nav = batch or NavBatch(config)
    cfg = nav.config
    horizon = min(max_steps or cfg.max_steps, cfg.max_steps)
    obs = nav.reset(scenes)
    b = len(scenes)
    observations = np.zeros((horizon + 1, b, cfg.obs_dim), dtype=np.float32)
    actions = np.zeros((horizon, b, 2), dtype=np.float32)
    rewards = np.zeros((horizon, b))
    poses = np.zeros((horizon + 1, b, 3))
    human = np.zeros((horizon + 1, b))
    goal = np.zeros((horizon + 1, b))
    loops = np.zeros((horizon, b), dtype=bool)
    length = np.zeros(b, dtype=np.int64)
    outcome = np.full(b, "unfinished", dtype=object)
    observations[0] = obs
    poses[0] = np.stack([nav.x, nav.y, nav.heading], axis=1)
    human[0] = nav.human_distance()
    goal[0] = nav.goal_distance()
    for t in range(horizon):
        active = nav.active.copy()
        if not active.any():
            break
        act = np.zeros((b, 2))
        act[active] = np.asarray(policy(obs[active]), dtype=float).reshape(-1, 2)
        obs, reward, _terminated, _truncated, info = nav.step(act)
        rows = np.flatnonzero(active)
        observations[t + 1, rows] = obs[rows]
        actions[t, rows] = act[rows]
        rewards[t, rows] = reward[rows]
        poses[t + 1, rows] = np.stack([nav.x[rows], nav.y[rows], nav.heading[rows]], axis=1)
        human[t + 1, rows] = info.human_distance[rows]
        goal[t + 1, rows] = info.goal_distance[rows]
        loops[t, rows] = info.loop[rows]
        length[rows] += 1
        outcome[rows[info.success[rows]]] = "success"
        outcome[rows[info.collision[rows]]] = "collision"
        outcome[rows[info.timeout[rows]]] = "timeout"
    out = []
    for i, scene in enumerate(scenes):
        n = int(length[i])
        out.append(Trajectory(
            scene=scene, observations=observations[: n + 1, i], actions=actions[:n, i],
            rewards=rewards[:n, i], poses=poses[: n + 1, i], human_distance=human[: n + 1, i],
            goal_distance=goal[: n + 1, i], loops=loops[:n, i], outcome=str(outcome[i]),
            policy_id=policy_id,
        ))
    return out


def rollout_scenes(policy: PolicyFn, scenes: Sequence[Scene], config: EnvConfig | None = None,
                   chunk: int = 256, **kwargs: object) -> list[Trajectory]:
    """:func:`rollout` over many scenes in chunks, bounding memory for long scene lists."""
    out: list[Trajectory] = []
    nav = NavBatch(config)
    try:
        for lo in range(0, len(scenes), chunk):
            out.extend(rollout(policy, scenes[lo: lo + chunk], nav.config, batch=nav, **kwargs))  # type: ignore[arg-type]
    finally:
        nav.close()
    return out

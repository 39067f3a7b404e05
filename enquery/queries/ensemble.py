"""EnQ queries (paper "Querying"): every ensemble member from the same start of a scene, drop
self-intersecting and colliding trajectories, and pair two of the rest at random."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from enquery.envs.config import EnvConfig
from enquery.envs.scene import Scene
from enquery.queries.types import QueryPair, SegmentRef
from enquery.rollouts.rollout import PolicyFn, rollout
from enquery.rollouts.trajectory import Trajectory


def usable(trajectory: Trajectory) -> bool:
    """Whether a trajectory may be a query side: it did not collide and never closed a loop."""
    return trajectory.outcome != "collision" and not trajectory.self_intersects


def ensemble_queries(members: Sequence[PolicyFn], scenes: Sequence[Scene], config: EnvConfig,
                     rng: np.random.Generator) -> tuple[list[Trajectory], list[QueryPair]]:
    """Roll out every member on every scene (batched per member); one pair per scene that has
    at least two usable trajectories. Returns the pool (scene-major, member-minor) and pairs."""
    per_member = [rollout(m, scenes, config, policy_id=f"member_{i}")
                  for i, m in enumerate(members)]
    pool: list[Trajectory] = []
    pairs: list[QueryPair] = []
    for s in range(len(scenes)):
        first = len(pool)
        pool.extend(per_member[m][s] for m in range(len(members)))
        ok = [first + m for m in range(len(members)) if usable(pool[first + m])]
        if len(ok) < 2:
            continue
        i, j = rng.choice(ok, size=2, replace=False)
        pairs.append(QueryPair(len(pairs), SegmentRef(int(i), 0, len(pool[i])),
                               SegmentRef(int(j), 0, len(pool[j]))))
    return pool, pairs

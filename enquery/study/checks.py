"""The obvious attention-check pairs: in one scene, pi_raw's clean arrival against a drive
into the person (a scripted collider), written as a trajectory pool and a query dataset whose
segment A is always the arrival."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from enquery.datasets.versions import Version
from enquery.envs.config import EnvConfig
from enquery.envs.scene import sample_scene
from enquery.errors import InvalidInputError
from enquery.queries.dataset import write_queries
from enquery.queries.types import QueryPair, SegmentRef
from enquery.rollouts import PolicyFn, rollout
from enquery.rollouts.trajectory import Trajectory

CHECK_METHOD = "obvious-check"
SCENES_PER_CHECK = 20  # give up when so few scenes give a collision beside a clean arrival


class Collider:
    """Drives straight at the person at full speed: a collision anyone would reject."""

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        turn = np.clip(4.0 * obs[:, 3], -1.0, 1.0)  # the human's bearing / pi
        return np.stack([np.ones(len(obs)), turn], axis=1).astype(np.float32)


def check_pairs(arrive: PolicyFn, config: EnvConfig, count: int, seed: int
                ) -> list[tuple[Trajectory, Trajectory]]:
    """``count`` (arrival, collision) pairs on seeded scenes where ``arrive`` reaches the goal
    without touching anything and the collider hits the person or an obstacle."""
    rng = np.random.default_rng([seed, 0xC4EC])
    found: list[tuple[Trajectory, Trajectory]] = []
    tried = 0
    while len(found) < count:
        if tried >= SCENES_PER_CHECK * count:
            raise InvalidInputError(f"{tried} scenes gave {len(found)} of {count} obvious check "
                                    "pairs (the policy rarely arrives cleanly where the collider "
                                    "crashes)")
        scenes = [sample_scene(rng, config) for _ in range(max(8, 2 * (count - len(found))))]
        tried += len(scenes)
        clean = rollout(arrive, scenes, config, policy_id="pi_raw")
        crash = rollout(Collider(), scenes, config, policy_id="collider")
        for a, b in zip(clean, crash, strict=True):
            if a.outcome == "success" and b.outcome == "collision" and len(found) < count:
                found.append((a, b))
    return found


def write_checks(pool_dir: Path, queries_dir: Path, pairs: list[tuple[Trajectory, Trajectory]],
                 command: str = "", seed: int = 0) -> Version:
    """The check pairs as a pool (arrival, collision, arrival, ...) and a query dataset over
    it (query i: episodes 2i and 2i + 1, whole)."""
    from enquery.datasets.pool import write_pool

    pool = [t for pair in pairs for t in pair]
    pool_v = write_pool(pool_dir, pool, command=command,
                        metadata={"source": "study attention checks", "seed": seed})
    refs = [QueryPair(i, SegmentRef(2 * i, 0, len(a)), SegmentRef(2 * i + 1, 0, len(b)))
            for i, (a, b) in enumerate(pairs)]
    return write_queries(queries_dir, pool_v, refs, method=CHECK_METHOD, command=command,
                         metadata={"seed": seed, "preferred": "A (the clean arrival)"})

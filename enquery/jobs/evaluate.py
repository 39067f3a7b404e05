"""The evaluate job: a deterministic policy, or every member of an ensemble, on the scenes of
one seed; an ensemble also reports its action diversity."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from enquery import paths
from enquery.agents.ensemble.io import is_ensemble, load_ensemble
from enquery.agents.policy_io import load_policy
from enquery.envs.batch import LIDAR_BACKENDS, NavBatch
from enquery.errors import InvalidInputError
from enquery.evaluate.runner import evaluate_policy
from enquery.jobs.train_ensemble import evaluate_members, members_diversity


@dataclass(frozen=True)
class EvaluateConfig:
    seed: int = 2026  # the reported scenes; model selection uses other seeds
    episodes: int = 100
    # "pybullet" (the reference sensor) or "planar" (exact 2D casting in numpy, ~10x faster;
    # agrees with pybullet except where a ray grazes a cube corner, see cards/benchmarks.md)
    lidar: str = "pybullet"

    def __post_init__(self) -> None:
        if self.episodes < 1 or self.seed < 0:
            raise InvalidInputError(f"episodes must be >= 1 and seed >= 0: {self}")
        if self.lidar not in LIDAR_BACKENDS:
            raise InvalidInputError(f"lidar must be one of {LIDAR_BACKENDS}, got {self.lidar!r}")


def _ensemble_buffer(config: dict[str, Any]) -> Path:
    """The replay buffer the ensemble trained from (relative records resolve against the
    home), falling back to pi_raw's shipped buffer."""
    recorded = Path(str(config.get("buffer", "")))
    for candidate in (recorded, paths.home() / recorded):
        if recorded.name and candidate.is_file():
            return candidate
    return paths.RAW_REPLAY_BUFFER


def evaluate_checkpoint(policy: Path, cfg: EvaluateConfig) -> dict[str, Any]:
    """Metrics of a policy folder, or per member and mean (and diversity) of an ensemble."""
    if is_ensemble(policy):
        members, config = load_ensemble(policy)
        results, mean = evaluate_members(members, cfg.seed, cfg.episodes, cfg.lidar)
        seed = int(config.get("ensemble", {}).get("seed", 0))
        diversity, states = members_diversity(members, _ensemble_buffer(config), seed)
        return {**mean, "diversity": diversity, "diversity_states": states,
                "episodes": cfg.episodes, "seed": cfg.seed, "lidar": cfg.lidar,
                "policy": paths.shown(policy),
                "members": [r.to_dict() for r in results]}
    loaded = load_policy(policy)
    nav = NavBatch(loaded.env_config, lidar=cfg.lidar)
    try:
        result, _ = evaluate_policy(loaded.act, loaded.env_config, cfg.seed, cfg.episodes,
                                    batch=nav)
    finally:
        nav.close()
    return {**result.to_dict(), "seed": cfg.seed, "lidar": cfg.lidar, "policy": paths.shown(policy)}

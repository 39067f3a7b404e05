"""The evaluate job: a deterministic policy, or every member of an ensemble, on the scenes of
one seed; an ensemble also reports its action diversity."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from enquery import paths
from enquery.agents.ensemble.io import is_ensemble, load_ensemble
from enquery.agents.policy_io import load_policy
from enquery.configs.jobs import EvaluateJob
from enquery.envs.batch import NavBatch
from enquery.errors import InvalidInputError
from enquery.evaluate.config import EvaluateConfig
from enquery.evaluate.runner import evaluate_policy
from enquery.jobs.train_ensemble import evaluate_members, members_diversity

__all__ = ["EvaluateConfig", "EvaluateJob", "evaluate_checkpoint"]


def _ensemble_buffer(config: dict[str, Any]) -> Path:
    """The replay buffer (file or dataset) the ensemble trained from (relative records resolve
    against the home), falling back to pi_raw's shipped buffer dataset."""
    recorded = Path(str(config.get("buffer", "")))
    for candidate in (recorded, paths.home() / recorded):
        if recorded.name and candidate.exists():
            return candidate
    return paths.RAW_BUFFER_DATASET


def evaluate_checkpoint(policy: Path, cfg: EvaluateConfig, teachers: tuple[str, ...] = (),
                        reward_model: Path | None = None,
                        against: Path | None = None, save_rollouts: Path | None = None,
                        command: str = "") -> dict[str, Any]:
    """Metrics of a policy folder, or per member and mean (and diversity) of an ensemble. With
    ``teachers`` or ``reward_model``, a policy is also judged against ``against`` (pi_raw by
    default) on the same scenes: each teacher's win rate, and P[policy > against] under the
    reward model (:mod:`enquery.evaluate.preference`). ``save_rollouts``: the policy's
    trajectories as a new version of a trajectory pool there (what ``enquery score``,
    ``record`` and ``load_pool`` read)."""
    if save_rollouts is not None:
        from enquery.datasets.pool import POOL_KIND
        from enquery.datasets.version_write import check_dataset_target

        if is_ensemble(policy):
            raise InvalidInputError(f"{policy}: --save-rollouts saves one policy's rollouts; "
                                    "evaluate an ensemble's members one by one")
        check_dataset_target(save_rollouts, POOL_KIND)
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
    verdict: dict[str, Any] = {}
    try:
        result, trajectories = evaluate_policy(loaded.act, loaded.env_config, cfg.seed,
                                               cfg.episodes, batch=nav)
        if teachers or reward_model is not None:
            verdict = _verdict(trajectories, cfg, nav, teachers, reward_model,
                               against or paths.RAW_POLICY)
    finally:
        nav.close()
    saved: dict[str, Any] = {}
    if save_rollouts is not None:
        from enquery.datasets.pool import write_pool

        v = write_pool(save_rollouts, trajectories, command, metadata={
            "env": loaded.env_config.to_dict(), "policy": paths.shown(policy),
            "scenes": {"seed": cfg.seed, "episodes": cfg.episodes, "lidar": cfg.lidar}})
        saved = {"rollouts": f"{v.root}@{v.name}"}
    return {**result.to_dict(), "seed": cfg.seed, "lidar": cfg.lidar,
            "policy": paths.shown(policy), **verdict, **saved}


def _verdict(trajectories: list[Any], cfg: EvaluateConfig, nav: NavBatch,
             teachers: tuple[str, ...], reward_model: Path | None, against: Path) -> dict[str, Any]:
    from enquery.jobs.align import verdicts
    from enquery.reward.model import RewardModel
    from enquery.teachers.simulated import make_teacher

    judges = {t: make_teacher(t) for t in teachers}  # unknown names fail before any rollout
    model = RewardModel.load(reward_model) if reward_model is not None else None
    other = load_policy(against)
    reference = evaluate_policy(other.act, other.env_config, cfg.seed, cfg.episodes, batch=nav)[1]
    out = verdicts(judges, model, trajectories, reference)
    return {"against": paths.shown(against),
            **({"reward_model": paths.shown(reward_model)} if reward_model is not None else {}),
            **out}

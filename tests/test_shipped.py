"""The artefacts shipped in the repository load and do what their cards say."""

import json

import numpy as np
import pytest

from enquery import paths
from enquery.agents.policy_io import load_policy
from enquery.datasets.replay_buffer import load_transitions
from enquery.evaluate.runner import evaluate_policy

pytestmark = pytest.mark.skipif(not paths.RAW_POLICY.is_dir(), reason="no shipped pi_raw")


def test_shipped_pi_raw_navigates():
    policy = load_policy(paths.RAW_POLICY)
    card = json.loads((paths.RAW_POLICY / "evaluation_seed2026.json").read_text())
    # A 30-scene subset of the card's evaluation set: same seed, so the same first scenes.
    result, _ = evaluate_policy(policy.act, policy.env_config, seed=card["seed"], episodes=30)
    assert result.success_rate >= 0.9
    assert card["success_rate"] >= 0.94 and card["collision_rate"] <= 0.06


def test_shipped_replay_buffer_fits_pi_raw():
    from datasets import Dataset

    arrays = load_transitions(paths.RAW_BUFFER_DATASET)  # the manifest checks the file
    policy = load_policy(paths.RAW_POLICY)
    assert arrays.env_config == policy.env_config.to_dict()
    assert arrays.observation.shape == (80_000, policy.env_config.obs_dim)
    assert np.isfinite(arrays.reward).all()
    ds = Dataset.from_parquet(str(paths.RAW_REPLAY_BUFFER))
    assert ds.num_rows == 80_000
    assert np.allclose(ds[123]["observation"], arrays.observation[123])


def test_shipped_reward_model_scores_the_published_pool():
    from enquery.datasets.pool import read_pool
    from enquery.reward import RewardModel

    model = RewardModel.load(paths.CARDS / "reward_enq_oracle")
    pool, _ = read_pool(paths.DATASETS / "bl_pool")
    rewards = model.score(pool[0])
    assert rewards.shape == (len(pool[0]),) and np.isfinite(rewards).all()


def test_shipped_ensemble_loads_four_members():
    from enquery.agents.ensemble.io import load_ensemble

    members, config = load_ensemble(paths.ENSEMBLE)
    assert len(members) == 4 and config["gmdr"]["kappa"] == 0.0625


def test_evaluating_the_ensemble_reports_its_action_diversity() -> None:
    """`enquery evaluate ENSEMBLE` measures the diversity the ensemble's operating point is
    defined by, on the same buffer states as its training job (so it matches its card)."""
    from enquery.jobs.evaluate import EvaluateConfig, evaluate_checkpoint

    report = evaluate_checkpoint(paths.ENSEMBLE, EvaluateConfig(episodes=2))
    card = json.loads((paths.ENSEMBLE / "config.json").read_text())["evaluation"]
    assert report["diversity_states"] == card["diversity_states"] == 1000
    assert abs(report["diversity"] - card["diversity"]) < 1e-3
    assert len(report["members"]) == 4 and report["episodes"] == 2


def test_shipped_oracle_reward_model_ranks_states_by_human_distance() -> None:
    """Recomputed here, not read from the card: on 20k replay-buffer states it was not trained
    on, R_hat rises with the human distance and ignores the speed."""
    from enquery.jobs.reward import diagnostic_states
    from enquery.reward import RewardModel
    from enquery.reward.diagnostics import diagnose

    model = RewardModel.load(paths.CARDS / "reward_enq_oracle")
    obs, act, d_h, source = diagnostic_states(None, model.obs_dim, 0, [])
    diag = diagnose(model, obs, act, d_h, source)
    assert diag.states == 20_000 and diag.spearman_human_distance >= 0.3
    assert abs(diag.speed_effect) < 0.1

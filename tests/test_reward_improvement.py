"""The improvement check: how sure a linear reward's labels make it that one set of
trajectories beats another, on hand-made trajectories of a speed preference."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from enquery.envs.scene import Scene
from enquery.reward.improvement import WEIGHT_COVARIANCE, improvement
from enquery.reward.model import RewardModel
from enquery.reward.train import RewardTrainConfig, train_reward_model
from enquery.rollouts.trajectory import Trajectory

SCENE = Scene((0.0, 0.0, 0.0), (6.0, 0.0), (3.0, 0.0))


def _trajectory(rng: np.random.Generator, speed: float, steps: int = 20) -> Trajectory:
    obs = rng.uniform(0.1, 1, (steps + 1, 34)).astype(np.float32)
    actions = np.stack([np.clip(speed + rng.normal(0, 0.2, steps), -1, 1),
                        rng.uniform(-1, 1, steps)], axis=1)
    return Trajectory(SCENE, obs, actions, np.zeros(steps), np.zeros((steps + 1, 3)),
                      obs[:, 2] * 10.0, np.ones(steps + 1), np.zeros(steps, dtype=bool), "success")


def _speed_model(pairs: int, seed: int = 0) -> RewardModel:
    """A features reward from ``pairs`` labels of a teacher who prefers the faster robot."""
    rng = np.random.default_rng(seed)
    labelled = []
    for _ in range(pairs):
        a, b = (_trajectory(rng, rng.uniform(-1, 1)) for _ in range(2))
        labelled.append((a, b, float(a.actions[:, 0].mean() > b.actions[:, 0].mean())))
    return train_reward_model(labelled, RewardTrainConfig(permutations=0, seed=seed))[0]


def test_a_faster_policy_is_a_sure_improvement_under_a_speed_reward() -> None:
    model = _speed_model(40)
    rng = np.random.default_rng(1)
    slow = [_trajectory(rng, -0.5) for _ in range(30)]
    fast = [_trajectory(rng, 0.5) for _ in range(30)]
    found = improvement(model, fast, slow)
    assert found is not None and found.scenes == 30
    assert found.gain > 0 and found.probability > 0.9  # the check's level
    backwards = improvement(model, slow, fast)
    assert backwards is not None and backwards.probability < 0.1
    same = improvement(model, slow, slow)
    assert same is not None and abs(same.probability - 0.5) < 1e-9


def test_fewer_labels_make_a_small_improvement_less_sure() -> None:
    rng = np.random.default_rng(2)
    reference = [_trajectory(rng, 0.0) for _ in range(30)]
    candidate = [_trajectory(rng, 0.15) for _ in range(30)]
    few = [improvement(_speed_model(6, s), candidate, reference) for s in range(4)]
    many = [improvement(_speed_model(60, s), candidate, reference) for s in range(4)]
    assert all(f is not None and m is not None for f, m in zip(few, many, strict=True))
    assert np.mean([f.sd_weights / abs(f.gain) for f in few if f]) > np.mean(
        [m.sd_weights / abs(m.gain) for m in many if m])


def test_unknown_without_a_posterior_or_a_shared_success(tmp_path: Path) -> None:
    model = _speed_model(10)
    rng = np.random.default_rng(3)
    a, b = [_trajectory(rng, 0.5)], [_trajectory(rng, 0.0)]
    failed = [replace(b[0], outcome="collision")]
    assert improvement(model, a, failed) is None  # no scene where both reach the goal
    old = RewardModel(model.nets, model.mean, model.std,
                      {k: v for k, v in model.meta.items() if k != WEIGHT_COVARIANCE})
    assert improvement(old, a, b) is None  # a checkpoint from before the posterior was kept
    # The posterior travels with the checkpoint (JSON, no code).
    loaded = RewardModel.load(model.save(tmp_path / "m", "card"))
    assert loaded.meta[WEIGHT_COVARIANCE] == model.meta[WEIGHT_COVARIANCE]
    assert improvement(loaded, a, b) == improvement(model, a, b)

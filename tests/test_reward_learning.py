"""Reward models learn the preference, not a shortcut: on a toy dataset whose teacher depends on
the human distance only (speed independent of the label), a model with the action among its
inputs recovers a positive d_h dependence and a near-zero speed dependence, for several seeds."""

from __future__ import annotations

import numpy as np
import pytest

from enquery.envs.scene import Scene
from enquery.reward.diagnostics import diagnose
from enquery.reward.train import RewardTrainConfig, train_reward_model
from enquery.rollouts.trajectory import Trajectory

SCENE = Scene((0.0, 0.0, 0.0), (6.0, 0.0), (3.0, 0.0))


def _segment(rng: np.random.Generator, steps: int = 10) -> Trajectory:
    obs = rng.uniform(0, 1, (steps + 1, 34)).astype(np.float32)
    d_h = rng.uniform(0.3, 4.0) + np.cumsum(rng.normal(0, 0.05, steps + 1))
    obs[:, 2] = np.clip(d_h, 0.05, 6.0) / 10.0
    return Trajectory(SCENE, obs, rng.uniform(-1, 1, (steps, 2)), np.zeros(steps),
                      np.zeros((steps + 1, 3)), obs[:, 2] * 10.0, np.ones(steps + 1),
                      np.zeros(steps, dtype=bool), "unfinished")


def _dataset(seed: int, pairs: int, teacher: str = "distance"
             ) -> list[tuple[Trajectory, Trajectory, float]]:
    """Pairs labelled by the larger minimum d_h ("distance") or the faster mean speed."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(pairs):
        a, b = _segment(rng), _segment(rng)
        prefer_a = (a.min_human_distance > b.min_human_distance if teacher == "distance"
                    else a.actions[:, 0].mean() > b.actions[:, 0].mean())
        out.append((a, b, float(prefer_a)))
    return out


def _diagnostics(teacher: str, seed: int) -> tuple[float, float]:
    cfg = RewardTrainConfig(steps=300, learning_rate=1e-3, weight_decay=1e-4, val_fraction=0.0,
                            seed=seed, inputs="state-action")
    model, _ = train_reward_model(_dataset(seed, 60, teacher), cfg)
    probe = _dataset(100 + seed, 50, teacher)  # states the model was not trained on
    segs = [t for a, b, _ in probe for t in (a, b)]
    obs = np.concatenate([t.observations[:-1] for t in segs])
    act = np.concatenate([t.actions for t in segs])
    d_h = np.concatenate([t.human_distance[:-1] for t in segs])
    diag = diagnose(model, obs, act, d_h, "toy")
    return diag.spearman_human_distance, diag.speed_effect


@pytest.mark.slow
def test_a_distance_teacher_is_learnt_without_a_speed_shortcut() -> None:
    """Five seeds: the distance teacher's model ranks states by d_h and its speed effect is
    noise around zero; the diagnostics do flag a real speed shortcut (a speed teacher)."""
    distance = [_diagnostics("distance", seed) for seed in range(5)]
    assert min(rho for rho, _ in distance) > 0.6
    speeds = np.array([v for _, v in distance])
    assert abs(speeds.mean()) < 0.3 and np.abs(speeds).max() < 1.0  # in R_hat std units
    shortcut = [_diagnostics("speed", seed) for seed in range(3)]
    assert min(v for _, v in shortcut) > 2.0
    assert max(abs(rho) for rho, _ in shortcut) < 0.3


def test_state_only_inputs_ignore_the_action_exactly() -> None:
    cfg = RewardTrainConfig(steps=20, val_fraction=0.0, inputs="state")
    model, _ = train_reward_model(_dataset(0, 10), cfg)
    seg = _segment(np.random.default_rng(5))
    flipped = np.asarray(model.rewards(seg.observations[:-1], -seg.actions))
    assert np.allclose(model.score(seg), flipped)

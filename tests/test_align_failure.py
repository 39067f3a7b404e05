"""What a collision is worth in the learned term (``AlignConfig.failure_value``): with the
step cost the learned term is negative on most states, so the paper's r* lets a crash save
the cost of the steps it cuts short; "mean" charges those steps at the buffer's mean."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from enquery.align.relabel import failed_terminals, learned_term, relabel
from enquery.align.trainer import AlignConfig
from enquery.datasets.replay_buffer import Transitions
from enquery.envs.scene import Scene
from enquery.recipes import with_recipe
from enquery.reward.model import RewardModel, RewardNet, RewardNetConfig
from enquery.rollouts.trajectory import Trajectory

SCENE = Scene((0.0, 0.0, 0.0), (6.0, 0.0), (3.0, 0.0))


def _buffer(n: int = 40) -> Transitions:
    """Random transitions; row 9 ends in a collision 3 m from the goal, row 19 at the goal,
    row 29 by the time limit."""
    rng = np.random.default_rng(0)
    nxt = rng.uniform(0.1, 1, (n, 34)).astype(np.float32)
    nxt[9, 0], nxt[19, 0], nxt[29, 0] = 0.3, 0.02, 0.5  # goal distance / 10
    done = np.zeros(n, dtype=bool)
    done[[9, 19, 29]] = True
    timeout = np.zeros(n, dtype=bool)
    timeout[29] = True
    return Transitions(observation=rng.uniform(0.1, 1, (n, 34)).astype(np.float32),
                       next_observation=nxt, action=rng.uniform(-1, 1, (n, 2)).astype(np.float32),
                       reward=rng.normal(size=n).astype(np.float32), done=done, timeout=timeout,
                       env_config={"distance_scale": 10.0, "goal_tolerance": 0.4, "max_steps": 60})


def _model() -> RewardModel:
    return RewardModel([RewardNet(RewardNetConfig())], [0.0], [1.0], {})


def test_only_collisions_are_charged_the_mean_for_ever() -> None:
    arrays, model = _buffer(), _model()
    assert np.flatnonzero(failed_terminals(arrays)).tolist() == [9]
    plain = relabel(arrays, [model], 0.25, "buffer", 0.9)
    charged = relabel(arrays, [model], 0.25, "buffer", 0.9, failure_value="mean", gamma=0.9)
    term, scorer = learned_term(model, arrays.observation, arrays.action, "buffer", 0.9,
                                failure_value="mean", gamma=0.9, horizon=60)
    # With the 0.9-quantile step cost the mean learned term is a cost.
    assert scorer.failure == pytest.approx(term.mean()) and scorer.failure < 0
    assert scorer.failure_charge == pytest.approx(scorer.failure / 0.1)
    difference = (charged.rewards - plain.rewards).numpy()[0]
    assert np.flatnonzero(np.abs(difference) > 1e-6).tolist() == [9]
    assert difference[9] == pytest.approx(0.25 * scorer.failure_charge, rel=1e-5)
    assert charged.scorers[0].horizon == 60 and plain.scorers[0].failure == 0.0


def test_a_crash_is_charged_the_steps_it_cut_short_in_the_learned_return() -> None:
    arrays, model = _buffer(), _model()
    _, scorer = learned_term(model, arrays.observation, arrays.action, "buffer", 0.9,
                             failure_value="mean", horizon=60)
    rng = np.random.default_rng(1)
    steps = 20
    obs = rng.uniform(0.1, 1, (steps + 1, 34)).astype(np.float32)
    actions = rng.uniform(-1, 1, (steps, 2)).astype(np.float32)

    def episode(outcome: str) -> Trajectory:
        return Trajectory(SCENE, obs, actions, np.zeros(steps), np.zeros((steps + 1, 3)),
                          np.ones(steps + 1), np.ones(steps + 1), np.zeros(steps, dtype=bool),
                          outcome)

    base = scorer(episode("success"))
    assert scorer(episode("timeout")) == pytest.approx(base)
    assert scorer(episode("collision")) == pytest.approx(base + 40 * scorer.failure)
    assert replace(scorer, failure=0.0)(episode("collision")) == pytest.approx(base)


def test_failure_value_is_validated() -> None:
    assert AlignConfig().failure_value == "mean"
    assert with_recipe(AlignConfig(), "paper").failure_value == "none"
    with pytest.raises(ValueError, match="failure_value"):
        AlignConfig(failure_value="worst")
    with pytest.raises(ValueError, match="failure_value"):
        learned_term(_model(), np.zeros((2, 34), np.float32), np.zeros((2, 2), np.float32),
                     failure_value="worst")

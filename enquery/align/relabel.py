"""r* = lambda * R_hat(s, a) + (1 - lambda) * r on a replay buffer, and the buffer it fills."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from enquery.agents.ensemble.ensemble_td3 import Batch
from enquery.configs.align import FAILURE_VALUES
from enquery.datasets.replay_buffer import Transitions
from enquery.envs.config import OBS_GOAL_DISTANCE, EnvConfig
from enquery.errors import InvalidInputError
from enquery.reward.model import RewardModel
from enquery.rollouts.trajectory import Trajectory


def mix_rewards(task: np.ndarray, learned: np.ndarray, lam: float) -> np.ndarray:
    """The paper's r*_t = lambda * R_hat(s_t, a_t) + (1 - lambda) * r_t."""
    if not 0.0 <= lam <= 1.0:
        raise InvalidInputError(f"lambda must lie in [0, 1], got {lam}")
    task, learned = np.asarray(task, dtype=np.float64), np.asarray(learned, dtype=np.float64)
    if task.shape != learned.shape:
        raise InvalidInputError(f"task rewards {task.shape} and learned rewards {learned.shape} differ")
    return lam * learned + (1.0 - lam) * task


# "buffer": mean 0, std 1 over the buffer; "scale": std 1 over the buffer, the model's own zero
# kept (a reward over features with a time feature has learnt what a step is worth);
# "preferences": the model's own normalisation.
NORMALISATIONS = ("buffer", "scale", "preferences")


@dataclass(frozen=True)
class LearnedReward:
    """The learned term of r* as the alignment sees it: R_hat re-normalised by (mean, std) and
    less a per-step ``cost``. Called on a trajectory it gives that trajectory's learned return
    (the epoch rule's measure). ``failure`` is the learned term of each step a collision cut
    short (0: the paper's r*, see :data:`FAILURE_VALUES`): the critic sees it discounted over an
    unending absorbing state (``failure_charge``, as it bootstraps through time limits), the
    learned return over the steps left to the ``horizon`` (the env's ``max_steps``)."""

    model: RewardModel
    mean: float
    std: float
    cost: float
    failure: float = 0.0
    gamma: float = 0.98
    horizon: int = 500

    def per_step(self, obs: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """The normalised learned reward of every buffer transition."""
        return (self.model.rewards(obs, actions) - self.mean) / self.std - self.cost

    @property
    def failure_charge(self) -> float:
        """The learned term added at a collision's transition: ``failure`` for ever, discounted."""
        return self.failure / (1.0 - self.gamma)

    def __call__(self, trajectory: Trajectory) -> float:
        total = float(self.per_step(trajectory.observations[:-1], trajectory.actions).sum())
        if trajectory.outcome == "collision":
            total += self.failure * max(self.horizon - len(trajectory.actions), 0)
        return total


def learned_rewards(model: RewardModel, obs: np.ndarray, actions: np.ndarray,
                    normalisation: str = "buffer", chunk: int = 8192) -> np.ndarray:
    """R_hat(s, a) for every transition, normalised as the alignment mixes it (no step cost).

    The model's output is normalised (mean 0, std 1) over the states of its preference pairs.
    With ``normalisation="buffer"`` it is re-normalised over the buffer it relabels: a per-step
    reward whose mean is not zero on the buffer is a living bonus or penalty, which pays the
    policy for long (timeouts) or short episodes regardless of the preference.
    """
    return learned_term(model, obs, actions, normalisation, chunk=chunk)[0]


def check_compatible(buffer_file: Path, obs_dim: int, model: RewardModel, model_dir: Path) -> None:
    """Refuse a reward model whose observation size differs from the buffer's, naming both files."""
    if model.obs_dim != obs_dim:
        raise InvalidInputError(f"{model_dir / 'config.json'}: the reward model expects observations of "
                         f"size {model.obs_dim}, the buffer {buffer_file} holds size {obs_dim}")


class RelabelledBuffer:
    """One set of transitions, K reward columns: alignment run k samples its own batches with
    rewards ``rewards[k]``. Observations are stored once for all runs."""

    def __init__(self, transitions: Transitions, rewards: np.ndarray,
                 scorers: list[LearnedReward] | None = None,
                 lams: Sequence[float] | None = None) -> None:
        rewards = np.atleast_2d(np.asarray(rewards, dtype=np.float32))
        n = len(transitions)
        if rewards.shape[1] != n:
            raise InvalidInputError(f"{rewards.shape[1]} relabelled rewards for {n} transitions")
        self.obs = torch.from_numpy(np.array(transitions.observation, dtype=np.float32))
        self.next_obs = torch.from_numpy(
            np.array(transitions.next_observation, dtype=np.float32))
        self.actions = torch.from_numpy(np.array(transitions.action, dtype=np.float32))
        # bootstrap through time limits
        self.dones = torch.from_numpy(transitions.terminal.astype(np.float32))
        self.rewards = torch.from_numpy(rewards)
        self.runs, self.size = rewards.shape
        self.scorers = scorers or []  # run k's learned term, for the epoch rule
        self.lams = list(lams) if lams is not None else []  # run k's lambda (new experience's r*)

    def sample(self, rng: np.random.Generator, batch_size: int) -> Batch:
        """A batch of transitions with each run's relabelled reward r*."""
        idx = torch.from_numpy(rng.integers(0, self.size, size=(self.runs, batch_size)))
        rows = torch.arange(self.runs)[:, None]
        return Batch(observations=self.obs[idx], actions=self.actions[idx],
                     rewards=self.rewards[rows, idx][..., None],
                     next_observations=self.next_obs[idx], dones=self.dones[idx][..., None])


def learned_term(model: RewardModel, obs: np.ndarray, actions: np.ndarray,
                 normalisation: str = "buffer", step_cost_quantile: float | None = None,
                 chunk: int = 8192, failure_value: str = "none", gamma: float = 0.98,
                 horizon: int = 500) -> tuple[np.ndarray, LearnedReward]:
    """The learned per-step term over a buffer and the scorer that reproduces it.

    ``step_cost_quantile`` q gives time its cost offline: the buffer holds almost no timeouts
    and relabelling bootstraps through time limits, so a learned reward that is positive where
    the policy can linger pays it to linger for ever. Subtracting the q-quantile c of the
    normalised R_hat makes the learned term a cost on a fraction q of the buffer's states: every
    extra step costs unless it is spent in the best states, and the goal's +20 stays the way
    out. None keeps the paper's r* (no cost). ``failure_value``, ``gamma`` and ``horizon`` set
    the scorer's value of a collision (:data:`FAILURE_VALUES`); the returned per-step term does
    not include it (:func:`relabel` adds it at the buffer's collisions)."""
    if failure_value not in FAILURE_VALUES:
        raise InvalidInputError(f"failure_value must be one of {FAILURE_VALUES}, got {failure_value!r}")
    if not 0.0 < gamma < 1.0 or horizon < 1:
        raise InvalidInputError(f"gamma must lie in (0, 1) and horizon be >= 1: {gamma}, {horizon}")
    if normalisation not in NORMALISATIONS:
        raise InvalidInputError(f"normalisation must be one of {NORMALISATIONS}, got {normalisation!r}")
    raw = [model.rewards(obs[i:i + chunk], actions[i:i + chunk]) for i in range(0, len(obs), chunk)]
    r = np.concatenate(raw) if raw else np.zeros(0)
    mean, std = 0.0, 1.0
    if normalisation in ("buffer", "scale") and len(r) > 1:
        mean, std = float(r.mean()), max(float(r.std()), 1e-8)
        if normalisation == "scale":
            # The model's zero, in the model's raw units: R = (raw - m) / s gives raw = 0 at -m/s.
            mean = float(np.mean([-m / s for m, s in zip(model.mean, model.std, strict=True)]))
    normalised = (r - mean) / std
    cost = 0.0
    if step_cost_quantile is not None:
        if not 0.0 <= step_cost_quantile <= 1.0:
            raise InvalidInputError(f"step_cost_quantile must lie in [0, 1], got {step_cost_quantile}")
        cost = float(np.quantile(normalised, step_cost_quantile))
    term = normalised - cost
    failure = float(term.mean()) if failure_value == "mean" and len(term) else 0.0
    return term, LearnedReward(model, mean, std, cost, failure, gamma, horizon)


def failed_terminals(transitions: Transitions) -> np.ndarray:
    """The transitions that ended an episode by a collision: terminal, and the goal not reached
    (its distance in the observation above the env's ``goal_tolerance``: the env's own test)."""
    cfg = EnvConfig()
    scale = float(transitions.env_config.get("distance_scale", cfg.distance_scale))
    tolerance = float(transitions.env_config.get("goal_tolerance", cfg.goal_tolerance))
    goal_distance = transitions.next_observation[:, OBS_GOAL_DISTANCE].astype(np.float64) * scale
    return np.asarray(transitions.terminal & (goal_distance > tolerance + 1e-6))


def relabel(transitions: Transitions, models: list[RewardModel], lam: float | Sequence[float],
            normalisation: str = "buffer", step_cost_quantile: float | None = None,
            failure_value: str = "none", gamma: float = 0.98) -> RelabelledBuffer:
    """One reward column r* per reward model, over the same transitions; ``lam`` is one lambda
    for all or one per model (a model listed twice is computed once). With ``failure_value``
    "mean" each collision's learned term also carries :attr:`LearnedReward.failure_charge`."""
    lams = [float(lam)] * len(models) if isinstance(lam, int | float) else [float(x) for x in lam]
    if len(lams) != len(models):
        raise InvalidInputError(f"{len(lams)} lambdas for {len(models)} reward models")
    horizon = int(transitions.env_config.get("max_steps", EnvConfig().max_steps))
    failed = failed_terminals(transitions) if failure_value != "none" else None
    cache: dict[int, tuple[np.ndarray, LearnedReward]] = {}
    for m in models:
        if id(m) not in cache:
            term, scorer = learned_term(m, transitions.observation, transitions.action,
                                        normalisation, step_cost_quantile,
                                        failure_value=failure_value, gamma=gamma, horizon=horizon)
            if failed is not None:
                term = np.where(failed, term + scorer.failure_charge, term)
            cache[id(m)] = term, scorer
    terms = [cache[id(m)] for m in models]
    columns = [mix_rewards(transitions.reward, t, x) for (t, _), x in zip(terms, lams, strict=True)]
    return RelabelledBuffer(transitions, np.stack(columns), [s for _, s in terms], lams)

"""Active query rounds: label a batch, retrain the reward ensemble, choose the next batch.

The state after a round is the ordered list of chosen candidates and their labels; the next
batch is a function of that state, the candidates and the config alone (seeded per round), so
a run resumed from any round's record continues exactly as an uninterrupted one: no query is
asked twice and none is skipped. The first round has no model and draws uniformly.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np

from enquery.active.selection import acquisition, preference_probabilities, top_k
from enquery.configs.active import ActiveConfig
from enquery.errors import InvalidInputError
from enquery.queries.dataset import slice_trajectory
from enquery.queries.types import QueryPair
from enquery.reward.model import RewardModel
from enquery.reward.train import LabelledPair, train_reward_model
from enquery.rollouts.trajectory import Trajectory

Preference = float | None
LabelFn = Callable[[Sequence[QueryPair], int], list[Preference]]  # pairs, round (0-based)


@dataclass(frozen=True)
class RoundState:
    """Candidates chosen so far, in the order asked, with their labels (None = skipped)."""

    chosen: tuple[int, ...] = ()
    labels: tuple[Preference, ...] = ()
    rounds_done: int = 0

    def __post_init__(self) -> None:
        if len(self.chosen) != len(self.labels) or len(set(self.chosen)) != len(self.chosen):
            raise InvalidInputError("a round state needs one label per chosen candidate and no "
                                    "candidate twice")


def labelled_pairs(candidates: Sequence[QueryPair], pool: Sequence[Trajectory],
                   state: RoundState) -> list[LabelledPair]:
    out: list[LabelledPair] = []
    for c, label in zip(state.chosen, state.labels, strict=True):
        if label is not None:
            p = candidates[c]
            out.append((slice_trajectory(pool[p.a.episode], p.a.start, p.a.stop),
                        slice_trajectory(pool[p.b.episode], p.b.start, p.b.stop), float(label)))
    return out


def selection_model(candidates: Sequence[QueryPair], pool: Sequence[Trajectory],
                    state: RoundState, cfg: ActiveConfig) -> RewardModel | None:
    """The reward ensemble trained on every label so far (None before the first label)."""
    pairs = labelled_pairs(candidates, pool, state)
    if not pairs:
        return None
    reward = replace(cfg.reward, ensemble=cfg.reward_ensemble,
                     seed=cfg.seed * 7_919 + 101 * state.rounds_done)
    return train_reward_model(pairs, reward)[0]


def next_batch(candidates: Sequence[QueryPair], pool: Sequence[Trajectory], state: RoundState,
               size: int, cfg: ActiveConfig) -> list[int]:
    """The next ``size`` candidate indices (never one already chosen)."""
    asked = set(state.chosen)
    remaining = [i for i in range(len(candidates)) if i not in asked]
    if size > len(remaining):
        raise InvalidInputError(f"{len(remaining)} candidates left, round needs {size}: generate "
                                "more candidates")
    rng = np.random.default_rng([cfg.seed, 0xAC7, state.rounds_done])
    model = None if cfg.select == "uniform" else selection_model(candidates, pool, state, cfg)
    if model is None:
        scores = np.zeros(len(remaining))
    else:
        probs = preference_probabilities(model, pool, [candidates[i] for i in remaining])
        scores = acquisition(probs, cfg.select)
    return [remaining[i] for i in top_k(scores, size, rng)]


def run_rounds(candidates: Sequence[QueryPair], pool: Sequence[Trajectory], label: LabelFn,
               cfg: ActiveConfig, state: RoundState | None = None,
               on_round: Callable[[RoundState, list[int]], None] | None = None,
               targets: Sequence[int] | None = None) -> RoundState:
    """Rounds from ``state`` (a fresh start by default) to the last target; ``on_round`` sees
    each round's state and its new candidates once they are labelled (e.g. to write versions)."""
    state = state or RoundState()
    targets = list(targets or cfg.targets())
    if any(b <= a for a, b in itertools.pairwise(targets)) or targets[0] < 1:
        raise InvalidInputError(f"round targets must increase from >= 1: {targets}")
    for r in range(state.rounds_done, len(targets)):
        new = next_batch(candidates, pool, state, targets[r] - len(state.chosen), cfg)
        answers = label([candidates[i] for i in new], r)
        if len(answers) != len(new):
            raise InvalidInputError(f"the teacher answered {len(answers)} of {len(new)} queries")
        state = RoundState(state.chosen + tuple(new), state.labels + tuple(answers), r + 1)
        if on_round is not None:
            on_round(state, new)
    return state

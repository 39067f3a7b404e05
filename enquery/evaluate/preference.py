"""The teacher's own verdict on an aligned policy: its win rate against RAW on the same scenes.

A policy aligned to a preference should produce trajectories the teacher prefers to RAW's. On
each scene that both policies finish (reach the goal), the teacher compares the two
trajectories: a win counts 1, an equal verdict 1/2, a loss 0; skipped comparisons do not count.
For a person's labels, where no teacher can be asked again, the reward model's predicted
probability P[aligned > RAW] = sigmoid(R_hat(aligned) - R_hat(RAW)) stands in.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass

import numpy as np

from enquery.errors import InvalidInputError
from enquery.rollouts.trajectory import Trajectory

Judge = Callable[[Trajectory, Trajectory, np.random.Generator], float | None]
ReturnFn = Callable[[Trajectory], float]


@dataclass(frozen=True)
class WinRate:
    """A teacher's verdict on candidate against reference trajectories: the win rate over the
    scenes both finish."""
    rate: float | None  # None when no scene counts
    wins: int
    equal: int
    losses: int
    skipped: int
    scenes: int  # scenes both policies finished

    def to_dict(self) -> dict[str, float | int | None]:
        """The verdict as a JSON-able dict."""
        return asdict(self)


def _paired(candidate: Sequence[Trajectory], reference: Sequence[Trajectory]
            ) -> list[tuple[Trajectory, Trajectory]]:
    if len(candidate) != len(reference):
        raise InvalidInputError(f"win rate needs the same scenes: {len(candidate)} trajectories "
                                f"against {len(reference)}")
    return [(c, r) for c, r in zip(candidate, reference, strict=True)
            if c.outcome == "success" and r.outcome == "success"]


def win_rate(judge: Judge, candidate: Sequence[Trajectory], reference: Sequence[Trajectory],
             rng: np.random.Generator | None = None) -> WinRate:
    """How often ``judge`` prefers ``candidate[i]`` to ``reference[i]`` (scene i of both), over
    the scenes both finish; equal verdicts count one half."""
    rng = rng or np.random.default_rng(0)
    wins = equal = losses = skipped = 0
    pairs = _paired(candidate, reference)
    for c, r in pairs:
        # The same trajectory (e.g. RAW shipped) is equal whatever a judge's tie rule says.
        verdict = 0.5 if np.array_equal(c.poses, r.poses) else judge(c, r, rng)
        if verdict is None:
            skipped += 1
        elif verdict == 0.5:
            equal += 1
        elif verdict == 1.0:
            wins += 1
        elif verdict == 0.0:
            losses += 1
        else:
            raise InvalidInputError(f"a judge answered {verdict!r}; expected 1, 0, 0.5 or None")
    counted = wins + equal + losses
    rate = (wins + 0.5 * equal) / counted if counted else None
    return WinRate(rate, wins, equal, losses, skipped, len(pairs))


def predicted_win_probability(returns: ReturnFn, candidate: Sequence[Trajectory],
                              reference: Sequence[Trajectory]) -> float | None:
    """Mean over the scenes both finish of sigmoid(R(candidate) - R(reference)) under a reward
    model's trajectory return ``returns``; None when no scene counts."""
    pairs = _paired(candidate, reference)
    if not pairs:
        return None
    diff = np.array([returns(c) - returns(r) for c, r in pairs])
    return float(np.mean(0.5 * (1.0 + np.tanh(0.5 * diff))))

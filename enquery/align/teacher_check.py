"""The teacher's own last word before a policy ships (``AlignConfig.teacher_check``).

The SR floor guards safety, not the preference: a reward model learned from 15 labels can point
the wrong way (a BL model of shorter-path labels predicted a win of 0.92 for a policy its teacher
preferred in 13 % of scenes). So K pairs of the chosen policy's and RAW's rollouts on fresh scenes
go to the teacher that gave the labels, and the policy ships only if the teacher prefers it
beyond chance: with w wins among the n pairs it decides (equal verdicts and abstentions left
out), the one-sided binomial p-value P[X >= w | n, 1/2] must be at most 1 - confidence.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from scipy.stats import binom

from enquery.errors import InvalidInputError
from enquery.evaluate.preference import Judge
from enquery.rollouts.trajectory import Trajectory


@dataclass(frozen=True)
class TeacherCheck:
    """The verdicts on K (aligned, RAW) pairs of fresh scenes and whether the policy passed."""

    seed: int
    scenes: int
    wins: int
    losses: int
    equal: int
    abstained: int
    p_value: float  # one-sided: P[X >= wins | wins + losses, 1/2]; 1.0 with no decided pair
    confidence: float
    passed: bool

    @property
    def win_rate(self) -> float | None:
        decided = self.wins + self.losses
        return self.wins / decided if decided else None

    def to_dict(self) -> dict[str, Any]:
        return {**asdict(self), "win_rate": self.win_rate}

    def reason(self) -> str:
        """Why RAW ships when the check fails."""
        return (f"the teacher preferred it to RAW in {self.wins} of {self.wins + self.losses} "
                f"decided pairs on {self.scenes} fresh scenes of seed {self.seed} (one-sided "
                f"binomial p = {self.p_value:.3f} > {1 - self.confidence:.2g}): RAW's weights "
                "shipped")


def one_sided_p(wins: int, losses: int) -> float:
    """P[X >= wins] for X ~ Binomial(wins + losses, 1/2) (1.0 when nothing was decided)."""
    n = wins + losses
    return float(binom.sf(wins - 1, n, 0.5)) if n else 1.0


def check_with_teacher(teacher: Judge, aligned: Sequence[Trajectory], raw: Sequence[Trajectory],
                       seed: int, confidence: float, rng: np.random.Generator) -> TeacherCheck:
    """The teacher's verdict on each (aligned, RAW) pair of the same scene, and the test."""
    if len(aligned) != len(raw) or not aligned:
        raise InvalidInputError(f"the teacher check needs the same scenes for both policies: "
                                f"{len(aligned)} against {len(raw)}")
    wins = losses = equal = abstained = 0
    for a, b in zip(aligned, raw, strict=True):
        verdict = 0.5 if np.array_equal(a.poses, b.poses) else teacher(a, b, rng)
        if verdict is None:
            abstained += 1
        elif verdict == 1.0:
            wins += 1
        elif verdict == 0.0:
            losses += 1
        elif verdict == 0.5:
            equal += 1
        else:
            raise InvalidInputError(f"a teacher answered {verdict!r}; expected 1, 0, 0.5 or None")
    p = one_sided_p(wins, losses)
    return TeacherCheck(seed, len(aligned), wins, losses, equal, abstained, p, confidence,
                        p <= 1.0 - confidence + 1e-12)

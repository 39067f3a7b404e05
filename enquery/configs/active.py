"""How queries are chosen round by round (the rounds: :mod:`enquery.active.rounds`)."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

from enquery.configs.reward import RewardTrainConfig
from enquery.errors import InvalidInputError
from enquery.limits import check_limits
from enquery.recipes import section

SELECTIONS = ("uniform", "disagreement", "entropy")


@dataclass(frozen=True)
class ActiveConfig:
    """How queries are chosen, round by round, up to ``queries`` (N_Q) in ``rounds`` rounds."""

    select: str = "disagreement"  # see enquery.active.selection.SELECTIONS
    queries: int = 15  # N_Q after the last round
    rounds: int = 5  # equal batches (the first drawn uniformly: no model yet)
    reward_ensemble: int = 3  # nets of the selection model (different initialisations)
    seed: int = 0
    reward: RewardTrainConfig = section(RewardTrainConfig)  # the nets' recipe

    def __post_init__(self) -> None:
        check_limits(self)
        if self.select not in SELECTIONS:
            raise InvalidInputError(f"select must be one of {list(SELECTIONS)}, got {self.select!r}")
        if self.queries < 1 or not 1 <= self.rounds <= self.queries or self.seed < 0:
            raise InvalidInputError(f"queries >= 1, 1 <= rounds <= queries and seed >= 0: {self}")
        if self.reward_ensemble < (2 if self.select == "disagreement" else 1):
            raise InvalidInputError(f"reward_ensemble must be >= 2 for disagreement, >= 1 "
                                    f"otherwise: {self.reward_ensemble}")

    def targets(self) -> list[int]:
        """Queries asked after each round (cumulative)."""
        return [round(self.queries * (r + 1) / self.rounds) for r in range(self.rounds)]

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


DESIGNS = ("uniform", "d-optimal")

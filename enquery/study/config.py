"""The configs of ``enquery study report`` and ``enquery study align``: the shared recipe's
reward and align sections, and the analysis's own scale (bootstrap resamples, folds, seed)."""

from __future__ import annotations

from dataclasses import dataclass

from enquery.configs.align import AlignConfig
from enquery.configs.evaluate import EvaluateConfig
from enquery.configs.reward import RewardTrainConfig
from enquery.errors import InvalidInputError
from enquery.recipes import section


@dataclass(frozen=True)
class StudyReportJob:
    """How the report is computed: the reward models' recipe and the analysis's scale."""
    reward: RewardTrainConfig = section(RewardTrainConfig)
    resamples: int = 1000  # bootstrap draws of the queries for alpha's interval
    folds: int = 5  # leave-pairs-out folds of each reward model's held-out accuracy
    seed: int = 0

    def __post_init__(self) -> None:
        if self.resamples < 0 or self.folds < 2 or self.seed < 0:
            raise InvalidInputError(f"resamples >= 0, folds >= 2 and seed >= 0: {self}")


@dataclass(frozen=True)
class StudyAlignJob:
    """Alignment per person: the recipe (as ``enquery align``), the reported scenes, the
    reward models' recipe (for models the report has not trained yet) and the seed of the
    control's coin."""
    # One alignment run of all the study's models uses every core (0), as `enquery align`.
    align: AlignConfig = section(AlignConfig, threads=0)
    evaluation: EvaluateConfig = section(EvaluateConfig)
    reward: RewardTrainConfig = section(RewardTrainConfig)
    seed: int = 0

    def __post_init__(self) -> None:
        if self.seed < 0:
            raise InvalidInputError(f"seed must be >= 0, got {self.seed}")


@dataclass(frozen=True)
class SimulateJob:
    """How simulated participants answer (``enquery study simulate``)."""
    noise: float = 0.1  # probability that a simulated participant flips a label
    seed: int = 0  # of the noise and the coin

    def __post_init__(self) -> None:
        if not 0.0 <= self.noise <= 1.0 or self.seed < 0:
            raise InvalidInputError(f"noise must be in [0, 1] and seed >= 0: {self}")


@dataclass(frozen=True)
class StudySettings:
    """The shape of a study: who takes part and which attention checks each one sees."""
    participants: int = 3  # each gets their own link and order
    repeats: int = 3  # queries shown twice (sides flipped): the consistency check
    obvious: int = 3  # clean arrival against collision: the obvious check
    seed: int = 0  # of the order, the sides and the check pairs

    def __post_init__(self) -> None:
        if not 1 <= self.participants <= 999:
            raise InvalidInputError(f"participants must be 1 to 999, got {self.participants}")
        if self.repeats < 0 or self.obvious < 0 or self.seed < 0:
            raise InvalidInputError(f"repeats, obvious and seed must be >= 0: {self}")

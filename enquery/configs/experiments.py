"""The experiments' configs: Table II, the ensemble grid, query efficiency, active queries and
the reward-inputs comparison (the runners: :mod:`enquery.experiments`)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from enquery.configs.active import SELECTIONS
from enquery.configs.align import AlignConfig
from enquery.configs.evaluate import EvaluateConfig
from enquery.configs.reward import RewardTrainConfig
from enquery.errors import InvalidInputError
from enquery.limits import check_limits
from enquery.recipes import section


@dataclass(frozen=True)
class TableConfig:
    methods: tuple[str, ...] = ("EnQ", "BL")
    queries: tuple[int, ...] = (15, 60)
    repeats: int = 10
    runs_per_task: int = 5
    # The recipe (AlignConfig's defaults, validated by this table and the panel); `--recipe
    # paper` runs the paper's literal one.
    align: AlignConfig = section(AlignConfig)
    reward: RewardTrainConfig = section(RewardTrainConfig)  # seed set per repeat
    eval_seed: int = 2026
    eval_episodes: int = 100
    seed: int = 0
    # N_Q values at which every method also gets a control row: the same pairs with coin-flip
    # labels, which carry no preference (what the recipe does by itself).
    controls: tuple[int, ...] = (15,)

    def __post_init__(self) -> None:
        check_limits(self)
        if self.controls and min(self.controls) < 1:
            raise InvalidInputError(f"controls must be N_Q values >= 1: {self.controls}")
        if (not self.queries or min(self.queries) < 1 or self.repeats < 1
                or self.runs_per_task < 1 or self.eval_episodes < 1 or self.seed < 0):
            raise InvalidInputError(f"queries, repeats, runs_per_task and eval_episodes must be "
                                    f">= 1 and seed >= 0: {self}")


@dataclass(frozen=True)
class GridConfig:
    """Paper figure a1's grid: every kappa x T, each cell an ensemble trained from pi_raw."""
    kappas: tuple[float, ...] = (0.0, 0.03, 0.05, 0.0625, 0.07, 0.1)  # GMDR weights
    steps: tuple[int, ...] = (5_000, 10_000, 25_000)  # T: environment steps per member
    seed: int = 0
    # Validation scenes: the grid chooses kappa and T, so it must not see the reported ones.
    val_seed: int = 1_000
    val_episodes: int = 50

    def __post_init__(self) -> None:
        check_limits(self)
        if not self.kappas or min(self.kappas) < 0 or not all(map(math.isfinite, self.kappas)):
            raise InvalidInputError(f"kappas must be finite numbers >= 0: {self.kappas}")
        if not self.steps or min(self.steps) < 1 or self.val_episodes < 1 or self.seed < 0:
            raise InvalidInputError(f"steps and val_episodes must be >= 1, seed >= 0: {self}")
        if self.val_seed == EvaluateConfig().seed:
            raise InvalidInputError(f"val_seed {self.val_seed} is the reported scenes' seed")


@dataclass(frozen=True)
class EfficiencyConfig:
    """Paper figure b2: reward models at each N_Q, ``repeats`` draws each, of one recipe."""
    counts: tuple[int, ...] = (3, 6, 9, 12, 15, 18, 24, 30, 45, 60)  # N_Q values
    repeats: int = 10
    seed: int = 0
    reward: RewardTrainConfig = section(RewardTrainConfig)

    def __post_init__(self) -> None:
        check_limits(self)
        if not self.counts or min(self.counts) < 1 or self.repeats < 1 or self.seed < 0:
            raise InvalidInputError(f"counts and repeats must be >= 1, seed >= 0: {self}")


@dataclass(frozen=True)
class ActiveExperimentConfig:
    methods: tuple[str, ...] = ("enq", "bl")
    selections: tuple[str, ...] = ("uniform", "disagreement")
    counts: tuple[int, ...] = (3, 6, 9, 12, 15, 30, 60)  # the rounds' cumulative N_Q
    repeats: int = 10
    reward_ensemble: int = 3  # nets of the selection model
    enq_scenes: int = 120
    bl_episodes: int = 100
    bl_pairs: int = 2_000
    segment_length: int = 20
    seed: int = 0
    reward: RewardTrainConfig = section(RewardTrainConfig)
    align_cells: tuple[str, ...] = ()  # e.g. ("enq-disagreement", "bl-uniform")
    align_queries: int = 15
    # The recipe (AlignConfig's defaults). The recorded cells of cards/experiments/active_queries
    # ran 10 x 1,000 offline: read them with `--align.epochs 10 --align.online-steps 0
    # --align.val-episodes 100 --align.blends ''`.
    align: AlignConfig = section(AlignConfig)
    eval_seed: int = 2026
    eval_episodes: int = 100

    def __post_init__(self) -> None:
        check_limits(self)
        bad = [s for s in self.selections if s not in SELECTIONS]
        if bad or not self.selections:
            raise InvalidInputError(f"selections must be some of {list(SELECTIONS)}: {bad}")
        if not set(self.methods) <= {"enq", "bl"} or not self.methods:
            raise InvalidInputError(f"methods must be some of ['enq', 'bl']: {self.methods}")
        if (not self.counts or min(self.counts) < 1 or list(self.counts) != sorted(set(self.counts))
                or self.repeats < 1):
            raise InvalidInputError(f"counts must increase from >= 1 and repeats be >= 1: {self}")
        for cell in self.align_cells:
            m, _, s = cell.partition("-")
            if m not in self.methods or s not in self.selections:
                raise InvalidInputError(f"align cell {cell!r} is not METHOD-SELECTION of this run")
        if "bl" in self.methods and max(self.counts) > self.bl_pairs:  # known before any work
            raise InvalidInputError(f"counts reach N_Q = {max(self.counts)}, but BL draws only "
                                    f"bl_pairs = {self.bl_pairs} candidate pairs; raise "
                                    "--bl-pairs or lower --counts")
        if self.align_cells and self.align_queries not in self.counts:
            raise InvalidInputError(f"align_queries {self.align_queries} must be one of the counts")


REWARD_INPUTS_TEACHERS = ("oracle", "shorter-path", "smoother-path", "pass-left", "pass-right",
            "personal-space", "obstacle-clearance", "slow-near-human", "bpref-stoc", "random")


# features: the all-feature model and test (single_features "off"; the default "test" has its
# accuracy and the next one's gate pass rate); features+single: a one-feature model may be the
# reward ("select"); human: the previous default.
REWARD_INPUTS_RECIPES = ("features", "features+single", "human")


@dataclass(frozen=True)
class RewardInputsConfig:
    """Reward recipes scored on held-out pairs of every teacher."""
    queries: int = 15  # N_Q per draw
    repeats: int = 6  # draws per teacher and method
    gate: float = 0.2  # the evidence gate whose pass rate is reported
    recipes: tuple[str, ...] = ("features", "human")
    teachers: tuple[str, ...] = REWARD_INPUTS_TEACHERS

    def __post_init__(self) -> None:
        check_limits(self)
        if self.queries < 2 or self.repeats < 1 or not 0 < self.gate <= 1:
            raise InvalidInputError(f"queries >= 2, repeats >= 1, gate in (0, 1]: {self}")
        if not self.recipes or set(self.recipes) - set(REWARD_INPUTS_RECIPES):
            raise InvalidInputError(f"recipes must be some of {list(REWARD_INPUTS_RECIPES)}: "
                                    f"{self.recipes}")

"""The preference panel's config: which teachers, methods and budget (shared by the panel's
runner and its summary, so neither imports the other)."""

from __future__ import annotations

from dataclasses import dataclass

from enquery.configs.active import DESIGNS
from enquery.configs.align import AlignConfig
from enquery.configs.reward import RewardTrainConfig
from enquery.configs.teachers import PANEL, check_teacher_name, is_custom
from enquery.configuration import added_field
from enquery.errors import InvalidInputError
from enquery.limits import check_limits
from enquery.recipes import section

CONTROL = "random"
QUERIES = {"EnQ": "enq_queries", "BL": "bl_queries"}


@dataclass(frozen=True)
class PanelConfig:
    teachers: tuple[str, ...] = PANEL
    # Who judges every aligned policy (win rate against RAW); empty: the labelling teachers. A
    # wider panel lets a few teachers' cells be rerun and read beside the whole panel's.
    judges: tuple[str, ...] = added_field(())
    control: bool = True  # add the random-label control (teacher "random")
    methods: tuple[str, ...] = ("EnQ", "BL")
    queries: int = 15
    # Which N_Q of the published pairs a repeat labels: "uniform" (a random draw, the paper's
    # EnQ) or "d-optimal" (enquery.active.design over ``design_candidates`` random candidates).
    design: str = added_field("uniform")
    design_candidates: int = added_field(50)
    repeats: int = 10
    runs_per_task: int = 10
    # The recipe (AlignConfig's defaults). The cells of the recorded panel of 2026-12-23 (10 x
    # 1,000 offline, ranked by learned return) are read with
    # `--align.epochs 10 --align.online-steps 0 --align.val-episodes 100 --align.blends ''
    # --align.choice-measure return`.
    align: AlignConfig = section(AlignConfig)
    reward: RewardTrainConfig = section(RewardTrainConfig)  # seed set per repeat
    eval_seed: int = 2026
    eval_episodes: int = 100
    seed: int = 0

    def __post_init__(self) -> None:
        check_limits(self)
        if not self.teachers:
            raise InvalidInputError("the panel needs at least one teacher")
        for name in (*self.teachers, *self.judges):
            check_teacher_name(name)  # an unknown name is refused here
            if is_custom(name):
                from enquery.teachers.simulated import make_teacher

                make_teacher(name)  # and so is a user's teacher that fails to load
        if sorted(set(self.methods) - set(QUERIES)):
            raise InvalidInputError(f"methods must be among {sorted(QUERIES)}: {self.methods}")
        if self.design not in DESIGNS or self.design_candidates < self.queries:
            raise InvalidInputError(f"design must be one of {DESIGNS} over design_candidates >= "
                                    f"queries: {self.design!r}, {self.design_candidates}")
        if min(self.queries, self.repeats, self.runs_per_task, self.eval_episodes) < 1:
            raise InvalidInputError(f"queries, repeats, runs_per_task, eval_episodes >= 1: {self}")
        if self.eval_seed == self.align.val_seed:
            raise InvalidInputError(f"eval_seed {self.eval_seed} is the validation seed")

    def judging(self) -> tuple[str, ...]:
        """The teachers that judge every aligned policy."""
        return self.judges or self.teachers

    def labelled(self) -> tuple[str, ...]:
        """The label sources, the control first (every teacher's gain is read against it)."""
        return (CONTROL, *self.teachers) if self.control else self.teachers

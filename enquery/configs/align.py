"""How a policy is aligned to a learned reward (the trainer: :mod:`enquery.align.trainer`)."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any, ClassVar

from enquery.configs.agents import OPTIMIZERS, PRECISIONS
from enquery.configs.env import LIDAR_BACKENDS
from enquery.configuration import added_field
from enquery.errors import InvalidInputError
from enquery.limits import check_limits

EPOCH_RULES = ("success", "reward")


# How aligned a record is: "return", the mean learned return over all its validation rollouts
# (a timed-out rollout sums the learned term over every step to the time limit, so an epoch
# that lingers where R_hat is high scores well for failing); "gain", the mean paired gain in
# learned return over RAW on the scenes both finish (the win rate's and the improvement
# check's scenes: failures are the SR floor's business).
MEASURES = ("return", "gain")


# What a failed episode's end (a collision) is worth in the learned term: "none" (the paper's
# r*: nothing, so with a per-step cost a crash saves the cost of the steps it cuts short) or
# "mean" (the buffer's mean learned term for every step it cut short: a crash buys no escape
# from the learned cost; the absorbing-state fix of Kostrikov et al. 2019, DAC).
FAILURE_VALUES = ("none", "mean")


@dataclass(frozen=True)
class AlignConfig:
    # The defaults are THE recipe: every command (`enquery align`, the pipeline presets,
    # alignment-table, preference-panel, the active-queries cells) runs them and changes only
    # its scale (``SCALE_FIELDS``; tests/test_recipe.py). Chosen on validation scenes (seeds 1000,
    # 1001, 1003; cards/experiments/preference_panel/pilot_seed1001.md) and validated by the
    # panel and Table II. The paper's literal recipe is ``with_recipe(AlignConfig(), "paper")``
    # (lambda 0.06, 3 x 10,000 offline plain TD3 updates, no step cost, best-SR epoch, fp32
    # with SB3's Adam, no evidence gate, improvement check or crash charge).
    """How pi_raw is aligned: lambda, the learned reward's normalisation and step cost, the TD3+BC
    updates and epochs, the epoch rule and its safety margin, the evidence gate, precision."""
    lam: float = 0.25  # lambda, the reward weighting factor (the paper's: 0.06)
    normalisation: str = "buffer"  # of R_hat before mixing: "buffer" or "preferences"
    # 15 epochs of 1,000 updates, each validated (the paper: 3 x 10,000, which over-aligns
    # here: cards/experiments/alignment_table_paper_budget). On the validation pilot 15 x 1,000
    # with new experience met the targets for as many teachers as 10 x 1,000 at a higher mean
    # win, and moved the oracle's runs RAW + 1.25 m against + 1.03 m.
    epochs: int = 15
    updates_per_epoch: int = 1_000
    # 200 validation scenes: 15 epochs (and 3 blends) are 18 candidates, and on 100 scenes the
    # SR floor admitted epochs that lost SR elsewhere (pilot: 5 of 7 teachers met against 4).
    val_episodes: int = 200
    val_seed: int = 1_000  # validation scenes for the epoch choice; reports use another seed
    # The validation rollouts' lidar: "planar" (exact 2D casting, all runs in one batch, 10x
    # faster; agrees with pybullet within sampling error, enquery.bench.lidar) or "pybullet"
    # (the reference sensor, which reported evaluations always use).
    val_lidar: str = "planar"
    seed: int = 0
    # torch threads of the alignment (0: every core; a single `enquery align` uses them all,
    # a process pool of stacked runs one per worker). Results are deterministic for a given
    # count; the card records the count used.
    threads: int = 1
    # Beyond the paper:
    step_cost_quantile: float | None = 0.9  # per-step cost: this quantile of R_hat (relabel.py)
    bc_alpha: float = 20.0  # > 0: TD3+BC actor loss with this alpha (0: plain TD3, the paper's)
    # "success": the epoch of best validation SR (the paper's implied rule); "reward": the epoch
    # ranked highest (``choice_measure``) on validation rollouts among those whose SR >= RAW's
    # validation SR - sr_margin (uses no oracle knowledge; a lingering epoch fails the floor).
    # When no epoch clears it, RAW's weights are shipped and the card and report say so.
    epoch_rule: str = "reward"
    sr_margin: float = 0.03
    # The learned term is used only when the reward model's labels show a preference: the
    # permutation p-value of its cross-validated fit (enquery.reward.linear) at most this. A
    # model that fails ships RAW ("no preference in the labels"); None uses every model.
    # Models without a recorded p-value (the critic-shaped nets) always pass.
    evidence_gate: float | None = 0.2
    # Speed (enquery.agents.ensemble.ensemble_td3): bf16 matrix products and a fused Adam, 3.2x
    # SB3's updates (2.1x our fp32 path) for 10 stacked runs with no loss on validation scenes
    # (cards/benchmarks.md); with bf16 the Adam and Polyak steps run as the kernels of
    # enquery.agents.ensemble.bf16_kernels (PyTorch's values bit for bit, ~1.2x per update).
    # "auto": bf16 where the CPU multiplies it in hardware (AMX, AVX512-BF16), else fp32 (an
    # AVX2-only CPU emulates bf16 products ~40x slower than fp32); the card records which ran.
    precision: str = "auto"
    optimizer: str = "fused-adam"
    # Weight-space blends RAW + alpha (aligned - RAW) of each run's most aligned epoch (highest
    # validation learned return), validated like the epochs and chosen by the same rule: a
    # partly aligned policy that keeps the SR floor where no full epoch does. () = off.
    # On the validation pilot the blends 0.25 / 0.5 / 0.75 met the targets for 6 of 7 teachers
    # against 5 (pass-left 0.68 -> 0.89 at the same SR).
    blends: tuple[float, ...] = added_field((0.25, 0.5, 0.75), recorded=())
    # A second look before shipping: what a run chose (its epoch or blend, the most aligned of
    # those that kept the floor) is rolled out again on this many fresh scenes of
    # ``confirm_seed`` beside RAW, and ships only if its SR loss against RAW there is within
    # ``sr_margin`` at ``confirm_confidence`` (a one-sided paired bound), else RAW ships.
    # Choosing among epochs, blends and runs on one set of scenes favours candidates that
    # passed the floor by luck; scenes no choice has seen do not. 0 = off, in every command:
    # on the validation pilot with new experience (500 scenes, 7 teachers) it bought 0.7 points
    # of mean SR for 0.04 of mean win, the same 4 teachers met the targets either way, and by
    # the rule fixed before the pilot (most teachers met, then mean win) it lost; as a 90 %
    # bound on 200 scenes it shipped RAW nearly always (pilot_seed1001.md, "New experience with
    # the confirmation's fallbacks", "10 x 1,000 with the confirmation"). The recipe's safety
    # rule is the SR floor on 200 validation scenes (with the improvement check and the
    # evidence gate); the confirmation stays available for a user who wants a second look.
    confirm_episodes: int = added_field(0)
    confirm_seed: int = added_field(1_002)
    confirm_confidence: float = added_field(0.9)
    # When a run's choice fails the confirmation, up to this many of its further eligible
    # epochs (the rule's order) are confirmed in turn on the same scenes before RAW ships
    # (enquery.align.confirm). 0 = RAW at the first failure.
    confirm_fallbacks: int = added_field(0)
    # Further lambdas tried beside ``lam`` for every reward model (stacked runs of their own):
    # each model ships the candidate, over lambdas and epochs, of highest validation learned
    # return among those that keep the SR floor (and its confirmation). How far to move is
    # then chosen per preference on validation scenes, not fixed for all. () = ``lam`` only.
    lam_choices: tuple[float, ...] = added_field(())
    # The improvement check: an epoch (or blend) is eligible only when the reward model's
    # weight posterior makes it better than RAW on the validation scenes with at least this
    # probability (enquery.reward.improvement; models without a posterior are not checked).
    # The probability is recorded in every epoch's validation record either way. 0.6: on the
    # crash-charged validation pilots it changed only the teacher whose model doubts its own
    # epochs (shorter-path 0.19 -> 0.42 win, SR 94.8 -> 99.0 %); >= 0.75 shipped RAW for real
    # preferences (cards/experiments/preference_panel/pilot_seed1001.md). None = off.
    improvement_level: float | None = added_field(0.6, recorded=None)
    # New experience (enquery.align.online): each run also drives this many steps per epoch in
    # its own pybullet env (TD3's exploration noise), spread evenly over the epoch's updates;
    # what it collects joins its buffer with the same r*. 0 = offline, the paper's alignment.
    # 1,000 (one env step per update): on the validation pilot it cut the timeouts that cost
    # long offline alignments their SR (4 of 7 teachers met against 3).
    online_steps: int = added_field(1_000, recorded=0)
    # What a collision is worth in the learned term (enquery.align.relabel.FAILURE_VALUES):
    # "none" (the paper's r*) or "mean" (the buffer's mean learned term for every step the crash
    # cut short, in the critic's targets and in the epoch rule's learned return). With the step
    # cost the learned term is negative on most states, so under "none" a crash saves the
    # policy the cost of the rest of its way to the goal. "mean" on the validation pilot kept
    # the gains of long alignments at RAW's SR (4 of 7 teachers met issue 26's targets, 2 with
    # "none"; pilot_seed1001.md).
    failure_value: str = added_field("mean", recorded="none")
    # How the "reward" rule ranks what keeps the floor (epochs, blends, lambdas, the pipeline's
    # runs): enquery.align.choice.MEASURES. On the validation pilots an epoch's learned return
    # rose with its timeout rate (median correlation within a run +0.55 at 10 x 1,000, +0.71 at
    # 15 x 1,000): "return" favours the epochs that linger on a few scenes, "gain" does not.
    # "gain" since 2026-12-23 (later): on the validation pilot it kept every teacher's targets
    # at 10 x 1,000 and took back 0-4.4 of the SR points the 15-epoch budget cost under
    # "return" (cards/experiments/preference_panel/pilot_seed1001.md).
    choice_measure: str = added_field("gain", recorded="return")
    # > 0: conservative critics (EnsembleTD3's ``conservative``): each critic also lowers
    # Q(s, pi(s)) against Q(s, a_buffer) with this weight. The timeouts that cost aligned
    # policies their SR are states where the policy stands still, which RAW's buffer barely
    # holds, though r* charges for them. At 1.0 on the validation pilot it lowered every
    # teacher's win and SR (pilot_seed1001.md), so it is off. 0 = plain TD3 critics.
    conservative_weight: float = added_field(0.0)
    # The teacher's own last word: the SR floor guards safety, not the preference. With K > 0,
    # what a run chose is rolled out beside RAW on K fresh scenes of ``teacher_seed`` and
    # the K pairs go to the teacher that gave the labels (enquery.align.teacher_check); the run
    # ships only if the teacher prefers it beyond chance: among the pairs it decides, a
    # one-sided binomial p-value of its wins against a fair coin of at most
    # 1 - ``teacher_confidence``, else RAW ships. The K queries count in the budget.
    # 0 = off: the recipe's default, since Table II and the panel compare fixed N_Q; the main
    # job turns it on.
    teacher_check: int = added_field(0)
    teacher_seed: int = added_field(1_004)
    teacher_confidence: float = added_field(0.9)

    def __post_init__(self) -> None:
        check_limits(self)
        if not 0.0 <= self.lam <= 1.0:
            raise InvalidInputError(f"lambda must lie in [0, 1], got {self.lam}")
        if self.epochs < 1 or self.updates_per_epoch < 1 or self.val_episodes < 1:
            raise InvalidInputError(f"epochs, updates per epoch and validation episodes must be >= 1: {self}")
        if self.epoch_rule not in EPOCH_RULES:
            raise InvalidInputError(f"epoch_rule must be one of {EPOCH_RULES}, got {self.epoch_rule!r}")
        if self.bc_alpha < 0 or not 0.0 <= self.sr_margin <= 1.0:
            raise InvalidInputError(f"bc_alpha must be >= 0 and sr_margin in [0, 1]: {self}")
        if self.evidence_gate is not None and not 0.0 < self.evidence_gate <= 1.0:
            raise InvalidInputError(f"evidence_gate must lie in (0, 1] or be None: {self.evidence_gate}")
        if self.precision not in PRECISIONS or self.optimizer not in OPTIMIZERS:
            raise InvalidInputError(f"precision must be one of {PRECISIONS}, optimizer one of "
                                    f"{OPTIMIZERS}: {self}")
        if self.val_lidar not in LIDAR_BACKENDS:
            raise InvalidInputError(f"val_lidar must be one of {LIDAR_BACKENDS}, got {self.val_lidar!r}")
        if self.threads < 0:
            raise InvalidInputError(f"threads must be >= 0 (0: every core), got {self.threads}")
        if self.failure_value not in FAILURE_VALUES:
            raise InvalidInputError(f"failure_value must be one of {FAILURE_VALUES}, got "
                                    f"{self.failure_value!r}")
        if self.confirm_episodes < 0:
            raise InvalidInputError(f"confirm_episodes must be >= 0 (0: off), got {self.confirm_episodes}")
        if self.confirm_episodes and self.confirm_seed == self.val_seed:
            raise InvalidInputError(f"confirm_seed {self.confirm_seed} equals val_seed: the "
                                    "confirmation needs scenes the choice has not seen")
        if self.confirm_fallbacks < 0:
            raise InvalidInputError(f"confirm_fallbacks must be >= 0, got {self.confirm_fallbacks}")
        if not 0.5 <= self.confirm_confidence < 1.0:
            raise InvalidInputError(f"confirm_confidence must lie in [0.5, 1), got {self.confirm_confidence}")
        if any(not 0.0 <= x <= 1.0 for x in self.lam_choices) or self.lam in self.lam_choices:
            raise InvalidInputError(f"lam_choices must lie in [0, 1] and differ from lam "
                                    f"{self.lam}: {self.lam_choices}")
        if any(not 0.0 < a < 1.0 for a in self.blends):
            raise InvalidInputError(f"blends must lie in (0, 1): {self.blends}")
        if self.step_cost_quantile is not None and not 0.0 <= self.step_cost_quantile <= 1.0:
            raise InvalidInputError(f"step_cost_quantile must lie in [0, 1]: {self.step_cost_quantile}")
        if self.choice_measure not in MEASURES:
            raise InvalidInputError(f"choice_measure must be one of {MEASURES}, got {self.choice_measure!r}")
        if self.conservative_weight < 0:
            raise InvalidInputError(f"conservative_weight must be >= 0 (0: off), got "
                                    f"{self.conservative_weight}")
        if self.online_steps < 0:
            raise InvalidInputError(f"online_steps must be >= 0 (0: offline), got {self.online_steps}")
        if self.teacher_check < 0:
            raise InvalidInputError(f"teacher_check must be >= 0 (0: off), got {self.teacher_check}")
        if self.teacher_check and self.teacher_seed in (self.val_seed, self.confirm_seed):
            raise InvalidInputError(f"teacher_seed {self.teacher_seed} is a validation "
                                    "or confirmation seed: the check needs scenes no choice has seen")
        if not 0.5 <= self.teacher_confidence < 1.0:
            raise InvalidInputError(f"teacher_confidence must lie in [0.5, 1), got "
                                    f"{self.teacher_confidence}")
        if self.improvement_level is not None and not 0.5 <= self.improvement_level < 1.0:
            raise InvalidInputError(f"improvement_level must lie in [0.5, 1) or be None: "
                                    f"{self.improvement_level}")

    def to_dict(self) -> dict[str, Any]:
        """The config as a JSON-able dict (what aligned cards record)."""
        return asdict(self)

    # What a command may set beside the recipe: how it runs, not what it chooses.
    SCALE_FIELDS: ClassVar[tuple[str, ...]] = ("threads", "seed")

    RECIPES: ClassVar[dict[str, dict[str, Any]]] = {"paper": {
        "epochs": 3, "updates_per_epoch": 10_000, "val_episodes": 100,
        "lam": 0.06, "step_cost_quantile": None, "bc_alpha": 0.0, "epoch_rule": "success",
        "precision": "fp32", "optimizer": "adam", "evidence_gate": None,
        "improvement_level": None, "failure_value": "none", "choice_measure": "return",
        "online_steps": 0, "conservative_weight": 0.0, "blends": (), "teacher_check": 0}}

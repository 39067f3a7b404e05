"""The jobs' configs: one ``*Job`` per command, composed of the sections it takes (the jobs
that run them: :mod:`enquery.jobs`)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

from enquery.configs.active import ActiveConfig
from enquery.configs.agents import (
    PRECISIONS,
    EnsembleConfig,
    GMDRConfig,
    SelectionConfig,
    TD3Config,
)
from enquery.configs.align import AlignConfig
from enquery.configs.env import LIDAR_BACKENDS, EnvConfig
from enquery.configs.evaluate import EvaluateConfig
from enquery.configs.reward import RewardTrainConfig
from enquery.configs.teachers import check_teacher_name
from enquery.configuration import added_field
from enquery.errors import InvalidInputError
from enquery.limits import check_limits, limit
from enquery.recipes import section

TRAINERS = ("sb3", "navbatch")

# SB3's TD3.learn as the shipped pi_raw before issue 55 was trained (the time-to-quality
# reference and, with the sparse rewards, the paper's recipe): TrainRawConfig's fields.
SB3_REFERENCE: dict[str, Any] = {
    "trainer": "sb3", "precision": "fp32", "saturation_penalty": 0.0, "stop_at_success": 0.0,
    "stop_confirm_episodes": 0, "actor_learning_rate": None, "steps": 80_000}

METHODS = ("enq", "bl")


@dataclass(frozen=True)
class TrainRawConfig:
    """How pi_raw is trained: steps, seed, the training reward's shaping, periodic validation,
    threads."""
    # At most this many env steps; the default run stops at the bar first (stop_at_success).
    # 120,000: 1.5x the budget of the SB3 reference, which trained the shipped pi_raw in 80,000.
    steps: int = 120_000
    # Potential-based progress shaping of the training reward (RewardConfig.progress_shaping):
    # 1 is the shipped pi_raw's setting; the paper trains on its sparse rewards only (0).
    progress_shaping: float = 1.0
    seed: int = 0
    eval_every: int = 5_000
    eval_episodes: int = 50
    eval_seed: int = 1_000  # validation scenes for model selection; reports use another seed
    # torch threads (0: every core this process may use; results are deterministic for a given
    # count, recorded in the card as threads_used)
    threads: int = 0
    # THE RECIPE (issue 55; cards/experiments/time_to_quality): the NavBatch trainer, bf16
    # where the CPU has it, the actor at 3e-4 with the saturation penalty, stopping at the bar.
    # On validation seeds 11-13 side by side with SB3's recipe it met the bar in 3 of 3 seeds
    # where SB3's met it in 1 of 3. The paper's recipe (``--recipe paper``) is SB3's.
    # "sb3": SB3's TD3.learn on one gymnasium env (the reference; precision fp32 and no
    # saturation penalty, which are the navbatch trainer's); "navbatch": the project's TD3
    # update (fused Adam) with robots collecting at once in one NavBatch, one gradient step per
    # transition as in SB3's recipe
    trainer: str = added_field("navbatch", recorded="sb3")
    # navbatch: robots collecting at once (steps and eval_every must be multiples of it). One
    # robot is SB3's data stream; 40 at once collect 1.13x faster but learnt nothing in 30k
    # steps where one robot reached validation SR 0.54-1.0 by 25k (cards/benchmarks.md)
    robots: int = added_field(1)
    # navbatch: the collection lidar ("pybullet", the reference; "planar": exact 2D casting,
    # faster for many robots); evaluations always use pybullet
    collect_lidar: str = added_field("pybullet")
    # navbatch: gradient steps per stored transition (SB3's recipe: 1). Below 1 with a larger
    # batch is FastTD3's trade: many robots, few large updates (fractions carry over).
    updates_per_step: float = added_field(1.0)
    # navbatch: the update's matrix products ("auto": bf16 where the CPU has it in hardware)
    precision: str = added_field("auto", recorded="fp32")
    # navbatch: the weight of a hinge penalty on the actor's pre-tanh outputs beyond 2
    # (EnsembleTD3.saturation_penalty): keeps the tanh out of the corner where it stops learning
    saturation_penalty: float = added_field(1.0, recorded=0.0)
    # > 0: stop after the first validation evaluation whose success rate reaches this (the
    # time-to-quality bar; the policy kept is that evaluation's)
    stop_at_success: float = added_field(0.95, recorded=0.0)
    # With stop_at_success: a validation evaluation that meets it stops the run only when the
    # same policy meets it again on this many fresh scenes of ``stop_confirm_seed`` (50 scenes
    # admit a lucky 0.95; the time-to-quality bar's second part). 0: no second look.
    stop_confirm_episodes: int = added_field(100, recorded=0)
    stop_confirm_seed: int = added_field(1_001)
    # The actor's learning rate while pi_raw trains (None: the td3 section's). The policy's td3
    # section stays what the ensemble and the alignment fine-tune it with, which their recipes
    # were validated on.
    actor_learning_rate: float | None = added_field(3e-4, recorded=None)

    # The paper's: SB3's TD3 (its section III) on the sparse rewards, for the reference budget.
    RECIPES: ClassVar[dict[str, dict[str, Any]]] = {"paper": {
        "progress_shaping": 0.0, **SB3_REFERENCE}}

    def __post_init__(self) -> None:
        check_limits(self)
        if self.progress_shaping < 0:
            raise InvalidInputError(f"progress_shaping must be >= 0, got {self.progress_shaping}")
        if min(self.steps, self.eval_every, self.eval_episodes, self.robots) < 1 or min(
                self.seed, self.threads) < 0:
            raise InvalidInputError(f"steps, eval_every, eval_episodes, robots >= 1 and seed, "
                                    f"threads >= 0 needed: {self}")
        if not (0.0 < self.updates_per_step <= 64.0 and 0.0 <= self.stop_at_success <= 1.0):
            raise InvalidInputError(f"updates_per_step must be in (0, 64] and stop_at_success in "
                                    f"[0, 1]: {self}")
        if self.precision not in PRECISIONS:
            raise InvalidInputError(f"precision must be one of {PRECISIONS}: {self}")
        if self.stop_confirm_episodes < 0 or self.stop_confirm_seed < 0 or not (
                self.actor_learning_rate is None or 0.0 < self.actor_learning_rate < 1.0):
            raise InvalidInputError(f"stop_confirm_episodes and stop_confirm_seed must be >= 0 "
                                    f"and actor_learning_rate in (0, 1) or None: {self}")
        if not 0.0 <= self.saturation_penalty < float("inf"):
            raise InvalidInputError(f"saturation_penalty must be finite and >= 0: {self}")
        if self.trainer == "sb3" and (self.updates_per_step != 1.0 or self.precision != "fp32"
                                      or self.saturation_penalty):
            raise InvalidInputError(
                "updates_per_step, precision and saturation_penalty are the navbatch trainer's "
                "(SB3's TD3.learn does one fp32 update per step): with --raw.trainer sb3 also "
                "pass --raw.precision fp32 --raw.saturation-penalty 0 (and keep "
                f"--raw.updates-per-step 1); got {self}")
        if self.trainer not in TRAINERS or self.collect_lidar not in LIDAR_BACKENDS:
            raise InvalidInputError(f"trainer must be one of {TRAINERS} and collect_lidar one of "
                                    f"{LIDAR_BACKENDS}: {self}")
        if self.trainer == "navbatch" and (self.steps % self.robots or self.eval_every % self.robots):
            raise InvalidInputError(f"trainer navbatch: steps ({self.steps}) and eval_every "
                                    f"({self.eval_every}) must be multiples of robots ({self.robots})")


@dataclass(frozen=True)
class TrainRawJob:
    """The config of ``enquery train-raw``: the training run and SB3 TD3's settings."""

    raw: TrainRawConfig = section(TrainRawConfig)
    td3: TD3Config = section(TD3Config)


@dataclass(frozen=True)
class AlignJob:
    """The config of ``enquery align``: how pi_raw is aligned, and the reported scenes the
    aligned policy is evaluated on."""

    # The recipe; one alignment run on its own uses every core (0; the card records the count).
    align: AlignConfig = section(AlignConfig, threads=0)
    evaluation: EvaluateConfig = section(EvaluateConfig)


@dataclass(frozen=True)
class DemoConfig:
    """The demo's scenes."""
    seed: int = 0  # of the demo scenes
    scenes: int = 4  # scenes rolled out

    def __post_init__(self) -> None:
        check_limits(self)
        if self.scenes < 1 or self.seed < 0:
            raise InvalidInputError(f"scenes must be >= 1 and seed >= 0: {self}")


@dataclass(frozen=True)
class DemoJob:
    """The config of ``enquery demo``."""

    demo: DemoConfig = section(DemoConfig)


@dataclass(frozen=True)
class EvaluateJob:
    """The config of ``enquery evaluate``: the reported scenes."""

    evaluation: EvaluateConfig = section(EvaluateConfig)


@dataclass(frozen=True)
class EnsembleQueryConfig:
    """EnQ: every ensemble member from the same start; two usable trajectories per query."""

    queries: int = 200  # N_Q
    seed: int = 0
    max_scenes_per_query: int = 20  # give up when the members rarely give two usable runs

    def __post_init__(self) -> None:
        check_limits(self)
        if self.queries < 1 or self.seed < 0 or self.max_scenes_per_query < 1:
            raise InvalidInputError(f"queries must be >= 1, max_scenes_per_query >= 1 and "
                                    f"seed >= 0: {self}")


@dataclass(frozen=True)
class SegmentQueryConfig:
    """BL (Christiano et al. 2017): uniform k-step segment pairs of a pi_raw pool."""

    queries: int = 200
    segment_length: int = 20  # k
    episodes: int = 100  # pi_raw trajectories on random scenes
    seed: int = 0

    def __post_init__(self) -> None:
        check_limits(self)
        if min(self.queries, self.segment_length, self.episodes) < 1 or self.seed < 0:
            raise InvalidInputError(f"queries, segment length and episodes must be >= 1, seed >= 0: {self}")
        longest = EnvConfig().max_steps
        if self.segment_length > longest:
            raise InvalidInputError(f"segment_length = {self.segment_length}: no episode is longer "
                                    f"than max_steps = {longest} steps")


@dataclass(frozen=True)
class LabelConfig:
    """Who labels the queries (a simulated teacher's name or "human") and the seed of stochastic
    teachers."""
    teacher: str = "oracle"  # see enquery.teachers.simulated.TEACHERS, or "human"
    seed: int = 0  # of stochastic teachers

    def __post_init__(self) -> None:
        if self.teacher != "human":
            # An unknown name, or a user's FILE.py that is missing, is refused here, before
            # any work (a user's teacher is loaded when the job starts).
            check_teacher_name(self.teacher)
        if self.seed < 0:
            raise InvalidInputError(f"seed must be >= 0, got {self.seed}")


@dataclass(frozen=True)
class EnsembleQueryJob:
    """The config of ``enquery query ensemble``."""

    enq: EnsembleQueryConfig = section(EnsembleQueryConfig)


@dataclass(frozen=True)
class SegmentQueryJob:
    """The config of ``enquery query segments``."""

    bl: SegmentQueryConfig = section(SegmentQueryConfig)


@dataclass(frozen=True)
class LabelJob:
    """The config of ``enquery label``."""

    labels: LabelConfig = section(LabelConfig)


@dataclass(frozen=True)
class RecordConfig:
    """What a recording holds: how many episodes (or query pairs), and the scenes of policy
    rollouts."""
    episodes: int = 10  # episodes, or query pairs of a query or label dataset
    seed: int = 2026  # evaluation scenes of policy rollouts
    streamplot: bool = False  # also log the stream plot (policies)

    def __post_init__(self) -> None:
        check_limits(self)
        if self.episodes < 1 or self.seed < 0:
            raise InvalidInputError(f"episodes must be >= 1 and seed >= 0: {self}")


@dataclass(frozen=True)
class RecordJob:
    """The config of ``enquery record``."""

    record: RecordConfig = section(RecordConfig)


@dataclass(frozen=True)
class RewardJob:
    """The config of ``enquery train-reward``."""

    reward: RewardTrainConfig = section(RewardTrainConfig)


@dataclass(frozen=True)
class StreamPlotConfig:
    """The stream plot's grid: cell size, extent, rollout steps per cell, lidar backend."""
    resolution: float = 0.25  # grid cell edge [m]
    size: float = 12.0  # grid edge [m], centred on the scene
    max_steps: int = 500  # rollout steps per cell for the traversal heat map
    lidar: str = "planar"  # "planar" (exact 2D, numpy) or "pybullet"

    def __post_init__(self) -> None:
        check_limits(self)
        if not (0.05 <= self.resolution <= self.size <= 100.0) or self.max_steps < 1:
            raise InvalidInputError(f"0.05 <= resolution <= size <= 100 m and max_steps >= 1 "
                                    f"needed: {self}")
        if self.lidar not in ("planar", "pybullet"):
            raise InvalidInputError(f"lidar must be 'planar' or 'pybullet', got {self.lidar!r}")
        # One rollout per cell: the grid's cell count is the work (12 m at 0.25 m: 2,304).
        cells, bound = round(self.size / self.resolution) ** 2, limit("streamplot_cells")
        if bound is not None and cells > bound:
            raise InvalidInputError(
                f"streamplot.size / streamplot.resolution = {cells:,} grid cells (one rollout "
                f"each), above the bound {bound:,}; coarsen the grid or set "
                "ENQUERY_LIMIT_STREAMPLOT_CELLS to allow more")


@dataclass(frozen=True)
class StreamPlotJob:
    """The config of ``enquery streamplot``."""

    streamplot: StreamPlotConfig = section(StreamPlotConfig)


@dataclass(frozen=True)
class TrainEnsembleJob:
    """The config of ``enquery train-ensemble``: the ensemble's training, GMDR, per-member
    selection on validation scenes, and the reported scenes of its card. One job uses every
    core (``ensemble.threads`` 0; the card's training record holds ``threads_used``)."""

    ensemble: EnsembleConfig = section(EnsembleConfig, threads=0)
    gmdr: GMDRConfig = section(GMDRConfig)
    selection: SelectionConfig = section(SelectionConfig)
    evaluation: EvaluateConfig = section(EvaluateConfig)


@dataclass(frozen=True)
class ActiveQueryConfig:
    """Active queries of one method: candidates, then ``active.rounds`` rounds."""

    method: str = "enq"  # "enq": member pairs of one scene; "bl": pi_raw segment pairs
    scenes: int = 100  # EnQ: candidate scenes (every usable member pair); BL: pi_raw episodes
    candidate_pairs: int = 2_000  # BL: uniform segment pairs to choose from
    segment_length: int = 20  # BL: k
    active: ActiveConfig = section(ActiveConfig)

    def __post_init__(self) -> None:
        check_limits(self)
        if self.method not in METHODS:
            raise InvalidInputError(f"method must be one of {list(METHODS)}, got {self.method!r}")
        if min(self.scenes, self.candidate_pairs, self.segment_length) < 1:
            raise InvalidInputError(f"scenes, candidate_pairs and segment_length must be >= 1: {self}")


@dataclass(frozen=True)
class ActiveQueryJob:
    """The config of ``enquery query active``: the rounds and who labels them."""

    queries: ActiveQueryConfig = section(ActiveQueryConfig)
    labels: LabelConfig = section(LabelConfig)

"""The pipeline's config: one section per stage, each the config dataclass of its job.

Presets: ``tiny`` (tests), ``quick`` (the README's main job), ``paper``. ``resolve`` applies the
seed (to every stage's seed) and then the user's ``--section.field VALUE`` overrides; the run
folder stores the result as ``config.json``.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields, is_dataclass, replace
from typing import Any

from enquery.configs.active import ActiveConfig
from enquery.configs.agents import EnsembleConfig, GMDRConfig
from enquery.configs.align import AlignConfig
from enquery.configs.evaluate import EvaluateConfig
from enquery.configs.jobs import (
    EnsembleQueryConfig,
    LabelConfig,
    SegmentQueryConfig,
    StreamPlotConfig,
    TrainRawConfig,
)
from enquery.configs.reward import RewardTrainConfig
from enquery.configuration import apply_overrides
from enquery.errors import InvalidInputError
from enquery.limits import check_limits
from enquery.recipes import section, with_recipe

# models/policy_<method>: what each method ships, aligned or (its card and the report say so) RAW.
POLICY_PREFIX = "policy_"


@dataclass(frozen=True)
class TableSection:
    """Table II (EnQ/BL at each N_Q, repeated) on the run's own label datasets."""

    enabled: bool = False
    queries: tuple[int, ...] = (15, 60)
    repeats: int = 10


@dataclass(frozen=True)
class ActiveSection:
    """Active EnQ (beyond the paper): the N_Q = ``enq.queries`` EnQ queries are asked in
    ``rounds`` rounds, each chosen by ``select`` over every usable member pair of ``scenes``
    scenes, with a reward ensemble of the ``reward`` recipe retrained after every round."""

    enabled: bool = False
    select: str = "disagreement"
    rounds: int = 5
    reward_ensemble: int = 3
    scenes: int = 100

    def __post_init__(self) -> None:
        check_limits(self)
        ActiveConfig(select=self.select, rounds=self.rounds, queries=max(self.rounds, 1),
                     reward_ensemble=self.reward_ensemble)  # validates the fields
        if self.scenes < 1:
            raise InvalidInputError(f"active.scenes must be >= 1, got {self.scenes}")


@dataclass(frozen=True)
class PipelineConfig:
    """The main job's config: one section per stage (each its job's config), runs per method,
    optional Table II and active sections."""
    name: str = "quick"
    seed: int = 0  # every stage's seed (set by ``resolve``; a stage's own seed may override)
    enq: EnsembleQueryConfig = section(EnsembleQueryConfig, queries=15)
    bl: SegmentQueryConfig = section(SegmentQueryConfig, queries=15)
    labels: LabelConfig = section(LabelConfig)
    reward: RewardTrainConfig = section(RewardTrainConfig)
    # The recipe (AlignConfig's defaults), one thread per alignment process (``workers``), and
    # the teacher's own last word: the one outcome field the main job sets beside the recipe
    # (issue 54: on in the main job, off where the paper's fixed-N_Q comparisons need it off).
    align: AlignConfig = section(AlignConfig, threads=1, teacher_check=20)
    evaluation: EvaluateConfig = section(EvaluateConfig)
    streamplot: StreamPlotConfig = section(StreamPlotConfig)
    record_episodes: int = 4
    # Alignment runs per method (stacked, differing by their batches): the report gives their
    # mean and spread, and the run chosen on validation scenes ships. One: at the recipe a
    # single EnQ-15 run is reliable (Table II, 10 runs: 1.90 +- 0.14 m, none shipped RAW).
    runs: int = 1
    # Alignment processes of one torch thread each, one per method with the control's: on 2
    # cores two such processes make 1.39x the updates of one process on two threads
    # (cards/benchmarks.md). Three, not two: when the control's coin flips pass the evidence
    # gate it aligns beside the methods (1.5x one alignment's time on 2 cores) instead of after
    # them (2x); when they fail it, its process ends in seconds and frees its core.
    workers: int = 3
    # The random-label control row: the EnQ pairs with coin-flip labels, aligned and judged like
    # the others (what the recipe does with no preference; the evidence gate usually ships RAW
    # before any update, so it costs little).
    control: bool = True
    table: TableSection = section(TableSection)
    active: ActiveSection = section(ActiveSection)
    # With --from-scratch: pi_raw and the ensemble (with GMDR) are trained first.
    raw: TrainRawConfig = section(TrainRawConfig)
    ensemble: EnsembleConfig = section(EnsembleConfig, threads=0)  # every core
    gmdr: GMDRConfig = section(GMDRConfig)

    def __post_init__(self) -> None:
        check_limits(self)
        if self.record_episodes < 1:
            raise InvalidInputError(f"record_episodes must be >= 1, got {self.record_episodes}")
        if not 1 <= self.runs <= 64:
            raise InvalidInputError(f"runs must lie in [1, 64], got {self.runs}")
        if not 1 <= self.workers <= 64:
            raise InvalidInputError(f"workers must lie in [1, 64], got {self.workers}")

    def to_dict(self) -> dict[str, Any]:
        """The config as a JSON-able dict."""
        return asdict(self)


# The presets are scales of the same recipe: overrides of ``PipelineConfig()`` (the quick
# main job), nothing more. ``--recipe`` picks the recipe they apply to. Only ``tiny`` shrinks
# outcome fields (``TINY_OUTCOME_FIELDS``, listed in tests/test_recipe.py): it is the test
# suite's smoke run, and its report says that it does not run the recipe.
TINY_OUTCOME_FIELDS = ("align.epochs", "align.updates_per_epoch", "align.val_episodes",
                       "align.online_steps", "align.teacher_check", "raw.steps", "ensemble.steps")
PRESETS: dict[str, dict[str, Any]] = {
    "tiny": {"enq.queries": 4, "bl.queries": 4, "bl.episodes": 8, "align.epochs": 1,
             "align.updates_per_epoch": 20, "align.val_episodes": 3, "align.online_steps": 20,
             "align.teacher_check": 4, "workers": 1,
             "evaluation.episodes": 6, "streamplot.resolution": 1.0, "streamplot.size": 4.0,
             "streamplot.max_steps": 40, "record_episodes": 1, "runs": 2, "raw.steps": 200,
             "ensemble.steps": 64},
    "quick": {},
    "paper": {"enq.queries": 200, "bl.queries": 200, "table.enabled": True},
}


def _with_seed(section: Any, seed: int) -> Any:
    """Every ``seed`` field in the tree set to ``seed``, except model-selection seeds
    (``val_seed``, ``eval_seed``), which keep their held-out scenes."""
    changes: dict[str, Any] = {}
    for f in fields(section):
        value = getattr(section, f.name)
        if f.name == "seed":
            changes[f.name] = seed
        elif is_dataclass(value) and f.name != "evaluation":  # the reported scenes stay fixed
            changes[f.name] = _with_seed(value, seed)
    return replace(section, **changes)


def preset_config(name: str, recipe: str = "default") -> PipelineConfig:
    """The preset ``name`` (its overrides of the quick job) under ``recipe``."""
    if name not in PRESETS:
        raise InvalidInputError(f"unknown preset {name!r}; choose one of {sorted(PRESETS)}")
    values = {key: json.dumps(v) if isinstance(v, bool) else str(v)
              for key, v in PRESETS[name].items()}
    return apply_overrides(with_recipe(PipelineConfig(name=name), recipe), values)


def resolve(name: str, seed: int = 0, overrides: Mapping[str, str] | None = None,
            recipe: str = "default") -> PipelineConfig:
    """The preset ``name`` under ``recipe`` (``"paper"``: the paper's literal reward and align
    recipe at the preset's scale), ``seed`` applied to every stage, then the dotted
    ``overrides``."""
    return apply_overrides(_with_seed(preset_config(name, recipe), seed), overrides or {})


def preset(name: str, seed: int = 0) -> PipelineConfig:
    """A named preset (``tiny``, ``quick``, ``paper``) with the seed applied."""
    return resolve(name, seed)

"""The pipeline's config: one section per stage, each the config dataclass of its job.

Presets: ``tiny`` (tests), ``quick`` (the README's main job), ``paper``. ``resolve`` applies the
seed (to every stage's seed) and then the user's ``--section.field VALUE`` overrides; the run
folder stores the result as ``config.json``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields, is_dataclass, replace
from typing import Any

from enquery.active.rounds import ActiveConfig
from enquery.agents.ensemble.train import EnsembleConfig
from enquery.align.trainer import AlignConfig
from enquery.configuration import apply_overrides
from enquery.errors import InvalidInputError
from enquery.jobs.evaluate import EvaluateConfig
from enquery.jobs.queries import EnsembleQueryConfig, LabelConfig, SegmentQueryConfig
from enquery.jobs.streamplot import StreamPlotConfig
from enquery.jobs.train_raw import TrainRawConfig
from enquery.limits import check_limits
from enquery.reward.train import RewardTrainConfig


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
    enq: EnsembleQueryConfig = field(default_factory=lambda: EnsembleQueryConfig(queries=15))
    bl: SegmentQueryConfig = field(default_factory=lambda: SegmentQueryConfig(queries=15))
    labels: LabelConfig = field(default_factory=LabelConfig)
    reward: RewardTrainConfig = field(default_factory=RewardTrainConfig)
    # Three runs per method at 3 x 1,000 updates (the preference panel's budget) on two threads:
    # the main job stays within a few minutes on two cores.
    align: AlignConfig = field(default_factory=lambda: AlignConfig(
        epochs=3, updates_per_epoch=1_000, val_episodes=100, threads=2))
    evaluation: EvaluateConfig = field(default_factory=EvaluateConfig)
    streamplot: StreamPlotConfig = field(default_factory=StreamPlotConfig)
    record_episodes: int = 4
    # Alignment runs per method (stacked, differing by their batches): the report gives their
    # mean and spread, and the run chosen on validation scenes ships.
    runs: int = 3
    table: TableSection = field(default_factory=TableSection)
    active: ActiveSection = field(default_factory=ActiveSection)
    # With --from-scratch: pi_raw and the ensemble are trained first.
    raw: TrainRawConfig = field(default_factory=TrainRawConfig)
    ensemble: EnsembleConfig = field(default_factory=EnsembleConfig)

    def __post_init__(self) -> None:
        check_limits(self)
        if self.record_episodes < 1:
            raise InvalidInputError(f"record_episodes must be >= 1, got {self.record_episodes}")
        if not 1 <= self.runs <= 64:
            raise InvalidInputError(f"runs must lie in [1, 64], got {self.runs}")

    def to_dict(self) -> dict[str, Any]:
        """The config as a JSON-able dict."""
        return asdict(self)


PRESETS: dict[str, PipelineConfig] = {
    "tiny": PipelineConfig(
        name="tiny", enq=EnsembleQueryConfig(queries=4),
        bl=SegmentQueryConfig(queries=4, episodes=8),
        align=AlignConfig(epochs=1, updates_per_epoch=20, val_episodes=3),
        evaluation=EvaluateConfig(episodes=6),
        streamplot=StreamPlotConfig(resolution=1.0, size=4.0, max_steps=40),
        record_episodes=1, runs=2, raw=TrainRawConfig(steps=200), ensemble=EnsembleConfig(steps=64)),
    "quick": PipelineConfig(),
    "paper": PipelineConfig(
        name="paper", enq=EnsembleQueryConfig(queries=200), bl=SegmentQueryConfig(queries=200),
        align=AlignConfig(epochs=3, updates_per_epoch=10_000, val_episodes=100),
        table=TableSection(enabled=True)),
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


def resolve(name: str, seed: int = 0, overrides: Mapping[str, str] | None = None,
            literal: bool = False) -> PipelineConfig:
    """A preset with ``seed`` applied to every stage, the paper's literal reward and align
    recipe when ``literal`` (at the preset's scale), then the dotted ``overrides``."""
    if name not in PRESETS:
        raise InvalidInputError(f"unknown preset {name!r}; choose one of {sorted(PRESETS)}")
    cfg = _with_seed(PRESETS[name], seed)
    if literal:
        cfg = replace(cfg, reward=cfg.reward.literal(), align=cfg.align.literal())
    return apply_overrides(cfg, overrides or {})


def preset(name: str, seed: int = 0) -> PipelineConfig:
    """A named preset (``tiny``, ``quick``, ``paper``) with the seed applied."""
    return resolve(name, seed)

"""Pipeline presets: ``tiny`` (tests), ``quick`` (the README's main job), ``paper``."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace
from typing import Any

from enquery.align.trainer import AlignConfig


@dataclass(frozen=True)
class PipelineConfig:
    name: str = "quick"
    seed: int = 0
    enq_queries: int = 15  # N_Q, the paper's low-query regime
    bl_queries: int = 15
    bl_episodes: int = 100  # pi_raw trajectories the BL segments are drawn from
    segment_length: int = 20  # k
    teacher: str = "oracle"
    align: AlignConfig = field(default_factory=lambda: AlignConfig(
        epochs=2, updates_per_epoch=2_000, val_episodes=50))
    eval_seed: int = 2026
    eval_episodes: int = 100
    stream_resolution: float = 0.25
    stream_size: float = 12.0
    stream_max_steps: int = 500
    record_episodes: int = 4
    # Table II (EnQ/BL at each N_Q, repeated) on this run's own label datasets.
    table: bool = False
    table_queries: tuple[int, ...] = (15, 60)
    table_repeats: int = 10
    # --from-scratch with the paper preset: train pi_raw and the ensemble first.
    raw_steps: int = 80_000
    ensemble_steps: int = 25_000

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


PRESETS: dict[str, PipelineConfig] = {
    "tiny": PipelineConfig(
        name="tiny", enq_queries=4, bl_queries=4, bl_episodes=8,
        align=AlignConfig(epochs=1, updates_per_epoch=20, val_episodes=3),
        eval_episodes=6, stream_resolution=1.0, stream_size=4.0, stream_max_steps=40,
        record_episodes=1, raw_steps=200, ensemble_steps=64),
    "quick": PipelineConfig(),
    "paper": PipelineConfig(
        name="paper", enq_queries=200, bl_queries=200,
        align=AlignConfig(epochs=3, updates_per_epoch=10_000, val_episodes=100), table=True),
}


def preset(name: str, seed: int = 0) -> PipelineConfig:
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; choose one of {sorted(PRESETS)}")
    return replace(PRESETS[name], seed=seed)

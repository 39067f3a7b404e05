"""Navigation metrics of the paper's Table II, computed from trajectories (no I/O)."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from enquery.errors import InvalidInputError
from enquery.rollouts.trajectory import Trajectory


@dataclass(frozen=True)
class EvaluationResult:
    """Rates are fractions in [0, 1]; distances in metres."""

    episodes: int
    success_rate: float
    collision_rate: float
    timeout_rate: float
    min_human_distance: float  # mean over episodes of the per-episode minimum
    path_length: float  # mean
    steps: float  # mean
    mean_return: float

    def to_dict(self) -> dict[str, Any]:
        """The metrics as a JSON-able dict."""
        return dataclasses.asdict(self)


def summarize(trajectories: Sequence[Trajectory]) -> EvaluationResult:
    """SR, CR, TR, mean min d_h and path length over ``trajectories``."""
    if not trajectories:
        raise InvalidInputError("cannot summarise an empty list of trajectories")
    outcomes = np.array([t.outcome for t in trajectories])
    return EvaluationResult(
        episodes=len(trajectories),
        success_rate=float(np.mean(outcomes == "success")),
        collision_rate=float(np.mean(outcomes == "collision")),
        timeout_rate=float(np.mean(outcomes == "timeout")),
        min_human_distance=float(np.mean([t.min_human_distance for t in trajectories])),
        path_length=float(np.mean([t.path_length for t in trajectories])),
        steps=float(np.mean([len(t) for t in trajectories])),
        mean_return=float(np.mean([t.ret for t in trajectories])),
    )

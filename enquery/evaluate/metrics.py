"""Navigation metrics of the paper's Table II, computed from trajectories (no I/O)."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from statistics import NormalDist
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


@dataclass(frozen=True)
class SuccessLoss:
    """How much lower a candidate's SR is than a reference's on the same scenes: the observed
    loss and a one-sided upper confidence bound on the true loss (paired: only the scenes
    where exactly one of the two succeeds carry information)."""

    scenes: int
    lost: int  # scenes the reference finishes and the candidate does not
    gained: int  # the reverse
    loss: float  # (lost - gained) / scenes: the reference's SR minus the candidate's
    upper_bound: float  # at ``confidence``
    confidence: float

    def to_dict(self) -> dict[str, Any]:
        """The figures as a JSON-able dict."""
        return dataclasses.asdict(self)


def success_loss(candidate: Sequence[Trajectory], reference: Sequence[Trajectory],
                 confidence: float = 0.95) -> SuccessLoss:
    """The paired SR loss of ``candidate`` against ``reference`` (trajectory i of each is the
    same scene), with a normal-approximation upper bound on the per-scene loss's mean."""
    if len(candidate) != len(reference) or not candidate:
        raise InvalidInputError(f"an SR comparison needs the same scenes: {len(candidate)} "
                                f"trajectories against {len(reference)}")
    if not 0.5 <= confidence < 1.0:
        raise InvalidInputError(f"confidence must lie in [0.5, 1), got {confidence}")
    c = np.array([t.outcome == "success" for t in candidate], dtype=float)
    r = np.array([t.outcome == "success" for t in reference], dtype=float)
    d = r - c  # +1 a scene lost, -1 a scene gained
    n = len(d)
    se = float(d.std(ddof=1) / np.sqrt(n)) if n > 1 else 0.0
    z = NormalDist().inv_cdf(confidence)
    return SuccessLoss(n, int((d > 0).sum()), int((d < 0).sum()), float(d.mean()),
                       float(d.mean() + z * se), confidence)

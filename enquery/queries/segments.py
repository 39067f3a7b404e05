"""BL queries (paper "Baseline Querying Approach", Christiano et al. 2017): uniformly sampled
pairs of k-step segments from a pool of pi_raw trajectories on randomised scenes."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from enquery.errors import InvalidInputError
from enquery.queries.types import QueryPair, SegmentRef
from enquery.rollouts.trajectory import Trajectory


def segment_queries(pool: Sequence[Trajectory], count: int, length: int,
                    rng: np.random.Generator) -> list[QueryPair]:
    """``count`` pairs of ``length``-step segments, each drawn uniformly over all such segments
    of the pool (episodes shorter than ``length`` contribute none)."""
    starts = [max(len(t) - length + 1, 0) for t in pool]
    total = sum(starts)
    if total < 2:
        raise InvalidInputError(f"the pool has {total} segments of {length} steps; need at least 2")
    offsets = np.cumsum([0, *starts])

    def draw() -> SegmentRef:
        flat = int(rng.integers(total))
        episode = int(np.searchsorted(offsets, flat, side="right") - 1)
        start = flat - int(offsets[episode])
        return SegmentRef(episode, start, start + length)

    pairs: list[QueryPair] = []
    while len(pairs) < count:
        a, b = draw(), draw()
        if a != b:
            pairs.append(QueryPair(len(pairs), a, b))
    return pairs

"""Which query to ask next: candidate pairs and acquisition rules over a reward ensemble.

Candidates are :class:`QueryPair` references into one trajectory pool: for EnQ every pair of
usable member trajectories of a scene (same start, same goal), for BL uniform segment pairs.
A rule scores each candidate from the members' Bradley-Terry probabilities
p_k = sigmoid(R_k(A) - R_k(B)) on their own (unnormalised) scale, as they were trained:

- ``uniform``: every candidate scores 0, so the draw is the seeded random order (today's EnQ);
- ``disagreement``: the variance of p_k over members (B-Pref's disagreement sampling);
- ``entropy``: the binary entropy of the mean p (closest to 0.5 first).

Ties are broken by a seeded random permutation, so a choice is a function of the scores and
the seed alone.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from enquery.configs.active import SELECTIONS
from enquery.errors import InvalidInputError
from enquery.queries.ensemble import usable
from enquery.queries.types import QueryPair, SegmentRef
from enquery.reward.model import RewardModel
from enquery.rollouts.trajectory import Trajectory


def enq_candidates(pool: Sequence[Trajectory], members: int) -> list[QueryPair]:
    """Every pair of usable trajectories of one scene; ``pool`` is scene-major, member-minor
    (as :func:`enquery.queries.ensemble.ensemble_queries` rolls it out)."""
    if members < 2 or len(pool) % members:
        raise InvalidInputError(f"a pool of {len(pool)} trajectories is not whole scenes of "
                                f"{members} members")
    out: list[QueryPair] = []
    for first in range(0, len(pool), members):
        ok = [first + m for m in range(members) if usable(pool[first + m])]
        for x, i in enumerate(ok):
            for j in ok[x + 1:]:
                out.append(QueryPair(len(out), SegmentRef(i, 0, len(pool[i])),
                                     SegmentRef(j, 0, len(pool[j]))))
    return out


def member_returns(model: RewardModel, pool: Sequence[Trajectory],
                   refs: Sequence[SegmentRef]) -> np.ndarray:
    """(members, len(refs)) summed raw rewards of each member over each segment; every pool
    episode a segment touches is scored once, segments by prefix sums."""
    episodes = sorted({r.episode for r in refs})
    if not episodes:
        return np.zeros((len(model.nets), 0))
    obs = torch.as_tensor(np.concatenate([pool[e].observations[:-1] for e in episodes]),
                          dtype=torch.float32)
    act = torch.as_tensor(np.concatenate([pool[e].actions for e in episodes]),
                          dtype=torch.float32)
    with torch.no_grad():
        steps = torch.stack([net(obs, act) for net in model.nets]).double().numpy()
    offsets = np.cumsum([0] + [len(pool[e]) for e in episodes])
    where = {e: int(offsets[i]) for i, e in enumerate(episodes)}
    prefix = np.concatenate([np.zeros((steps.shape[0], 1)), np.cumsum(steps, axis=1)], axis=1)
    lo = np.array([where[r.episode] + r.start for r in refs])
    hi = np.array([where[r.episode] + r.stop for r in refs])
    return prefix[:, hi] - prefix[:, lo]


def preference_probabilities(model: RewardModel, pool: Sequence[Trajectory],
                             pairs: Sequence[QueryPair]) -> np.ndarray:
    """(members, len(pairs)) P_k[A preferred] under each member's Bradley-Terry model."""
    refs = [p.a for p in pairs] + [p.b for p in pairs]
    returns = member_returns(model, pool, refs)
    n = len(pairs)
    return 1.0 / (1.0 + np.exp(np.clip(returns[:, n:] - returns[:, :n], -60, 60)))


def acquisition(probabilities: np.ndarray, rule: str) -> np.ndarray:
    """Score (higher = ask first) of each candidate from (members, candidates) probabilities."""
    p = np.asarray(probabilities, dtype=np.float64)
    if p.ndim != 2:
        raise InvalidInputError(f"probabilities must be (members, candidates), got {p.shape}")
    if rule == "uniform":
        return np.zeros(p.shape[1])
    if rule == "disagreement":
        if p.shape[0] < 2:
            raise InvalidInputError("disagreement needs a reward ensemble of at least 2 members")
        return p.var(axis=0)
    if rule == "entropy":
        m = np.clip(p.mean(axis=0), 1e-12, 1 - 1e-12)
        return -(m * np.log(m) + (1 - m) * np.log(1 - m))
    raise InvalidInputError(f"unknown selection rule {rule!r}; choose from {list(SELECTIONS)}")


def top_k(scores: np.ndarray, k: int, rng: np.random.Generator) -> list[int]:
    """Indices of the ``k`` highest scores, ties in a seeded random order."""
    scores = np.asarray(scores, dtype=np.float64)
    if not 0 <= k <= len(scores):
        raise InvalidInputError(f"cannot choose {k} of {len(scores)} candidates")
    tiebreak = rng.permutation(len(scores))
    order = np.lexsort((tiebreak, -scores))  # last key is primary
    return [int(i) for i in order[:k]]

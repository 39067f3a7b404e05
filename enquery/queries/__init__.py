"""Queries: pairs of trajectories (EnQ) or segments (BL) of a trajectory pool, for a teacher."""

from enquery.queries.types import QueryPair, SegmentRef

__all__ = ["QueryPair", "SegmentRef"]

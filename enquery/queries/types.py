"""Frozen, validated references from queries into a trajectory pool."""

from __future__ import annotations

from dataclasses import dataclass

from enquery.errors import InvalidInputError


@dataclass(frozen=True)
class SegmentRef:
    """Frames [start, stop) of episode ``episode`` of a pool version."""

    episode: int
    start: int
    stop: int

    def __post_init__(self) -> None:
        if self.episode < 0 or not 0 <= self.start < self.stop:
            raise InvalidInputError(f"invalid segment reference {self}")

    @property
    def length(self) -> int:
        """Number of steps of the segment."""
        return self.stop - self.start


@dataclass(frozen=True)
class QueryPair:
    """A query: two segment references (A, B) and its id."""
    query_id: int
    a: SegmentRef
    b: SegmentRef

    def __post_init__(self) -> None:
        if self.a == self.b:
            raise InvalidInputError(f"query {self.query_id} compares a segment with itself")

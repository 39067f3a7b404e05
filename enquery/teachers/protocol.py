"""Who answers query pairs: one protocol for the simulated teachers and for a person.

A :class:`QueryTeacher` labels the pairs ``ids`` of a query set, in one go (``enquery label``)
or round by round (active queries, ``round_info = (round, rounds)``), and says what the label
dataset should record about it. :class:`SimulatedQueryTeacher` asks a simulated teacher pair
by pair; :class:`enquery.teachers.human.HumanTeacher` serves the labelling page.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Protocol

import numpy as np

from enquery.queries.dataset import QuerySet
from enquery.teachers.simulated import Preference, make_teacher


class QueryTeacher(Protocol):
    """Labels query pairs of a query set (None: skipped)."""

    name: str

    def label(self, queries: QuerySet, ids: Sequence[int],
              round_info: tuple[int, int] | None = None) -> list[Preference]:
        """The preference for each query of ``ids`` (1: A, 0: B, 0.5: equal, None: skipped)."""
        ...

    def metadata(self) -> dict[str, Any]:
        """What the label dataset records about how its labels were given."""
        ...

    def close(self) -> None:
        """Release what the teacher holds (a person's labelling page)."""
        ...


class SimulatedQueryTeacher:
    """A simulated teacher (``enquery.teachers.simulated.TEACHERS``) as a query teacher. A
    stochastic one draws from a generator seeded by ``seed`` (and the round), so a resumed run's
    labels equal an uninterrupted run's."""

    def __init__(self, name: str, seed: int = 0) -> None:
        self.name, self.seed = name, seed
        self.judge = make_teacher(name)  # an unknown name is refused here

    def label(self, queries: QuerySet, ids: Sequence[int],
              round_info: tuple[int, int] | None = None) -> list[Preference]:
        """Each pair judged by the simulated teacher."""
        key = [self.seed, 0x1A] if round_info is None else [self.seed, 0x1A, round_info[0] - 1]
        rng = np.random.default_rng(key)
        by_id = {p.query_id: p for p in queries.pairs}
        return [self.judge(queries.segment(by_id[i].a), queries.segment(by_id[i].b), rng)
                for i in ids]

    def metadata(self) -> dict[str, Any]:
        """The seed of a stochastic teacher, and for a user's own teacher the SHA-256 of the
        file that defines it."""
        from enquery.teachers.custom import source_digest

        digest = source_digest(self.name)
        return {"seed": self.seed, **({"teacher_source_sha256": digest} if digest else {})}

    def close(self) -> None:
        """Nothing to release."""

"""What each participant of a study sees, in which order: the counterbalanced plan.

Every participant answers every query of the study's query dataset. The order of the queries is
a row of a balanced Latin square (Williams design: across rows each query appears once at each
position and follows every other query equally often) over a seeded relabelling of the query
ids; which side shows which segment is balanced per participant (half the queries swapped). The
attention checks go in at seeded positions:

* a **repeat**: a query shown again later, sides flipped, so that a consistent person presses
  the other button for the same choice (the consistency check);
* an **obvious** pair: a clean arrival against a collision in the same scene (the check query
  dataset, :mod:`enquery.study.checks`); anyone attending prefers the arrival.

The plan is data (``study.json``), fixed when the study is made, so a restart, the export and
the analysis all read the same order.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from enquery.errors import InvalidInputError

KINDS = ("query", "repeat", "obvious")


@dataclass(frozen=True)
class Item:
    """One pair a participant answers: a study query, its repeat, or an obvious check pair
    (``query_id`` of the check query dataset). ``swap``: segment B is shown on the left (A)."""
    kind: str
    query_id: int
    swap: bool

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise InvalidInputError(f"item kind must be one of {KINDS}, got {self.kind!r}")

    def canonical(self, shown: float | None) -> float | None:
        """The preference of the dataset's segment A from the preference of the left one."""
        return None if shown is None else (1.0 - shown if self.swap else shown)


@dataclass(frozen=True)
class ParticipantPlan:
    """One participant's id, Latin-square row and items in the order shown."""
    participant: str
    row: int
    items: tuple[Item, ...]

    def to_dict(self) -> dict[str, Any]:
        """As stored in ``study.json``."""
        return {"participant": self.participant, "row": self.row,
                "items": [[i.kind, i.query_id, i.swap] for i in self.items]}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ParticipantPlan:
        """Back from ``study.json`` (values checked)."""
        items = tuple(Item(str(k), int(q), bool(s)) for k, q, s in data["items"])
        return cls(str(data["participant"]), int(data["row"]), items)


def participant_ids(count: int) -> list[str]:
    """``p01``, ``p02``, ...: ids that say nothing about the person."""
    if not 1 <= count <= 999:
        raise InvalidInputError(f"participants must be 1 to 999, got {count}")
    width = max(2, len(str(count)))
    return [f"p{i + 1:0{width}d}" for i in range(count)]


def williams_row(n: int, row: int) -> list[int]:
    """Row ``row`` of a balanced Latin square of order ``n`` (Williams 1949): positions 0..n-1.
    For odd ``n`` rows n..2n-1 are the mirror images, which balance the carry-over."""
    if n < 1:
        raise InvalidInputError("a Latin square needs at least one query")
    base, lo, hi = [0], 1, n - 1
    while len(base) < n:
        base.append(lo)
        lo += 1
        if len(base) < n:
            base.append(hi)
            hi -= 1
    rows = n if n % 2 == 0 else 2 * n
    r = row % rows
    seq = [(b + r) % n for b in base]
    return seq[::-1] if r >= n else seq


def make_plan(query_ids: Sequence[int], check_ids: Sequence[int], participants: int,
              repeats: int, obvious: int, seed: int) -> list[ParticipantPlan]:
    """The items of every participant (see the module doc); the same arguments give the same
    plan."""
    ids = list(query_ids)
    if repeats > len(ids):
        raise InvalidInputError(f"{repeats} repeats of {len(ids)} queries: at most one each")
    if obvious > len(check_ids):
        raise InvalidInputError(f"{obvious} obvious checks, the check dataset has "
                                f"{len(check_ids)} pairs")
    relabel = np.random.default_rng([seed, 0x5A]).permutation(len(ids))  # one for the study
    plans = []
    for row, pid in enumerate(participant_ids(participants)):
        rng = np.random.default_rng([seed, row])
        order = [ids[relabel[k]] for k in williams_row(len(ids), row)]
        swaps = np.zeros(len(order), dtype=bool)
        swaps[rng.permutation(len(order))[: len(order) // 2]] = True
        items = [Item("query", q, bool(s)) for q, s in zip(order, swaps, strict=True)]
        # Repeats come from the first half and go in at least a quarter of the list later.
        gap = max(2, len(order) // 4)
        first_half = max(repeats, len(order) // 2)
        for p in sorted(rng.choice(first_half, size=repeats, replace=False), reverse=True):
            original = items[p]
            at = int(rng.integers(min(p + gap, len(items)), len(items) + 1))
            items.insert(at, Item("repeat", original.query_id, not original.swap))
        for q in rng.choice(len(check_ids), size=obvious, replace=False):
            at = int(rng.integers(1, len(items) + 1))  # never first: the first pair is a warm-up
            items.insert(at, Item("obvious", int(check_ids[q]), bool(rng.random() < 0.5)))
        plans.append(ParticipantPlan(pid, row, tuple(items)))
    return plans

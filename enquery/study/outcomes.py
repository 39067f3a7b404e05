"""What a participant's answers say, read against their plan: the preference for each study
query (sides put back), and how they did on the attention checks.

The flag rule, fixed before any study ran: a participant is flagged when they answer any
obvious pair wrongly (the collision, "equal" or a skip) or keep fewer than
``MIN_CONSISTENCY`` of their repeats (the same choice both times; a skip on either showing
leaves that repeat out). Someone answering at random passes 3 obvious checks and 2 of 3
repeats with probability 1/8 * 1/2 = 1/16.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from enquery.study.journal import Answer
from enquery.study.plan import ParticipantPlan

MIN_CONSISTENCY = 2 / 3


@dataclass(frozen=True)
class QueryAnswer:
    """A participant's answer to one study query, as a preference of its segment A."""
    query_id: int
    preference: float
    position: int  # the item's place in the participant's order (0 = first)
    swapped: bool  # B was shown on the left
    response_ms: int | None
    comment: str


@dataclass(frozen=True)
class Outcome:
    """One participant's answers and attention checks."""
    participant: str
    answers: list[QueryAnswer]
    skipped: int
    unanswered: int
    obvious_correct: int
    obvious_total: int
    repeats_kept: int
    repeats_total: int
    response_ms: list[int] = field(default_factory=list)  # every answer's, checks included

    @property
    def consistency(self) -> float | None:
        """The share of repeats answered the same both times (None: no repeat answered)."""
        return self.repeats_kept / self.repeats_total if self.repeats_total else None

    @property
    def reasons(self) -> list[str]:
        """Why the participant is flagged (empty: not flagged)."""
        out = []
        if self.obvious_correct < self.obvious_total:
            out.append(f"{self.obvious_total - self.obvious_correct} of {self.obvious_total} "
                       "obvious pairs answered wrongly")
        if self.consistency is not None and self.consistency < MIN_CONSISTENCY:
            out.append(f"kept {self.repeats_kept} of {self.repeats_total} repeats (below "
                       f"{MIN_CONSISTENCY:.2f})")
        return out

    @property
    def flagged(self) -> bool:
        """Whether the attention checks flag the participant."""
        return bool(self.reasons)

    def checks(self) -> dict[str, Any]:
        """The attention-check record that datasets and cards carry."""
        return {"obvious_correct": self.obvious_correct, "obvious_total": self.obvious_total,
                "repeats_kept": self.repeats_kept, "repeats_total": self.repeats_total,
                "flagged": self.flagged, "reasons": self.reasons}


def outcome(plan: ParticipantPlan, answers: dict[int, Answer]) -> Outcome:
    """Read ``answers`` (item -> answer) against ``plan``."""
    first: dict[int, float | None] = {}
    repeats: list[tuple[int, float | None]] = []
    out: list[QueryAnswer] = []
    skipped = obvious_ok = obvious_n = 0
    times = []
    for i, item in enumerate(plan.items):
        a = answers.get(i)
        if a is None:
            continue
        if a.response_ms is not None:
            times.append(a.response_ms)
        pref = item.canonical(a.shown_preference)
        if item.kind == "obvious":
            obvious_n += 1
            obvious_ok += pref == 1.0  # segment A of a check pair is the clean arrival
        elif item.kind == "repeat":
            repeats.append((item.query_id, pref))
        else:
            first[item.query_id] = pref
            if pref is None:
                skipped += 1
            else:
                out.append(QueryAnswer(item.query_id, pref, i, item.swap, a.response_ms,
                                       a.comment))
    pairs = [(first[q], p) for q, p in repeats if q in first]
    usable = [(x, y) for x, y in pairs if x is not None and y is not None]
    return Outcome(plan.participant, sorted(out, key=lambda q: q.query_id), skipped,
                   len(plan.items) - len(answers), obvious_ok, obvious_n,
                   sum(x == y for x, y in usable), len(usable), times)

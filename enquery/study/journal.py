"""The answers of every participant of a study: one journal, one fsynced JSON line per answer.

The header binds the journal to the study's plan (its hash), so answers are never read against
another order. Each line names its participant and item; a second answer to an item needs
``replace`` and is a line of its own (the first stays on record). A torn last line (kill -9
mid-write, never acknowledged) is cut off on open, so nothing accepted is lost.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import json
import math
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from enquery.errors import InvalidInputError
from enquery.locks import hold_journal
from enquery.teachers.human.journal import ANSWERS, DuplicateAnswerError, append_line, repaired_lines

STUDY_JOURNAL_FORMAT = 1
MAX_COMMENT = 1000  # characters
MAX_RESPONSE_MS = 24 * 3600 * 1000


@dataclass(frozen=True)
class Answer:
    """One participant's answer to one item of their plan. ``response_ms``: from the pair's
    first frame on the page to the click (the page's clock); ``server_ms``: from the server
    sending the pair to the answer's arrival (None after a restart)."""
    participant: str
    item: int
    answer: str
    response_ms: int | None = None
    server_ms: int | None = None
    comment: str = ""
    at: str = ""  # when it was journalled (UTC, ISO 8601)

    def __post_init__(self) -> None:
        if self.answer not in ANSWERS:
            raise InvalidInputError(f"answer must be one of {sorted(ANSWERS)}, got {self.answer!r}")
        for name in ("response_ms", "server_ms"):
            v = getattr(self, name)
            if v is not None and (isinstance(v, bool) or not isinstance(v, int)
                                  or not 0 <= v <= MAX_RESPONSE_MS):
                raise InvalidInputError(f"{name} must be a whole number of milliseconds in "
                                        f"[0, {MAX_RESPONSE_MS}], got {v!r}")
        if not isinstance(self.comment, str) or len(self.comment) > MAX_COMMENT:
            raise InvalidInputError(f"a comment is text of at most {MAX_COMMENT} characters")

    @property
    def shown_preference(self) -> float | None:
        """The preference of the left segment (A 1, B 0, equal 0.5, skip None)."""
        return ANSWERS[self.answer]


class StudyJournal:
    """The answers so far, keyed by (participant, item); see the module doc."""

    def __init__(self, path: Path, plan_sha256: str, items: dict[str, int]) -> None:
        self.path = Path(path)
        self.items = items  # participant -> number of items in their plan
        hold_journal(self.path)  # one server per study: a second is refused
        self.answers: dict[tuple[str, int], Answer] = {}
        self.replaced = 0
        self._lock = threading.Lock()
        if not self.path.exists() or self.path.stat().st_size == 0:
            append_line(self.path, {"study_journal": STUDY_JOURNAL_FORMAT,
                                    "plan_sha256": plan_sha256})
            return
        lines = repaired_lines(self.path)
        try:
            header = json.loads(lines[0]) if lines else None
        except json.JSONDecodeError:
            header = None
        if not isinstance(header, dict) or header.get("study_journal") != STUDY_JOURNAL_FORMAT:
            raise InvalidInputError(f"{self.path}: not an enquery study journal (no header line)")
        if header.get("plan_sha256") != plan_sha256:
            raise InvalidInputError(f"{self.path}: holds answers to another study plan "
                                    f"({str(header.get('plan_sha256'))[:12]}, this study's is "
                                    f"{plan_sha256[:12]})")
        for n, line in enumerate(lines[1:], 2):
            try:
                row = json.loads(line, parse_constant=_no_constant)
                answer = Answer(row["participant"], row["item"], row["answer"],
                                row.get("response_ms"), row.get("server_ms"),
                                row.get("comment", ""), str(row.get("at", "")))
                self._check_item(answer.participant, answer.item)
            except (json.JSONDecodeError, KeyError, TypeError, ValueError,
                    InvalidInputError) as exc:
                raise InvalidInputError(f"{self.path}:{n}: not a study journal line ({exc})") \
                    from None
            self.answers[(answer.participant, answer.item)] = answer

    def _check_item(self, participant: str, item: int) -> None:
        if participant not in self.items:
            raise InvalidInputError(f"no participant {participant!r} in this study")
        if isinstance(item, bool) or not isinstance(item, int) or \
                not 0 <= item < self.items[participant]:
            raise InvalidInputError(f"item {item!r} is not one of {participant}'s "
                                    f"{self.items[participant]} items")

    def record(self, answer: Answer, replace: bool = False) -> None:
        """Append ``answer`` (fsynced before this returns); a second answer to an item is
        refused unless ``replace``."""
        self._check_item(answer.participant, answer.item)
        key = (answer.participant, answer.item)
        with self._lock:
            if key in self.answers and not replace:
                raise DuplicateAnswerError(f"item {answer.item} already has the answer "
                                           f"{self.answers[key].answer!r}; send replace: true "
                                           "to change it")
            row: dict[str, Any] = {"participant": answer.participant, "item": answer.item,
                                   "answer": answer.answer, "response_ms": answer.response_ms,
                                   "server_ms": answer.server_ms, "comment": answer.comment,
                                   "at": dt.datetime.now(dt.UTC).isoformat(timespec="seconds")}
            if key in self.answers:
                row["replaces"] = self.answers[key].answer
                self.replaced += 1
            append_line(self.path, row)
            self.answers[key] = dataclasses.replace(answer, at=row["at"])

    def of(self, participant: str) -> dict[int, Answer]:
        """One participant's answers by item."""
        with self._lock:
            return {i: a for (p, i), a in self.answers.items() if p == participant}


def _no_constant(name: str) -> float:
    if name in ("NaN", "Infinity", "-Infinity"):
        raise ValueError(f"{name} is not JSON")
    return math.nan

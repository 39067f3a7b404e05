"""What the labelling page shows and takes: the next unanswered query, and a checked answer."""

from __future__ import annotations

import json
import threading
from typing import Any

from enquery.errors import InvalidInputError
from enquery.queries.dataset import QuerySet
from enquery.rollouts.trajectory import Trajectory
from enquery.teachers.human.journal import ANSWERS, DuplicateAnswerError, Journal

MAX_JSON_DEPTH = 2  # an answer is one flat object; deeper nesting is refused unparsed

__all__ = ["ANSWERS", "DuplicateAnswerError", "LabelApp", "parse_answer"]


def segment_json(t: Trajectory) -> dict[str, Any]:
    """A segment as the pages draw it: its path, length, outcome and scene."""
    scene = t.scene
    return {"xy": t.poses[:, :2].round(3).tolist(), "steps": len(t), "outcome": t.outcome,
            "scene": {"goal": scene.goal, "human": scene.human,
                      "obstacles": [[o.x, o.y, o.size, o.yaw] for o in scene.obstacles]}}


class LabelApp:
    """What the page shows: the next unanswered query of ``queries``. With active rounds,
    :meth:`switch` moves it to the next round's queries, and between rounds ``waiting`` is the
    message the page shows (it polls until the next round is there)."""

    def __init__(self, queries: QuerySet, journal: Journal) -> None:
        self.queries = queries
        self.journal = journal
        self.round: tuple[int, int] | None = None  # (round, rounds) of active rounds
        self.waiting: str | None = None
        self._lock = threading.Lock()

    def switch(self, queries: QuerySet, journal: Journal, round_info: tuple[int, int] | None,
               waiting: str | None = None) -> None:
        """Serve another round's queries with its journal (active queries)."""
        with self._lock:
            self.queries, self.journal, self.round, self.waiting = (queries, journal,
                                                                     round_info, waiting)

    def known(self) -> set[int]:
        """The query ids the page may answer."""
        with self._lock:
            return {p.query_id for p in self.queries.pairs}

    def record(self, query_id: int, answer: str, replace: bool = False) -> None:
        """Journal an answer (a second answer to a query needs ``replace``)."""
        with self._lock:
            self.journal.record(query_id, answer, replace)

    def unanswered(self) -> int:
        """Whether some query of the current round has no answer yet."""
        with self._lock:
            return sum(p.query_id not in self.journal.answers for p in self.queries.pairs)

    def next_payload(self) -> dict[str, Any]:
        """What the page shows next: the next unanswered pair, or done / waiting."""
        with self._lock:
            pairs = self.queries.pairs
            total = len(pairs)
            todo = [p for p in pairs if p.query_id not in self.journal.answers]
            extra = {} if self.round is None else {"round": self.round[0], "rounds": self.round[1]}
            if not todo:
                if self.waiting is not None:
                    return {"done": False, "waiting": True, "message": self.waiting,
                            "total": total, "answered": total, **extra}
                return {"done": True, "total": total, "answered": total, **extra}
            p = todo[0]
            a, b = self.queries.segment(p.a), self.queries.segment(p.b)
            return {
                "done": False, "query_id": p.query_id, "position": total - len(todo) + 1,
                "total": total, "answered": total - len(todo),
                "a": segment_json(a), "b": segment_json(b), **extra,
            }


def parse_answer(body: bytes, known: set[int]) -> tuple[int, str, bool]:
    """(query id, answer, replace) from a POST body of exactly ``{"query_id": int, "answer":
    "A" | "B" | "equal" | "skip"}`` (optionally ``"replace": true``); anything else raises."""
    def no_constants(name: str) -> None:
        raise ValueError(f"{name} is not JSON")

    if json_nesting(body) > MAX_JSON_DEPTH:
        raise InvalidInputError(f"the body nests deeper than {MAX_JSON_DEPTH} levels; an answer "
                                "is one flat JSON object")
    try:
        data = json.loads(body.decode("utf-8"), parse_constant=no_constants)
    except (UnicodeDecodeError, ValueError, RecursionError) as exc:
        raise InvalidInputError(f"the body is not JSON ({type(exc).__name__})") from None
    if not isinstance(data, dict) or not {"query_id", "answer"} <= set(data) <= {
            "query_id", "answer", "replace"}:
        raise InvalidInputError('expected {"query_id": ..., "answer": ...}')
    query_id, answer, replace = data["query_id"], data["answer"], data.get("replace", False)
    if isinstance(query_id, bool) or not isinstance(query_id, int) or query_id not in known:
        raise InvalidInputError(f"query_id {query_id!r} is not a query of this dataset")
    if not isinstance(answer, str) or answer not in ANSWERS:
        raise InvalidInputError(f"answer must be one of {sorted(ANSWERS)}")
    if not isinstance(replace, bool):
        raise InvalidInputError("replace must be true or false")
    return query_id, answer, replace


def json_nesting(body: bytes) -> int:
    """The deepest bracket nesting of a JSON text, strings skipped (no parsing, no recursion)."""
    depth = deepest = 0
    in_string = escaped = False
    for byte in body:
        if in_string:
            if escaped:
                escaped = False
            elif byte == 0x5C:  # backslash
                escaped = True
            elif byte == 0x22:  # quote
                in_string = False
        elif byte == 0x22:
            in_string = True
        elif byte in (0x5B, 0x7B):  # [ {
            depth += 1
            deepest = max(deepest, depth)
        elif byte in (0x5D, 0x7D):
            depth -= 1
    return deepest

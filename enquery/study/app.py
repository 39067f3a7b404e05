"""What the study page shows each participant and what it takes from them.

A participant is known only by the token of their link. The page gets the participant's next
unanswered item (the pair with its sides as the plan says; never the item's kind, so an
attention check looks like any other pair) and sends back an answer for an item of their own
plan. Nothing returns another participant's answers."""

from __future__ import annotations

import hashlib
import json
import threading
import time
from typing import Any

from enquery.envs.config import EnvConfig
from enquery.errors import InvalidInputError
from enquery.rollouts.trajectory import Trajectory
from enquery.study.journal import Answer, StudyJournal
from enquery.study.plan import Item
from enquery.study.store import Study, token_hashes
from enquery.teachers.human.app import json_nesting, segment_json
from enquery.teachers.human.journal import ANSWERS

ANSWER_FIELDS = {"item", "answer", "response_ms", "comment", "replace"}


class StudyApp:
    """The study's pages for every participant at once (thread-safe: the journal locks)."""

    def __init__(self, study: Study, journal: StudyJournal) -> None:
        self.study, self.journal = study, journal
        self._by_hash = token_hashes(study)
        self._served: dict[tuple[str, int], float] = {}  # (participant, item) -> monotonic
        self._lock = threading.Lock()
        env = study.queries.pool_version.manifest.get("env")
        self.dt = float(env["dt"]) if isinstance(env, dict) and "dt" in env else EnvConfig().dt

    def participant(self, token: str) -> str | None:
        """The participant a token belongs to (None: nobody's)."""
        return self._by_hash.get(hashlib.sha256(token.encode("utf-8", "surrogateescape"))
                                 .hexdigest())

    def trajectories(self, item: Item) -> tuple[Trajectory, Trajectory]:
        """The item's two segments as shown: (left, right)."""
        queries = self.study.checks if item.kind == "obvious" else self.study.queries
        pair = next(p for p in queries.pairs if p.query_id == item.query_id)
        a, b = queries.segment(pair.a), queries.segment(pair.b)
        return (b, a) if item.swap else (a, b)

    def next_payload(self, participant: str) -> dict[str, Any]:
        """The participant's next unanswered item, or done."""
        plan = self.study.plans[participant]
        answered = self.journal.of(participant)
        total = len(plan.items)
        todo = [i for i in range(total) if i not in answered]
        if not todo:
            return {"done": True, "participant": participant, "total": total,
                    "answered": total}
        i = todo[0]
        left, right = map(segment_json, self.trajectories(plan.items[i]))
        with self._lock:
            self._served.setdefault((participant, i), time.monotonic())
        return {"done": False, "participant": participant, "item": i, "position": i + 1,
                "total": total, "answered": len(answered), "a": left, "b": right,
                "dt": self.dt}

    def record(self, participant: str, body: bytes) -> dict[str, Any]:
        """Journal an answer from ``body`` (see :func:`parse_study_answer`) and return the next
        payload."""
        fields = parse_study_answer(body)
        item = fields["item"]
        if isinstance(item, bool) or not isinstance(item, int) or \
                not 0 <= item < len(self.study.plans[participant].items):
            raise InvalidInputError(f"item {item!r} is not one of your items")
        with self._lock:
            served = self._served.get((participant, item))
        server_ms = None if served is None else int(1000 * (time.monotonic() - served))
        answer = Answer(participant, item, fields["answer"], fields.get("response_ms"),
                        server_ms, fields.get("comment", ""))
        self.journal.record(answer, bool(fields.get("replace", False)))
        return self.next_payload(participant)


def parse_study_answer(body: bytes) -> dict[str, Any]:
    """The fields of a POST body ``{"item": int, "answer": "A" | "B" | "equal" | "skip"}``
    with optional ``response_ms`` (int), ``comment`` (text) and ``replace`` (bool); anything
    else raises :class:`InvalidInputError`."""
    if json_nesting(body) > 1:
        raise InvalidInputError("an answer is one flat JSON object")

    def no_constants(name: str) -> None:
        raise ValueError(f"{name} is not JSON")

    try:
        data = json.loads(body.decode("utf-8"), parse_constant=no_constants)
    except (UnicodeDecodeError, ValueError, RecursionError) as exc:
        raise InvalidInputError(f"the body is not JSON ({type(exc).__name__})") from None
    if not isinstance(data, dict) or not {"item", "answer"} <= set(data) <= ANSWER_FIELDS:
        raise InvalidInputError(f'expected {{"item": ..., "answer": ...}} with optional '
                                f"{sorted(ANSWER_FIELDS - {'item', 'answer'})}")
    if not isinstance(data["answer"], str) or data["answer"] not in ANSWERS:
        raise InvalidInputError(f"answer must be one of {sorted(ANSWERS)}")
    if not isinstance(data.get("replace", False), bool):
        raise InvalidInputError("replace must be true or false")
    return data

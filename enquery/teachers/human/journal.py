"""The answer journal of a person's labelling session: one fsynced JSON line per answer."""

from __future__ import annotations

import json
import os
import threading
from pathlib import Path
from typing import Any

from enquery.errors import InvalidInputError
from enquery.locks import hold_journal

JOURNAL_FORMAT = 1
ANSWERS = {"A": 1.0, "B": 0.0, "equal": 0.5, "skip": None}  # -> the preference of A


class Journal:
    """Answers so far, one JSON line each, after a header line that binds the journal to one
    query dataset version (its content hash): answers given to other queries are never reused.

    Every line is fsynced before the page gets the next query. A last line cut short by a kill
    mid-write (never acknowledged to the page) is cut off on open, so the next append starts
    on a clean line and no acknowledged answer is lost.
    """

    def __init__(self, path: Path, queries: str, content_hash: str) -> None:
        self.path = Path(path)
        hold_journal(self.path)  # one labelling session per journal: a second is refused
        self.answers: dict[int, str] = {}
        self.replaced = 0
        self._lock = threading.Lock()
        header = {"journal": JOURNAL_FORMAT, "queries": queries, "content_hash": content_hash}
        if not self.path.exists() or self.path.stat().st_size == 0:
            append_line(self.path, header)
            return
        lines = repaired_lines(self.path)
        try:
            found = json.loads(lines[0]) if lines else None
        except json.JSONDecodeError:
            found = None
        if not isinstance(found, dict) or found.get("journal") != JOURNAL_FORMAT:
            raise InvalidInputError(f"{self.path}: not an enquery labelling journal (no header "
                                    "line); pass another --journal")
        if found.get("content_hash") != content_hash:
            raise InvalidInputError(
                f"{self.path}: holds answers to {found.get('queries')} (content hash "
                f"{str(found.get('content_hash'))[:12]}), not to {queries} ({content_hash[:12]});"
                " pass another --journal (or --out) for these queries")
        for n, line in enumerate(lines[1:], 2):
            try:
                row = json.loads(line)
                query_id, answer = row["query_id"], row["answer"]
                if not isinstance(query_id, int) or answer not in ANSWERS:
                    raise ValueError
            except (json.JSONDecodeError, KeyError, TypeError, ValueError):
                raise InvalidInputError(f"{self.path}:{n}: not a journal line: {line!r}") from None
            self.answers[query_id] = answer

    def record(self, query_id: int, answer: str, replace: bool = False) -> None:
        """Append an answer. A second answer to a query is refused unless ``replace``; the
        replacement is a journal line of its own (the old answer stays on record)."""
        if answer not in ANSWERS:
            raise InvalidInputError(f"answer must be one of {sorted(ANSWERS)}, got {answer!r}")
        with self._lock:
            if query_id in self.answers and not replace:
                raise DuplicateAnswerError(f"query {query_id} already has the answer "
                                           f"{self.answers[query_id]!r}; send replace: true "
                                           "to change it")
            row: dict[str, Any] = {"query_id": query_id, "answer": answer}
            if query_id in self.answers:
                row["replaces"] = self.answers[query_id]
                self.replaced += 1
            append_line(self.path, row)
            self.answers[query_id] = answer

    def preferences(self) -> dict[int, float]:
        """The answers as preferences (A -> 1, B -> 0, equal -> 0.5; skipped queries left out)."""
        out = {}
        for q, a in self.answers.items():
            value = ANSWERS[a]
            if value is not None:
                out[q] = value
        return out


class DuplicateAnswerError(InvalidInputError):
    """An answer to a query that already has one, without ``replace``."""


def repaired_lines(path: Path) -> list[str]:
    """The journal's non-empty lines, after cutting off a torn last line (a kill mid-write:
    never acknowledged, so nothing accepted is lost)."""
    data = path.read_bytes()
    end = data.rfind(b"\n") + 1
    if end < len(data):
        with path.open("r+b") as f:
            f.truncate(end)
            os.fsync(f.fileno())
        data = data[:end]
    try:
        return [line for line in data.decode().splitlines() if line.strip()]
    except UnicodeDecodeError as exc:
        raise InvalidInputError(f"{path}: not a text journal ({exc})") from exc


def append_line(path: Path, row: dict[str, Any]) -> None:
    """One JSON line, flushed and fsynced before the caller acknowledges it."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("a") as f:
        f.write(json.dumps(row) + "\n")
        f.flush()
        os.fsync(f.fileno())

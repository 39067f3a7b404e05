"""A person as a :class:`enquery.teachers.protocol.QueryTeacher`: the labelling page."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

from enquery.queries.dataset import QuerySet
from enquery.teachers.human.journal import Journal
from enquery.teachers.human.server import RoundServer
from enquery.teachers.simulated import Preference

JournalPath = Callable[[QuerySet, tuple[int, int] | None], Path]  # a journal per query set/round


class HumanTeacher:
    """Serves the labelling page on 127.0.0.1:``port`` (``on_ready`` gets its address). Each
    query set (each round) has its own journal (``journal_for``), bound to that query version,
    so an interrupted session continues where it stopped. One page serves every round: between
    rounds it shows that the next round is being chosen.

    Labelling a whole set in one go (``round_info`` None) ends at the last answer or at Ctrl-C,
    with the answers so far; in rounds Ctrl-C propagates (the journal keeps the answers)."""

    name = "human"

    def __init__(self, journal_for: JournalPath, port: int = 0,
                 on_ready: Callable[[str], None] | None = None) -> None:
        self.journal_for = journal_for
        self.server = RoundServer(port, on_ready)
        self.journal: Journal | None = None

    def label(self, queries: QuerySet, ids: Sequence[int],
              round_info: tuple[int, int] | None = None) -> list[Preference]:
        """The person's answer to each query of ``ids`` (None: skipped or not answered)."""
        self.journal = Journal(self.journal_for(queries, round_info),
                               f"{queries.version.root}@{queries.version.name}",
                               queries.version.content_hash)
        wanted = set(ids)
        asked = replace(queries, pairs=[p for p in queries.pairs if p.query_id in wanted])
        if round_info is None:
            try:
                prefs = self.server.serve_round(asked, self.journal, None, None)
            except KeyboardInterrupt:
                prefs = self.journal.preferences()
        else:
            r, rounds = round_info
            message = (f"round {r} answered; training the reward model that chooses round "
                       f"{r + 1} (this page updates by itself)" if r < rounds else None)
            prefs = self.server.serve_round(asked, self.journal, round_info, message)
        return [prefs.get(i) for i in ids]

    def metadata(self) -> dict[str, Any]:
        """The journal, and how many answers were skips or replaced."""
        if self.journal is None:
            return {}
        return {"journal": str(self.journal.path),
                "skipped": len(self.journal.answers) - len(self.journal.preferences()),
                "replaced": self.journal.replaced}

    def close(self) -> None:
        """Stop serving the page and free the port."""
        self.server.close()

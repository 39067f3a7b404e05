"""A real person labels queries in the browser: ``enquery label --labels.teacher human``.

A small HTTP server on the loopback interface serves one page that draws the two trajectories
of a query side by side in their scene (with playback) and takes A / B / equal / skip from
buttons or the keys a, b, e, s. Every answer is appended to a journal file and fsynced before
the page gets the next query, so nothing is lost if the browser or the server dies; a restart
with the same journal continues at the first unanswered query. When the person is done (or
stops the server) the answers become a preference-label dataset.

The parts: :mod:`.journal` (the fsynced answers), :mod:`.app` (what the page shows, and the
check of an answer), :mod:`.server` (the loopback HTTP server and the server of active rounds).
:class:`HumanTeacher` (:mod:`.teacher`) is the person as a
:class:`enquery.teachers.protocol.QueryTeacher`, like the simulated ones.
"""

from __future__ import annotations

from enquery.teachers.human.app import ANSWERS, MAX_JSON_DEPTH, LabelApp, parse_answer
from enquery.teachers.human.journal import JOURNAL_FORMAT, DuplicateAnswerError, Journal
from enquery.teachers.human.server import (
    MAX_BODY,
    READ_TIMEOUT_S,
    REQUEST_DEADLINE_S,
    RoundServer,
    make_server,
)
from enquery.teachers.human.teacher import HumanTeacher

__all__ = ["ANSWERS", "JOURNAL_FORMAT", "MAX_BODY", "MAX_JSON_DEPTH", "READ_TIMEOUT_S",
           "REQUEST_DEADLINE_S", "DuplicateAnswerError", "HumanTeacher", "Journal", "LabelApp", "RoundServer",
           "make_server", "parse_answer"]

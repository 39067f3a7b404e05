"""The study's HTTP server: one page per participant link, every participant at once.

Every request must carry a participant's token: the page's own address is ``/p/TOKEN`` and the
API calls send it as ``X-Enquery-Token``; a request without a valid token gets 403 whatever it
asks for. The server binds to 127.0.0.1 unless told otherwise (``--host 0.0.0.0`` for a LAN):
the Host header must name the server by an IP address or ``localhost`` with its port (a page
that reaches it through a rebound domain name is refused), and an Origin, when sent, must be
the same address. The hardening of the labelling page applies (deadlines, the in-flight bound,
one copy of each header that decides a check).
"""

from __future__ import annotations

import contextlib
import threading
from pathlib import Path
from typing import Any

from enquery.errors import InvalidInputError
from enquery.study.app import StudyApp
from enquery.teachers.human.guarded_http import (
    BodyError,
    GuardedHandler,
    GuardedServer,
    bind_error,
    is_address_host,
)
from enquery.teachers.human.journal import DuplicateAnswerError

PAGE = Path(__file__).with_name("study_page.html")
LINK_PREFIX = "/p/"


class _StudyHandler(GuardedHandler):
    """One request of one participant."""

    server: StudyServer
    server_version = "enquery-study"

    def _participant(self) -> str | None:
        """The request's participant, after the header checks; None after a refusal."""
        repeated = self.repeated_header()
        if repeated:
            self.send_json(400, {"error": f"one {repeated} header at most"})
            return None
        host, origin = self.headers.get("Host"), self.headers.get("Origin")
        if not is_address_host(host, self.server.server_address[1]) or (
                origin is not None and origin != f"http://{host}"):
            self.send_json(403, {"error": "requests must come from the study page"})
            return None
        if self.path.startswith(LINK_PREFIX):
            token = self.path[len(LINK_PREFIX):]
        else:
            token = self.headers.get("X-Enquery-Token", "")
        participant = self.server.app.participant(token) if token else None
        if participant is None:
            self.send_json(403, {"error": "open the study with your own participant link"})
        return participant

    def do_GET(self) -> None:
        participant = self._participant()
        if participant is None:
            return
        if self.path.startswith(LINK_PREFIX):
            self.send_body(200, self.server.page, "text/html; charset=utf-8")
        elif self.path == "/api/next":
            self.send_json(200, self.server.app.next_payload(participant))
        else:
            self.send_json(404, {"error": "no such path"})

    def do_POST(self) -> None:
        participant = self._participant()
        if participant is None:
            return
        if self.path != "/api/answer":
            self.send_json(404, {"error": "no such path"})
            return
        try:
            body = self.read_body()
        except BodyError as exc:
            with contextlib.suppress(OSError):
                self.send_json(exc.status, {"error": str(exc)})
            return
        try:
            reply = self.server.app.record(participant, body)
        except DuplicateAnswerError as exc:
            self.send_json(409, {"error": str(exc)})
            return
        except InvalidInputError as exc:
            self.send_json(400, {"error": str(exc)})
            return
        self.send_json(200, reply)


class StudyServer(GuardedServer):
    """The study's server (see the module doc); ``serve_in_background`` runs it in a thread."""

    label = "study server"

    def __init__(self, app: StudyApp, host: str = "127.0.0.1", port: int = 0) -> None:
        self.app, self.page = app, PAGE.read_bytes()
        try:
            super().__init__((host, port), _StudyHandler)
        except OSError as exc:
            raise bind_error(host, port, exc, "study page") from None

    def links(self, tokens: dict[str, str], host: str | None = None) -> dict[str, str]:
        """participant -> their link (``host``: the address others reach this machine at)."""
        bound, port = str(self.server_address[0]), int(self.server_address[1])
        name = host or ("127.0.0.1" if bound in ("0.0.0.0", "") else bound)
        return {p: f"http://{name}:{port}{LINK_PREFIX}{t}" for p, t in tokens.items()}

    def serve_in_background(self) -> threading.Thread:
        """Serve in a daemon thread until :meth:`shutdown`."""
        thread = threading.Thread(target=self.serve_forever, daemon=True)
        thread.start()
        return thread

    def all_answered(self) -> bool:
        """Whether every participant answered every item."""
        study = self.app.study
        return all(len(self.app.journal.of(p)) == len(plan.items)
                   for p, plan in study.plans.items())

    def progress(self) -> dict[str, Any]:
        """participant -> items answered."""
        return {p: len(self.app.journal.of(p)) for p in self.app.study.plans}

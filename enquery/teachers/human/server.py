"""The labelling page's HTTP server on the loopback interface, and the server of active rounds."""

from __future__ import annotations

import contextlib
import secrets
import sys
import threading
import time
from http.server import ThreadingHTTPServer
from pathlib import Path
from typing import Any

from enquery.errors import InvalidInputError
from enquery.queries.dataset import QuerySet
from enquery.teachers.human.app import LabelApp, parse_answer
from enquery.teachers.human.guarded_http import (
    MAX_BODY,
    MAX_IN_FLIGHT,
    READ_TIMEOUT_S,
    REQUEST_DEADLINE_S,
    BodyError,
    GuardedHandler,
    GuardedServer,
    bind_error,
)
from enquery.teachers.human.journal import DuplicateAnswerError, Journal

__all__ = ["MAX_BODY", "MAX_IN_FLIGHT", "READ_TIMEOUT_S", "REQUEST_DEADLINE_S", "RoundServer",
           "make_server"]

PAGE = Path(__file__).with_name("label_page.html")


class _PageHandler(GuardedHandler):
    """One request to the labelling page or its API (``/api/next``, ``/api/answer``)."""

    server: _LabelServer

    server_version = "enquery-label"

    def _refused(self, api: bool) -> bool:
        """Answer 403 to a request from anywhere but the page; True when refused."""
        bound = self.server.server_address[1]
        hosts = {f"127.0.0.1:{bound}", f"localhost:{bound}"}
        repeated = self.repeated_header()
        if repeated:  # which copy counts differs between parsers and proxies: none does
            self.send_json(400, {"error": f"one {repeated} header at most"})
            return True
        origin = self.headers.get("Origin")
        if self.headers.get("Host") not in hosts or (
                origin is not None and origin not in {f"http://{h}" for h in hosts}):
            self.send_json(403, {"error": "requests must come from the labelling page"})
            return True
        if api and not secrets.compare_digest(
                self.headers.get("X-Enquery-Token", "").encode("utf-8", "surrogateescape"),
                self.server.session.encode()):
            self.send_json(403, {"error": "missing or wrong session token; reload the page"})
            return True
        return False

    def do_GET(self) -> None:
        if self._refused(api=self.path.startswith("/api/")):
            return
        if self.path in ("/", "/index.html"):
            self.send_body(200, self.server.page, "text/html; charset=utf-8")
        elif self.path == "/api/next":
            self.send_json(200, self.server.app.next_payload())
        else:
            self.send_json(404, {"error": "no such path"})

    def do_POST(self) -> None:
        if self._refused(api=True):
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
            query_id, answer, replace = parse_answer(body, self.server.app.known())
            self.server.app.record(query_id, answer, replace)
        except DuplicateAnswerError as exc:
            self.send_json(409, {"error": str(exc)})
            return
        except InvalidInputError as exc:
            self.send_json(400, {"error": str(exc)})
            return
        if replace:
            sys.stderr.write(f"query {query_id}: answer replaced by {answer!r}\n")
        self.send_json(200, self.server.app.next_payload())


def make_server(app: LabelApp, port: int = 0, token: str | None = None) -> ThreadingHTTPServer:
    """An HTTP server on 127.0.0.1 (loopback only); port 0 picks a free one.

    Only the page it serves can use the API: requests must name the loopback address as Host
    (no DNS rebinding), carry no foreign Origin, and send the per-session token the page holds
    (another web site cannot read the page, so it cannot learn the token).
    """
    session: str = token or secrets.token_urlsafe(24)
    page = PAGE.read_text().replace("__ENQUERY_TOKEN__", session).encode()
    try:
        return _LabelServer(("127.0.0.1", port), app, session, page)
    except OSError as exc:
        raise bind_error("127.0.0.1", port, exc, "labelling page") from None


class _LabelServer(GuardedServer):
    """The server of one labelling session: its app, session token and page."""

    def __init__(self, address: tuple[str, int], app: LabelApp, session: str,
                 page: bytes) -> None:
        self.app, self.session, self.page = app, session, page
        super().__init__(address, _PageHandler)


class RoundServer:
    """A labelling server in a background thread. For active runs one server serves every
    round: the page stays open; when a round is answered it shows ``next_message`` (e.g.
    "training the reward model") and polls until the next round's queries are there."""

    def __init__(self, port: int = 0, on_ready: Any = None, poll: float = 0.5) -> None:
        self.port, self.on_ready, self.poll = port, on_ready, poll
        self.app: LabelApp | None = None
        self.server: ThreadingHTTPServer | None = None

    def start(self, app: LabelApp) -> None:
        """Serve ``app`` in a background thread and report the page's address."""
        self.app = app
        self.server = make_server(app, self.port)
        threading.Thread(target=self.server.serve_forever, daemon=True).start()
        if self.on_ready is not None:
            self.on_ready(f"http://127.0.0.1:{self.server.server_address[1]}/")

    def wait(self) -> None:
        """Until every query of the app's current set has an answer."""
        assert self.app is not None
        while self.app.unanswered():
            time.sleep(self.poll)

    def serve_round(self, queries: QuerySet, journal: Journal,
                    round_info: tuple[int, int] | None,
                    next_message: str | None) -> dict[int, float]:
        """Serve ``queries`` until each has an answer (Ctrl-C propagates; the journal keeps
        what was answered); returns the round's preferences (skipped queries absent)."""
        # The message is in place before the first answer: the moment the last one lands,
        # the page must read "waiting", never "done", unless this is the last round.
        if self.app is None:
            app = LabelApp(queries, journal)
            app.round, app.waiting = round_info, next_message
            self.start(app)
        else:
            self.app.switch(queries, journal, round_info, next_message)
        self.wait()
        return journal.preferences()

    def close(self) -> None:
        """Stop serving and free the port."""
        if self.server is not None:
            self.server.shutdown()
            self.server.server_close()
            self.server = None


"""The labelling page's HTTP server on the loopback interface, and the server of active rounds."""

from __future__ import annotations

import contextlib
import errno
import json
import secrets
import socket
import sys
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any

from enquery.errors import InvalidInputError
from enquery.queries.dataset import QuerySet
from enquery.teachers.human.app import LabelApp, parse_answer
from enquery.teachers.human.journal import DuplicateAnswerError, Journal

PAGE = Path(__file__).with_name("label_page.html")
MAX_BODY = 4096  # bytes; an answer is ~40
READ_TIMEOUT_S = 10  # a client may pause this long between two reads...
# Headers a request may carry once: a second Host or Origin could pass one check and mean the
# other, a second Content-Length or Transfer-Encoding makes the body's end ambiguous.
SINGLE_HEADERS = ("Host", "Origin", "Content-Length", "Transfer-Encoding")
REQUEST_DEADLINE_S = 20  # ...and take this long for its whole request (headers and body)
# Requests answered at once: a burst beyond it gets 503 with Retry-After straight away (a reply,
# never a silent drop), and the kernel queues this many connections before accept.
MAX_IN_FLIGHT = 16
LISTEN_BACKLOG = 1024


class _PageHandler(BaseHTTPRequestHandler):
    """One request to the labelling page or its API (``/api/next``, ``/api/answer``)."""

    server: _LabelServer

    server_version = "enquery-label"

    def setup(self) -> None:
        super().setup()
        self.connection.settimeout(READ_TIMEOUT_S)  # read per request (tests shorten it)
        # A total deadline: a client that sends one header line every few seconds never
        # trips the per-read timeout, so the connection is shut when the deadline passes.
        self._deadline = threading.Timer(REQUEST_DEADLINE_S, self._expire)
        self._deadline.daemon = True
        self._deadline.start()

    def _expire(self) -> None:
        with contextlib.suppress(OSError):
            self.connection.shutdown(socket.SHUT_RDWR)

    def finish(self) -> None:
        self._deadline.cancel()
        with contextlib.suppress(OSError):
            super().finish()

    def log_message(self, *args: Any) -> None:  # keep the terminal for the summary
        pass

    def _send(self, code: int, body: bytes, kind: str) -> None:
        self.send_response(code)
        self.send_header("Content-Type", kind)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        self.send_header("X-Content-Type-Options", "nosniff")
        self.end_headers()
        self.wfile.write(body)

    def _json(self, code: int, data: dict[str, Any]) -> None:
        self._send(code, json.dumps(data).encode(), "application/json")

    def _refused(self, api: bool) -> bool:
        """Answer 403 to a request from anywhere but the page; True when refused."""
        bound = self.server.server_address[1]
        hosts = {f"127.0.0.1:{bound}", f"localhost:{bound}"}
        repeated = [h for h in SINGLE_HEADERS if len(self.headers.get_all(h) or ()) > 1]
        if repeated:  # which copy counts differs between parsers and proxies: none does
            self._json(400, {"error": f"one {repeated[0]} header at most"})
            return True
        origin = self.headers.get("Origin")
        if self.headers.get("Host") not in hosts or (
                origin is not None and origin not in {f"http://{h}" for h in hosts}):
            self._json(403, {"error": "requests must come from the labelling page"})
            return True
        if api and not secrets.compare_digest(
                self.headers.get("X-Enquery-Token", "").encode("utf-8", "surrogateescape"),
                self.server.session.encode()):
            self._json(403, {"error": "missing or wrong session token; reload the page"})
            return True
        return False

    def handle_one_request(self) -> None:
        """One request, or 503 at once while ``MAX_IN_FLIGHT`` others are being answered."""
        slots = self.server.slots
        if not slots.acquire(blocking=False):
            self.raw_requestline = self.rfile.readline(65537)
            if not self.raw_requestline or not self.parse_request():
                self.close_connection = True
                return
            self.send_response(503)
            self.send_header("Retry-After", "1")
            body = json.dumps({"error": "busy; retry in a second"}).encode()
            self.send_header("Content-Type", "application/json")
            self.send_header("Content-Length", str(len(body)))
            self.send_header("Connection", "close")
            self.end_headers()
            self.wfile.write(body)
            self.close_connection = True
            return
        try:
            super().handle_one_request()
        finally:
            slots.release()

    def do_GET(self) -> None:
        if self._refused(api=self.path.startswith("/api/")):
            return
        if self.path in ("/", "/index.html"):
            self._send(200, self.server.page, "text/html; charset=utf-8")
        elif self.path == "/api/next":
            self._json(200, self.server.app.next_payload())
        else:
            self._json(404, {"error": "no such path"})

    def do_POST(self) -> None:
        if self._refused(api=True):
            return
        if self.path != "/api/answer":
            self._json(404, {"error": "no such path"})
            return
        if self.headers.get_content_type() != "application/json":
            self._json(415, {"error": "send application/json"})
            return
        length = self.headers.get("Content-Length", "")
        if not length.isdigit():
            self._json(411, {"error": "a Content-Length is required"})
            return
        if int(length) > MAX_BODY:
            self._json(413, {"error": f"the body may have at most {MAX_BODY} bytes"})
            return
        try:
            body = self.rfile.read(int(length))
        except TimeoutError:
            self._json(408, {"error": f"the body stopped before its Content-Length "
                                      f"({length} bytes) within {READ_TIMEOUT_S} s"})
            return
        if len(body) < int(length):
            with contextlib.suppress(OSError):
                self._json(400, {"error": f"the body has {len(body)} bytes, its "
                                          f"Content-Length says {length}"})
            return
        try:
            query_id, answer, replace = parse_answer(body, self.server.app.known())
            self.server.app.record(query_id, answer, replace)
        except DuplicateAnswerError as exc:
            self._json(409, {"error": str(exc)})
            return
        except InvalidInputError as exc:
            self._json(400, {"error": str(exc)})
            return
        if replace:
            sys.stderr.write(f"query {query_id}: answer replaced by {answer!r}\n")
        self._json(200, self.server.app.next_payload())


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
        if exc.errno == errno.EADDRINUSE:
            raise InvalidInputError(f"127.0.0.1:{port}: the port is in use (another labelling "
                                    "page?); choose another with --port (0 = any free "
                                    "port)") from None
        raise InvalidInputError(f"127.0.0.1:{port}: cannot serve the labelling page there "
                                f"({exc.strerror or exc})") from None


class _LabelServer(ThreadingHTTPServer):
    """The server of one labelling session: its app, session token and page."""

    request_queue_size = LISTEN_BACKLOG
    daemon_threads = True

    def __init__(self, address: tuple[str, int], app: LabelApp, session: str,
                 page: bytes) -> None:
        self.app, self.session, self.page = app, session, page
        self.slots = threading.BoundedSemaphore(MAX_IN_FLIGHT)
        super().__init__(address, _PageHandler)

    def handle_error(self, request: Any, client_address: Any) -> None:  # one line, no traceback
        sys.stderr.write(f"labelling server: dropped a request from {client_address[0]} "
                         f"({sys.exc_info()[1]!r})\n")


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


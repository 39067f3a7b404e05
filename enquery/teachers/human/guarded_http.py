"""The hardened HTTP plumbing shared by the labelling page and the study server: per-read and
per-request deadlines, a bound on requests answered at once (503 beyond it, never a silent
drop), one copy at most of the headers that decide a check, and a checked JSON body."""

from __future__ import annotations

import contextlib
import errno
import ipaddress
import json
import socket
import sys
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any

from enquery.errors import InvalidInputError

MAX_BODY = 4096  # bytes; an answer is ~40 (a study answer with its comment a few hundred)
READ_TIMEOUT_S = 10  # a client may pause this long between two reads...
REQUEST_DEADLINE_S = 20  # ...and take this long for its whole request (headers and body)
# Headers a request may carry once: a second Host or Origin could pass one check and mean the
# other, a second Content-Length or Transfer-Encoding makes the body's end ambiguous.
SINGLE_HEADERS = ("Host", "Origin", "Content-Length", "Transfer-Encoding")
# Requests answered at once: a burst beyond it gets 503 with Retry-After straight away, and the
# kernel queues this many connections before accept.
MAX_IN_FLIGHT = 16
LISTEN_BACKLOG = 1024


class BodyError(Exception):
    """A request body that cannot be read as sent: (HTTP status, message)."""

    def __init__(self, status: int, message: str) -> None:
        super().__init__(message)
        self.status = status


class GuardedHandler(BaseHTTPRequestHandler):
    """A request handler with deadlines, the in-flight bound and helpers for JSON replies."""

    server: GuardedServer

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

    def send_body(self, code: int, body: bytes, kind: str) -> None:
        """A complete reply that no cache keeps and no browser sniffs."""
        self.send_response(code)
        self.send_header("Content-Type", kind)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        self.send_header("X-Content-Type-Options", "nosniff")
        self.send_header("Referrer-Policy", "no-referrer")
        self.end_headers()
        self.wfile.write(body)

    def send_json(self, code: int, data: dict[str, Any]) -> None:
        """A JSON reply."""
        self.send_body(code, json.dumps(data).encode(), "application/json")

    def repeated_header(self) -> str | None:
        """The first of ``SINGLE_HEADERS`` the request carries twice (None: none)."""
        return next((h for h in SINGLE_HEADERS if len(self.headers.get_all(h) or ()) > 1), None)

    def read_body(self) -> bytes:
        """The JSON body of a POST, read within the bounds; raises :class:`BodyError`."""
        if self.headers.get_content_type() != "application/json":
            raise BodyError(415, "send application/json")
        length = self.headers.get("Content-Length", "")
        if not length.isdigit():
            raise BodyError(411, "a Content-Length is required")
        if int(length) > MAX_BODY:
            raise BodyError(413, f"the body may have at most {MAX_BODY} bytes")
        try:
            body = self.rfile.read(int(length))
        except TimeoutError:
            raise BodyError(408, f"the body stopped before its Content-Length ({length} bytes) "
                                 f"within {READ_TIMEOUT_S} s") from None
        if len(body) < int(length):
            raise BodyError(400, f"the body has {len(body)} bytes, its Content-Length says "
                                 f"{length}")
        return body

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


class GuardedServer(ThreadingHTTPServer):
    """A threading server with the in-flight bound and one-line error reports."""

    request_queue_size = LISTEN_BACKLOG
    daemon_threads = True
    label = "labelling server"

    def __init__(self, address: tuple[str, int], handler: type[GuardedHandler]) -> None:
        self.slots = threading.BoundedSemaphore(MAX_IN_FLIGHT)
        super().__init__(address, handler)

    def handle_error(self, request: Any, client_address: Any) -> None:  # one line, no traceback
        sys.stderr.write(f"{self.label}: dropped a request from {client_address[0]} "
                         f"({sys.exc_info()[1]!r})\n")


def bind_error(host: str, port: int, exc: OSError, what: str) -> InvalidInputError:
    """The one-line error of a server that cannot listen on ``host:port``."""
    if exc.errno == errno.EADDRINUSE:
        return InvalidInputError(f"{host}:{port}: the port is in use (another {what}?); choose "
                                 "another with --port (0 = any free port)")
    return InvalidInputError(f"{host}:{port}: cannot serve the {what} there "
                             f"({exc.strerror or exc})")


def is_address_host(host: str | None, port: int) -> bool:
    """Whether a Host header names this server by an IP address or ``localhost`` with its port.
    A DNS-rebinding page reaches the server under a domain name, which is refused."""
    if not host or not host.endswith(f":{port}"):
        return False
    name = host[: -len(f":{port}")]
    if name == "localhost":
        return True
    with contextlib.suppress(ValueError):
        ipaddress.ip_address(name.strip("[]"))
        return True
    return False

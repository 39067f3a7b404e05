"""A real person labels queries in the browser: ``enquery label --labels.teacher human``.

A small HTTP server on the loopback interface serves one page that draws the two trajectories
of a query side by side in their scene (with playback) and takes A / B / equal / skip from
buttons or the keys a, b, e, s. Every answer is appended to a journal file and fsynced before
the page gets the next query, so nothing is lost if the browser or the server dies; a restart
with the same journal continues at the first unanswered query. When the person is done (or
stops the server) the answers become a preference-label dataset.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import secrets
import socket
import sys
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any

from enquery.errors import InvalidInputError
from enquery.queries.dataset import QuerySet
from enquery.rollouts.trajectory import Trajectory

ANSWERS = {"A": 1.0, "B": 0.0, "equal": 0.5, "skip": None}
_PAGE = Path(__file__).with_name("label_page.html")


JOURNAL_FORMAT = 1
MAX_BODY = 4096  # bytes; an answer is ~40
READ_TIMEOUT_S = 10  # a client may pause this long between two reads...
REQUEST_DEADLINE_S = 20  # ...and take this long for its whole request (headers and body)
MAX_JSON_DEPTH = 2  # an answer is one flat object; deeper nesting is refused unparsed


class Journal:
    """Answers so far, one JSON line each, after a header line that binds the journal to one
    query dataset version (its content hash): answers given to other queries are never reused.

    Every line is fsynced before the page gets the next query. A last line cut short by a kill
    mid-write (never acknowledged to the page) is cut off on open, so the next append starts
    on a clean line and no acknowledged answer is lost.
    """

    def __init__(self, path: Path, queries: str, content_hash: str) -> None:
        self.path = Path(path)
        self.answers: dict[int, str] = {}
        self.replaced = 0
        self._lock = threading.Lock()
        header = {"journal": JOURNAL_FORMAT, "queries": queries, "content_hash": content_hash}
        if not self.path.exists() or self.path.stat().st_size == 0:
            self._append(header)
            return
        lines = self._repaired_lines()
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

    def _repaired_lines(self) -> list[str]:
        data = self.path.read_bytes()
        end = data.rfind(b"\n") + 1
        if end < len(data):  # a torn last line: it was never acknowledged, drop it
            with self.path.open("r+b") as f:
                f.truncate(end)
                os.fsync(f.fileno())
            data = data[:end]
        try:
            return [line for line in data.decode().splitlines() if line.strip()]
        except UnicodeDecodeError as exc:
            raise InvalidInputError(f"{self.path}: not a text journal ({exc})") from exc

    def _append(self, row: dict[str, Any]) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with self.path.open("a") as f:
            f.write(json.dumps(row) + "\n")
            f.flush()
            os.fsync(f.fileno())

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
            self._append(row)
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


def _segment_json(t: Trajectory) -> dict[str, Any]:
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

    def switch(self, queries: QuerySet, journal: Journal, round_info: tuple[int, int],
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
                "a": _segment_json(a), "b": _segment_json(b), **extra,
            }


def parse_answer(body: bytes, known: set[int]) -> tuple[int, str, bool]:
    """(query id, answer, replace) from a POST body of exactly ``{"query_id": int, "answer":
    "A" | "B" | "equal" | "skip"}`` (optionally ``"replace": true``); anything else raises."""
    def no_constants(name: str) -> None:
        raise ValueError(f"{name} is not JSON")

    if _nesting(body) > MAX_JSON_DEPTH:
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


def _nesting(body: bytes) -> int:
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


def make_server(app: LabelApp, port: int = 0, token: str | None = None) -> ThreadingHTTPServer:
    """An HTTP server on 127.0.0.1 (loopback only); port 0 picks a free one.

    Only the page it serves can use the API: requests must name the loopback address as Host
    (no DNS rebinding), carry no foreign Origin, and send the per-session token the page holds
    (another web site cannot read the page, so it cannot learn the token).
    """
    session: str = token or secrets.token_urlsafe(24)
    page = _PAGE.read_text().replace("__ENQUERY_TOKEN__", session).encode()

    class Handler(BaseHTTPRequestHandler):
        timeout = READ_TIMEOUT_S
        server_version = "enquery-label"

        def setup(self) -> None:
            super().setup()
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
            bound = self.server.server_address[1]  # type: ignore[index]
            hosts = {f"127.0.0.1:{bound}", f"localhost:{bound}"}
            origin = self.headers.get("Origin")
            if self.headers.get("Host") not in hosts or (
                    origin is not None and origin not in {f"http://{h}" for h in hosts}):
                self._json(403, {"error": "requests must come from the labelling page"})
                return True
            if api and not secrets.compare_digest(
                    self.headers.get("X-Enquery-Token", "").encode("utf-8", "surrogateescape"),
                    session.encode()):
                self._json(403, {"error": "missing or wrong session token; reload the page"})
                return True
            return False

        def do_GET(self) -> None:
            if self._refused(api=self.path.startswith("/api/")):
                return
            if self.path in ("/", "/index.html"):
                self._send(200, page, "text/html; charset=utf-8")
            elif self.path == "/api/next":
                self._json(200, app.next_payload())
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
                query_id, answer, replace = parse_answer(body, app.known())
                app.record(query_id, answer, replace)
            except DuplicateAnswerError as exc:
                self._json(409, {"error": str(exc)})
                return
            except InvalidInputError as exc:
                self._json(400, {"error": str(exc)})
                return
            if replace:
                sys.stderr.write(f"query {query_id}: answer replaced by {answer!r}\n")
            self._json(200, app.next_payload())

    try:
        return _LabelServer(("127.0.0.1", port), Handler)
    except OSError as exc:
        if exc.errno == errno.EADDRINUSE:
            raise InvalidInputError(f"127.0.0.1:{port}: the port is in use (another labelling "
                                    "page?); choose another with --port (0 = any free "
                                    "port)") from None
        raise InvalidInputError(f"127.0.0.1:{port}: cannot serve the labelling page there "
                                f"({exc.strerror or exc})") from None


class _LabelServer(ThreadingHTTPServer):
    def handle_error(self, request: Any, client_address: Any) -> None:  # one line, no traceback
        sys.stderr.write(f"labelling server: dropped a request from {client_address[0]} "
                         f"({sys.exc_info()[1]!r})\n")


def serve_until_done(app: LabelApp, port: int = 0, poll: float = 0.5,
                     on_ready: Any = None) -> None:
    """Serve until every query has an answer or the process is interrupted (Ctrl-C)."""
    server = RoundServer(port, on_ready, poll)
    try:
        server.start(app)
        server.wait()
    except KeyboardInterrupt:
        pass
    finally:
        server.close()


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
        stop = threading.Event()
        while self.app.unanswered() and not stop.wait(self.poll):
            pass

    def serve_round(self, queries: QuerySet, journal: Journal, round_info: tuple[int, int],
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

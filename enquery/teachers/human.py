"""A real person labels queries in the browser: ``enquery label --teacher human``.

A small HTTP server on the loopback interface serves one page that draws the two trajectories
of a query side by side in their scene (with playback) and takes A / B / equal / skip from
buttons or the keys a, b, e, s. Every answer is appended to a journal file and fsynced before
the page gets the next query, so nothing is lost if the browser or the server dies; a restart
with the same journal continues at the first unanswered query. When the person is done (or
stops the server) the answers become a preference-label dataset.
"""

from __future__ import annotations

import json
import os
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any

from enquery.errors import InvalidInputError
from enquery.queries.dataset import QuerySet
from enquery.rollouts.trajectory import Trajectory

ANSWERS = {"A": 1.0, "B": 0.0, "equal": 0.5, "skip": None}
_PAGE = Path(__file__).with_name("label_page.html")


class Journal:
    """Answers so far, one JSON line each: {"query_id": ..., "answer": "A" | "B" | ...}."""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        self.answers: dict[int, str] = {}
        lines = self.path.read_text().splitlines() if self.path.exists() else []
        for n, line in enumerate(lines, 1):
            if not line.strip():
                continue
            try:
                row = json.loads(line)
                self.answers[int(row["query_id"])] = str(row["answer"])
            except (json.JSONDecodeError, KeyError, ValueError):
                # A last line cut short by a crash mid-write is the only expected damage.
                if n != len(lines):
                    raise InvalidInputError(f"{self.path}:{n}: not a journal line: {line!r}") from None
        self._lock = threading.Lock()

    def record(self, query_id: int, answer: str) -> None:
        if answer not in ANSWERS:
            raise InvalidInputError(f"answer must be one of {sorted(ANSWERS)}, got {answer!r}")
        with self._lock:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            with self.path.open("a") as f:
                f.write(json.dumps({"query_id": query_id, "answer": answer}) + "\n")
                f.flush()
                os.fsync(f.fileno())
            self.answers[query_id] = answer

    def preferences(self) -> dict[int, float]:
        out = {}
        for q, a in self.answers.items():
            value = ANSWERS[a]
            if value is not None:
                out[q] = value
        return out


def _segment_json(t: Trajectory) -> dict[str, Any]:
    scene = t.scene
    return {"xy": t.poses[:, :2].round(3).tolist(), "steps": len(t), "outcome": t.outcome,
            "scene": {"goal": scene.goal, "human": scene.human,
                      "obstacles": [[o.x, o.y, o.size, o.yaw] for o in scene.obstacles]}}


class LabelApp:
    def __init__(self, queries: QuerySet, journal: Journal) -> None:
        self.queries = queries
        self.journal = journal

    def next_payload(self) -> dict[str, Any]:
        pairs = self.queries.pairs
        total = len(pairs)
        todo = [p for p in pairs if p.query_id not in self.journal.answers]
        if not todo:
            return {"done": True, "total": total, "answered": total}
        p = todo[0]
        a, b = self.queries.segment(p.a), self.queries.segment(p.b)
        return {
            "done": False, "query_id": p.query_id, "position": total - len(todo) + 1,
            "total": total, "answered": total - len(todo),
            "a": _segment_json(a), "b": _segment_json(b),
        }


def make_server(app: LabelApp, port: int = 0) -> ThreadingHTTPServer:
    """An HTTP server on 127.0.0.1 (loopback only); port 0 picks a free one."""
    page = _PAGE.read_bytes()

    class Handler(BaseHTTPRequestHandler):
        def log_message(self, *args: Any) -> None:  # keep the terminal for the summary
            pass

        def _send(self, code: int, body: bytes, kind: str) -> None:
            self.send_response(code)
            self.send_header("Content-Type", kind)
            self.send_header("Content-Length", str(len(body)))
            self.send_header("Cache-Control", "no-store")
            self.end_headers()
            self.wfile.write(body)

        def _json(self, code: int, data: dict[str, Any]) -> None:
            self._send(code, json.dumps(data).encode(), "application/json")

        def do_GET(self) -> None:
            if self.path in ("/", "/index.html"):
                self._send(200, page, "text/html; charset=utf-8")
            elif self.path == "/api/next":
                self._json(200, app.next_payload())
            else:
                self._json(404, {"error": f"no such path {self.path}"})

        def do_POST(self) -> None:
            if self.path != "/api/answer":
                self._json(404, {"error": f"no such path {self.path}"})
                return
            try:
                length = int(self.headers.get("Content-Length", "0"))
                body = json.loads(self.rfile.read(length))
                query_id, answer = int(body["query_id"]), str(body["answer"])
                if query_id not in {p.query_id for p in app.queries.pairs}:
                    raise InvalidInputError(f"unknown query {query_id}")
                app.journal.record(query_id, answer)
            except (ValueError, KeyError, json.JSONDecodeError) as exc:
                self._json(400, {"error": str(exc)})
                return
            self._json(200, app.next_payload())

    return ThreadingHTTPServer(("127.0.0.1", port), Handler)


def serve_until_done(app: LabelApp, port: int = 0, poll: float = 0.5,
                     on_ready: Any = None) -> None:
    """Serve until every query has an answer or the process is interrupted (Ctrl-C)."""
    server = make_server(app, port)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    if on_ready is not None:
        on_ready(f"http://127.0.0.1:{server.server_address[1]}/")
    done = threading.Event()
    try:
        while not done.wait(poll):
            if len(app.journal.answers) >= len(app.queries.pairs):
                done.set()
    except KeyboardInterrupt:
        pass
    finally:
        server.shutdown()
        server.server_close()

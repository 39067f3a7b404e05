"""The labelling server refuses everything but its own page's well-formed answers (real HTTP
requests on the loopback), and its journal never loses an acknowledged answer."""

import contextlib
import http.client
import json
import re
import threading

import numpy as np
import pytest

from enquery.datasets.pool import write_pool
from enquery.envs import evaluation_scenes
from enquery.queries.dataset import read_queries, write_queries
from enquery.queries.segments import segment_queries
from enquery.rollouts import rollout
from enquery.rollouts.scripted import GoToGoalController
from enquery.teachers.human import Journal, LabelApp, make_server


@pytest.fixture(scope="module")
def queries(tmp_path_factory):
    root = tmp_path_factory.mktemp("label-server")
    pool = rollout(GoToGoalController(), evaluation_scenes(4, 2), max_steps=40)
    write_queries(root / "q", write_pool(root / "pool", pool),
                  segment_queries(pool, 4, 10, np.random.default_rng(0)), method="bl")
    return read_queries(root / "q")


@contextlib.contextmanager
def _serving(queries, tmp_path):
    """A labelling server on a free port: (port, the page's token, the journal)."""
    journal = Journal(tmp_path / "j.jsonl", "q@v0001", queries.version.content_hash)
    srv = make_server(LabelApp(queries, journal), 0)
    threading.Thread(target=srv.serve_forever, daemon=True).start()
    port = srv.server_address[1]
    try:
        page = _request(port, "GET", "/")[1]
        yield port, re.search(r'const TOKEN = "([^"]+)"', page).group(1), journal
    finally:
        srv.shutdown()
        srv.server_close()


@pytest.fixture
def server(queries, tmp_path):
    with _serving(queries, tmp_path) as served:
        yield served


def _request(port, method, path, body=None, headers=None, host=None):
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=10)
    conn.putrequest(method, path, skip_host=True, skip_accept_encoding=True)
    conn.putheader("Host", host or f"127.0.0.1:{port}")
    for k, v in (headers or {}).items():
        conn.putheader(k, v)
    data = body if isinstance(body, bytes) else (body or "").encode()
    if method == "POST" and "Content-Length" not in (headers or {}):
        conn.putheader("Content-Length", str(len(data)))
    conn.endheaders(data if method == "POST" else None)
    response = conn.getresponse()
    text = response.read().decode()
    conn.close()
    return response.status, text


def _post(port, token, body, **headers):
    base = {"Content-Type": "application/json", "X-Enquery-Token": token}
    return _request(port, "POST", "/api/answer", body, {**base, **headers})


def test_the_page_answers_and_the_journal_records(server, queries):
    port, token, journal = server
    first = queries.pairs[0].query_id
    status, text = _post(port, token, json.dumps({"query_id": first, "answer": "A"}))
    assert status == 200 and json.loads(text)["answered"] == 1
    assert journal.answers == {first: "A"}


@pytest.mark.parametrize("headers,host", [
    ({"Origin": "http://evil.example"}, None),           # another web site's page
    ({}, "evil.example:80"),                             # DNS rebinding: a foreign Host
    ({"X-Enquery-Token": "guess"}, None),                # no session token
])
def test_foreign_requests_are_refused(server, queries, headers, host):
    port, token, journal = server
    body = json.dumps({"query_id": queries.pairs[0].query_id, "answer": "A"})
    status, _ = _request(port, "POST", "/api/answer", body,
                         {"Content-Type": "application/json", "X-Enquery-Token": token,
                          **headers}, host=host)
    assert status == 403 and journal.answers == {}
    assert _request(port, "GET", "/api/next", headers=headers, host=host)[0] == 403


@pytest.mark.parametrize("repeated", ["Host", "Origin", "Content-Length", "Transfer-Encoding"])
def test_a_header_that_must_be_single_is_refused_when_repeated(server, queries, repeated):
    """The good value first, a second copy after it: the request is refused, not read by
    whichever copy a parser happens to keep."""
    port, token, journal = server
    body = json.dumps({"query_id": queries.pairs[0].query_id, "answer": "A"}).encode()
    good = {"Host": f"127.0.0.1:{port}", "Origin": f"http://127.0.0.1:{port}",
            "Content-Length": str(len(body)), "Transfer-Encoding": "identity"}
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=10)
    conn.putrequest("POST", "/api/answer", skip_host=True, skip_accept_encoding=True)
    for name in ("Host", "Origin", "Content-Length"):
        conn.putheader(name, good[name])
    if repeated == "Transfer-Encoding":
        conn.putheader(repeated, "identity")
    conn.putheader(repeated, "evil.example:80" if repeated == "Host" else
                   "http://evil.example" if repeated == "Origin" else good[repeated])
    conn.putheader("Content-Type", "application/json")
    conn.putheader("X-Enquery-Token", token)
    conn.endheaders(body)
    response = conn.getresponse()
    assert response.status == 400 and repeated in response.read().decode()
    conn.close()
    assert journal.answers == {}


@pytest.mark.parametrize("body", [
    '{"query_id": 1.9, "answer": "A"}', '{"query_id": true, "answer": "A"}',
    '{"query_id": 99999, "answer": "A"}', '{"query_id": 0, "answer": "maybe"}',
    '{"query_id": 0, "answer": "A", "extra": 1}', '{"query_id": Infinity, "answer": "A"}',
    '[0, "A"]', 'null', '{"query_id": 0', '\xff\xfe',
])
def test_malformed_bodies_are_refused(server, body):
    port, token, journal = server
    status, text = _post(port, token, body.encode("latin-1"))
    assert status == 400 and "error" in json.loads(text) and journal.answers == {}


def test_wrong_type_oversize_and_missing_length_are_refused(server, queries):
    port, token, journal = server
    body = json.dumps({"query_id": queries.pairs[0].query_id, "answer": "A"})
    assert _post(port, token, body, **{"Content-Type": "text/plain"})[0] == 415
    assert _post(port, token, body, **{"Content-Length": "20000000"})[0] == 413  # not read
    assert _post(port, token, body, **{"Content-Length": str(10**12)})[0] == 413
    assert _post(port, token, body, **{"Content-Length": "-1"})[0] == 411
    assert journal.answers == {}


def test_a_second_answer_needs_replace(server, queries):
    port, token, journal = server
    q = queries.pairs[0].query_id
    assert _post(port, token, json.dumps({"query_id": q, "answer": "A"}))[0] == 200
    assert _post(port, token, json.dumps({"query_id": q, "answer": "B"}))[0] == 409
    assert journal.answers[q] == "A"
    assert _post(port, token, json.dumps({"query_id": q, "answer": "B", "replace": True}))[0] == 200
    assert journal.answers[q] == "B" and journal.replaced == 1


def test_torn_last_line_loses_no_earlier_answer(queries, tmp_path):
    path = tmp_path / "j.jsonl"
    h = queries.version.content_hash
    journal = Journal(path, "q", h)
    ids = [p.query_id for p in queries.pairs]
    journal.record(ids[0], "A")
    journal.record(ids[1], "B")
    with path.open("a") as f:
        f.write(f'{{"query_id": {ids[2]}, "ans')  # killed mid-write: never acknowledged
    reopened = Journal(path, "q", h)
    assert reopened.answers == {ids[0]: "A", ids[1]: "B"}
    reopened.record(ids[2], "equal")  # lands on a clean line
    again = Journal(path, "q", h)
    assert again.answers == {ids[0]: "A", ids[1]: "B", ids[2]: "equal"}


def test_journal_of_other_queries_is_refused(queries, tmp_path):
    path = tmp_path / "j.jsonl"
    Journal(path, "q", queries.version.content_hash).record(queries.pairs[0].query_id, "A")
    with pytest.raises(ValueError, match=r"holds answers to q .*pass another --journal"):
        Journal(path, "other@v0002", "f" * 64)


def test_deeply_nested_json_gets_a_reply(server):
    """2,000 nested lists in 4 KB: refused unparsed (no RecursionError in the handler)."""
    port, token, journal = server
    status, text = _post(port, token, b"[" * 2000 + b"]" * 2000)
    assert status == 400 and "nests deeper" in json.loads(text)["error"]
    assert journal.answers == {}


def _raw_connection(port):
    import socket

    conn = socket.create_connection(("127.0.0.1", port), timeout=30)
    return conn


def test_a_body_shorter_than_its_length_gets_a_reply(queries, tmp_path, monkeypatch):
    import enquery.teachers.human.guarded_http as human

    monkeypatch.setattr(human, "READ_TIMEOUT_S", 1)
    with _serving(queries, tmp_path) as (port, token, journal):
        conn = _raw_connection(port)
        conn.sendall(f"POST /api/answer HTTP/1.0\r\nHost: 127.0.0.1:{port}\r\n"
                     f"Content-Type: application/json\r\nX-Enquery-Token: {token}\r\n"
                     "Content-Length: 100\r\n\r\n{\"query_id\"".encode())
        reply = conn.recv(4096).decode()  # the client waits; the server answers in ~1 s
        conn.close()
        assert reply.startswith("HTTP/1.0 408") and "Content-Length" in reply
        assert journal.answers == {}


def test_a_slow_client_is_cut_off_at_the_deadline(queries, tmp_path, monkeypatch):
    """One header line every 0.4 s never trips the per-read timeout; the total deadline does."""
    import time

    import enquery.teachers.human.guarded_http as human

    monkeypatch.setattr(human, "REQUEST_DEADLINE_S", 1.0)
    with _serving(queries, tmp_path) as (port, _, _):
        conn = _raw_connection(port)
        conn.sendall(b"GET / HTTP/1.0\r\n")
        t0, closed = time.monotonic(), False
        while time.monotonic() - t0 < 6:
            try:
                conn.sendall(b"X-Slow: 1\r\n")
            except OSError:
                closed = True
                break
            time.sleep(0.4)
        conn.close()
        assert closed and time.monotonic() - t0 < 4


def test_a_busy_port_is_one_clear_error(queries, tmp_path):
    import socket

    from enquery.errors import InvalidInputError

    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        journal = Journal(tmp_path / "j.jsonl", "q@v0001", queries.version.content_hash)
        with pytest.raises(InvalidInputError, match=f"127.0.0.1:{port}: the port is in use"):
            make_server(LabelApp(queries, journal), port)


@pytest.mark.parametrize("method", ["POST", "GET"])
def test_a_burst_of_200_requests_gets_a_reply_each_and_loses_no_answer(server, queries, method):
    """200 clients at once: every one gets an HTTP reply (200, 409 for a query answered already,
    or 503 with Retry-After while the server is busy), and every accepted answer is in the
    journal exactly once."""
    from concurrent.futures import ThreadPoolExecutor

    port, token, journal = server
    ids = [p.query_id for p in queries.pairs]

    def one(i: int) -> tuple[int, str]:
        conn = http.client.HTTPConnection("127.0.0.1", port, timeout=30)
        try:
            if method == "POST":
                body = json.dumps({"query_id": ids[i % len(ids)], "answer": "A"}).encode()
                conn.request("POST", "/api/answer", body, {
                    "Host": f"127.0.0.1:{port}", "Content-Type": "application/json",
                    "X-Enquery-Token": token})
            else:
                conn.request("GET", "/api/next", headers={"Host": f"127.0.0.1:{port}",
                                                         "X-Enquery-Token": token})
            response = conn.getresponse()
            response.read()
            return response.status, response.getheader("Retry-After") or ""
        finally:
            conn.close()

    with ThreadPoolExecutor(200) as pool:
        replies = list(pool.map(one, range(200)))
    statuses = [s for s, _ in replies]
    assert set(statuses) <= {200, 409, 503}, sorted(set(statuses))
    assert all(retry == "1" for s, retry in replies if s == 503)
    if method == "POST":
        lines = [json.loads(x) for x in journal.path.read_text().splitlines()[1:]]
        assert statuses.count(200) == len(lines) == len({row["query_id"] for row in lines})
        assert set(journal.answers) == {row["query_id"] for row in lines}

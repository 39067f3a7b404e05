"""The study server over real HTTP: every request needs a participant's token, one
participant can neither read nor write another's answers, the journal keeps every accepted
answer across a torn write, and the exports, the card and the report are what a researcher
reads."""

import http.client
import json
import os

import numpy as np
import pytest

from enquery.datasets.pool import write_pool
from enquery.envs import evaluation_scenes
from enquery.errors import InvalidInputError
from enquery.queries.dataset import read_labels, write_queries
from enquery.queries.segments import segment_queries
from enquery.rollouts import rollout
from enquery.rollouts.scripted import GoToGoalController
from enquery.study.app import StudyApp
from enquery.study.export import export_study
from enquery.study.journal import StudyJournal
from enquery.study.server import StudyServer
from enquery.study.simulate import SimulatedParticipant, answer_all
from enquery.study.store import StudySettings, create_study, open_study, serve_study


@pytest.fixture(scope="module")
def queries(tmp_path_factory):
    root = tmp_path_factory.mktemp("study-q")
    pool = rollout(GoToGoalController(), evaluation_scenes(4, 4), max_steps=60)
    write_queries(root / "q", write_pool(root / "pool", pool),
                  segment_queries(pool, 8, 20, np.random.default_rng(0)), method="bl")
    return root / "q"


@pytest.fixture
def study(queries, tmp_path):
    return create_study(tmp_path / "study", queries, StudySettings(3, repeats=2, obvious=2))


def _journal(study):
    return StudyJournal(study.journal_path, study.plan_sha256,
                        {p: len(plan.items) for p, plan in study.plans.items()})


@pytest.fixture
def served(study):
    server = StudyServer(StudyApp(study, _journal(study)))
    server.serve_in_background()
    try:
        yield server, study.tokens()
    finally:
        server.shutdown()
        server.server_close()


def _request(port, method, path, token=None, body=None, host=None, headers=()):
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=10)
    conn.putrequest(method, path, skip_host=True, skip_accept_encoding=True)
    conn.putheader("Host", host or f"127.0.0.1:{port}")
    if token is not None:
        conn.putheader("X-Enquery-Token", token)
    data = b"" if body is None else json.dumps(body).encode()
    if method == "POST":
        conn.putheader("Content-Type", "application/json")
        conn.putheader("Content-Length", str(len(data)))
    for k, v in headers:
        conn.putheader(k, v)
    conn.endheaders(data)
    reply = conn.getresponse()
    text = reply.read().decode()
    conn.close()
    return reply.status, text


def test_no_request_without_a_valid_token_is_accepted(served):
    server, tokens = served
    port = server.server_address[1]
    answer = {"item": 0, "answer": "A"}
    for method, path, token, body in [("GET", "/", None, None), ("GET", "/index.html", None, None),
                                      ("GET", "/api/next", None, None),
                                      ("GET", "/api/next", "not-a-token", None),
                                      ("GET", "/p/not-a-token", None, None),
                                      ("POST", "/api/answer", None, answer),
                                      ("POST", "/api/answer", "", answer),
                                      ("GET", "/nothing", None, None)]:
        status, text = _request(port, method, path, token, body)
        assert status == 403 and "participant link" in text, (method, path, token)
    assert server.app.journal.answers == {}
    assert _request(port, "GET", "/p/" + tokens["p01"])[0] == 200


def test_a_participant_cannot_read_or_write_anothers_answers(served):
    server, tokens = served
    port = server.server_address[1]
    status, text = _request(port, "POST", "/api/answer", tokens["p01"],
                            {"item": 0, "answer": "A", "response_ms": 1500, "comment": "ok"})
    assert status == 200 and json.loads(text)["participant"] == "p01"
    # p02's token answers p02's item 0, however the body is dressed up; p01's answer stands
    for body in ({"item": 0, "answer": "B", "replace": True},
                 {"item": 0, "answer": "B", "participant": "p01"}):
        _request(port, "POST", "/api/answer", tokens["p02"], body)
    answers = server.app.journal.answers
    assert answers[("p01", 0)].answer == "A" and answers[("p02", 0)].answer == "B"
    assert ("p01", 0) in answers and len(server.app.journal.of("p01")) == 1
    status, text = _request(port, "GET", "/api/next", tokens["p02"])
    reply = json.loads(text)
    assert reply["participant"] == "p02" and "p01" not in text and reply["answered"] == 1
    # a second answer to an item needs replace; nothing else is accepted
    assert _request(port, "POST", "/api/answer", tokens["p01"], {"item": 0, "answer": "B"})[0] == 409
    for bad in ({"item": 99, "answer": "A"}, {"item": 0, "answer": "maybe"},
                {"item": 1, "answer": "A", "response_ms": -5},
                {"item": 1, "answer": "A", "comment": "x" * 1001}):
        assert _request(port, "POST", "/api/answer", tokens["p01"], bad)[0] == 400, bad


def test_hosts_and_origins_that_are_not_the_servers_address_are_refused(served):
    server, tokens = served
    port = server.server_address[1]
    t = tokens["p01"]
    assert _request(port, "GET", "/api/next", t, host=f"evil.example:{port}")[0] == 403
    assert _request(port, "GET", "/api/next", t, host="127.0.0.1:1")[0] == 403
    assert _request(port, "GET", "/api/next", t, host=f"localhost:{port}")[0] == 200
    assert _request(port, "GET", "/api/next", t,
                    headers=[("Origin", "http://evil.example")])[0] == 403
    assert _request(port, "GET", "/api/next", t,
                    headers=[("Origin", f"http://127.0.0.1:{port}")])[0] == 200
    assert _request(port, "GET", "/api/next", t,
                    headers=[("Host", f"evil.example:{port}")])[0] == 400  # two Hosts


def test_the_journal_keeps_every_accepted_answer_and_binds_to_the_plan(study):
    journal = _journal(study)
    app = StudyApp(study, journal)
    answer_all(app, "p01", SimulatedParticipant("oracle"), np.random.default_rng(0))
    kept = dict(journal.answers)
    with study.journal_path.open("a") as f:
        f.write('{"participant": "p02", "item": 0, "ans')  # a kill -9 mid-write
    reopened = StudyJournal(study.journal_path, study.plan_sha256, journal.items)
    assert reopened.answers.keys() == kept.keys()
    assert all(reopened.answers[k].answer == v.answer for k, v in kept.items())
    with pytest.raises(InvalidInputError, match="another study plan"):
        StudyJournal(study.journal_path, "0" * 64, journal.items)


def test_a_study_continues_as_it_was_made_and_refuses_another_shape(study, queries, tmp_path):
    again, made = serve_study(study.root, None, None)
    assert not made and again.plans == study.plans
    with pytest.raises(InvalidInputError, match="cannot change"):
        serve_study(study.root, None, StudySettings(4))
    with pytest.raises(InvalidInputError, match="not a study folder"):
        open_study(tmp_path)
    (tmp_path / "taken").mkdir()
    (tmp_path / "taken" / "thesis.tex").write_text("mine")
    with pytest.raises(InvalidInputError, match="not a study folder"):
        create_study(tmp_path / "taken", queries, StudySettings())
    assert (tmp_path / "taken" / "thesis.tex").read_text() == "mine"
    assert oct(os.stat(study.root / "tokens.json").st_mode & 0o777) == "0o600"


def test_exports_carry_participant_order_times_and_checks_and_pool_the_unflagged(study):
    journal = _journal(study)
    app = StudyApp(study, journal)
    for k, (p, who) in enumerate(zip(study.plans, ("oracle", "oracle", "random"), strict=True)):
        answer_all(app, p, SimulatedParticipant(who), np.random.default_rng([7, k]))
    out = export_study(study, journal)
    flagged = [p for p, o in out.outcomes.items() if o.flagged]
    assert "p01" not in flagged and "p02" not in flagged
    labels = read_labels(out.labels["p01"].root, out.labels["p01"].name)
    assert len(labels.preferences) == len(study.queries.pairs)
    import pyarrow.parquet as pq

    table = pq.read_table(out.labels["p01"].file("labels.parquet")).to_pydict()
    assert set(table["participant"]) == {"p01"} and all(t > 0 for t in table["response_ms"])
    assert sorted(table["position"]) == sorted(set(table["position"]))
    assert out.labels["p01"].manifest["attention_checks"]["flagged"] is False
    pooled = read_labels(out.pooled.root, out.pooled.name)
    kept = [p for p in study.plans if p not in flagged]
    assert len(pooled.preferences) == len(kept) * len(study.queries.pairs)
    assert out.pooled.manifest["participants"] == kept
    card = (study.root / "README.md").read_text()
    assert all(p in card for p in study.plans) and "tokens" not in card.lower()
    assert not any(t in card for t in study.tokens().values())
    # an identical export adds no version
    again = export_study(study, journal)
    assert again.labels["p01"].name == out.labels["p01"].name

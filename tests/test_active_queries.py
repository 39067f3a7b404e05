"""Active queries: the acquisition rules on a toy reward ensemble, and rounds that resume."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from enquery import paths
from enquery.active.rounds import ActiveConfig, RoundState, run_rounds
from enquery.active.selection import (
    acquisition,
    enq_candidates,
    member_returns,
    preference_probabilities,
    top_k,
)
from enquery.datasets.pool import read_pool
from enquery.datasets.versions import version_names
from enquery.errors import InvalidInputError
from enquery.jobs import active_queries as job
from enquery.jobs.queries import LabelConfig
from enquery.queries.dataset import read_labels, read_queries
from enquery.queries.segments import segment_queries
from enquery.reward.model import RewardModel
from enquery.reward.train import RewardTrainConfig


class HumanDistance(torch.nn.Module):
    """A toy reward net: ``sign`` x the normalised human distance of the state."""

    def __init__(self, sign: float) -> None:
        super().__init__()
        self.sign = sign

    def forward(self, obs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        return self.sign * obs[:, 2]


def _toy(signs: list[float]) -> RewardModel:
    return RewardModel([HumanDistance(s) for s in signs], [0.0] * len(signs),  # type: ignore[misc]
                       [1.0] * len(signs), {})


@pytest.fixture(scope="module")
def pool():
    trajectories, _ = read_pool(paths.DATASETS / "bl_pool")
    return trajectories[:30]


@pytest.fixture(scope="module")
def pairs(pool):
    return segment_queries(pool, 60, 20, np.random.default_rng(3))


def _gap(pool, pairs) -> np.ndarray:
    """|sum d_h(A) - sum d_h(B)| of each pair, computed without the selection code."""
    def total(ref):
        return pool[ref.episode].observations[ref.start:ref.stop, 2].astype(np.float64).sum()
    return np.array([abs(total(p.a) - total(p.b)) for p in pairs])


def test_member_returns_are_segment_sums(pool, pairs):
    returns = member_returns(_toy([1.0, -2.0]), pool, [p.a for p in pairs])
    expected = np.array([pool[p.a.episode].observations[p.a.start:p.a.stop, 2].sum()
                         for p in pairs])
    np.testing.assert_allclose(returns[0], expected, rtol=1e-5)
    np.testing.assert_allclose(returns[1], -2 * expected, rtol=1e-5)


def test_disagreement_picks_the_pair_the_members_disagree_on_most(pool, pairs):
    # Member 0 prefers the farther segment, member 1 the nearer one: they disagree the more,
    # the larger the gap in summed human distance.
    probs = preference_probabilities(_toy([1.0, -1.0]), pool, pairs)
    chosen = top_k(acquisition(probs, "disagreement"), 1, np.random.default_rng(0))
    gap = _gap(pool, pairs)
    assert chosen == [int(np.argmax(gap))]
    order = top_k(acquisition(probs, "disagreement"), 10, np.random.default_rng(0))
    assert list(gap[order]) == sorted(gap, reverse=True)[:10]


def test_entropy_picks_the_closest_call(pool, pairs):
    probs = preference_probabilities(_toy([1.0, 1.0]), pool, pairs)
    assert acquisition(probs, "disagreement").max() == pytest.approx(0.0)  # members agree
    chosen = top_k(acquisition(probs, "entropy"), 1, np.random.default_rng(0))
    assert chosen == [int(np.argmin(_gap(pool, pairs)))]


def test_ties_are_broken_by_seed():
    scores = np.array([1.0, 0.0, 1.0, 1.0, 0.0])
    a = top_k(scores, 3, np.random.default_rng(1))
    assert sorted(a) == [0, 2, 3]
    assert a == top_k(scores, 3, np.random.default_rng(1))
    firsts = {top_k(np.zeros(20), 1, np.random.default_rng(s))[0] for s in range(20)}
    assert len(firsts) > 5  # uniform: the seed decides


def test_rules_refuse_what_they_cannot_score():
    with pytest.raises(InvalidInputError, match="at least 2"):
        acquisition(np.full((1, 4), 0.5), "disagreement")
    with pytest.raises(InvalidInputError, match="unknown selection"):
        acquisition(np.full((2, 4), 0.5), "margin")
    with pytest.raises(InvalidInputError, match="reward_ensemble"):
        ActiveConfig(select="disagreement", reward_ensemble=1)


def test_enq_candidates_are_usable_member_pairs_of_one_scene():
    trajectories, _ = read_pool(paths.DATASETS / "enq_pool")
    pool = trajectories[:8]  # not whole scenes of 4 members in general: only the structure
    cands = enq_candidates(pool, 2)
    for c in cands:
        assert c.a.episode // 2 == c.b.episode // 2 and c.a.episode < c.b.episode
        assert c.a.stop == len(pool[c.a.episode]) and c.b.stop == len(pool[c.b.episode])
    with pytest.raises(InvalidInputError, match="whole scenes"):
        enq_candidates(pool[:7], 2)


def test_rounds_never_ask_twice_and_each_round_uses_the_labels(pool, pairs):
    cfg = ActiveConfig(select="disagreement", queries=12, rounds=3, reward_ensemble=2,
                       reward=RewardTrainConfig(steps=5))
    seen: list[list[int]] = []

    def label(batch, _round):
        return [1.0 if a > b else 0.0 for a, b in zip(
            [pool[p.a.episode].human_distance[p.a.start:p.a.stop + 1].min() for p in batch],
            [pool[p.b.episode].human_distance[p.b.start:p.b.stop + 1].min() for p in batch],
            strict=True)]

    state = run_rounds(pairs, pool, label, cfg, on_round=lambda s, new: seen.append(new))
    assert [len(n) for n in seen] == [4, 4, 4] and len(set(state.chosen)) == 12
    # Uniform shares round 1 (same seed) and then differs: the model steered rounds 2 and 3.
    uniform = run_rounds(pairs, pool, label, replace(cfg, select="uniform"))
    assert uniform.chosen[:4] == state.chosen[:4] and uniform.chosen != state.chosen
    # Resuming from round 1's state gives the same rounds 2 and 3.
    resumed = run_rounds(pairs, pool, label, cfg,
                         RoundState(state.chosen[:4], state.labels[:4], 1))
    assert resumed == state


class KilledError(Exception):
    pass


def _run(tmp: Path, cfg: job.ActiveQueryConfig, teacher: LabelConfig, **kw):
    return job.make_active_queries(paths.ENSEMBLE, cfg, tmp / "q", tmp / "pool", tmp / "labels",
                                   teacher, **kw)


def _asked(tmp: Path):
    qs = read_queries(tmp / "q")
    labels = read_labels(tmp / "labels")
    return [(p.a, p.b) for p in qs.pairs], labels.preferences, labels.version.manifest["round"]


@pytest.mark.slow
def test_active_job_resumes_after_a_kill_without_repeating_or_skipping(tmp_path, monkeypatch):
    cfg = job.ActiveQueryConfig(method="enq", scenes=6, active=ActiveConfig(
        queries=6, rounds=3, reward_ensemble=2, reward=RewardTrainConfig(steps=5)))
    teacher = LabelConfig("bpref-stoc", seed=1)  # stochastic: labels must not depend on resume
    _run(tmp_path / "whole", cfg, teacher)
    whole = _asked(tmp_path / "whole")
    assert len(version_names(tmp_path / "whole" / "q")) == 3 and whole[2] == 3

    # KilledError after round 2's queries were written, before its labels: resume labels round 2.
    real = job._write_round_labels

    def write_labels_then_die(labels_dir, qset, state, *args):
        if state.rounds_done == 2:
            raise KilledError
        return real(labels_dir, qset, state, *args)

    monkeypatch.setattr(job, "_write_round_labels", write_labels_then_die)
    with pytest.raises(KilledError):
        _run(tmp_path / "cut", cfg, teacher)
    monkeypatch.setattr(job, "_write_round_labels", real)
    assert len(version_names(tmp_path / "cut" / "q")) == 2
    assert len(version_names(tmp_path / "cut" / "labels")) == 1
    _run(tmp_path / "cut", cfg, teacher)
    assert _asked(tmp_path / "cut") == whole

    # KilledError after round 1 was complete (labels written): resume starts at round 2.
    def stop_after_round_one(message: str) -> None:
        if message.startswith("round 1/"):
            raise KilledError

    with pytest.raises(KilledError):
        _run(tmp_path / "cut1", cfg, teacher, progress=stop_after_round_one)
    _run(tmp_path / "cut1", cfg, teacher)
    assert _asked(tmp_path / "cut1") == whole
    assert len(version_names(tmp_path / "cut1" / "q")) == 3  # one version per round

    # Other settings into the same folders are refused, not interleaved.
    other = replace(cfg, active=replace(cfg.active, select="uniform"))
    with pytest.raises(InvalidInputError, match="another run"):
        _run(tmp_path / "whole", other, teacher)


@pytest.mark.slow
def test_a_person_answers_every_round_on_one_page(tmp_path):
    """The labelling page serves round after round (real HTTP): between rounds it says the
    model is training and the page polls; each round becomes one label version."""
    import json
    import queue
    import re
    import threading

    from test_label_server import _request

    cfg = job.ActiveQueryConfig(method="enq", scenes=6, active=ActiveConfig(
        queries=4, rounds=2, reward_ensemble=2, reward=RewardTrainConfig(steps=5)))
    urls: queue.Queue[str] = queue.Queue()
    errors: list[BaseException] = []

    def run() -> None:
        try:
            _run(tmp_path, cfg, LabelConfig("human"), on_ready=urls.put)
        except BaseException as exc:  # reported by the test below
            errors.append(exc)

    worker = threading.Thread(target=run, daemon=True)
    worker.start()
    port = int(urls.get(timeout=120).rsplit(":", 1)[1].strip("/"))
    token = re.search(r'const TOKEN = "([^"]+)"', _request(port, "GET", "/")[1]).group(1)
    headers = {"X-Enquery-Token": token}
    seen_rounds, waited = set(), False
    for _ in range(2000):
        status, text = _request(port, "GET", "/api/next", headers=headers)
        assert status == 200, text
        q = json.loads(text)
        if q["done"]:
            break
        if q.get("waiting"):
            waited = True
            assert "training the reward model" in q["message"]
            threading.Event().wait(0.2)
            continue
        seen_rounds.add(q["round"])
        body = json.dumps({"query_id": q["query_id"], "answer": "A"})
        status, text = _request(port, "POST", "/api/answer", body,
                                {**headers, "Content-Type": "application/json"})
        assert status == 200, text
    worker.join(timeout=120)
    assert not errors and not worker.is_alive()
    assert seen_rounds == {1, 2} and waited
    assert len(version_names(tmp_path / "labels")) == 2
    assert read_labels(tmp_path / "labels").preferences == {i: 1.0 for i in range(4)}

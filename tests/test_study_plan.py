"""The study's design and statistics without a server: the counterbalanced order, the
attention checks' flag rule (proved on many simulated participants), and Krippendorff's alpha
against the published worked example."""

import itertools

import numpy as np
import pytest

from enquery.errors import InvalidInputError
from enquery.study.agreement import bootstrap_alpha, krippendorff_alpha
from enquery.study.journal import Answer
from enquery.study.outcomes import outcome
from enquery.study.plan import Item, make_plan, williams_row


@pytest.mark.parametrize("n", [4, 6, 7])
def test_the_latin_square_is_balanced_for_position_and_carry_over(n):
    rows = [williams_row(n, r) for r in range(n if n % 2 == 0 else 2 * n)]
    for col in zip(*rows, strict=True):  # each query once at each position (per n rows)
        assert sorted(col) == sorted(list(range(n)) * (len(rows) // n))
    follows = {}
    for row in rows:
        for a, b in itertools.pairwise(row):
            follows[(a, b)] = follows.get((a, b), 0) + 1
    assert set(follows) == {(a, b) for a in range(n) for b in range(n) if a != b}
    assert len(set(follows.values())) == 1  # every ordered pair follows equally often


def test_a_plan_is_seeded_complete_and_its_checks_are_placed_as_documented():
    ids, checks = list(range(10, 30)), [0, 1, 2, 3]
    plans = make_plan(ids, checks, participants=4, repeats=3, obvious=3, seed=5)
    assert plans == make_plan(ids, checks, 4, 3, 3, 5)
    assert plans != make_plan(ids, checks, 4, 3, 3, 6)
    orders = set()
    for plan in plans:
        main = [(k, it) for k, it in enumerate(plan.items) if it.kind == "query"]
        assert sorted(it.query_id for _, it in main) == ids  # every query exactly once
        assert sum(it.swap for _, it in main) == len(ids) // 2  # sides balanced
        assert plan.items[0].kind == "query"  # the first pair is never a check
        repeats = [(k, it) for k, it in enumerate(plan.items) if it.kind == "repeat"]
        assert len(repeats) == 3
        for k, it in repeats:
            first = next(j for j, o in main if o.query_id == it.query_id)
            assert k > first and it.swap != plan.items[first].swap
        assert sum(it.kind == "obvious" for it in plan.items) == 3
        orders.add(tuple(it.query_id for _, it in main))
    assert len(orders) == 4  # every participant has their own order


def test_plans_refuse_more_checks_than_there_are_pairs():
    with pytest.raises(InvalidInputError, match="repeats"):
        make_plan([0, 1], [0], 1, repeats=3, obvious=0, seed=0)
    with pytest.raises(InvalidInputError, match="obvious"):
        make_plan([0, 1], [0], 1, repeats=0, obvious=2, seed=0)


def _answers(plan, choose):
    return {i: Answer(plan.participant, i, choose(it)) for i, it in enumerate(plan.items)}


def test_the_flag_rule_catches_random_answers_and_spares_attentive_ones():
    """Over 300 coin-flip participants the checks flag about 15 in 16 (the module doc's
    figure); a participant who holds any fixed preference and rejects the collision is never
    flagged."""
    plans = make_plan(list(range(12)), [0, 1, 2], 300, repeats=3, obvious=3, seed=1)
    rng = np.random.default_rng(0)
    flagged = [outcome(p, _answers(p, lambda it: "AB"[rng.integers(2)])).flagged for p in plans]
    assert 0.88 <= np.mean(flagged) <= 0.99
    likes = {q: rng.random() < 0.5 for q in range(12)}  # a fixed preference per query

    def attentive(it: Item) -> str:
        if it.kind == "obvious":
            return "B" if it.swap else "A"  # the clean arrival, wherever it is shown
        a_wins = likes[it.query_id] != it.swap
        return "A" if a_wins else "B"

    assert not any(outcome(p, _answers(p, attentive)).flagged for p in plans[:50])
    o = outcome(plans[0], _answers(plans[0], attentive))
    assert (o.obvious_correct, o.repeats_kept, o.repeats_total) == (3, 3, 3)
    assert {a.query_id: a.preference for a in o.answers} == {q: float(v) for q, v in likes.items()}


def test_krippendorffs_alpha_matches_the_published_worked_example():
    """Krippendorff (2011), 'Computing Krippendorff's alpha-reliability': 4 observers, 12 units,
    alpha = 0.743 (nominal) and 0.849 (interval)."""
    nan = np.nan
    data = np.array([[1, 2, 3, 3, 2, 1, 4, 1, 2, nan, nan, nan],
                     [1, 2, 3, 3, 2, 2, 4, 1, 2, 5, nan, 3],
                     [nan, 3, 3, 3, 2, 3, 4, 2, 2, 5, 1, nan],
                     [1, 2, 3, 3, 2, 4, 4, 1, 2, 5, 1, nan]])
    assert krippendorff_alpha(data, "nominal") == pytest.approx(0.743, abs=5e-4)
    assert krippendorff_alpha(data, "interval") == pytest.approx(0.849, abs=5e-4)


def test_alpha_tells_agreement_from_chance_with_its_interval():
    rng = np.random.default_rng(3)
    truth = rng.choice([0.0, 1.0], size=60)
    agree = np.stack([np.where(rng.random(60) < 0.1, 1 - truth, truth) for _ in range(3)])
    coins = rng.choice([0.0, 1.0], size=(3, 60))
    high = bootstrap_alpha(agree, np.random.default_rng(0), 300)
    chance = bootstrap_alpha(coins, np.random.default_rng(0), 300)
    assert high.low > 0.4 and high.low <= high.alpha <= high.high
    assert chance.low < 0 < chance.high or abs(chance.alpha) < 0.15
    assert high.low > chance.high

"""The teacher's check: a one-sided binomial test of the teacher's verdicts on fresh pairs."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest
from scipy.stats import binomtest

from enquery.align.teacher_check import check_with_teacher, one_sided_p
from enquery.errors import InvalidInputError


@dataclass(frozen=True)
class Path:  # what the check reads of a trajectory: its poses (identical ones are equal)
    poses: np.ndarray
    score: float


def _pairs(scores_a, scores_b):
    a = [Path(np.full((3, 3), i + 0.5), s) for i, s in enumerate(scores_a)]
    b = [Path(np.full((3, 3), float(i)), s) for i, s in enumerate(scores_b)]
    return a, b


def prefers_higher(x, y, rng):
    return 1.0 if x.score > y.score else 0.0 if x.score < y.score else 0.5


@pytest.mark.parametrize("wins", range(0, 21))
def test_the_p_value_is_the_binomial_tail_and_14_of_20_is_the_bar(wins):
    assert one_sided_p(wins, 20 - wins) == pytest.approx(
        binomtest(wins, 20, 0.5, alternative="greater").pvalue)
    a, b = _pairs([1.0] * wins + [0.0] * (20 - wins), [0.5] * 20)
    check = check_with_teacher(prefers_higher, a, b, 1004, 0.9, np.random.default_rng(0))
    assert (check.wins, check.losses) == (wins, 20 - wins)
    assert check.passed == (wins >= 14)  # P[X >= 14 | 20, 1/2] = 0.058, P[X >= 13] = 0.13


def test_equal_verdicts_and_abstentions_are_left_out_and_a_bad_answer_is_refused():
    a, b = _pairs([1.0] * 6 + [0.5] * 10, [0.5] * 16)
    b[0] = Path(a[0].poses, 0.5)  # the very same trajectory: equal whatever the teacher says
    check = check_with_teacher(prefers_higher, a, b, 1004, 0.9, np.random.default_rng(0))
    assert (check.wins, check.losses, check.equal) == (5, 0, 11)
    assert check.passed and check.win_rate == 1.0  # 5 of 5 decided: p = 1/32
    abstains = check_with_teacher(lambda x, y, rng: None, a, b, 1004, 0.9, np.random.default_rng(0))
    assert abstains.abstained == 15 and not abstains.passed and abstains.p_value == 1.0
    with pytest.raises(InvalidInputError, match=r"expected 1, 0, 0\.5 or None"):
        check_with_teacher(lambda x, y, rng: 2.0, a, b, 1004, 0.9, np.random.default_rng(0))
    with pytest.raises(InvalidInputError, match="same scenes"):
        check_with_teacher(prefers_higher, a, b[:3], 1004, 0.9, np.random.default_rng(0))

"""The linear feature reward's selection: single-feature candidates find the one feature the
labels depend on, and the permutation p-value stays calibrated with them in the selection."""

from __future__ import annotations

import numpy as np
import pytest

from enquery.reward.linear import fit_weights, select_and_test


def _design(seed: int, n: int = 15, k: int = 16) -> np.ndarray:
    # Columns on very different scales, as summed navigation features are.
    rng = np.random.default_rng(seed)
    return rng.normal(size=(n, k)) * np.geomspace(0.01, 100.0, k)


def test_single_feature_candidates_find_the_feature_the_labels_follow() -> None:
    found, dense_p, single_p = [], [], []
    for seed in range(4):
        D = _design(seed)
        y = (D[:, 5] > 0).astype(float)
        dense = select_and_test(D, y, permutations=50, rng=np.random.default_rng(seed))
        single = select_and_test(D, y, permutations=50, rng=np.random.default_rng(seed),
                                 singles=tuple(range(16)))
        assert dense.column is None and "column" not in dense.to_dict()
        tested = select_and_test(D, y, permutations=50, rng=np.random.default_rng(seed),
                                 singles=tuple(range(16)), choose_single=False)
        assert tested.column is None and tested.alpha == dense.alpha
        assert tested.p_value == single.p_value  # the same test; only the model differs
        found.append(single.column)
        dense_p.append(dense.p_value)
        single_p.append(single.p_value)
        w = fit_weights(D, y, single.alpha, single.column)
        assert w[5] > 0 and np.count_nonzero(w) == 1
    assert found == [5] * 4, found
    # One weight is learnt from 15 labels far more surely than sixteen.
    assert max(single_p) < 0.05 and np.mean(single_p) < np.mean(dense_p), (single_p, dense_p)


def test_a_probe_sharpens_the_test_and_never_becomes_the_model() -> None:
    """Labels that follow a statistic outside the features: with it as a probe the p-value
    drops, the model (all features, or one of them with "select") stays what it was."""
    for seed in range(3):
        D = _design(seed, k=4)
        probe = np.random.default_rng(seed + 50).normal(size=(15, 1))
        y = (probe[:, 0] > 0).astype(float)
        rng = np.random.default_rng
        plain = select_and_test(D, y, permutations=50, rng=rng(seed), singles=tuple(range(4)))
        probed = select_and_test(D, y, permutations=50, rng=rng(seed), singles=tuple(range(4)),
                                 probes=probe)
        assert probed.p_value < 0.05 < plain.p_value, (probed.p_value, plain.p_value)
        assert (probed.alpha, probed.column) == (plain.alpha, plain.column)
        assert probed.cv_log_likelihood == plain.cv_log_likelihood  # the model's own figure


def test_a_choosable_single_can_be_the_model_where_the_others_only_test() -> None:
    """choose_single False with column 2 choosable: labels on column 2 choose it (the best of
    all candidates), labels on column 3 keep the all-feature model (column 3 is not
    choosable, and column 2 is not the best), the p-value is the same test's either way."""
    for seed in range(3):
        D = _design(seed, k=4)
        rng = np.random.default_rng
        for column, expected in ((2, 2), (3, None)):
            y = (D[:, column] > 0).astype(float)
            kw = dict(permutations=50, singles=tuple(range(4)), choose_single=False)
            plain = select_and_test(D, y, rng=rng(seed), **kw)
            ev = select_and_test(D, y, rng=rng(seed), choosable=(2,), **kw)
            assert ev.column == expected and plain.column is None
            assert ev.p_value == plain.p_value
            if expected is None:
                assert (ev.alpha, ev.cv_log_likelihood) == (plain.alpha, plain.cv_log_likelihood)


@pytest.mark.slow
def test_the_p_value_stays_calibrated_with_single_feature_candidates() -> None:
    """Coin-flip labels: with the 17 feature sets in the selection (and in every permutation)
    p <= 0.2 happens about one time in five, not more."""
    p = [select_and_test(_design(seed), np.random.default_rng(seed + 100).integers(0, 2, 15)
                         .astype(float), permutations=20, rng=np.random.default_rng(seed),
                         singles=tuple(range(16))).p_value for seed in range(30)]
    passed = sum(v <= 0.2 for v in p)
    # With 20 permutations P[p <= 0.2] = 4/21 under the null; Binomial(30, 0.19): mean 5.7,
    # P[X >= 12] ~ 1 %, P[X <= 1] ~ 1 %.
    assert 1 < passed < 12, sorted(p)


def _loss(D: np.ndarray, y: np.ndarray, w: np.ndarray, alpha: float) -> float:
    # fit_weights' objective in the unscaled weights: the L2 term acts on w * scale_of(D).
    z = D @ w
    s = float(np.sqrt(np.mean(D ** 2)))
    return float(np.sum(np.logaddexp(0.0, z) - y * z) + 0.5 * alpha * np.sum((w * s) ** 2))


def test_the_weight_covariance_is_the_inverse_hessian_at_the_fit() -> None:
    from enquery.reward.linear import weight_covariance

    D = _design(3, k=4)
    y = (D[:, 1] + 0.3 * np.random.default_rng(0).normal(size=15) > 0).astype(float)
    alpha = 0.3
    w = fit_weights(D, y, alpha)
    eps = 1e-4 * np.maximum(np.abs(w), 1e-3)
    H = np.zeros((4, 4))
    for i in range(4):
        for j in range(4):
            e_i, e_j = np.eye(4)[i] * eps[i], np.eye(4)[j] * eps[j]
            H[i, j] = (_loss(D, y, w + e_i + e_j, alpha) - _loss(D, y, w + e_i - e_j, alpha)
                       - _loss(D, y, w - e_i + e_j, alpha) + _loss(D, y, w - e_i - e_j, alpha)
                       ) / (4 * eps[i] * eps[j])
    cov, expected = weight_covariance(D, y, alpha), np.linalg.inv(H)
    unit = np.sqrt(np.outer(np.diag(expected), np.diag(expected)))  # columns differ by 1e4
    np.testing.assert_allclose(cov / unit, expected / unit, atol=1e-3)
    single = weight_covariance(D, y, alpha, column=1)
    assert single[1, 1] > 0 and np.count_nonzero(single) == 1
    # More labels pin the weights down further.
    D2, y2 = np.concatenate([D] * 4), np.concatenate([y] * 4)
    assert np.trace(weight_covariance(D2, y2, alpha)) < np.trace(weight_covariance(D, y, alpha))

"""Label-free query design (enquery.active.design)."""

from __future__ import annotations

import numpy as np
import pytest

from enquery.active.design import d_optimal, scaled_differences
from enquery.errors import InvalidInputError


def test_d_optimal_spans_the_directions_a_uniform_draw_leaves_out() -> None:
    rng = np.random.default_rng(0)
    # 40 candidates whose two features move together, 4 that separate them.
    along = rng.normal(size=(40, 1)) * np.array([[1.0, 1.0]]) + 0.01 * rng.normal(size=(40, 2))
    across = np.array([[1.0, -1.0], [-1.0, 1.0], [2.0, -2.0], [-2.0, 2.0]])
    d = np.vstack([along, across])
    chosen = d_optimal(d, 4, first=0)
    assert len(set(chosen)) == 4 and chosen[0] == 0
    assert sum(i >= 40 for i in chosen) >= 2  # most of the batch separates the features
    z = scaled_differences(d)
    info = np.linalg.slogdet(np.eye(2) + z[chosen].T @ z[chosen])[1]
    uniform = [np.linalg.slogdet(np.eye(2) + z[s].T @ z[s])[1]
               for s in (rng.choice(44, 4, replace=False) for _ in range(200))]
    assert info >= np.quantile(uniform, 0.95)


def test_d_optimal_is_a_function_of_its_input() -> None:
    d = np.random.default_rng(1).normal(size=(30, 5))
    assert d_optimal(d, 10, first=3) == d_optimal(d.copy(), 10, first=3)
    assert d_optimal(d, 30)[-1] in range(30) and sorted(d_optimal(d, 30)) == list(range(30))
    with pytest.raises(InvalidInputError, match="design of 31 of 30"):
        d_optimal(d, 31)


def test_the_panels_draw_keeps_its_uniform_subsets_and_designs_among_candidates() -> None:
    from enquery import paths
    from enquery.experiments.panel_config import QUERIES, PanelConfig
    from enquery.experiments.preference_panel import draw, label_pairs

    pairs = label_pairs(paths.DATASETS / QUERIES["EnQ"], "oracle", 0)[:60]
    cfg = PanelConfig()

    def rng() -> np.random.Generator:
        return np.random.default_rng([0, 1, 15, 0])

    # "uniform" is the draw the recorded cells used.
    assert draw(pairs, cfg, rng()) == sorted(int(i) for i in rng().choice(60, 15, replace=False))
    designed = PanelConfig(design="d-optimal", design_candidates=30)
    chosen = draw(pairs, designed, rng())
    assert chosen == draw(pairs, designed, rng()) and len(set(chosen)) == 15
    assert set(chosen) <= {int(i) for i in rng().choice(60, 30, replace=False)}
    with pytest.raises(InvalidInputError, match="design_candidates"):
        PanelConfig(design="d-optimal", design_candidates=10)

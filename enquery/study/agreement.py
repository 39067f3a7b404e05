"""Agreement between raters: Krippendorff's alpha (any number of raters, missing answers
allowed) with a bootstrap interval over the rated units, and pairwise percent agreement.

Preferences are 1 (A), 0.5 (equal) and 0 (B): the interval metric counts "equal" against "A"
as half a disagreement; the nominal metric counts every difference alike.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

METRICS = ("interval", "nominal")


def krippendorff_alpha(ratings: np.ndarray, metric: str = "interval") -> float:
    """Alpha of a (raters, units) array with NaN for a missing rating; NaN when fewer than two
    units have two ratings or every pairable value is the same (no expected disagreement)."""
    if metric not in METRICS:
        raise ValueError(f"metric must be one of {METRICS}, got {metric!r}")
    r = np.asarray(ratings, dtype=float)
    units = [col[~np.isnan(col)] for col in r.T]
    units = [u for u in units if len(u) >= 2]
    if not units:
        return float("nan")
    values = np.concatenate(units)
    n = len(values)

    def delta(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        d = x[:, None] - y[None, :]
        return d * d if metric == "interval" else (d != 0).astype(float)

    observed = sum(delta(u, u).sum() / (len(u) - 1) for u in units) / n
    expected = delta(values, values).sum() / (n * (n - 1))
    if expected == 0:
        return float("nan")
    return float(1.0 - observed / expected)


@dataclass(frozen=True)
class AlphaEstimate:
    """Alpha with its percentile bootstrap interval over units."""
    alpha: float
    low: float
    high: float
    units: int
    raters: int
    resamples: int


def bootstrap_alpha(ratings: np.ndarray, rng: np.random.Generator, resamples: int = 1000,
                    metric: str = "interval", level: float = 0.95) -> AlphaEstimate:
    """Alpha and a ``level`` interval from ``resamples`` draws of the units with replacement
    (draws where alpha is undefined are left out)."""
    r = np.asarray(ratings, dtype=float)
    alpha = krippendorff_alpha(r, metric)
    draws = []
    for _ in range(resamples):
        a = krippendorff_alpha(r[:, rng.integers(0, r.shape[1], r.shape[1])], metric)
        if not np.isnan(a):
            draws.append(a)
    tail = (1 - level) / 2
    low, high = (np.quantile(draws, [tail, 1 - tail]) if draws else (np.nan, np.nan))
    return AlphaEstimate(alpha, float(low), float(high), r.shape[1], r.shape[0], len(draws))


def percent_agreement(x: np.ndarray, y: np.ndarray) -> float:
    """The share of units both rated where the two ratings are equal (NaN: none shared)."""
    both = ~(np.isnan(x) | np.isnan(y))
    return float(np.mean(x[both] == y[both])) if both.any() else float("nan")

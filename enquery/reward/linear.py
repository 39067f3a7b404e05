"""A linear Bradley-Terry reward over navigation features, its L2 strength chosen by
leave-one-out cross-validation on the labels, and the labels' evidence of a preference.

With R(s, a) = w . phi(s, a) a trajectory's return is w . Phi (Phi the summed features), so
P[A > B] = sigmoid(w . (Phi_A - Phi_B)): L2-regularised logistic regression on the pairs'
feature differences, solved exactly by Newton's method (convex, deterministic, no seed). All
fits of a call (every L2 strength x every left-out pair x every label permutation) run as one
batch of small Newton problems.

**Evidence.** A person's labels are the only ground truth there is. The criterion is the
leave-one-out (20-fold beyond 20 pairs) log-likelihood of the labels, maximised over the L2
grid; its p-value is the share of random permutations of the labels among the pairs that reach
it (the whole selection repeated on each permutation; ties count as reached, so the test is
conservative). The alignment uses the learned reward only when p is small
(``AlignConfig.evidence_gate``).

**Single-feature candidates** (``singles``): besides the model over all features, every model
on one feature alone competes in the same cross-validated selection. Many preferences people
state are about one quantity (the distance kept from the human, the side it is passed on, the
turning), and a one-weight model is learnt from far fewer labels than a sixteen-weight one; the
permutation test repeats the whole selection, candidates included, so its p-value stays exact.
With ``choose_single`` False they enter the test only, except that a ``choosable`` one that
the labels single out (the best of all candidates) is the model.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np

from enquery.configs.reward import L2_GRID


@dataclass(frozen=True)
class Evidence:
    """What the labels support: the chosen L2 strength, its leave-one-out figures and the
    permutation p-value of the whole selection."""

    alpha: float
    pairs: int
    cv_log_likelihood: float  # mean per pair, nats
    cv_gain: float  # cv_log_likelihood - log(0.5): > 0 predicts held-out labels better than chance
    cv_accuracy: float | None  # on strict (0/1) labels; None when there are none
    p_value: float
    permutations: int
    column: int | None = None  # the single feature chosen; None: all features

    def to_dict(self) -> dict[str, float | int | None]:
        """The evidence as a JSON-able dict (``column`` only when one feature was chosen)."""
        out = asdict(self)
        if self.column is None:
            del out["column"]
        return out


def _sigmoid(z: np.ndarray) -> np.ndarray:
    return np.asarray(0.5 * (1.0 + np.tanh(0.5 * z)))


def fit_batch(D: np.ndarray, Y: np.ndarray, M: np.ndarray, alphas: np.ndarray,
              iterations: int = 40) -> np.ndarray:
    """Newton fits of B problems at once. D (n, K) differences, Y (B, n) labels, M (B, n) pair
    weights (0 leaves a pair out), alphas (B,) L2 strengths; returns W (B, K) minimising
    sum_i M_i [softplus(z_i) - Y_i z_i] + alpha/2 |w|^2, z = D w."""
    B, K = Y.shape[0], D.shape[1]
    W = np.zeros((B, K))
    eye = np.eye(K)
    for _ in range(iterations):
        Z = W @ D.T
        P = _sigmoid(Z)
        grad = ((P - Y) * M) @ D + alphas[:, None] * W
        H = np.einsum("bn,nk,nl->bkl", M * P * (1.0 - P), D, D) + alphas[:, None, None] * eye
        step = np.linalg.solve(H, grad[..., None])[..., 0]
        W -= step
        if float(np.abs(step).max()) < 1e-10:
            break
    return W


def _log_likelihood(z: np.ndarray, y: np.ndarray) -> np.ndarray:
    # y log sigmoid(z) + (1 - y) log sigmoid(-z), stably.
    return np.asarray(-(y * np.logaddexp(0.0, -z) + (1.0 - y) * np.logaddexp(0.0, z)))


def cv_scores(D: np.ndarray, Y: np.ndarray, alphas: Sequence[float], folds: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray]:
    """Cross-validated predictions for every label vector in Y (P, n) and L2 strength, pair j
    predicted by the fit without its fold ``folds[j]``: returns the held-out logits (P, A, n)
    and the mean held-out log-likelihood (P, A)."""
    P_ = Y.shape[0]
    A = len(alphas)
    F = int(folds.max()) + 1
    # Batch index (p, a, f): label vector p, strength a, fold f left out.
    Yb = np.repeat(Y, A * F, axis=0)
    Mb = np.tile((folds[None, :] != np.arange(F)[:, None]).astype(np.float64), (P_ * A, 1))
    ab = np.tile(np.repeat(np.asarray(alphas, dtype=np.float64), F), P_)
    W = fit_batch(D, Yb, Mb, ab).reshape(P_, A, F, -1)
    logits = np.einsum("pank,nk->pan", W[:, :, folds, :], D)
    ll = _log_likelihood(logits, Y[:, None, :]).mean(axis=2)
    return logits, ll


def fold_ids(n: int, rng: np.random.Generator, max_folds: int = 20) -> np.ndarray:
    """Leave-one-out up to ``max_folds`` pairs, else ``max_folds`` folds of a seeded shuffle."""
    if n <= max_folds:
        return np.arange(n)
    return np.asarray(rng.permutation(n) % max_folds)


def _candidate_scores(Ds: np.ndarray, Y: np.ndarray, alphas: Sequence[float], folds: np.ndarray,
                      singles: Sequence[int], probes: np.ndarray | None = None
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Held-out logits (P, C, n) and log-likelihoods (P, C) of every candidate: all features at
    each L2 strength, then each column of ``singles`` alone, then each column of ``probes``
    alone, scaled to unit RMS, at each."""
    logits, ll = cv_scores(Ds, Y, alphas, folds)
    columns = [Ds[:, k:k + 1] for k in singles]
    if probes is not None:
        columns += [probes[:, k:k + 1] for k in range(probes.shape[1])]
    if not columns:
        return logits, ll
    parts_z, parts_ll = [logits], [ll]
    for col in columns:
        z, l_ = cv_scores(col / scale_of(col), Y, alphas, folds)
        parts_z.append(z)
        parts_ll.append(l_)
    return np.concatenate(parts_z, axis=1), np.concatenate(parts_ll, axis=1)


def scale_of(D: np.ndarray) -> float:
    """The RMS of a design matrix's entries (1 when they are all zero): one scale for all."""
    rms = float(np.sqrt(np.mean(D ** 2))) if D.size else 0.0
    return rms if rms > 1e-12 else 1.0


def select_and_test(D: np.ndarray, y: np.ndarray, alphas: Sequence[float] = L2_GRID,
                    permutations: int = 200, rng: np.random.Generator | None = None,
                    chunk: int = 50, singles: Sequence[int] = (), choose_single: bool = True,
                    probes: np.ndarray | None = None, choosable: Sequence[int] = ()) -> Evidence:
    """Choose the L2 strength (and with ``singles`` the feature set: all, or one of those
    columns) by leave-one-out log-likelihood and test the labels against ``permutations``
    random permutations of them (the selection repeated on each). With ``choose_single``
    False the single-feature models enter the test only: the model is the best all-feature
    one, unless the best of all is a ``choosable`` column of ``singles``; the p-value is that of
    the best candidate. ``probes`` (n, E): differences of statistics that are not reward
    features; each enters the test alone, never the model."""
    n = len(y)
    if n < 3:  # too few pairs to hold one out and still learn
        return Evidence(float(max(alphas)), n, float(np.log(0.5)), 0.0, None, 1.0, 0)
    rng = rng or np.random.default_rng(0)
    Ds = D / scale_of(D)
    folds = fold_ids(n, rng)
    # Many pairs are strong evidence by themselves; fewer permutations bound the work.
    permutations = min(permutations, max(50, (200 * 15) // n)) if permutations else 0
    logits, ll = _candidate_scores(Ds, y[None, :], alphas, folds, singles, probes)
    A = len(alphas)
    models = A * (1 + len(singles))  # the candidates that can be the model: not the probes
    # Ties: the first feature set (all features first), and within it the stronger L2.
    top = np.flatnonzero(ll[0, :models] >= ll[0, :models].max() - 1e-12)
    best = int(top[top // A == top[0] // A][-1])
    if not choose_single and (best < A or singles[best // A - 1] not in choosable):
        best = int(np.flatnonzero(ll[0, :A] >= ll[0, :A].max() - 1e-12)[-1])
    strict = (y == 0.0) | (y == 1.0)
    accuracy = (float(np.mean((logits[0, best, strict] > 0) == (y[strict] == 1.0)))
                if strict.any() else None)
    observed = float(ll[0].max())
    null: list[np.ndarray] = []
    for lo in range(0, permutations, chunk):
        Yp = np.stack([rng.permutation(y) for _ in range(min(chunk, permutations - lo))])
        null.append(_candidate_scores(Ds, Yp, alphas, folds, singles, probes)[1].max(axis=1))
    reached = int(np.sum(np.concatenate(null) >= observed - 1e-12)) if null else 0
    p = (1 + reached) / (1 + permutations)
    chosen = float(ll[0, best])
    return Evidence(float(alphas[best % A]), n, chosen, chosen - float(np.log(0.5)),
                    accuracy, float(p), permutations,
                    None if best < A else int(singles[best // A - 1]))


def fit_weights(D: np.ndarray, y: np.ndarray, alpha: float, column: int | None = None
                ) -> np.ndarray:
    """The weights on all pairs at L2 strength ``alpha`` (on the unit-RMS scaled differences),
    returned for the unscaled differences; with ``column`` a model on that feature alone (the
    other weights 0), scaled as in the selection."""
    s = scale_of(D)
    if column is None:
        W = fit_batch(D / s, y[None, :], np.ones((1, len(y))), np.array([alpha]))
        return np.asarray(W[0] / s)
    col = D[:, column:column + 1] / s
    c = scale_of(col)
    w = np.zeros(D.shape[1])
    w[column] = fit_batch(col / c, y[None, :], np.ones((1, len(y))), np.array([alpha]))[0, 0] / (s * c)
    return w


def weight_covariance(D: np.ndarray, y: np.ndarray, alpha: float, column: int | None = None
                      ) -> np.ndarray:
    """The Laplace posterior covariance of :func:`fit_weights`'s weights (same units): the
    inverse Hessian of the L2-regularised log-loss at the fit. With ``column`` only that
    weight varies (the others are fixed at 0)."""
    K = D.shape[1]
    w = fit_weights(D, y, alpha, column)
    p = _sigmoid(D @ w)
    s = scale_of(D)
    scale = s if column is None else s * scale_of(D[:, column:column + 1] / s)
    keep = np.arange(K) if column is None else np.array([column])
    # In the scaled coordinates of the fit (W = w * scale) the L2 term is alpha |W|^2 / 2.
    Ds = D[:, keep] / scale
    H = (Ds * (p * (1.0 - p))[:, None]).T @ Ds + alpha * np.eye(len(keep))
    cov = np.zeros((K, K))
    cov[np.ix_(keep, keep)] = np.linalg.inv(H) / scale ** 2
    return cov

"""Label-free query design: which of many candidate pairs to label, chosen before any label.

A linear Bradley-Terry reward over the navigation features compares two trajectories by
w . (Phi_A - Phi_B), Phi the summed features. At w = 0 every label carries Fisher information
1/4 d d^T about w, d = Phi_A - Phi_B, so a batch whose differences span many directions pins
more of w down than one whose features move together (along the ensemble's trajectories of one
scene the shorter path is usually also the closer pass). :func:`d_optimal` picks greedily the
batch of largest log det(I + sum z z^T), each feature scaled to unit std over the candidates.
"""

from __future__ import annotations

import numpy as np

from enquery.configs.active import DESIGNS  # noqa: F401
from enquery.errors import InvalidInputError


def scaled_differences(differences: np.ndarray) -> np.ndarray:
    """Each column of (n, K) feature differences divided by its std over the n candidates
    (constant columns kept as they are)."""
    d = np.asarray(differences, dtype=np.float64)
    std = d.std(axis=0)
    return d / np.where(std > 1e-12, std, 1.0)


def d_optimal(differences: np.ndarray, count: int, first: int = 0) -> list[int]:
    """``count`` row indices of ``differences`` (n, K), starting from row ``first``, each next
    one the row of largest z^T A^-1 z (A = I + the chosen rows' z z^T, z scaled by
    :func:`scaled_differences`): greedy D-optimal design. Ties go to the lower index."""
    z = scaled_differences(differences)
    n = len(z)
    if not 1 <= count <= n or not 0 <= first < n:
        raise InvalidInputError(f"a design of {count} of {n} candidates from row {first}")
    chosen = [first]
    A = np.eye(z.shape[1]) + np.outer(z[first], z[first])
    taken = np.zeros(n, dtype=bool)
    taken[first] = True
    for _ in range(count - 1):
        gain = np.einsum("nk,kl,nl->n", z, np.linalg.inv(A), z)
        gain[taken] = -np.inf
        k = int(np.argmax(gain))
        chosen.append(k)
        taken[k] = True
        A += np.outer(z[k], z[k])
    return chosen

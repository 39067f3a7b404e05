"""Label-free query design against uniform draws, without alignment: which 15 of the published
EnQ pairs to label. For every repeat, 50 candidate pairs are drawn at random; ``uniform`` labels
15 of them at random (the panel's draw), ``d-optimal`` the 15 a greedy D-optimal design picks
(max log det(I + sum z z^T) over the pairs' summed-feature differences, each feature scaled to
unit std over the 200 pairs), ``d-optimal-all`` the design over all 200. The default reward
recipe is fitted on the 15 labels; reported: its accuracy on the other 185 pairs (strict labels)
and how often its labels pass the evidence gate (p <= 0.2).

    python cards/experiments/preference_panel/query_design_check.py [REPEATS] [TEACHERS]
"""

import sys

import numpy as np

from enquery import paths
from enquery.experiments.panel_config import CONTROL, PANEL, QUERIES
from enquery.experiments.preference_panel import label_pairs
from enquery.reward.model import RewardNet, RewardNetConfig
from enquery.reward.train import RewardTrainConfig, train_reward_model

CANDIDATES, QUERIES_PER_DRAW, GATE = 50, 15, 0.2


def d_optimal(Z: np.ndarray, candidates: np.ndarray, first: int, count: int) -> list[int]:
    """Greedy D-optimal choice of ``count`` rows of Z among ``candidates``, from ``first``."""
    chosen = [first]
    A = np.eye(Z.shape[1]) + np.outer(Z[first], Z[first])
    for _ in range(count - 1):
        gain = np.einsum("nk,kl,nl->n", Z[candidates], np.linalg.inv(A), Z[candidates])
        gain[np.isin(candidates, chosen)] = -1.0
        k = int(candidates[int(np.argmax(gain))])
        chosen.append(k)
        A += np.outer(Z[k], Z[k])
    return chosen


def main() -> None:
    repeats = int(sys.argv[1]) if len(sys.argv) > 1 else 12
    teachers = sys.argv[2].split(",") if len(sys.argv) > 2 else [CONTROL, *PANEL]
    net = RewardNet(RewardNetConfig(inputs="features"))
    for teacher in teachers:
        pairs = label_pairs(paths.DATASETS / QUERIES["EnQ"], teacher, 0)
        D = np.stack([net.feature_sum(a) - net.feature_sum(b) for a, b, _ in pairs])
        y = np.array([float(p[2]) for p in pairs])
        std = D.std(axis=0)
        Z = D / np.where(std > 1e-9, std, 1.0)
        line = [teacher]
        for rule in ("uniform", "d-optimal", "d-optimal-all"):
            accuracy, passed = [], []
            for r in range(repeats):
                rng = np.random.default_rng([r, 77])
                candidates = (np.arange(len(pairs)) if rule == "d-optimal-all"
                              else rng.choice(len(pairs), CANDIDATES, replace=False))
                first = int(rng.integers(len(pairs))) if rule == "d-optimal-all" else int(candidates[0])
                chosen = (list(candidates[:QUERIES_PER_DRAW]) if rule == "uniform"
                          else d_optimal(Z, candidates, first, QUERIES_PER_DRAW))
                model = train_reward_model([pairs[i] for i in sorted(chosen)],
                                           RewardTrainConfig(seed=r))[0]
                head = model.nets[0]
                w = head.linear.weight.detach().double().numpy()[0] / head.feature_scale.double().numpy()
                held = np.setdiff1d(np.arange(len(pairs)), chosen)
                strict = (y[held] == 0.0) | (y[held] == 1.0)
                hit = ((D[held] @ w > 0) == (y[held] == 1.0))[strict]
                accuracy.append(float(hit.mean()) if hit.size else float("nan"))
                passed.append(model.meta["evidence"]["p_value"] <= GATE)
            line.append(f"{rule} {np.mean(accuracy):.3f} ± {np.std(accuracy):.3f} "
                        f"(gate {np.mean(passed):.2f})")
        print(" | ".join(line), flush=True)


if __name__ == "__main__":
    main()

"""A reward model per participant and a pooled one: held-out accuracy by leave-pairs-out
cross-validation, the evidence test of the model on every pair, and the saved model."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from enquery.checkpoints.card import ModelCard, render_card
from enquery.checkpoints.folder import check_target
from enquery.datasets.versions import Version
from enquery.queries.dataset import read_labels
from enquery.reward.model import REWARD_KIND
from enquery.reward.train import RewardTrainConfig, evaluate, train_reward_model

FOLDS = 5


@dataclass(frozen=True)
class ModelResult:
    """One participant's (or the pool's) reward model: cross-validated accuracy over its
    labels, the evidence test's p-value on all of them, and where it was saved."""
    who: str
    pairs: int
    cv_accuracy: float | None  # None: fewer than 2 pairs
    evidence_p: float | None
    folder: str


def cross_validated_accuracy(pairs: list, cfg: RewardTrainConfig, folds: int,
                             rng: np.random.Generator) -> float | None:
    """Leave-pairs-out accuracy: ``folds`` seeded folds, each held out once (equal labels count
    half); the fold models skip the evidence test (it does not change the fit)."""
    if len(pairs) < 2:
        return None
    k = min(folds, len(pairs))
    fold = rng.permutation(len(pairs)) % k
    quick = replace(cfg, permutations=0)
    right = 0.0
    for f in range(k):
        train = [p for p, g in zip(pairs, fold, strict=True) if g != f]
        test = [p for p, g in zip(pairs, fold, strict=True) if g == f]
        model, _ = train_reward_model(train, quick)
        right += evaluate(model, test)["accuracy"] * len(test)
    return right / len(pairs)


def train_study_model(who: str, labels: Version, out: Path, cfg: RewardTrainConfig,
                      folds: int, seed: int, command: str = "") -> ModelResult:
    """Cross-validate, then fit on every label of ``labels`` and save to ``out`` (replacing an
    earlier study model there)."""
    check_target(out, REWARD_KIND, overwrite=True)
    prefs = read_labels(labels.root, labels.name)
    pairs = prefs.pairs()
    accuracy = cross_validated_accuracy(pairs, cfg, folds, np.random.default_rng([seed, 0xCF]))
    source = {"dataset": str(labels.root.name), "version": labels.name,
              "content_hash": labels.content_hash}
    model, _ = train_reward_model(pairs, cfg, meta={"trained_on": source, "participant": who})
    model.meta.update(test_accuracy=accuracy, test_pairs=len(pairs),
                      test="leave-pairs-out cross-validation")
    evidence = model.meta.get("evidence")
    p = evidence.get("p_value") if isinstance(evidence, dict) else None
    card = render_card(ModelCard(
        title=f"Reward model of study participant {who}", library="enquery",
        summary=(f"A Bradley-Terry reward model R_hat(s, a) fitted on every label of "
                 f"`{labels.root.name}@{labels.name}` ({len(pairs)} pairs, participant "
                 f"`{who}`). Accuracy on held-out labels, {min(folds, len(pairs))}-fold "
                 f"leave-pairs-out: "
                 + ("-" if accuracy is None else f"{accuracy:.2f}")
                 + (". The evidence test's permutation p = "
                    + ("-" if p is None else f"{p:.3f}") + ".")),
        tags=["reward-model", "bradley-terry", "preference-study"],
        datasets=[f"{labels.root.name}@{labels.name}"], lineage={"trained_on": source,
                                                                 "participant": who},
        metrics={} if accuracy is None else {"cv_accuracy": accuracy},
        metrics_dataset=f"{labels.root.name} (leave-pairs-out)", command=command,
        hyperparameters=asdict(cfg)))
    model.save(out, card)
    return ModelResult(who, len(pairs), accuracy,
                       None if p is None or (isinstance(p, float) and math.isnan(p)) else float(p),
                       str(out))

"""The study's analysis: agreement between participants, attention checks, response times,
a reward model per participant and pooled, and which panel teacher each participant agrees
with most. :mod:`enquery.study.report` renders it."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from enquery.reward.train import RewardTrainConfig
from enquery.study.agreement import AlphaEstimate, bootstrap_alpha, percent_agreement
from enquery.study.export import POOLED, Export, label_dir
from enquery.study.models import FOLDS, ModelResult, train_study_model
from enquery.study.outcomes import Outcome
from enquery.study.store import Study
from enquery.teachers.simulated import PANEL, make_teacher


@dataclass(frozen=True)
class StudyAnalysis:
    """What the report shows (every figure from the study's own data)."""
    participants: list[str]
    outcomes: dict[str, Outcome]
    ratings: np.ndarray  # (participants, queries) preference of A, NaN = none
    query_ids: list[int]
    alpha_kept: AlphaEstimate | None  # the participants the checks did not flag
    alpha_all: AlphaEstimate | None
    pairwise: np.ndarray  # (participants, participants) percent agreement
    teachers: list[str]
    teacher_agreement: np.ndarray  # (participants, teachers)
    models: dict[str, ModelResult] = field(default_factory=dict)

    def best_teacher(self, participant: str) -> tuple[str, float]:
        """The panel teacher whose labels agree most with the participant's (ties: the first
        in the panel's order)."""
        row = self.teacher_agreement[self.participants.index(participant)]
        if np.all(np.isnan(row)):
            return "-", float("nan")
        k = int(np.nanargmax(row))
        return self.teachers[k], float(row[k])

    def to_dict(self) -> dict[str, Any]:
        """The figures as JSON (``report.json``)."""
        def est(a: AlphaEstimate | None) -> dict[str, Any] | None:
            return None if a is None else {**a.__dict__}

        return {
            "participants": {p: {**o.checks(), "skipped": o.skipped, "unanswered": o.unanswered,
                                 "median_response_ms": (float(np.median(o.response_ms))
                                                        if o.response_ms else None),
                                 "best_teacher": self.best_teacher(p)[0],
                                 "best_teacher_agreement": _num(self.best_teacher(p)[1])}
                             for p, o in self.outcomes.items()},
            "alpha_interval_not_flagged": est(self.alpha_kept),
            "alpha_interval_all": est(self.alpha_all),
            "pairwise_agreement": {p: {q: _num(self.pairwise[i, j])
                                       for j, q in enumerate(self.participants)}
                                   for i, p in enumerate(self.participants)},
            "teacher_agreement": {p: {t: _num(self.teacher_agreement[i, k])
                                      for k, t in enumerate(self.teachers)}
                                  for i, p in enumerate(self.participants)},
            "reward_models": {w: m.__dict__ for w, m in self.models.items()},
        }


def _num(x: float) -> float | None:
    return None if np.isnan(x) else round(float(x), 4)


def teacher_labels(study: Study, teachers: list[str], seed: int) -> np.ndarray:
    """(teachers, queries): each teacher's preference for every study query (NaN: skipped)."""
    pairs = study.queries.pairs
    out = np.full((len(teachers), len(pairs)), np.nan)
    for k, name in enumerate(teachers):
        teacher, rng = make_teacher(name), np.random.default_rng([seed, k])
        for j, p in enumerate(pairs):
            pref = teacher(study.queries.segment(p.a), study.queries.segment(p.b), rng)
            out[k, j] = np.nan if pref is None else pref
    return out


def _alpha(ratings: np.ndarray, rng: np.random.Generator, resamples: int) -> AlphaEstimate | None:
    if ratings.shape[0] < 2:
        return None
    return bootstrap_alpha(ratings, rng, resamples)


def analyse(study: Study, exported: Export, seed: int = 0, resamples: int = 1000,
            teachers: tuple[str, ...] = PANEL, reward: RewardTrainConfig | None = None,
            folds: int = FOLDS, command: str = "", models: bool = True) -> StudyAnalysis:
    """Every figure of the report; with ``models``, the reward models (saved under
    ``STUDY/models/reward_<id>`` and ``reward_pooled``)."""
    participants = list(study.plans)
    ids = [p.query_id for p in study.queries.pairs]
    column = {q: j for j, q in enumerate(ids)}
    ratings = np.full((len(participants), len(ids)), np.nan)
    for i, p in enumerate(participants):
        for a in exported.outcomes[p].answers:
            ratings[i, column[a.query_id]] = a.preference
    kept = [i for i, p in enumerate(participants) if not exported.outcomes[p].flagged]
    rng = np.random.default_rng([seed, 0xA1])
    n = len(participants)
    pairwise = np.array([[percent_agreement(ratings[i], ratings[j]) for j in range(n)]
                         for i in range(n)])
    theirs = teacher_labels(study, list(teachers), seed)
    by_teacher = np.array([[percent_agreement(ratings[i], theirs[k]) for k in range(len(teachers))]
                           for i in range(n)])
    results: dict[str, ModelResult] = {}
    if models:
        cfg = reward or RewardTrainConfig()
        for who, version in [*exported.labels.items(), (POOLED, exported.pooled)]:
            if version is not None:
                results[who] = train_study_model(
                    who, version, study.root / "models" / f"reward_{who}", cfg, folds, seed,
                    command)
    return StudyAnalysis(participants, exported.outcomes, ratings, ids,
                         _alpha(ratings[kept], rng, resamples), _alpha(ratings, rng, resamples),
                         pairwise, list(teachers), by_teacher, results)


def model_dir(study: Study, who: str) -> Path:
    """Where a participant's (or the pool's) reward model is saved."""
    return study.root / "models" / f"reward_{who}"


__all__ = ["StudyAnalysis", "analyse", "label_dir", "model_dir", "teacher_labels"]

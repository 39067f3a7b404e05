"""Alignment per person: pi_raw aligned to each participant's reward model, to the pooled one
and to the random-label control (the study queries labelled by a fair coin), all with the
unified recipe (``AlignJob``'s defaults) and its safety rule, stacked in one run. Each policy
goes to ``STUDY/policies/aligned_<id>``; its card names the participant and the label dataset
version. Participants flagged by the attention checks are aligned too (their rows say so), so
that a reader sees what their labels would have done."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from enquery import paths
from enquery.datasets.versions import Version
from enquery.evaluate.preference import Judge
from enquery.jobs.align import AlignJob, AlignResult, align_with_models
from enquery.queries.dataset import write_labels
from enquery.reward.model import RewardModel
from enquery.reward.train import RewardTrainConfig
from enquery.study.analysis import model_dir
from enquery.study.export import POOLED, Export, label_dir
from enquery.study.models import train_study_model
from enquery.study.store import Study
from enquery.teachers.simulated import make_teacher

CONTROL = "control"  # the study queries with coin-flip labels


def policy_dir(study: Study, who: str) -> Path:
    """Where the policy aligned to ``who``'s labels goes."""
    return study.root / "policies" / f"aligned_{who}"


def align_study(study: Study, exported: Export, job: AlignJob | None = None,
                reward: RewardTrainConfig | None = None, seed: int = 0, command: str = "",
                judges: Mapping[str, Judge] | None = None, progress: bool = True,
                policy: Path | None = None, buffer: str | Path | None = None
                ) -> dict[str, AlignResult]:
    """Align pi_raw to every participant with labels, the pool and the control (see the module
    doc); a participant's reward model from ``study report`` is used when it is there and
    trained on the current labels, else trained now."""
    job = job or AlignJob()
    cfg = reward or RewardTrainConfig()
    control = control_labels(study, seed, command)
    sources = {**{p: v for p, v in exported.labels.items() if v is not None},
               **({POOLED: exported.pooled} if exported.pooled is not None else {}),
               CONTROL: control}
    models: list[tuple[str, RewardModel, str]] = []
    for who, version in sources.items():
        folder = model_dir(study, who)
        model = _current(folder, version.content_hash)
        if model is None:
            train_study_model(who, version, folder, cfg, 5, seed, command)
            model = RewardModel.load(folder)
        models.append((who, model, paths.shown(folder)))
    outs = [policy_dir(study, who) for who in sources]
    results = align_with_models(policy or paths.RAW_POLICY, buffer or paths.RAW_BUFFER_DATASET,
                                models, outs, job.align, job.evaluation, command, progress,
                                judges=judges)
    return {r.name: r for r in results}


def control_labels(study: Study, seed: int, command: str = "") -> Version:
    """The study queries (the version the study serves) labelled by a fair coin."""
    import numpy as np

    coin, rng = make_teacher("random"), np.random.default_rng([seed, 0xC0])
    q = study.queries
    labels = {p.query_id: coin(q.segment(p.a), q.segment(p.b), rng) for p in q.pairs}
    return write_labels(label_dir(study, CONTROL), q, {k: float(v) for k, v in labels.items()
                                                      if v is not None},
                        teacher="random", command=command, metadata={"control": True})


def _current(folder: Path, content_hash: str) -> RewardModel | None:
    """The reward model in ``folder`` when it was trained on labels of ``content_hash``."""
    if not (folder / "config.json").is_file():
        return None
    model = RewardModel.load(folder)
    trained = model.meta.get("trained_on") or {}
    return model if trained.get("content_hash") == content_hash else None


def summary_rows(results: Mapping[str, AlignResult], own: Mapping[str, str] | None = None
                 ) -> list[dict[str, Any]]:
    """One row per aligned policy: SR, min d_h, whether RAW shipped, and the win against RAW
    under the participant's own teacher (``own``: participant -> judge name; simulations)."""
    rows = []
    for who, r in results.items():
        e = r.evaluation
        judge = (own or {}).get(who)
        win = (r.win_rates.get(judge) or {}).get("rate") if judge else None
        rows.append({"who": who, "success_rate": e["success_rate"],
                     "min_human_distance": e["min_human_distance"], "shipped_raw": r.shipped_raw,
                     "predicted_win": r.predicted_win, "own_teacher": judge, "own_win": win})
    return rows

"""The study pipeline on simulated participants: does the report find who holds which
preference, and does each person's aligned policy win under that person's own teacher?

    python -m enquery.experiments.study_simulation --out runs/study_sim

Five participants hold five of the panel's eight scripted preferences, drawn before any run by
``np.random.default_rng(58).choice(8, 5, replace=False)``, each flipping a label with
probability ``--noise`` (0.1); a sixth answers at random (the one the checks must flag). They
answer the shipped EnQ queries (``enq_queries``, 200 pairs) through the study app. Then the
report (agreement, checks, reward models, closest teacher) and the alignment per person at
the unified recipe, judged on the reported scenes by each participant's own teacher. Writes
``OUT/summary.json``; cards/experiments/study_simulation holds the result.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from enquery.jobs.align import AlignJob
from enquery.study.align import align_study
from enquery.study.analysis import analyse
from enquery.study.app import StudyApp
from enquery.study.export import export_study
from enquery.study.journal import StudyJournal
from enquery.study.report import write_report
from enquery.study.simulate import SimulatedParticipant, answer_all
from enquery.study.store import StudySettings, create_study
from enquery.teachers.simulated import PANEL, make_teacher

SCRIPTED = PANEL[:8]
DRAW_SEED = 58


def drawn_teachers() -> list[str]:
    """The five preferences of the simulated participants (the fixed draw)."""
    return [SCRIPTED[i] for i in np.random.default_rng(DRAW_SEED).choice(8, 5, replace=False)]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--queries", default="enq_queries")
    parser.add_argument("--noise", type=float, default=0.1)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    from enquery import paths

    t0 = time.perf_counter()
    teachers = [*drawn_teachers(), "random"]
    study = create_study(args.out, Path(paths.resolve(args.queries)),
                         StudySettings(participants=len(teachers), seed=args.seed),
                         command="python -m enquery.experiments.study_simulation")
    journal = StudyJournal(study.journal_path, study.plan_sha256,
                           {p: len(plan.items) for p, plan in study.plans.items()})
    app = StudyApp(study, journal)
    holds = dict(zip(study.plans, teachers, strict=True))
    for k, (p, t) in enumerate(holds.items()):
        answer_all(app, p, SimulatedParticipant(t, args.noise), np.random.default_rng([args.seed, k]))
    exported = export_study(study, journal)
    analysis = analyse(study, exported, args.seed)
    write_report(study, analysis)
    t_report = time.perf_counter() - t0
    judges = {t: make_teacher(t) for t in teachers if t != "random"}
    results = align_study(study, exported, AlignJob(), seed=args.seed, judges=judges)
    summary = {
        "holds": holds, "noise": args.noise,
        "flagged": [p for p, o in exported.outcomes.items() if o.flagged],
        "closest_teacher": {p: analysis.best_teacher(p) for p in study.plans},
        "recovered": sum(analysis.best_teacher(p)[0] == t for p, t in holds.items()
                         if t != "random"),
        "alpha_not_flagged": analysis.to_dict()["alpha_interval_not_flagged"],
        "reward_models": analysis.to_dict()["reward_models"],
        "aligned": {who: {"shipped_raw": r.shipped_raw,
                          "success_rate": r.evaluation["success_rate"],
                          "min_human_distance": r.evaluation["min_human_distance"],
                          "own_teacher": holds.get(who),
                          "own_win": (r.win_rates.get(holds.get(who, "")) or {}).get("rate"),
                          "win_rates": {n: w.get("rate") for n, w in r.win_rates.items()}}
                    for who, r in results.items()},
        "wall_s": {"answers_and_report": round(t_report, 1),
                   "total": round(time.perf_counter() - t0, 1)},
    }
    (args.out / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    print(json.dumps({k: summary[k] for k in ("flagged", "recovered", "closest_teacher")},
                     indent=1))
    for who, row in summary["aligned"].items():
        print(who, row["own_teacher"], row["own_win"], row["success_rate"],
              row["min_human_distance"], row["shipped_raw"])


if __name__ == "__main__":
    main()

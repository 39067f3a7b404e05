"""A study's answers as versioned label datasets, and its card.

* ``datasets/labels_<id>``: one participant's labels of the study queries (a normal
  preference-label dataset: ``enquery train-reward`` reads it), with the columns participant,
  position, swapped, response_ms and comment, and the attention-check record in the manifest;
* ``datasets/pooled_queries`` + ``datasets/labels_pooled``: every answer of the participants
  the checks did not flag, one query per answer (the same segments, renumbered, with the
  source query id), so that a model trained on it sees each person's answer once;
* ``README.md``: the study card (ids only, dates, queries, checks).

Each export is a new version only when the answers changed (an identical export adds none).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from enquery import paths
from enquery.datasets.versions import Version
from enquery.fileio import atomic_write
from enquery.queries.dataset import write_labels, write_queries
from enquery.queries.types import QueryPair
from enquery.study.journal import StudyJournal
from enquery.study.outcomes import MIN_CONSISTENCY, Outcome, outcome
from enquery.study.store import Study

POOLED = "pooled"


@dataclass(frozen=True)
class Export:
    """What an export wrote: each participant's label version (None: no answer yet), the
    pooled one (None: nobody left to pool) and every participant's outcome."""
    labels: dict[str, Version | None]
    pooled: Version | None
    outcomes: dict[str, Outcome]


def label_dir(study: Study, who: str) -> Path:
    """The label dataset of a participant id or ``pooled``."""
    return study.root / "datasets" / f"labels_{who}"


def outcomes_of(study: Study, journal: StudyJournal) -> dict[str, Outcome]:
    """Every participant's answers read against their plan."""
    return {p: outcome(plan, journal.of(p)) for p, plan in study.plans.items()}


def export_study(study: Study, journal: StudyJournal, command: str = "") -> Export:
    """Write the label datasets and the card from the journal (see the module doc)."""
    outcomes = outcomes_of(study, journal)
    versions: dict[str, Version | None] = {}
    source = {"study": paths.shown(study.root), "plan_sha256": study.plan_sha256}
    for p, o in outcomes.items():
        if not o.answers:
            versions[p] = None
            continue
        by_id = {a.query_id: a for a in o.answers}
        versions[p] = write_labels(
            label_dir(study, p), study.queries, {q: a.preference for q, a in by_id.items()},
            teacher=f"participant {p}", command=command,
            metadata={**source, "participant": p, "attention_checks": o.checks(),
                      "skipped": o.skipped, "unanswered": o.unanswered},
            columns={"participant": {q: p for q in by_id},
                     "position": {q: a.position for q, a in by_id.items()},
                     "swapped": {q: a.swapped for q, a in by_id.items()},
                     "response_ms": {q: a.response_ms for q, a in by_id.items()},
                     "comment": {q: a.comment for q, a in by_id.items()}})
    pooled = _pooled(study, outcomes, source, command)
    write_study_card(study, journal, outcomes, versions, pooled)
    return Export(versions, pooled, outcomes)


def _pooled(study: Study, outcomes: dict[str, Outcome], source: dict[str, Any],
            command: str) -> Version | None:
    kept = [o for o in outcomes.values() if not o.flagged and o.answers]
    if not kept:
        return None
    by_id = {p.query_id: p for p in study.queries.pairs}
    rows = [(o.participant, a) for o in kept for a in o.answers]
    pairs = [QueryPair(n, by_id[a.query_id].a, by_id[a.query_id].b)
             for n, (_, a) in enumerate(rows)]
    qv = write_queries(study.root / "datasets/pooled_queries", study.queries.pool_version, pairs,
                       method=str(study.queries.version.manifest.get("method", "enq")),
                       command=command, metadata={**source, "pooled_from": [
                           o.participant for o in kept]})
    from enquery.queries.dataset import read_queries

    pooled_queries = read_queries(qv.root, qv.name)
    n = range(len(rows))
    return write_labels(
        label_dir(study, POOLED), pooled_queries, {i: rows[i][1].preference for i in n},
        teacher="participants pooled", command=command,
        metadata={**source, "participants": [o.participant for o in kept],
                  "left_out": {p: o.reasons for p, o in outcomes.items() if o.flagged}},
        columns={"participant": {i: rows[i][0] for i in n},
                 "source_query_id": {i: rows[i][1].query_id for i in n},
                 "position": {i: rows[i][1].position for i in n},
                 "response_ms": {i: rows[i][1].response_ms for i in n}})


def write_study_card(study: Study, journal: StudyJournal, outcomes: dict[str, Outcome],
                     versions: dict[str, Version | None], pooled: Version | None) -> Path:
    """``STUDY/README.md``: who took part (ids only), when, which queries and checks."""
    times = sorted(a.at for a in journal.answers.values() if a.at)
    s = study.data["settings"]
    q, c = study.data["queries"], study.data["checks"]
    lines = [
        "# Preference study", "",
        f"Made {study.data['created']} with `{study.data.get('command') or 'enquery study serve'}`."
        f" Answers from {times[0] if times else '-'} to {times[-1] if times else '-'}.", "",
        f"- **Queries**: `{q['path']}@{q['version']}` ({len(study.queries.pairs)} pairs, "
        f"content hash `{q['content_hash'][:12]}`), every participant answers every one.",
        f"- **Order**: a row of a balanced Latin square per participant over a seeded "
        f"relabelling of the queries (seed {s['seed']}); half the pairs per participant shown "
        "with the sides swapped. The order is in `study.json`.",
        f"- **Attention checks**: {s['repeats']} repeats (a pair again later, sides flipped) "
        f"and {s['obvious']} obvious pairs (a clean arrival against a collision, "
        f"`{c['path']}@{c['version']}`). Flagged: any obvious pair answered wrongly, or fewer "
        f"than {MIN_CONSISTENCY:.0%} of the repeats kept.",
        f"- **Journal**: `answers.journal.jsonl` ({len(journal.answers)} answers, "
        f"{journal.replaced} replaced this session).", "",
        "| participant | answered | skipped | obvious | repeats kept | flagged | labels |",
        "| --- | --- | --- | --- | --- | --- | --- |"]
    for p, o in outcomes.items():
        v = versions.get(p)
        lines.append(
            f"| {p} | {len(study.plans[p].items) - o.unanswered} of {len(study.plans[p].items)} "
            f"| {o.skipped} | {o.obvious_correct}/{o.obvious_total} | "
            f"{o.repeats_kept}/{o.repeats_total} | {'; '.join(o.reasons) or 'no'} | "
            f"{f'`datasets/labels_{p}@{v.name}`' if v else '-'} |")
    lines += ["", "Pooled labels (participants not flagged): "
              + (f"`datasets/labels_pooled@{pooled.name}` ({pooled.manifest['labels']} answers)"
                 if pooled else "none"), ""]
    return atomic_write(study.root / "README.md", "\n".join(lines))

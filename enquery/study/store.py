"""A study folder: its plan (``study.json``), the participants' tokens, the check pairs and the
answer journal.

::

    STUDY/study.json              the plan: queries, checks, every participant's items
    STUDY/tokens.json             each participant's link token (mode 0600; never in a card)
    STUDY/answers.journal.jsonl   every answer (enquery.study.journal)
    STUDY/datasets/check_pool, check_queries   the obvious attention-check pairs
    STUDY/datasets/labels_<id>, labels_pooled  the exported label datasets (enquery.study.export)

The plan is made once (``create_study``) and read by every later command (``open_study``):
serving again continues the same order, and another ``--queries`` or participant count is
refused rather than mixed in.
"""

from __future__ import annotations

import datetime as dt
import hashlib
import json
import os
import secrets
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from enquery import paths
from enquery.datasets.versions import open_version, reference
from enquery.errors import InvalidInputError
from enquery.fileio import atomic_write
from enquery.locks import hold_folder
from enquery.queries.dataset import QuerySet, read_queries
from enquery.study.config import StudySettings
from enquery.study.plan import ParticipantPlan, make_plan

STUDY_FORMAT = 1
PLAN_FILE, TOKENS_FILE, JOURNAL_FILE = "study.json", "tokens.json", "answers.journal.jsonl"


@dataclass(frozen=True)
class Study:
    """An opened study folder (the plan checked against the datasets it names)."""
    root: Path
    data: dict[str, Any]
    queries: QuerySet
    checks: QuerySet
    plans: dict[str, ParticipantPlan]

    @property
    def journal_path(self) -> Path:
        """Where the answers are."""
        return self.root / JOURNAL_FILE

    @property
    def plan_sha256(self) -> str:
        """The hash of the participants' items: what the journal binds to."""
        text = json.dumps([p.to_dict() for p in self.plans.values()], sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()

    def tokens(self) -> dict[str, str]:
        """participant -> link token (from ``tokens.json``, checked against the plan's hashes)."""
        path = self.root / TOKENS_FILE
        try:
            tokens = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise InvalidInputError(f"{path}: cannot read the participants' tokens ({exc})") from None
        hashes = self.data["token_sha256"]
        if not isinstance(tokens, dict) or set(tokens) != set(hashes) or any(
                _token_hash(str(tokens[p])) != hashes[p] for p in hashes):
            raise InvalidInputError(f"{path}: the tokens do not match {self.root / PLAN_FILE}")
        return {p: str(t) for p, t in tokens.items()}


def _token_hash(token: str) -> str:
    return hashlib.sha256(token.encode()).hexdigest()


def token_hashes(study: Study) -> dict[str, str]:
    """token sha256 -> participant (what the server looks a request's token up in)."""
    return {h: p for p, h in study.data["token_sha256"].items()}


def create_study(root: Path, queries_dir: Path, settings: StudySettings,
                 command: str = "") -> Study:
    """Make the study's plan, check pairs and tokens in a new folder ``root``."""
    from enquery.agents.policy_io import load_policy
    from enquery.study.checks import check_pairs, write_checks

    root = Path(root)
    if root.exists() and any(root.iterdir()):
        raise InvalidInputError(f"{root}: exists and is not a study folder (no {PLAN_FILE}); "
                                "choose a new --out")
    hold_folder(root, "this study folder")
    queries = read_queries(queries_dir)
    raw = load_policy(paths.RAW_POLICY)
    check_v = write_checks(root / "datasets/check_pool", root / "datasets/check_queries",
                           check_pairs(raw.act, raw.env_config, max(settings.obvious, 1),
                                       settings.seed), command=command, seed=settings.seed)
    checks = read_queries(check_v.root, check_v.name)
    plans = make_plan([p.query_id for p in queries.pairs], [p.query_id for p in checks.pairs],
                      settings.participants, settings.repeats, settings.obvious, settings.seed)
    tokens = {p.participant: secrets.token_urlsafe(24) for p in plans}
    data = {
        "study": STUDY_FORMAT, "command": command,
        "created": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
        "settings": settings.__dict__, "queries": reference(queries.version, root),
        "checks": reference(checks.version, root),
        "participants": [p.to_dict() for p in plans],
        "token_sha256": {p: _token_hash(t) for p, t in tokens.items()},
    }
    path = root / TOKENS_FILE
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w") as f:
        json.dump(tokens, f, indent=1)
        f.flush()
        os.fsync(f.fileno())
    atomic_write(root / PLAN_FILE, json.dumps(data, indent=1) + "\n")  # last: the study exists
    return open_study(root)


def open_study(root: Path) -> Study:
    """A study folder made by :func:`create_study`; errors name the file."""
    root = Path(root)
    path = root / PLAN_FILE
    if not path.is_file():
        raise InvalidInputError(f"{root}: not a study folder (no {PLAN_FILE}); make one with "
                                "`enquery study serve --queries DATASET --out STUDY`")
    try:
        data = json.loads(path.read_text())
        if data.get("study") != STUDY_FORMAT:
            raise ValueError(f"study format {data.get('study')!r}, expected {STUDY_FORMAT}")
        plans = {p.participant: p for p in map(ParticipantPlan.from_dict, data["participants"])}
        sets = {}
        for key in ("queries", "checks"):
            ref = data[key]
            v = open_version((root / ref["path"]).resolve(), ref["version"])
            if v.content_hash != ref["content_hash"]:
                raise ValueError(f"its {key} {ref['path']}@{ref['version']} changed (content "
                                 f"hash {v.content_hash[:12]}, recorded {ref['content_hash'][:12]})")
            sets[key] = read_queries(v.root, v.name)
    except (OSError, KeyError, TypeError, ValueError) as exc:
        raise InvalidInputError(f"{path}: not a readable study plan ({exc})") from None
    known = {p.query_id for p in sets["queries"].pairs}
    checks = {p.query_id for p in sets["checks"].pairs}
    for plan in plans.values():
        for item in plan.items:
            if item.query_id not in (checks if item.kind == "obvious" else known):
                raise InvalidInputError(f"{path}: {plan.participant}'s item {item} names a "
                                        "query its datasets do not have")
    return Study(root, data, sets["queries"], sets["checks"], plans)


def serve_study(root: Path, queries_dir: Path | None, settings: StudySettings | None,
                command: str = "") -> tuple[Study, bool]:
    """The study at ``root``: made now (True) from ``queries_dir`` with ``settings`` (None:
    the defaults), or the one already there (False; settings or queries that differ from its
    plan are refused)."""
    if not (Path(root) / PLAN_FILE).is_file():
        if queries_dir is None:
            raise InvalidInputError(f"{root}: no study yet; pass --queries DATASET to make one")
        return create_study(root, queries_dir, settings or StudySettings(), command), True
    hold_folder(Path(root), "this study folder")
    study = open_study(root)
    recorded = StudySettings(**study.data["settings"])
    if settings is not None and settings != recorded:
        raise InvalidInputError(f"{root}: the study was made with {recorded}; it cannot change "
                                "(leave the settings out to continue it, or make a new study)")
    if queries_dir is not None:
        given = read_queries(queries_dir).version
        if given.content_hash != study.queries.version.content_hash:
            raise InvalidInputError(f"{root}: the study serves {study.data['queries']['path']}@"
                                    f"{study.data['queries']['version']}, not {queries_dir}")
    return study, False

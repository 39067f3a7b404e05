"""The active query job: candidates once, then rounds, each round a dataset version.

A run writes one pool version (every candidate's trajectories), and per round one version of
the query dataset (all queries asked so far, in the order asked; ``query_id`` = position) and
one of the label dataset (all answers so far). Each version's manifest carries the run's key
(a hash of the settings and of the policy files read) and the round; a killed run restarted
with the same settings reads the latest versions and continues with the next round, labelling
first a round whose queries were written but not yet answered.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path

import numpy as np

from enquery import paths
from enquery.active.rounds import Preference, RoundState, next_batch
from enquery.active.selection import enq_candidates
from enquery.configs.jobs import METHODS, ActiveQueryConfig, ActiveQueryJob  # noqa: F401
from enquery.datasets.pool import POOL_KIND, read_pool, write_pool
from enquery.datasets.version_write import check_dataset_target
from enquery.datasets.versions import Version, open_version, version_names
from enquery.envs.config import EnvConfig
from enquery.envs.scene import sample_scene
from enquery.errors import InvalidInputError
from enquery.hashing import artefact_hash
from enquery.jobs.queries import LabelConfig, query_teacher
from enquery.queries.dataset import (
    LABEL_KIND,
    QUERY_KIND,
    QuerySet,
    read_labels,
    read_queries,
    write_labels,
    write_queries,
)
from enquery.queries.segments import segment_queries
from enquery.queries.types import QueryPair, SegmentRef
from enquery.rollouts.rollout import rollout
from enquery.rollouts.trajectory import Trajectory


def candidates(source: Path, cfg: ActiveQueryConfig, seed: int
               ) -> tuple[list[Trajectory], list[QueryPair], EnvConfig]:
    """The candidate pool and pairs of ``cfg.method`` from ``source`` (an ensemble for EnQ,
    pi_raw for BL), on scenes of ``seed``."""
    if cfg.method == "enq":
        from enquery.agents.ensemble.io import load_ensemble

        members, _ = load_ensemble(source)
        env = members[0].env_config
        rng = np.random.default_rng([seed, 0xAC1])
        scenes = [sample_scene(rng, env) for _ in range(cfg.scenes)]
        per_member = [rollout(m.act, scenes, env, policy_id=f"member_{i}")
                      for i, m in enumerate(members)]
        pool = [per_member[m][s] for s in range(len(scenes)) for m in range(len(members))]
        pairs = enq_candidates(pool, len(members))
    else:
        from enquery.agents.policy_io import load_policy

        policy = load_policy(source)
        env = policy.env_config
        rng = np.random.default_rng([seed, 0xAC2])
        scenes = [sample_scene(rng, env) for _ in range(cfg.scenes)]
        pool = rollout(policy.act, scenes, env, policy_id="pi_raw")
        pairs = segment_queries(pool, cfg.candidate_pairs, cfg.segment_length, rng)
    if len(pairs) < cfg.active.queries:
        raise InvalidInputError(f"{paths.shown(source)}: {len(pairs)} candidate pairs for "
                                f"N_Q = {cfg.active.queries}; use more scenes")
    return pool, pairs, env


def run_key(source: Path, cfg: ActiveQueryConfig, teacher: LabelConfig) -> str:
    text = json.dumps({"config": asdict(cfg), "teacher": asdict(teacher),
                       "source_sha256": artefact_hash(source)}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()


def _latest(root: Path, kind: str, key: str) -> Version | None:
    """The latest version of the run ``key`` at ``root`` (None: no dataset yet); another run's
    dataset is refused, so two runs never interleave their rounds."""
    if not Path(root).exists() or not version_names(root):
        return None
    v = open_version(root)
    if v.manifest.get("kind") != kind or v.manifest.get("active_key") != key:
        raise InvalidInputError(f"{root}: holds another run's {kind} (other settings, teacher or "
                                "policy); resume with the same settings or choose another folder")
    return v


def _round_journal(labels_dir: Path) -> Callable[[QuerySet, tuple[int, int] | None], Path]:
    """Each round's answers go to their own journal, bound to that round's query version."""
    def path(_queries: QuerySet, round_info: tuple[int, int] | None) -> Path:
        r = round_info[0] if round_info is not None else 1
        return labels_dir.with_name(f"{labels_dir.name}.round{r:03d}.journal.jsonl")

    return path


def make_active_queries(source: Path, cfg: ActiveQueryConfig, out: Path, pool_dir: Path,
                        labels_dir: Path, teacher: LabelConfig | None = None,
                        command: str = "", progress: Callable[[str], None] | None = None,
                        port: int = 0, on_ready: Callable[[str], None] | None = None
                        ) -> tuple[Version, Version, Version]:
    """Run (or resume) every round; returns the pool, the last query and label versions.
    With ``teacher.teacher == "human"`` one labelling page on 127.0.0.1:``port`` serves the
    rounds (``on_ready`` gets its address)."""
    teacher = teacher or LabelConfig()  # (LabelConfig refuses an unknown teacher)
    dirs = [Path(out).resolve(), Path(pool_dir).resolve(), Path(labels_dir).resolve()]
    if len(set(dirs)) != 3:
        raise InvalidInputError(f"{out}: queries, pool and labels need three folders")
    check_dataset_target(out, QUERY_KIND)
    check_dataset_target(pool_dir, POOL_KIND)
    check_dataset_target(labels_dir, LABEL_KIND)
    key = run_key(source, cfg, teacher)
    seed = cfg.active.seed
    pool_version = _latest(pool_dir, POOL_KIND, key)
    pairs: list[QueryPair]
    if pool_version is None:
        pool, pairs, env = candidates(source, cfg, seed)
        pool_version = write_pool(pool_dir, pool, command=command, metadata={
            "active_key": key, "source": paths.shown(source), "source_sha256": artefact_hash(source),
            "seed": seed, "env": env.to_dict(),
            "candidates": [[p.a.episode, p.a.start, p.a.stop, p.b.episode, p.b.start, p.b.stop]
                           for p in pairs]})
    else:
        pool, _ = read_pool(pool_version.root, pool_version.name)
        pairs = _stored_candidates(pool_version)
    state, pending = _resume_state(out, labels_dir, key)
    teach = query_teacher(teacher, _round_journal(Path(labels_dir)), port, on_ready)
    targets = cfg.active.targets()

    def finish_round(qset: QuerySet, asked: RoundState, before: int) -> RoundState:
        answers = teach.label(qset, list(range(before, len(asked.chosen))),
                              (asked.rounds_done, cfg.active.rounds))
        done = RoundState(asked.chosen, asked.labels[:before] + tuple(answers), asked.rounds_done)
        _write_round_labels(labels_dir, qset, done, key, teacher, command)
        if progress is not None:
            progress(f"round {done.rounds_done}/{len(targets)}: {len(done.chosen)} queries asked")
        return done

    try:
        if pending is not None:  # a round's queries were written, its labels were not
            state = finish_round(pending[0], state, pending[1])
        for r in range(state.rounds_done, len(targets)):
            new = next_batch(pairs, pool, state, targets[r] - len(state.chosen), cfg.active)
            asked = RoundState(state.chosen + tuple(new), state.labels + (None,) * len(new), r + 1)
            qset = _write_round_queries(out, pool_version, pairs, asked, key, cfg, command)
            state = finish_round(qset, asked, len(state.chosen))
    finally:
        teach.close()
    return pool_version, open_version(out), open_version(labels_dir)


def _stored_candidates(v: Version) -> list[QueryPair]:
    rows = v.manifest.get("candidates")
    if not isinstance(rows, list) or not rows:
        raise InvalidInputError(f"{v.path / 'manifest.json'}: no candidate list")
    return [QueryPair(i, SegmentRef(*r[:3]), SegmentRef(*r[3:])) for i, r in enumerate(rows)]


def _resume_state(out: Path, labels_dir: Path, key: str
                  ) -> tuple[RoundState, tuple[QuerySet, int] | None]:
    """The state after the last labelled round, and the last round's query set with the number
    of queries asked before it when its labels are missing."""
    qv = _latest(out, QUERY_KIND, key)
    lv = _latest(labels_dir, LABEL_KIND, key)
    if qv is None:
        return RoundState(), None
    chosen = [int(c) for c in qv.manifest["candidates"]]
    q_round = int(qv.manifest["round"])
    prefs = read_labels(lv.root, lv.name).preferences if lv is not None else {}
    l_round = int(lv.manifest["round"]) if lv is not None else 0
    labels: list[Preference] = [prefs.get(i) for i in range(len(chosen))]
    state = RoundState(tuple(chosen), tuple(labels), q_round)
    if l_round == q_round:
        return state, None
    if l_round != q_round - 1:
        raise InvalidInputError(f"{labels_dir}: labels of round {l_round}, queries of round "
                                f"{q_round}; the datasets do not belong together")
    asked_before = int(lv.manifest["asked"]) if lv is not None else 0
    return state, (read_queries(qv.root, qv.name), asked_before)


def _write_round_queries(out: Path, pool_version: Version, pairs: list[QueryPair],
                         state: RoundState, key: str, cfg: ActiveQueryConfig,
                         command: str) -> QuerySet:
    asked = [QueryPair(i, pairs[c].a, pairs[c].b) for i, c in enumerate(state.chosen)]
    v = write_queries(out, pool_version, asked, method=cfg.method, command=command, metadata={
        "active_key": key, "round": state.rounds_done, "rounds": cfg.active.rounds,
        "select": cfg.active.select, "candidates": list(state.chosen),
        "active": asdict(cfg)})
    return read_queries(v.root, v.name)


def _write_round_labels(labels_dir: Path, qset: QuerySet, state: RoundState, key: str,
                        teacher: LabelConfig, command: str) -> Version:
    labels = {i: float(p) for i, p in enumerate(state.labels) if p is not None}
    return write_labels(labels_dir, qset, labels, teacher=teacher.teacher, command=command,
                        metadata={"active_key": key, "round": state.rounds_done,
                                  "asked": len(state.chosen), "seed": teacher.seed})

"""The query and label jobs: EnQ ensemble pairs, BL segment pairs, teacher labels."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from enquery import paths
from enquery.agents.ensemble.io import load_ensemble
from enquery.agents.policy_io import load_policy
from enquery.configs.jobs import (  # noqa: F401
    EnsembleQueryConfig,
    EnsembleQueryJob,
    LabelConfig,
    LabelJob,
    SegmentQueryConfig,
    SegmentQueryJob,
)
from enquery.datasets.pool import POOL_KIND, write_pool
from enquery.datasets.version_write import check_dataset_target
from enquery.datasets.versions import Version
from enquery.envs.scene import sample_scene
from enquery.errors import InvalidInputError
from enquery.hashing import artefact_hash
from enquery.queries.dataset import (
    LABEL_KIND,
    QUERY_KIND,
    read_queries,
    write_labels,
    write_queries,
)
from enquery.queries.ensemble import ensemble_queries
from enquery.queries.segments import segment_queries
from enquery.queries.types import QueryPair, SegmentRef
from enquery.rollouts.rollout import rollout
from enquery.rollouts.trajectory import Trajectory
from enquery.teachers.protocol import QueryTeacher, SimulatedQueryTeacher


class QueryGenerationError(InvalidInputError):
    """The policies do not produce the trajectories a query needs."""


def make_ensemble_queries(ensemble_dir: Path, cfg: EnsembleQueryConfig, out: Path, pool_dir: Path,
                          command: str = "") -> tuple[Version, Version]:
    """EnQ: scenes from ``seed`` until ``count`` scenes gave a usable pair."""
    count, seed = cfg.queries, cfg.seed
    _check_targets(out, pool_dir)
    members, _ = load_ensemble(ensemble_dir)
    config = members[0].env_config
    rng = np.random.default_rng([seed, 0xE0])
    pool: list[Trajectory] = []
    pairs: list[QueryPair] = []
    tried, budget = 0, cfg.max_scenes_per_query * count
    while len(pairs) < count:
        if tried >= budget:
            raise QueryGenerationError(
                f"{paths.shown(ensemble_dir)}: {tried} scenes gave only {len(pairs)} of {count} "
                "queries (a query needs two members without collision or self-intersection); "
                "the ensemble's members fail too often for EnQ queries")
        scenes = [sample_scene(rng, config)
                  for _ in range(min(max(8, count - len(pairs)), budget - tried))]
        tried += len(scenes)
        chunk, chunk_pairs = ensemble_queries([m.act for m in members], scenes, config, rng)
        offset = len(pool)
        pool.extend(chunk)
        for p in chunk_pairs[: count - len(pairs)]:
            pairs.append(QueryPair(len(pairs), SegmentRef(p.a.episode + offset, p.a.start, p.a.stop),
                                   SegmentRef(p.b.episode + offset, p.b.start, p.b.stop)))
    pool, pairs = _queried_only(pool, pairs)
    pool_version = write_pool(pool_dir, pool, command=command,
                              metadata={"source": paths.shown(ensemble_dir), "seed": seed,
                                        "source_sha256": artefact_hash(ensemble_dir),
                                        "env": config.to_dict()})
    return pool_version, write_queries(out, pool_version, pairs, method="enq", command=command,
                                       metadata={"seed": seed})


def _check_targets(out: Path, pool_dir: Path) -> None:
    if Path(out).resolve() == Path(pool_dir).resolve():
        raise InvalidInputError(f"{out}: the query dataset and its pool need two folders")
    check_dataset_target(out, QUERY_KIND)
    check_dataset_target(pool_dir, POOL_KIND)


def _queried_only(pool: list[Trajectory], pairs: list[QueryPair]
                  ) -> tuple[list[Trajectory], list[QueryPair]]:
    """Keep the trajectories that queries use (published pools stay small), renumbered."""
    used = sorted({p.a.episode for p in pairs} | {p.b.episode for p in pairs})
    new = {old: i for i, old in enumerate(used)}

    def ref(r: SegmentRef) -> SegmentRef:
        return SegmentRef(new[r.episode], r.start, r.stop)

    return [pool[i] for i in used], [QueryPair(p.query_id, ref(p.a), ref(p.b)) for p in pairs]


def make_segment_queries(policy_dir: Path, cfg: SegmentQueryConfig, out: Path, pool_dir: Path,
                         command: str = "") -> tuple[Version, Version]:
    """BL: ``episodes`` pi_raw trajectories on random scenes, ``count`` uniform segment pairs."""
    count, length, episodes, seed = cfg.queries, cfg.segment_length, cfg.episodes, cfg.seed
    _check_targets(out, pool_dir)
    policy = load_policy(policy_dir)
    rng = np.random.default_rng([seed, 0xB1])
    scenes = [sample_scene(rng, policy.env_config) for _ in range(episodes)]
    pool = rollout(policy.act, scenes, policy.env_config, policy_id="pi_raw")
    pairs = segment_queries(pool, count, length, rng)  # before any write: no orphan pool
    pool_version = write_pool(pool_dir, pool, command=command,
                              metadata={"source": paths.shown(policy_dir), "seed": seed,
                                        "source_sha256": artefact_hash(policy_dir),
                                        "env": policy.env_config.to_dict()})
    return pool_version, write_queries(out, pool_version, pairs, method="bl", command=command,
                                       metadata={"seed": seed, "segment_length": length})


def query_teacher(cfg: LabelConfig, journal_for: Any = None, port: int = 0,
                  on_ready: Callable[[str], None] | None = None) -> QueryTeacher:
    """The teacher ``cfg`` names: a simulated one, or a person on the labelling page
    (``journal_for(query_set, round_info)`` gives each set's journal path)."""
    if cfg.teacher == "human":
        from enquery.teachers.human import HumanTeacher

        if journal_for is None:
            raise InvalidInputError("a person's labels need a journal path")
        return HumanTeacher(journal_for, port, on_ready)
    return SimulatedQueryTeacher(cfg.teacher, cfg.seed)


def label_queries(queries_dir: Path, cfg: LabelConfig, out: Path, command: str = "",
                  port: int = 0, journal: Path | None = None,
                  on_ready: Callable[[str], None] | None = None) -> Version | None:
    """Label every query of a dataset, as a new version of the label dataset at ``out``: by a
    simulated teacher, or (``cfg.teacher == "human"``) by a person on the labelling page on
    127.0.0.1:``port`` until every query is answered or Ctrl-C (the journal, default
    ``OUT.journal.jsonl``, keeps every answer, so a restart continues). None when a person
    gave no answer yet."""
    check_dataset_target(out, LABEL_KIND)
    queries = read_queries(queries_dir)
    journal_path = journal or out.with_name(out.name + ".journal.jsonl")
    teacher = query_teacher(cfg, lambda _q, _r: journal_path, port, on_ready)
    try:
        ids = [p.query_id for p in queries.pairs]
        answers = teacher.label(queries, ids)
    finally:
        teacher.close()
    labels = {i: a for i, a in zip(ids, answers, strict=True) if a is not None}
    if not labels and cfg.teacher == "human":
        return None
    return write_labels(out, queries, labels, teacher=cfg.teacher, command=command,
                        metadata=teacher.metadata())

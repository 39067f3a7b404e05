"""The query and label jobs behind ``enquery query ...`` and ``enquery label``."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from enquery.agents.ensemble.io import load_ensemble
from enquery.agents.policy_io import load_policy
from enquery.datasets.pool import write_pool
from enquery.datasets.versions import Version
from enquery.envs.scene import sample_scene
from enquery.queries.dataset import read_queries, write_labels, write_queries
from enquery.queries.ensemble import ensemble_queries
from enquery.queries.segments import segment_queries
from enquery.queries.types import QueryPair, SegmentRef
from enquery.rollouts.rollout import rollout
from enquery.rollouts.trajectory import Trajectory
from enquery.teachers.simulated import make_teacher


def make_ensemble_queries(ensemble_dir: Path, count: int, seed: int, out: Path, pool_dir: Path,
                          command: str = "") -> tuple[Version, Version]:
    """EnQ: scenes from ``seed`` until ``count`` scenes gave a usable pair."""
    members, _ = load_ensemble(ensemble_dir)
    config = members[0].env_config
    rng = np.random.default_rng([seed, 0xE0])
    pool: list[Trajectory] = []
    pairs: list[QueryPair] = []
    while len(pairs) < count:
        scenes = [sample_scene(rng, config) for _ in range(max(8, count - len(pairs)))]
        chunk, chunk_pairs = ensemble_queries([m.act for m in members], scenes, config, rng)
        offset = len(pool)
        pool.extend(chunk)
        for p in chunk_pairs[: count - len(pairs)]:
            pairs.append(QueryPair(len(pairs), SegmentRef(p.a.episode + offset, p.a.start, p.a.stop),
                                   SegmentRef(p.b.episode + offset, p.b.start, p.b.stop)))
    pool, pairs = _queried_only(pool, pairs)
    pool_version = write_pool(pool_dir, pool, command=command,
                              metadata={"source": str(ensemble_dir), "seed": seed})
    return pool_version, write_queries(out, pool_version, pairs, method="enq", command=command,
                                       metadata={"seed": seed})


def _queried_only(pool: list[Trajectory], pairs: list[QueryPair]
                  ) -> tuple[list[Trajectory], list[QueryPair]]:
    """Keep the trajectories that queries use (published pools stay small), renumbered."""
    used = sorted({p.a.episode for p in pairs} | {p.b.episode for p in pairs})
    new = {old: i for i, old in enumerate(used)}

    def ref(r: SegmentRef) -> SegmentRef:
        return SegmentRef(new[r.episode], r.start, r.stop)

    return [pool[i] for i in used], [QueryPair(p.query_id, ref(p.a), ref(p.b)) for p in pairs]


def make_segment_queries(policy_dir: Path, count: int, length: int, episodes: int, seed: int,
                         out: Path, pool_dir: Path, command: str = "") -> tuple[Version, Version]:
    """BL: ``episodes`` pi_raw trajectories on random scenes, ``count`` uniform segment pairs."""
    policy = load_policy(policy_dir)
    rng = np.random.default_rng([seed, 0xB1])
    scenes = [sample_scene(rng, policy.env_config) for _ in range(episodes)]
    pool = rollout(policy.act, scenes, policy.env_config, policy_id="pi_raw")
    pool_version = write_pool(pool_dir, pool, command=command,
                              metadata={"source": str(policy_dir), "seed": seed})
    pairs = segment_queries(pool, count, length, rng)
    return pool_version, write_queries(out, pool_version, pairs, method="bl", command=command,
                                       metadata={"seed": seed, "segment_length": length})


def label_queries(queries_dir: Path, teacher_name: str, seed: int, out: Path,
                  command: str = "") -> Version:
    queries = read_queries(queries_dir)
    teacher = make_teacher(teacher_name)
    rng = np.random.default_rng([seed, 0x1A])
    labels = {}
    for p in queries.pairs:
        pref = teacher(queries.segment(p.a), queries.segment(p.b), rng)
        if pref is not None:
            labels[p.query_id] = pref
    return write_labels(out, queries, labels, teacher=teacher_name, command=command,
                        metadata={"seed": seed})


def label_by_human(queries_dir: Path, out: Path, port: int = 0, journal: Path | None = None,
                   command: str = "", on_ready: object = None) -> Version | None:
    """Serve the labelling page until all queries are answered or Ctrl-C; the journal keeps
    every answer, so a restart continues. Writes a label dataset when there are answers."""
    from enquery.teachers.human import Journal, LabelApp, serve_until_done

    queries = read_queries(queries_dir)
    journal_path = journal or out.with_name(out.name + ".journal.jsonl")
    app = LabelApp(queries, Journal(journal_path))
    serve_until_done(app, port, on_ready=on_ready)
    prefs = app.journal.preferences()
    if not prefs:
        return None
    return write_labels(out, queries, prefs, teacher="human", command=command,
                        metadata={"journal": str(journal_path),
                                  "skipped": len(app.journal.answers) - len(prefs)})

"""Query-pair and preference-label datasets: versioned parquet tables that reference a pool.

A query dataset version holds ``queries.parquet`` (query_id, a_episode, a_start, a_stop,
b_episode, b_start, b_stop) and its manifest names the pool (path relative to the query
dataset), the pool version and its content hash. A label dataset version holds
``labels.parquet`` (query_id, preference, teacher) with preference 1 = A preferred, 0 = B,
0.5 = equal, and references the query dataset the same way. Readers check every reference.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from enquery.datasets.arrow import read_table
from enquery.datasets.card import write_dataset_card
from enquery.datasets.pool import EPISODES_FILE, read_pool
from enquery.datasets.replay_buffer import DatasetError
from enquery.datasets.version_write import write_version
from enquery.datasets.versions import Version, open_reference, open_version, reference
from enquery.queries.types import QueryPair, SegmentRef
from enquery.rollouts.trajectory import Trajectory

QUERY_KIND = "query-pairs"
LABEL_KIND = "preference-labels"
_Q_COLUMNS = ("query_id", "a_episode", "a_start", "a_stop", "b_episode", "b_start", "b_stop")
PREFERENCES = (0.0, 0.5, 1.0)  # B preferred, equal, A preferred


def _read_table(path: Path, columns: Sequence[str]) -> dict[str, list[Any]]:
    """The named columns of a parquet file; an error naming the file when one is missing."""
    table = read_table(path, columns)
    return {c: table.column(c).to_pylist() for c in columns}


def _integers(path: Path, table: dict[str, list[Any]], columns: Sequence[str]) -> None:
    for c in columns:
        bad = [v for v in table[c] if isinstance(v, bool) or not isinstance(v, int)]
        if bad:
            raise DatasetError(f"{path}: column {c!r} must hold integers, found {bad[0]!r}")


def _unique(path: Path, ids: list[int]) -> None:
    if len(set(ids)) != len(ids):
        dup = sorted({i for i in ids if ids.count(i) > 1})
        raise DatasetError(f"{path}: query ids {dup[:5]} appear more than once")


def write_queries(root: Path, pool: Version, pairs: Sequence[QueryPair], method: str,
                  command: str = "", metadata: dict[str, Any] | None = None) -> Version:
    """Write query ``pairs`` over ``pool`` as a new version of the query dataset at ``root``
    (``method``: "enq" or "bl"); every segment is checked against the pool's episode lengths."""
    if not pairs:
        raise DatasetError(f"{root}: no query pairs to write")
    lengths = pq.read_table(pool.file(EPISODES_FILE), columns=["length"]).column("length")
    lengths = lengths.to_pylist()
    for p in pairs:
        for ref in (p.a, p.b):
            if ref.episode >= len(lengths) or ref.stop > lengths[ref.episode]:
                raise DatasetError(
                    f"{root}: query {p.query_id} references episode {ref.episode} frames "
                    f"{ref.start}:{ref.stop}, which pool {pool.root}@{pool.name} does not have")
    table = pa.table({
        "query_id": [p.query_id for p in pairs],
        "a_episode": [p.a.episode for p in pairs], "a_start": [p.a.start for p in pairs],
        "a_stop": [p.a.stop for p in pairs],
        "b_episode": [p.b.episode for p in pairs], "b_start": [p.b.start for p in pairs],
        "b_stop": [p.b.stop for p in pairs],
    })

    def build(folder: Path) -> dict[str, Any]:
        pq.write_table(table, folder / "queries.parquet", compression="zstd")
        return {"method": method, "queries": len(pairs),
                "pool": reference(pool, root),
                **(metadata or {})}

    Path(root).mkdir(parents=True, exist_ok=True)
    version = write_version(root, build, kind=QUERY_KIND, command=command)
    write_dataset_card(root, f"enquery {method.upper()} query pairs")
    return version


@dataclass(frozen=True)
class QuerySet:
    """One version of a query dataset, with the pool version its segments refer to."""
    version: Version
    pairs: list[QueryPair]
    pool: list[Trajectory]
    pool_version: Version

    def segment(self, ref: SegmentRef) -> Trajectory:
        """The trajectory segment a :class:`SegmentRef` names (frames [start, stop) of a pool
        episode)."""
        return slice_trajectory(self.pool[ref.episode], ref.start, ref.stop)


def slice_trajectory(t: Trajectory, start: int, stop: int) -> Trajectory:
    """Steps [start, stop) of ``t`` with the states start .. stop."""
    return Trajectory(
        scene=t.scene, observations=t.observations[start:stop + 1], actions=t.actions[start:stop],
        rewards=t.rewards[start:stop], poses=t.poses[start:stop + 1],
        human_distance=t.human_distance[start:stop + 1],
        goal_distance=t.goal_distance[start:stop + 1], loops=t.loops[start:stop],
        outcome=t.outcome if stop == len(t) else "unfinished", policy_id=t.policy_id)


def read_queries(root: Path, version: str | None = None) -> QuerySet:
    """One version of a query dataset (the latest unless ``version`` pins one), hash-checked, with
    its pool."""
    v = open_version(root, version)
    if v.manifest.get("kind") != QUERY_KIND:
        raise DatasetError(f"{v.path / 'manifest.json'}: not a query dataset")
    pool_version = open_reference(v, "pool")
    pool, _ = read_pool(pool_version.root, pool_version.name)
    path = v.file("queries.parquet")
    table = _read_table(path, _Q_COLUMNS)
    _integers(path, table, _Q_COLUMNS)
    _unique(path, table["query_id"])
    pairs = []
    for row in zip(*(table[c] for c in _Q_COLUMNS), strict=True):
        qid, ae, a0, a1, be, b0, b1 = row
        for episode, stop in ((ae, a1), (be, b1)):
            if not 0 <= episode < len(pool) or stop > len(pool[episode]):
                raise DatasetError(f"{path}: query {qid} references episode {episode} frames up "
                                   f"to {stop}, which pool {pool_version.name} does not have "
                                   f"({len(pool)} episodes)")
        try:
            pairs.append(QueryPair(qid, SegmentRef(ae, a0, a1), SegmentRef(be, b0, b1)))
        except ValueError as exc:
            raise DatasetError(f"{path}: query {qid}: {exc}") from exc
    return QuerySet(v, pairs, pool, pool_version)


def write_labels(root: Path, queries: QuerySet, labels: dict[int, float], teacher: str,
                 command: str = "", metadata: dict[str, Any] | None = None,
                 columns: dict[str, dict[int, Any]] | None = None) -> Version:
    """Write ``labels`` (query id -> 1 / 0 / 0.5) for ``queries`` as a new version of the label
    dataset at ``root``. ``columns``: more per-label columns (name -> query id -> value), e.g.
    a study's participant, position and response time; readers of labels ignore them."""
    if not labels:
        raise DatasetError(f"{root}: no labels to write")
    known = {p.query_id for p in queries.pairs}
    unknown = sorted(set(labels) - known)
    if unknown:
        raise DatasetError(f"{root}: labels for queries {unknown[:5]} that "
                           f"{queries.version.path} does not have")
    odd = sorted(q for q, p in labels.items() if float(p) not in PREFERENCES)
    if odd:
        raise DatasetError(f"{root}: preferences of queries {odd[:5]} are not one of "
                           f"{list(PREFERENCES)}")
    ids = sorted(labels)
    extra = columns or {}
    clash = sorted(set(extra) & {"query_id", "preference", "teacher"})
    if clash or any(set(v) != set(ids) for v in extra.values()):
        raise DatasetError(f"{root}: extra label columns must not be named {clash} and must "
                           "hold a value for every label")
    table = pa.table({"query_id": ids, "preference": [float(labels[i]) for i in ids],
                      "teacher": [teacher] * len(ids),
                      **{name: [values[i] for i in ids] for name, values in extra.items()}})

    def build(folder: Path) -> dict[str, Any]:
        pq.write_table(table, folder / "labels.parquet", compression="zstd")
        return {"teacher": teacher, "labels": len(ids),
                "queries": reference(queries.version, root),
                **(metadata or {})}

    Path(root).mkdir(parents=True, exist_ok=True)
    version = write_version(root, build, kind=LABEL_KIND, command=command)
    write_dataset_card(root, f"enquery preference labels ({teacher})")
    return version


@dataclass(frozen=True)
class PreferenceSet:
    """One version of a preference-label dataset with the query set it labels
    (``enquery.load_preferences`` wraps it)."""
    version: Version
    queries: QuerySet
    preferences: dict[int, float]

    def pairs(self) -> list[tuple[Trajectory, Trajectory, float]]:
        """(segment A, segment B, label) per labelled query, in query-id order."""
        return [(a, b, label) for _, a, b, label in self.labelled()]

    def labelled(self) -> list[tuple[int, Trajectory, Trajectory, float]]:
        """(query id, segment A, segment B, label) per labelled query, in query-id order."""
        by_id = {p.query_id: p for p in self.queries.pairs}
        return [(q, self.queries.segment(by_id[q].a), self.queries.segment(by_id[q].b), pref)
                for q, pref in sorted(self.preferences.items())]


def read_labels(root: Path, version: str | None = None) -> PreferenceSet:
    """One version of a label dataset (the latest unless ``version`` pins one), hash-checked, with
    its queries and their pool."""
    v = open_version(root, version)
    if v.manifest.get("kind") != LABEL_KIND:
        raise DatasetError(f"{v.path / 'manifest.json'}: not a preference-label dataset")
    qv = open_reference(v, "queries", "query dataset")
    queries = read_queries(qv.root, qv.name)
    path = v.file("labels.parquet")
    table = _read_table(path, ("query_id", "preference"))
    _integers(path, table, ("query_id",))
    _unique(path, table["query_id"])
    prefs = {}
    for q, p in zip(table["query_id"], table["preference"], strict=True):
        if isinstance(p, bool) or not isinstance(p, int | float) or float(p) not in PREFERENCES:
            raise DatasetError(f"{path}: query {q} has preference {p!r}; a label is one of "
                               f"{list(PREFERENCES)} (1 = A preferred, 0 = B, 0.5 = equal)")
        prefs[q] = float(p)
    known = {p.query_id for p in queries.pairs}
    missing = sorted(set(prefs) - known)
    if missing:
        raise DatasetError(f"{path}: labels for queries {missing[:5]} not in {qv.path}")
    return PreferenceSet(v, queries, prefs)
